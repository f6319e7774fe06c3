"""Stable terrain proposed from the strip and the mosaic, horizontal misregistration, Nuth–Kääb.

Science on synthetic arrays with known offsets, shifts and outliers; the real Longyearbyen crop
with its known 20 m shift; the `register` and `run` commands on the sample scene and on copies
of its strip shifted horizontally (the issue-17 case: 4 m and 10 m kept status ok).
"""

import json
import shutil

import numpy as np
import pytest
import rasterio
import shapely
from click.testing import CliRunner
from rasterio.transform import Affine

from melange_cli.cli import cli
from melange_cli.config import terminus_config_from_dict
from melange_cli.io.rasters import Grid
from melange_cli.science import stable_terrain as st
from tests.cli.test_cli import register_args, strip_path
from tests.conftest import ROOT, SAMPLE, real

TRUTH = json.loads((SAMPLE / "truth.json").read_text()) if (SAMPLE / "truth.json").exists() else {}
needs_sample = pytest.mark.skipif(not TRUTH, reason="no sample scene")
OFFSET_TOL_M = 0.02  # proposed rock against the scene's true offset
SHIFT_TOL_M = 0.1  # Nuth–Kääb against the known horizontal shift


def terrain(x, y):
    """Hills facing every way, slopes mostly 4-22 degrees."""
    return 80 * np.sin(x / 300) * np.cos(y / 420) + 30 * np.sin((x + y) / 170)


def lattice(step=10.0, size=3000.0):
    xs, ys = np.arange(0, size, step) + step / 2, np.arange(size, 0, -step) - step / 2
    return np.meshgrid(xs, ys)


# --------------------------------------------------------------------------- science
def test_gradient_slope_and_aspect_of_a_plane():
    x, y = lattice(step=10.0, size=200.0)
    z = -0.5 * x + 0.0 * y  # falls towards the east, 0.5 m/m
    gx, gy = st.gradient(z, 10.0)
    slope, aspect = st.slope_aspect(gx, gy)
    np.testing.assert_allclose(gx, -0.5)
    np.testing.assert_allclose(gy, 0.0, atol=1e-12)
    np.testing.assert_allclose(slope, np.degrees(np.arctan(0.5)))
    np.testing.assert_allclose(aspect, 90.0)
    _, north = st.slope_aspect(np.zeros(1), np.array([-1.0]))  # falls towards the north
    assert north[0] == pytest.approx(0.0)
    assert st.compass(135.0) == "SE" and st.compass(350.0) == "N"


def test_stable_terrain_recovers_the_offset_despite_outliers_and_steep_ground():
    rng = np.random.default_rng(3)
    n = 20_000
    mosaic = rng.uniform(50, 300, n)
    strip = mosaic + 1.3 + rng.normal(0, 0.3, n)  # offset mosaic − strip = −1.3 m
    slope = rng.uniform(0, 35, n)
    snow = rng.random(n) < 0.1
    strip[snow] += rng.uniform(3, 15, snow.sum())  # snow, clouds: far from the median
    strip[rng.random(n) < 0.05] = np.nan
    ter = st.stable_terrain(strip, mosaic, slope, max_slope_deg=20.0, k=3.0)
    assert ter.median_m == pytest.approx(-1.3, abs=0.01)
    assert ter.nmad_m == pytest.approx(0.3, rel=0.1)
    assert not (ter.mask & (slope >= 20)).any()
    assert (ter.mask & snow).sum() < 0.01 * snow.sum()
    d = (mosaic - strip)[ter.mask]
    assert np.mean(d) == pytest.approx(-1.3, abs=0.01)
    assert ter.n_stable == ter.mask.sum() > 0.5 * n * 20 / 35 and ter.iterations >= 2
    empty = st.stable_terrain(strip, mosaic, np.full(n, 40.0))
    assert empty.n_stable == 0 and empty.n_candidates == 0


def test_fjord_sides_of_an_oblique_fjord():
    axis = np.array([np.cos(np.radians(30)), np.sin(np.radians(30))])  # 30° north of east
    across = np.array([-axis[1], axis[0]])
    fjord = shapely.Polygon([tuple(a * axis + b * across) for a, b in
                             ((0, -600), (4000, -600), (4000, 600), (0, 600))])
    u = np.array([2000.0, 2000.0, 4500.0, -300.0, 2000.0])
    v = np.array([900.0, -900.0, 0.0, 0.0, 0.0])  # NW wall, SE wall, mouth, head, inside
    pts = u[:, None] * axis + v[:, None] * across
    sides, names = st.fjord_sides(fjord, pts[:, 0], pts[:, 1])
    assert names == ("NW wall", "SE wall")
    assert sides.tolist() == [1, -1, 0, 0, 0]


