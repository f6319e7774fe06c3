"""The `melange` commands end to end on the committed sample scene, and their bad-input errors."""

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest
import rasterio
from click.testing import CliRunner

from melange_cli.cli import cli
from tests.conftest import SAMPLE, real

pytestmark = pytest.mark.skipif(not (SAMPLE / "truth.json").exists(), reason="no sample scene")


def strip_path():
    return next(SAMPLE.glob("SETSM_*_dem.tif"))


def invoke(*args):
    return CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)


def register_args(out, strip=None, **over):
    opts = {
        "--mosaic": SAMPLE / "mosaic_10m.tif",
        "--rock": SAMPLE / "rock_segments.geojson",
        "--fjord": SAMPLE / "fjord.geojson",
        "--geoid": SAMPLE / "geoid_egm_like.tif",
        "--tide": SAMPLE / "tide.csv",
    }
    opts.update(over)
    args = ["register", strip or strip_path()]
    for k, v in opts.items():
        if v is not None:
            args += [k, v]
    return args + ["-o", out]


def seaward():
    return (SAMPLE / "seaward.txt").read_text().strip()


def profile_args(out, reg, source=None, **over):
    opts = {"--terminus": SAMPLE / "terminus.geojson", "--fjord": SAMPLE / "fjord.geojson",
            "--seaward": seaward(), "--registration": reg}
    opts.update(over)
    args = ["profile", source or strip_path()]
    for k, v in opts.items():
        if v is not None:
            args += [k, v]
    return args + ["-o", out]


@pytest.fixture(scope="module")
def truth():
    return json.loads((SAMPLE / "truth.json").read_text())


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """The whole pipeline once on the sample scene."""
    d = tmp_path_factory.mktemp("pipeline")
    r = invoke(*register_args(d / "registration.json"), "--write-dem", d / "corrected.tif")
    assert r.exit_code == 0, r.output
    r = invoke(*profile_args(d / "profile.nc", d / "registration.json"), "--plot",
               d / "profile.png", "--json")
    assert r.exit_code == 0, r.output
    prof_json = json.loads(r.output)
    assert invoke("thickness", d / "profile.nc", "-o", d / "thickness.json").exit_code == 0
    assert invoke("force", d / "thickness.json", "-o", d / "force.json").exit_code == 0
    return d, prof_json


def test_register_recovers_truth(run, truth):
    d, _ = run
    reg = json.loads((d / "registration.json").read_text())
    assert reg["offset_m"] == pytest.approx(truth["offset_m"], abs=0.05)
    assert reg["tide_m"] == pytest.approx(truth["tide_m"], abs=1e-6)
    assert reg["geoid_m"] == pytest.approx(truth["geoid_m"], abs=0.02)
    assert reg["sea_level_ok"] and reg["status"] == "ok"
    assert reg["n_samples"] > 500 and reg["offset_nmad_m"] < 1.0
    assert {s["id"] for s in reg["segments"]} >= {"seg1", "seg2"}
    assert reg["acquisition_time"] == truth["acquisition_time"].replace("+00:00", "Z")


def test_profile_recovers_z0(run, truth):
    d, prof = run
    assert set(prof) == {"z0_m", "z0_spread_m", "n_points", "n_window", "terminus"}
    assert prof["terminus"] == "nearest date" and 0 < prof["n_window"] < prof["n_points"]
    assert abs(prof["z0_m"] - truth["z0_m"]) <= 0.5  # half an elevation bin (dz = 1 m)
    assert 0 <= prof["z0_spread_m"] < 0.5
    import xarray as xr

    with xr.open_dataset(d / "profile.nc") as ds:
        assert ds.density.dims == ("distance", "elevation")
        assert int(ds.density.sum()) == ds.attrs["n_points"] == prof["n_points"]
        assert ds.attrs["z0_m"] == prof["z0_m"]
        assert "provenance" in ds.attrs and ds.distance.attrs["units"] == "m"
    assert (d / "profile.png").stat().st_size > 10_000


def test_thickness_and_force_chain(run):
    d, prof = run
    th = json.loads((d / "thickness.json").read_text())
    fo = json.loads((d / "force.json").read_text())
    assert th["z0_m"] == prof["z0_m"]
    assert th["h0_low_m"] < th["h0_m"] < th["h0_high_m"]
    assert fo["h0_m"] == pytest.approx(th["h0_m"])
    assert fo["fw_low_n_per_m"] < fo["fw_n_per_m"] < fo["fw_high_n_per_m"]
    assert fo["method"] == "interval"


def test_profile_on_corrected_dem_matches(run):
    d, prof = run
    r = invoke(*profile_args(d / "p2.nc", None, source=d / "corrected.tif"), "--json")
    assert r.exit_code == 0, r.output
    assert json.loads(r.output)["z0_m"] == pytest.approx(prof["z0_m"], abs=0.26)


