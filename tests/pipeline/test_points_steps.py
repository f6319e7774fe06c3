"""register/profile for point sources on synthetic TLS scans and ATL06 tracks with known truth."""



import json  # noqa: E402
import shutil  # noqa: E402
from pathlib import Path  # noqa: E402

import netCDF4  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from melange_cli.errors import MelangeError  # noqa: E402
from melange_cli.io.records import write_json  # noqa: E402
from melange_cli.io.vectors import parse_point  # noqa: E402
from melange_cli.pipeline.profile import ProfileOptions  # noqa: E402
from melange_cli.pipeline.register import RegisterOptions  # noqa: E402
from melange_cli.pipeline.run import run_profile, run_register  # noqa: E402
from melange_cli.sources import SourceOptions  # noqa: E402
from melange_cli.synthetic.tls import TLSScene, TLSSpec, make_atl06_tracks  # noqa: E402
from melange_cli.synthetic.write_tls import CsvWriter, write_atl06, write_tls_scene  # noqa: E402

# the keys steps.run_register writes (README, cli.py): a point registration carries them all
REGISTER_KEYS = {"offset_m", "offset_std_m", "offset_nmad_m", "n_samples", "segments", "geoid_m",
                 "tide_m", "acquisition_time", "sea_level_peak_m", "sea_level_ok", "status",
                 "reason", "geoid_grid", "registered", "strip", "strip_id", "sensor", "geoid_source",
                 "tide_source", "time_source", "sea_level_bin_m", "geoid_min_m", "geoid_max_m",
                 "n_fjord_pixels", "provenance", "corrected_dem"}
PROFILE_KEYS = {"z0_m", "z0_spread_m", "n_points", "n_within", "z0_rule", "z0_within_m", "dx_m", "dz_m",
                "iceberg_max_m", "z0_by_bins", "terminus_rule", "terminus_properties",
                "acquisition_time", "time_source", "registration", "registration_status", "provenance"}
OFFSET = 0.6
SOURCE_KEYS = ("src_crs", "band", "beams", "chunk_size", "subsample")


def _split(kw: dict, option_class) -> tuple[dict, dict]:
    """The keyword arguments of the old point-step functions, split into the options records."""
    kw = {("granule_" + k[len("use_granule_"):] if k.startswith("use_granule_") else k): v
          for k, v in kw.items()}
    src = {k: kw.pop(k) for k in SOURCE_KEYS if k in kw}
    return option_class(**kw), src


def run_register_points(source, output, overwrite=False, **kw):
    opts, src = _split(kw, RegisterOptions)
    return run_register(source, opts, output, SourceOptions(**src), overwrite=overwrite)


def run_profile_points(source, terminus, fjord, seaward, output, registration=None,
                       registration_record=None, plot=None, overwrite=False, **kw):
    opts, src = _split(kw, ProfileOptions)
    return run_profile(source, terminus, fjord, seaward, output, opts, registration,
                       SourceOptions(**src), plot=plot, overwrite=overwrite,
                       registration_record=registration_record)
FORMATS = ("las", "laz", "csv", "csv3413")


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    d = tmp_path_factory.mktemp("tls_scene")
    spec = TLSSpec(seed=3, n_points=60_000, offset_m=OFFSET)
    truth = write_tls_scene(d, spec, formats=FORMATS, grid_dem=True)
    tracks = make_atl06_tracks(TLSScene(spec))
    write_atl06(d / "ATL06_synthetic.h5", tracks)
    return d, truth, tracks["truth"]


def _args(d):
    return d / "terminus.geojson", d / "fjord.geojson", parse_point((d / "seaward.txt").read_text())


def _register(d, source, tmp, **kw):
    opts = dict(geoid=d / "geoid_3413.tif", tide=d / "tide.csv", fjord=d / "fjord.geojson",
                mosaic=d / "mosaic_20m.tif", rock=d / "rock_segments.geojson")
    opts.update(kw)
    opts = {k: (str(v) if isinstance(v, Path) else v) for k, v in opts.items()}
    out = tmp / "reg.json"
    rec = run_register_points(str(source), str(out), overwrite=True, **opts)
    return rec, out