def test_fit_shift_and_nuth_kaab_recover_a_shift():
    rng = np.random.default_rng(0)
    x, y = lattice()
    mosaic = terrain(x, y)
    gx, gy = st.gradient(mosaic, 10.0)
    shift, dz = (4.0, -3.0), -1.2  # the strip drawn 4 m east, 3 m south, 1.2 m high

    def strip_at(px, py):
        return terrain(px - shift[0], py - shift[1]) - dz + rng.normal(0, 0.3, np.shape(px))

    fit = st.fit_shift((mosaic - strip_at(x, y)).ravel(), gx.ravel(), gy.ravel())
    assert (fit.shift_x_m, fit.shift_y_m, fit.dz_m) == pytest.approx((4.0, -3.0, -1.2), abs=0.05)
    assert fit.azimuth_deg == pytest.approx(np.degrees(np.arctan2(4, -3)) % 360, abs=1.0)
    co = st.nuth_kaab(x.ravel(), y.ravel(), mosaic.ravel(), gx.ravel(), gy.ravel(), strip_at)
    assert co.converged and co.iterations <= 5
    assert (co.shift_x_m, co.shift_y_m) == pytest.approx((-4.0, 3.0), abs=0.02)
    assert co.dz_m == pytest.approx(-1.2, abs=0.02)
    assert co.nmad_after_m == pytest.approx(0.3, rel=0.1) and co.nmad_before_m > 0.6
    # ground facing one way only cannot tell a horizontal shift from a vertical one
    plane = 0.3 * x
    flat_gx, flat_gy = st.gradient(plane, 10.0)
    assert st.fit_shift(np.zeros(x.size), flat_gx.ravel(), flat_gy.ravel()) is None


def test_misregistration_flags_walls_that_disagree_not_noise():
    rng = np.random.default_rng(1)
    x, y = lattice()
    mosaic = terrain(x, y)
    gx, gy = st.gradient(mosaic, 10.0)
    side = np.where(x > 1500, 1, -1).ravel()
    noise = rng.normal(0, 0.3, x.shape)
    ok = st.misregistration((-1.0 + noise).ravel(), side, ("E wall", "W wall"), gx.ravel(),
                            gy.ravel())
    assert not ok.flagged and ok.reason is None
    assert abs(ok.wall_difference_m) < 0.05 and ok.shift_m < 0.1
    # a shift towards the east: the walls' offsets follow their mean gradient
    shifted = mosaic - (terrain(x - 6.0, y) + 1.0 + noise)
    bad = st.misregistration(shifted.ravel(), side, ("E wall", "W wall"), gx.ravel(), gy.ravel(),
                             wall_tolerance_m=100.0)
    assert bad.flagged and "horizontal shift towards 90°" in bad.reason
    assert bad.shift_x_m == pytest.approx(6.0, abs=0.3) and bad.residual_slope_gain_m > 1.0


def test_nuth_kaab_on_the_real_longyearbyen_crop(realdata):
    """The crop is xdem-data's DEM with its georeferencing moved +20 m east and north (pixels
    untouched); the unshifted reference is not in realdata, so it is rebuilt as the same pixels
    20 m back. Real slopes (to 45°) and aspects, a shift of one whole pixel."""
    d = real(realdata, "dem/xdem_longyearbyen")
    with rasterio.open(d / "shifted_reprojected_xoff20.0_yoff20.0.tif") as src:
        v = src.read(1).astype(float)
        v[v == src.nodata] = np.nan
        t = src.transform
    with rasterio.open(d / "slope_Horn.tif") as src:
        horn = src.read(1).astype(float)
        horn[horn == src.nodata] = np.nan
        assert (src.transform.c, src.transform.f) == (t.c - 20, t.f - 20)
    shifted = Grid(v, t.c, t.f, t.a, t.a, "EPSG:25833")
    ref = Grid(v, t.c - 20, t.f - 20, t.a, t.a, "EPSG:25833")
    gx, gy = st.gradient(ref.values, t.a)
    slope, _ = st.slope_aspect(gx, gy)
    assert np.nanmedian(np.abs(slope - horn)) < 2.0  # central differences against GDAL's Horn
    xc, yc = ref.centres()
    x, y = np.meshgrid(xc, yc)
    ok = np.isfinite(gx) & np.isfinite(gy)
    co = st.nuth_kaab(x[ok], y[ok], v[ok], gx[ok], gy[ok], shifted.bilinear)
    assert co.converged
    assert (co.shift_x_m, co.shift_y_m) == pytest.approx((-20.0, -20.0), abs=SHIFT_TOL_M)
    assert abs(co.dz_m) < 0.05 and co.nmad_after_m < 0.05