def test_report_row(run, truth, tmp_path):
    import pandas as pd

    d, _ = run
    r = invoke("report", d, "--truth", SAMPLE / "truth.json", "-o", tmp_path / "cat.csv")
    assert r.exit_code == 0, r.output
    row = pd.read_csv(tmp_path / "cat.csv").iloc[0]
    assert row["status"] == "ok" and abs(row["error_offset_m"]) < 0.05
    piped = invoke("report", d, "-o", "-")
    assert piped.exit_code == 0 and piped.stdout.splitlines()[0].startswith("terminus_id,")


def test_report_refuses_records_of_different_strips(run, tmp_path):
    """A force record of another thickness (here H0 = 60 m given by hand) is not joined."""
    d, _ = run
    mixed = tmp_path / "mixed"
    shutil.copytree(d, mixed)
    (mixed / "force.json").unlink()
    assert invoke("force", "--h0", "60", "-o", mixed / "force.json").exit_code == 0
    out = tmp_path / "cat.csv"
    r = invoke("report", mixed, "-o", out)
    assert_clean_failure(r, "mixed", "force.json is not of thickness.json", out=out)


@pytest.mark.parametrize("cmd", ["", "register", "profile", "thickness", "force", "report", "synth"])
def test_help(cmd):
    r = invoke(*([cmd] if cmd else []), "--help")
    assert r.exit_code == 0
    assert "Example" in r.output
    if cmd in ("register", "profile", "thickness", "force"):
        assert "(m" in r.output or "N/m" in r.output


def test_console_script_runs():
    exe = shutil.which("melange") or str(__import__("pathlib").Path(sys.executable).parent / "melange")
    out = subprocess.run([exe, "force", "--h0", "60", "--json"], capture_output=True, text=True)
    assert out.returncode == 0 and json.loads(out.stdout)["fw_n_per_m"] == pytest.approx(1.66e6, rel=3e-3)


# --------------------------------------------------------------------------- bad input
def assert_clean_failure(result, *needles, out=None):
    assert result.exit_code != 0
    text = result.output.strip()
    assert "Traceback" not in text
    assert len(text.splitlines()) == 1, text
    for n in needles:
        assert str(n) in text, text
    if out is not None:
        assert not out.exists()
        assert not list(out.parent.glob(f".{out.name}*")), "temporary file left behind"


def test_missing_strip(tmp_path):
    out = tmp_path / "r.json"
    r = invoke(*register_args(out, strip=tmp_path / "nope.tif"))
    assert_clean_failure(r, "nope.tif", "not found", out=out)


def test_broken_geotransform_strip(realdata, tmp_path):
    bad = real(realdata, "dem/pgc_workshop2024/coregistered_nearest.tif")
    out = tmp_path / "r.json"
    assert_clean_failure(invoke(*register_args(out, strip=bad)), bad.name, "georeferencing", out=out)


def _shifted_vector(src, dst, dx):
    doc = json.loads(src.read_text())

    def shift(c):
        return [shift(v) for v in c] if isinstance(c[0], list) else [c[0] + dx, *c[1:]]
    for f in doc["features"]:
        f["geometry"]["coordinates"] = shift(f["geometry"]["coordinates"])
    dst.write_text(json.dumps(doc))
    return dst


def test_fjord_not_overlapping(tmp_path):
    far = _shifted_vector(SAMPLE / "fjord.geojson", tmp_path / "far.geojson", 200_000)
    out = tmp_path / "r.json"
    assert_clean_failure(invoke(*register_args(out, **{"--fjord": far})), "does not overlap", out=out)


def test_segments_not_overlapping(tmp_path):
    far = _shifted_vector(SAMPLE / "rock_segments.geojson", tmp_path / "far.geojson", 5.0)
    out = tmp_path / "r.json"
    assert_clean_failure(invoke(*register_args(out, **{"--rock": far})), "rock segment", out=out)


def _copy_strip(tmp_path, edit):
    src = strip_path()
    dst = tmp_path / src.name
    with rasterio.open(src) as s:
        prof, arr = s.profile, s.read(1)
    arr = edit(arr, prof["nodata"])
    with rasterio.open(dst, "w", **prof) as d:
        d.write(arr, 1)
    return dst


def test_all_nodata_strip(tmp_path):
    strip = _copy_strip(tmp_path, lambda a, nd: np.full_like(a, nd))
    out = tmp_path / "r.json"
    assert_clean_failure(invoke(*register_args(out, strip=strip)), strip.name, "too few valid", out=out)


def test_nodata_over_the_fjord_in_profile(run, tmp_path):
    d, _ = run
    strip = _copy_strip(tmp_path, lambda a, nd: np.full_like(a, nd))
    out = tmp_path / "p.nc"
    r = invoke(*profile_args(out, None, source=strip))  # the sample's registration is of another strip
    assert_clean_failure(r, strip.name, "no valid pixels", out=out)