@pytest.mark.parametrize("fmt", FORMATS)
def test_z0_recovered_every_format(scene, tmp_path, fmt):
    """Z0 to 0.1 m of truth from LAS, LAZ and CSV in UTM 24N (transformed) and CSV in EPSG:3413."""
    d, truth, _ = scene
    src = truth["files"][fmt]
    reg, reg_path = _register(d, src, tmp_path)
    assert REGISTER_KEYS <= set(reg)
    assert reg["registered"] is True and reg["status"] == "ok" and reg["sea_level_ok"]
    assert reg["offset_m"] == pytest.approx(OFFSET, abs=0.05)
    assert reg["src_crs"] == ("EPSG:3413" if fmt == "csv3413" else "EPSG:32624")
    assert reg["tide_m"] == pytest.approx(truth["tide_m"], abs=0.01)
    assert reg["geoid_m"] == pytest.approx(truth["geoid_at_terminus_m"], abs=1.0)
    term, fjord, sea = _args(d)
    out = tmp_path / "profile.nc" if fmt == "laz" else None  # the netCDF and figure once
    plot = tmp_path / "profile.png" if fmt == "laz" else None
    rec = run_profile_points(src, str(term), str(fjord), sea, out and str(out),
                             registration=str(reg_path), plot=plot and str(plot), chunk_size=25_000)
    assert PROFILE_KEYS <= set(rec)
    assert rec["z0_rule"] == "mean" and rec["z0_within_m"] == 1000.0
    assert abs(rec["z0_m"] - truth["z0_m"]) < 0.1, (fmt, rec["z0_m"], truth["z0_m"])
    assert rec["n_within"] == truth["n_within_true"]
    assert rec["n_read"] == truth["n_returned"]
    print(f"{fmt}: Z0 {rec['z0_m']:.3f} m, truth {truth['z0_m']:.3f} m, error "
          f"{rec['z0_m'] - truth['z0_m']:+.3f} m; offset error {reg['offset_m'] - OFFSET:+.3f} m")
    if out is None:
        return
    with netCDF4.Dataset(out) as ds:
        assert set(ds.variables) >= {"density", "mode_profile", "count", "distance", "elevation"}
        assert ds.getncattr("z0_m") == pytest.approx(rec["z0_m"])
        assert int(ds.variables["density"][:].sum()) == rec["n_points"]
    assert plot.stat().st_size > 1000


def test_unregistered_scan_keeps_its_error(scene, tmp_path):
    d, truth, _ = scene
    reg, reg_path = _register(d, truth["files"]["laz"], tmp_path, mosaic=None, rock=None)
    assert reg["registered"] is False and reg["offset_m"] == 0.0 and reg["n_samples"] == 0
    assert "not registered" in reg["offset_source"]
    term, fjord, sea = _args(d)
    rec = run_profile_points(truth["files"]["laz"], str(term), str(fjord), sea, None,
                             registration=str(reg_path))
    assert rec["z0_m"] - truth["z0_m"] == pytest.approx(-OFFSET, abs=0.05)


def test_chunk_size_and_record_in_memory(scene):
    d, truth, _ = scene
    reg = run_register_points(truth["files"]["las"], None, geoid=str(d / "geoid_3413.tif"),
                              tide=str(d / "tide.csv"), fjord=str(d / "fjord.geojson"),
                              mosaic=str(d / "mosaic_20m.tif"), rock=str(d / "rock_segments.geojson"),
                              chunk_size=9_999)
    term, fjord, sea = _args(d)
    a = run_profile_points(truth["files"]["las"], str(term), str(fjord), sea, None,
                           registration_record=reg, chunk_size=7_777)
    b = run_profile_points(truth["files"]["las"], str(term), str(fjord), sea, None,
                           registration_record=reg)
    assert a["z0_m"] == pytest.approx(b["z0_m"], abs=1e-9) and a["n_points"] == b["n_points"]
    sub = run_profile_points(truth["files"]["las"], str(term), str(fjord), sea, None,
                             registration_record=reg, subsample=10)
    assert sub["n_read"] == pytest.approx(truth["n_returned"] / 10, abs=1)
    assert abs(sub["z0_m"] - truth["z0_m"]) < 0.15