# --------------------------------------------------------------------------- commands
def run_cli(*args):
    return CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)


def register(out, strip=None, rock="auto", *extra):
    res = run_cli(*register_args(out, strip, **{"--rock": rock}), *extra)
    assert res.exit_code == 0, res.output
    return json.loads(out.read_text())


@pytest.fixture(scope="module")
def shifted(tmp_path_factory):
    """Copies of the sample strip (with its metadata) moved (dx, dy) m by their geotransform."""
    made = {}

    def make(dx, dy):
        if (dx, dy) not in made:
            d = tmp_path_factory.mktemp(f"shift_{dx}_{dy}")
            strip = strip_path()
            shutil.copy(strip.with_name(strip.name.replace("_dem.tif", "_meta.txt")), d)
            with rasterio.open(strip) as src:
                profile = {**src.profile, "transform": Affine.translation(dx, dy) @ src.transform}
                with rasterio.open(d / strip.name, "w", **profile) as dst:
                    dst.write(src.read(1), 1)
            made[(dx, dy)] = d / strip.name
        return made[(dx, dy)]

    return make


@needs_sample
def test_register_rock_auto_recovers_the_truth_and_writes_the_rock(tmp_path):
    rec = register(tmp_path / "reg.json", None, "auto", "--write-rock", tmp_path / "rock.geojson")
    assert rec["offset_m"] == pytest.approx(TRUTH["offset_m"], abs=OFFSET_TOL_M)
    assert rec["status"] == "ok" and rec["rock_source"] == "auto"
    assert [s["id"] for s in rec["segments"]] == ["NW wall", "SE wall"]
    assert all(s["used"] for s in rec["segments"])
    ter = rec["stable_terrain"]
    assert ter["band_m"] == [100.0, 1000.0] and ter["n_stable"] == rec["n_samples"] > 5000
    mis = rec["misregistration"]
    assert not mis["flagged"] and abs(mis["wall_difference_m"]) < 0.1 and mis["shift_m"] < 0.5
    assert rec["coregistration"] is None and rec["shift_x_m"] is None
    rock = json.loads((tmp_path / "rock.geojson").read_text())
    assert rock["type"] == "FeatureCollection" and "crs" not in rock
    assert [f["properties"]["wall"] for f in rock["features"]] == ["NW wall", "SE wall"]
    lon, lat = np.concatenate([np.asarray(shapely.get_coordinates(shapely.geometry.shape(
        f["geometry"]))) for f in rock["features"]]).T
    assert (-38.2 < lon).all() and (lon < -38.0).all() and (66.3 < lat).all() and (lat < 66.4).all()
    cells = sum(f["properties"]["n_cells"] for f in rock["features"])
    assert cells == ter["n_stable"]


@needs_sample
@pytest.mark.parametrize("rock", ["auto", "segments"])
@pytest.mark.parametrize("dx", [4.0, 10.0])
def test_a_horizontally_shifted_strip_is_flagged(tmp_path, shifted, rock, dx):
    segments = str(SAMPLE / "rock_segments.geojson")
    rec = register(tmp_path / "reg.json", shifted(dx, 0.0), "auto" if rock == "auto" else segments)
    mis = rec["misregistration"]
    assert rec["status"] == "flagged" and mis["flagged"]
    assert "horizontal misregistration" in rec["reason"] and "horizontal shift" in rec["reason"]
    assert abs(mis["wall_difference_m"]) > 0.8  # 1.0-2.7 m measured; unshifted below 0.1 m
    assert mis["shift_x_m"] == pytest.approx(dx, abs=0.7) and abs(mis["shift_y_m"]) < 0.7