def test_geoid_not_covering(tmp_path):
    g = tmp_path / "geoid_far.tif"
    with rasterio.open(g, "w", driver="GTiff", width=4, height=4, count=1, dtype="float32",
                       crs="EPSG:4326", transform=rasterio.transform.from_origin(10, 60, 0.1, 0.1)) as dst:
        dst.write(np.full((4, 4), 40, "float32"), 1)
    out = tmp_path / "r.json"
    assert_clean_failure(invoke(*register_args(out, **{"--geoid": g})), "geoid", "does not cover", out=out)


def test_tide_not_covering_time(tmp_path):
    out = tmp_path / "r.json"
    r = invoke(*register_args(out), "--time", "2030-01-01T00:00:00Z")
    assert_clean_failure(r, "tide.csv", "does not cover", out=out)


def test_terminus_outside_fjord(run, tmp_path):
    d, _ = run
    far = _shifted_vector(SAMPLE / "terminus.geojson", tmp_path / "t.geojson", 100_000)
    out = tmp_path / "p.nc"
    r = invoke(*profile_args(out, d / "registration.json", **{"--terminus": far}))
    assert_clean_failure(r, "no terminus line crosses", out=out)


def test_seaward_point_outside_fjord(run, tmp_path):
    d, _ = run
    x, y = (float(v) for v in seaward().split(","))
    out = tmp_path / "p.nc"
    r = invoke(*profile_args(out, d / "registration.json", **{"--seaward": f"{x + 50000},{y}"}))
    assert_clean_failure(r, "seaward point", out=out)


def test_seaward_point_on_glacier_side(run, tmp_path, truth):
    d, _ = run
    import shapely
    from shapely.geometry import shape

    fjord = shape(json.loads((SAMPLE / "fjord.geojson").read_text())["features"][0]["geometry"])
    term = json.loads((SAMPLE / "terminus.geojson").read_text())["features"]
    line = next(shape(f["geometry"]) for f in term if f["properties"]["date"] == truth["terminus_date"])
    glacier = [g for g in shapely.ops.split(fjord, line).geoms
               if not g.contains(shapely.Point(*truth["seaward_xy"]))]
    p = max(glacier, key=lambda g: g.area).representative_point()
    out = tmp_path / "p.nc"
    r = invoke(*profile_args(out, d / "registration.json", **{"--seaward": f"{p.x},{p.y}"}))
    assert_clean_failure(r, "glacier side", out=out)


def test_unreadable_mosaic(tmp_path):
    bad = tmp_path / "mosaic.tif"
    bad.write_bytes(b"II*\x00garbage")
    out = tmp_path / "r.json"
    assert_clean_failure(invoke(*register_args(out, **{"--mosaic": bad})), "mosaic.tif", "cannot read",
                         out=out)


@pytest.mark.parametrize(
    "args, needle",
    [
        (["thickness", "--z0", "5", "--rho-i", "1030"], "below sea-water"),
        (["force", "--h0", "60", "--phi0", "1.5"], "(0, 1]"),
        (["force", "--h0", "60", "--phi0", "0"], "(0, 1]"),
        (["thickness", "--z0", "-3"], ">= 0"),
        (["thickness", "--z0", "nan"], "finite"),
        (["force", "--h0", "-1"], ">= 0"),
        (["thickness"], "exactly one"),
    ],
)
def test_bad_numbers(args, needle):
    assert_clean_failure(invoke(*args), needle)


def test_existing_output_not_overwritten(run, tmp_path):
    d, _ = run
    out = tmp_path / "t.json"
    out.write_text("precious")
    r = invoke("thickness", d / "profile.nc", "-o", out)
    assert_clean_failure(r, "--overwrite")
    assert out.read_text() == "precious"
    assert invoke("thickness", d / "profile.nc", "-o", out, "--overwrite").exit_code == 0
    assert json.loads(out.read_text())["h0_m"] > 0


def test_synth_command_writes_a_scene(tmp_path):
    out = tmp_path / "scene"
    r = invoke("synth", "strips", out, "--seed", "7", "--angle", "55", "--curvature", "0.05")
    assert r.exit_code == 0, r.output
    truth = json.loads((out / "truth.json").read_text())
    assert truth["spec"]["seed"] == 7 and truth["spec"]["fjord_angle_deg"] == 55
    assert (out / truth["files"]["strip"]).exists()
    assert_clean_failure(invoke("synth", "strips", out, "--seed", "7"), "--overwrite")


def test_version_names_the_package_and_the_libraries():
    res = CliRunner().invoke(cli, ["--version"])
    assert res.exit_code == 0, res.output
    first, libraries = res.output.splitlines()[:2]
    assert first.startswith("melange ") and "numpy" in libraries and "rasterio" in libraries