def test_gridded_dem_band(scene, tmp_path):
    import rasterio

    from melange_cli.io.points import raster_band

    d, truth, _ = scene
    dem = truth["files"]["dem100m"]
    with rasterio.open(dem) as src:
        assert src.count == 3 and raster_band(src, "mean") == 3 and src.res == (100.0, 100.0)
    reg, reg_path = _register(d, dem, tmp_path, band="mean", mosaic=None, rock=None)
    assert reg["band"] == 3 and not reg["registered"]
    term, fjord, sea = _args(d)
    rec = run_profile_points(dem, str(term), str(fjord), sea, None, registration=str(reg_path),
                             band="mean", z0_stat="mean", z0_within=1000.0, min_count=1)
    # not registered: the scan's heights sit OFFSET below the mosaic's; 100 m cells average
    # unevenly sampled points
    assert abs(rec["z0_m"] + OFFSET - truth["z0_m"]) < 0.6


# --------------------------------------------------------------------------- ATL06 tracks
def test_atl06_track_granule_corrections(scene, tmp_path):
    d, _, ttruth = scene
    src = str(d / "ATL06_synthetic.h5")
    reg, reg_path = _register(d, src, tmp_path, geoid=None, tide=None, mosaic=None, rock=None,
                              use_granule_geoid=True, use_granule_tide=True)
    assert reg["granule_geoid"] and reg["granule_tide"] and reg["registered"] is False
    assert [b["beam"] for b in reg["beams"]] == ["gt1r", "gt2r", "gt3r"]
    term, fjord, sea = _args(d)
    rec = run_profile_points(src, str(term), str(fjord), sea, None, registration=str(reg_path))
    assert rec["distance_rule"].startswith("along-track")
    assert rec["beams_used"] == "gt1r,gt2r,gt3r"
    assert abs(rec["z0_m"] - ttruth["z0_strong_m"]) < 0.1
    assert rec["n_within"] == ttruth["n_within_strong"]
    # the same with the scene's geoid grid and tide CSV instead of the granule's fields
    reg2, reg2_path = _register(d, src, tmp_path, mosaic=None, rock=None)
    rec2 = run_profile_points(src, str(term), str(fjord), sea, None, registration=str(reg2_path))
    assert abs(rec2["z0_m"] - rec["z0_m"]) < 0.05
    # all six beams, granule corrections applied by the profile step itself
    rec3 = run_profile_points(src, str(term), str(fjord), sea, None, beams="all",
                              use_granule_geoid=True, use_granule_tide=True)
    assert abs(rec3["z0_m"] - ttruth["z0_all_m"]) < 0.1 and rec3["n_within"] == ttruth["n_within_all"]


def test_atl06_never_twice(scene, tmp_path):
    d, _, _ = scene
    src = str(d / "ATL06_synthetic.h5")
    with pytest.raises(MelangeError, match="geoid would be applied twice"):
        _register(d, src, tmp_path, mosaic=None, rock=None, use_granule_geoid=True)
    with pytest.raises(MelangeError, match="tide would be applied twice"):
        _register(d, src, tmp_path, mosaic=None, rock=None, tide_height=0.0, tide=None,
                  use_granule_tide=True)
    _, reg_path = _register(d, src, tmp_path, mosaic=None, rock=None)
    term, fjord, sea = _args(d)
    with pytest.raises(MelangeError, match="geoid would be applied twice"):
        run_profile_points(src, str(term), str(fjord), sea, None, registration=str(reg_path),
                           use_granule_geoid=True)
    with pytest.raises(MelangeError, match="ATL06 granules only"):
        _register(d, d / "helheim_tls_20191130_120000.laz", tmp_path, geoid=None, mosaic=None,
                  rock=None, use_granule_geoid=True)


def test_track_missing_the_terminus(scene, tmp_path):
    d, _, _ = scene
    sc = TLSScene(TLSSpec(seed=3))
    tracks = make_atl06_tracks(sc, angle_deg=90.0, pair_spacing_m=500.0)  # across the fjord
    for b in tracks["beams"].values():  # shift the track 4 km seaward: it never meets the terminus
        x, y = sc.to_xy(*sc.to_uv(*_lonlat_to_3413(b["lon"], b["lat"])) + np.array([[4000.0], [0.0]]))
        b["lon"], b["lat"] = _3413_to_lonlat(x, y)
    write_atl06(tmp_path / "ATL06_miss.h5", tracks)
    term, fjord, sea = _args(d)
    with pytest.raises(MelangeError, match="no beam of the track crosses the terminus"):
        run_profile_points(str(tmp_path / "ATL06_miss.h5"), str(term), str(fjord), sea, None,
                           use_granule_geoid=True, use_granule_tide=True)