@needs_sample
def test_the_unshifted_strip_with_drawn_segments_is_not_flagged(tmp_path):
    rec = register(tmp_path / "reg.json", None, str(SAMPLE / "rock_segments.geojson"))
    assert rec["status"] == "ok" and rec["rock_source"] == "segments"
    assert not rec["misregistration"]["flagged"] and rec["stable_terrain"] is None


@needs_sample
@pytest.mark.parametrize("shift", [(10.0, 0.0), (3.0, -4.0)])
def test_coregister_nuth_kaab_recovers_the_shift(tmp_path, shifted, shift):
    rec = register(tmp_path / "reg.json", shifted(*shift), "auto", "--coregister", "nuth-kaab")
    co = rec["coregistration"]
    assert co["method"] == "nuth-kaab" and co["converged"]
    assert (rec["shift_x_m"], rec["shift_y_m"]) == pytest.approx((-shift[0], -shift[1]),
                                                                 abs=SHIFT_TOL_M)
    assert rec["offset_m"] == pytest.approx(TRUTH["offset_m"], abs=OFFSET_TOL_M)
    assert rec["status"] == "ok" and not rec["misregistration"]["flagged"]


@needs_sample
def test_run_with_rock_auto_and_coregistration_equals_the_steps(tmp_path, shifted):
    """The fused run shifts the strip for its profile; `profile --registration` does the same."""
    strip = shifted(10.0, 0.0)
    cfg = ROOT / "config" / "termini" / "sample_helheim.toml"
    res = run_cli("run", strip, "--terminus-config", cfg, "-o", tmp_path / "fused", "--rock",
                  "auto", "--coregister", "nuth-kaab", "--no-plot")
    assert res.exit_code == 0, res.output
    fused = json.loads((tmp_path / "fused" / "registration.json").read_text())
    assert fused["shift_x_m"] == pytest.approx(-10.0, abs=SHIFT_TOL_M)
    reg = register(tmp_path / "reg.json", strip, "auto", "--coregister", "nuth-kaab")
    assert reg["shift_x_m"] == fused["shift_x_m"] and reg["offset_m"] == fused["offset_m"]
    prof = run_cli("profile", strip, "--registration", tmp_path / "reg.json", "--terminus",
                   SAMPLE / "terminus.geojson", "--fjord", SAMPLE / "fjord.geojson", "--seaward",
                   (SAMPLE / "seaward.txt").read_text().strip(), "-o", tmp_path / "p.nc", "--json")
    assert prof.exit_code == 0, prof.output
    z0 = json.loads(prof.stdout)["z0_m"]
    fused_z0 = json.loads((tmp_path / "fused" / "thickness.json").read_text())["z0_m"]
    assert z0 == pytest.approx(fused_z0, abs=1e-9)


@needs_sample
def test_rock_auto_errors_are_one_line(tmp_path):
    res = run_cli(*register_args(tmp_path / "r.json", None), "--write-rock", tmp_path / "x.geojson")
    assert res.exit_code == 1 and "--write-rock" in res.output and "--rock auto" in res.output
    assert not (tmp_path / "r.json").exists()
    res = run_cli(*register_args(tmp_path / "r.json", None, **{"--rock": "auto", "--fjord": None}))
    assert res.exit_code == 1 and "--rock auto needs --fjord" in res.output
    assert "Traceback" not in res.output and not (tmp_path / "r.json").exists()


def test_a_terminus_config_takes_rock_auto_and_the_register_keys(tmp_path):
    doc = {"id": "t", "fjord": str(SAMPLE / "fjord.geojson"), "seaward": [312165.7, -2577327.0],
           "rock": "auto", "mosaic": str(SAMPLE / "mosaic_10m.tif"),
           "terminus": str(SAMPLE / "terminus.geojson"), "geoid_height": 30.0, "tide_height": 0.0,
           "register": {"coregister": "nuth-kaab", "rock_max_slope": 15.0, "rock_band": [50, 800],
                        "wall_tolerance": 0.5, "shift_tolerance": 3.0}}
    if not (SAMPLE / "fjord.geojson").exists():
        pytest.skip("no sample scene")
    cfg = terminus_config_from_dict(doc, tmp_path)
    assert cfg.rock == "auto" and cfg.register["coregister"] == "nuth-kaab"
    from melange_cli.config import ConfigError

    with pytest.raises(ConfigError, match="register.rock_max_slope"):
        terminus_config_from_dict({**doc, "register": {"rock_max_slope": 0.0}}, tmp_path)