def _lonlat_to_3413(lon, lat):
    from pyproj import Transformer

    return np.array(Transformer.from_crs("EPSG:4326", "EPSG:3413", always_xy=True).transform(lon, lat))


def _3413_to_lonlat(x, y):
    from pyproj import Transformer

    return Transformer.from_crs("EPSG:3413", "EPSG:4326", always_xy=True).transform(x, y)


# --------------------------------------------------------------------------- bad input
def test_cloud_misses_the_fjord(scene, tmp_path):
    d, truth, _ = scene
    far = TLSScene(TLSSpec(seed=1, n_points=5000, origin=(250000.0, -2600000.0)))
    w = CsvWriter(tmp_path / "far.csv", "EPSG:3413")
    c = far.sample(5000, 0)
    w.write(c["x"], c["y"], c["z_ell"], c["t"])
    w.close()
    term, fjord, sea = _args(d)
    out = tmp_path / "p.nc"
    with pytest.raises(MelangeError, match="misses the fjord") as exc:
        run_profile_points(str(tmp_path / "far.csv"), str(term), str(fjord), sea, str(out))
    assert "far.csv" in str(exc.value)
    with pytest.raises(MelangeError, match="no valid point inside the fjord"):
        _register(d, tmp_path / "far.csv", tmp_path, mosaic=None, rock=None)
    # a LAS elsewhere fails on its header bounds before any point is read
    las = tmp_path / "far.las"
    from melange_cli.synthetic.write_tls import LasWriter

    lw = LasWriter(las, "EPSG:32624", (500000.0, 7300000.0, 0.0))
    from pyproj import Transformer

    ux, uy = Transformer.from_crs("EPSG:3413", "EPSG:32624", always_xy=True).transform(c["x"], c["y"])
    lw.write(ux, uy, c["z_ell"], c["t"])
    lw.close()
    with pytest.raises(MelangeError, match="does not overlap the seaward part of the fjord"):
        run_profile_points(str(las), str(term), str(fjord), sea, str(out))
    assert not out.exists() and not list(tmp_path.glob(".p.nc*"))


def test_no_points_within_the_z0_window(scene, tmp_path):
    d, truth, _ = scene
    sc = TLSScene(TLSSpec(seed=3, n_points=60_000, offset_m=OFFSET))
    c = sc.sample(60_000, 0)
    far = c["d_true"] > 1500.0
    w = CsvWriter(tmp_path / "far_only.csv", "EPSG:3413")
    w.write(c["x"][far], c["y"][far], c["z_ell"][far], c["t"][far])
    w.close()
    _, reg_path = _register(d, tmp_path / "far_only.csv", tmp_path)
    term, fjord, sea = _args(d)
    out, plot = tmp_path / "p.nc", tmp_path / "p.png"
    with pytest.raises(MelangeError, match="no valid elevations within 1000 m") as exc:
        run_profile_points(str(tmp_path / "far_only.csv"), str(term), str(fjord), sea, str(out),
                           registration=str(reg_path), plot=str(plot))
    assert "far_only.csv" in str(exc.value)
    assert not out.exists() and not plot.exists()


def test_bad_sources(scene, tmp_path):
    d, truth, _ = scene
    term, fjord, sea = _args(d)
    fake = tmp_path / "scan.laz"
    fake.write_bytes(b"this is not a point cloud at all")
    with pytest.raises(MelangeError, match="not a LAS/LAZ file") as exc:
        run_profile_points(str(fake), str(term), str(fjord), sea, str(tmp_path / "p.nc"))
    assert "scan.laz" in str(exc.value)
    nocrs = tmp_path / "nocrs.csv"
    shutil.copy(truth["files"]["csv"], nocrs)
    nocrs.write_text("\n".join(nocrs.read_text().splitlines()[1:]) + "\n")  # drop the '# crs:' line
    with pytest.raises(MelangeError, match="no CRS"):
        run_profile_points(str(nocrs), str(term), str(fjord), sea, None)
    import h5py

    with h5py.File(tmp_path / "ATL06_empty.h5", "w") as f:
        f.create_group("ancillary_data")
    with pytest.raises(MelangeError, match="not an ATL06 granule"):
        run_profile_points(str(tmp_path / "ATL06_empty.h5"), str(term), str(fjord), sea, None)
    with pytest.raises(MelangeError, match="give a geoid"):
        run_register_points(truth["files"]["laz"], None, tide_height=0.0)
    with pytest.raises(MelangeError, match="--mosaic and --rock together"):
        run_register_points(truth["files"]["laz"], None, geoid_height=40.0, tide_height=0.0,
                            mosaic=str(d / "mosaic_20m.tif"))
    out = tmp_path / "exists.json"
    write_json(out, {"a": 1})
    with pytest.raises(MelangeError, match="output exists"):
        run_register_points(truth["files"]["laz"], str(out), geoid_height=40.0, tide_height=0.0)
    assert json.loads(out.read_text()) == {"a": 1}


def test_ellipsoidal_heights_hint(scene):
    d, truth, _ = scene
    term, fjord, sea = _args(d)
    with pytest.raises(MelangeError, match="heights ellipsoidal"):
        run_profile_points(truth["files"]["laz"], str(term), str(fjord), sea, None)


def test_region_mask_is_exact():
    """The cell raster only decides what shapely would decide; edge points go to shapely."""
    import shapely
    from shapely.geometry import Polygon

    from melange_cli.science.points import RegionMask

    rng = np.random.default_rng(1)
    th = np.linspace(0, 2 * np.pi, 300)
    r = 3000 + 600 * np.sin(7 * th)
    poly = Polygon(np.c_[311000 + r * np.cos(th), -2578000 + r * np.sin(th)])
    x = rng.uniform(307000, 315000, 200_000)
    y = rng.uniform(-2582000, -2574000, 200_000)
    v = shapely.get_coordinates(poly)  # vertices and edge midpoints: on the boundary
    x = np.r_[x, v[:, 0], 0.5 * (v[:-1, 0] + v[1:, 0]), np.nan]
    y = np.r_[y, v[:, 1], 0.5 * (v[:-1, 1] + v[1:, 1]), 0.0]
    m = RegionMask(poly)
    np.testing.assert_array_equal(m.contains(x, y), shapely.contains_xy(poly, x, y))
    assert 0 < m.n_exact < 0.1 * x.size


def test_real_atl06_track_through_profile(realdata, tmp_path):
    """The real granule through the profile: a 'terminus' drawn across the strong beams over
    the Greenland Sea; the sea surface (granule geoid and ocean tide removed) is near 0 m and
    1 km along track holds ~50 segments of 20 m per beam."""
    from melange_cli.io.points import read_atl06
    from tests.conftest import real

    src = real(realdata, "icesat2/janmayen/ATL06_20210513184226_07631103_005_01.h5")
    g = {b.name: b for b in read_atl06(src)}["gt2r"]
    k = g.x.size // 2
    p = np.array([g.x[k], g.y[k]])
    e = np.array([g.x[k + 20] - p[0], g.y[k + 20] - p[1]])
    e /= np.hypot(*e)
    n = np.array([-e[1], e[0]])
    crs = {"type": "name", "properties": {"name": "urn:ogc:def:crs:EPSG::3413"}}

    def fc(geom):
        return json.dumps({"type": "FeatureCollection", "crs": crs,
                           "features": [{"type": "Feature", "properties": {}, "geometry": geom}]})

    ring = [list(p + a * e + c * n) for a, c in ((-15e3, -1e4), (15e3, -1e4), (15e3, 1e4), (-15e3, 1e4),
                                                 (-15e3, -1e4))]
    (tmp_path / "fjord.geojson").write_text(fc({"type": "Polygon", "coordinates": [ring]}))
    (tmp_path / "term.geojson").write_text(fc({"type": "LineString",
                                               "coordinates": [list(p - 12e3 * n), list(p + 12e3 * n)]}))
    rec = run_profile_points(str(src), str(tmp_path / "term.geojson"), str(tmp_path / "fjord.geojson"),
                             tuple(p + 5000 * e), None, use_granule_geoid=True, use_granule_tide=True)
    assert rec["beams_used"] == "gt1r,gt2r,gt3r" and rec["distance_rule"].startswith("along-track")
    assert abs(rec["z0_m"]) < 1.0
    assert 120 <= rec["n_within"] <= 160
