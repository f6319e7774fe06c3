"""`melange run` (the fused pass) gives the records the four step commands give."""

import json

import netCDF4
import numpy as np
import pytest
from click.testing import CliRunner

from melange_cli.cli import cli
from melange_cli.synthetic.tls import TLSSpec
from melange_cli.synthetic.write_tls import write_tls_scene
from tests.cli.test_cli import profile_args, register_args, strip_path
from tests.conftest import ROOT, SAMPLE

# what differs between two runs by design: paths of inputs and outputs, times, provenance
NOT_NUMBERS = {"provenance", "source", "registration", "corrected_dem", "geoid_source", "tide_source",
               "strip", "records"}


def invoke(*args):
    res = CliRunner().invoke(cli, [str(a) for a in args])
    assert res.exit_code == 0, res.output
    return res


def assert_same_record(a: dict, b: dict, name: str) -> None:
    assert set(a) == set(b), (name, set(a) ^ set(b))
    for k in set(a) - NOT_NUMBERS:
        if isinstance(a[k], float) and isinstance(b[k], float):
            assert a[k] == pytest.approx(b[k], rel=1e-12, abs=1e-12), (name, k)
        else:
            assert a[k] == b[k], (name, k)


def assert_same_profile(a, b) -> None:
    with netCDF4.Dataset(a) as x, netCDF4.Dataset(b) as y:
        for v in ("density", "mode_profile", "count", "z0", "z0_spread"):
            np.testing.assert_array_equal(np.asarray(x[v][:]), np.asarray(y[v][:]), err_msg=v)
        for k in ("z0_m", "z0_spread_m", "n_points", "n_within", "terminus_rule", "acquisition_time"):
            assert x.getncattr(k) == y.getncattr(k), k


def steps(tmp, source, reg_extra=(), prof_extra=(), reg_args=None, prof_args=None):
    tmp.mkdir()
    invoke(*(reg_args or register_args(tmp / "registration.json", source)), *reg_extra)
    invoke(*(prof_args or profile_args(tmp / "profile.nc", tmp / "registration.json", source)),
           *prof_extra)
    invoke("thickness", tmp / "profile.nc", "-o", tmp / "thickness.json")
    invoke("force", tmp / "thickness.json", "-o", tmp / "force.json")
    return tmp


def compare(fused, stepped) -> None:
    for name in ("registration.json", "thickness.json", "force.json"):
        assert_same_record(json.loads((fused / name).read_text()),
                           json.loads((stepped / name).read_text()), name)
    assert_same_profile(fused / "profile.nc", stepped / "profile.nc")


@pytest.mark.skipif(not (SAMPLE / "truth.json").exists(), reason="no sample scene")
def test_run_equals_the_four_steps_on_a_strip(tmp_path):
    cfg = ROOT / "config" / "termini" / "sample_helheim.toml"
    res = invoke("run", strip_path(), "--terminus-config", cfg, "-o", tmp_path / "fused", "--json")
    summary = json.loads(res.stdout)
    assert set(summary) == {"z0_m", "h0_m", "fw_n_per_m", "offset_m", "status"}
    assert sorted(p.name for p in (tmp_path / "fused").iterdir()) == [
        "force.json", "profile.nc", "profile.png", "registration.json", "thickness.json"]
    compare(tmp_path / "fused", steps(tmp_path / "steps", strip_path()))
    # outputs exist: refused without --overwrite, nothing changed
    again = CliRunner().invoke(cli, ["run", str(strip_path()), "--terminus-config", str(cfg),
                                     "-o", str(tmp_path / "fused")])
    assert again.exit_code == 1 and "exists" in again.output


def test_run_equals_the_four_steps_on_a_cloud_with_a_mosaic(tmp_path):
    """A cloud registered on the points near the rock: two passes, the same records."""
    d = tmp_path / "scene"
    truth = write_tls_scene(d, TLSSpec(seed=4, n_points=30_000, offset_m=0.5), formats=("laz",))
    laz = truth["files"]["laz"]
    cfg = tmp_path / "tls.toml"
    sea = (d / "seaward.txt").read_text().strip().split(",")
    cfg.write_text("\n".join([
        'id = "tls"', 'name = "TLS scene"', 'region = "CW"',
        f'fjord = "{d / "fjord.geojson"}"', f"seaward = [{sea[0]}, {sea[1]}]",
        f'rock = "{d / "rock_segments.geojson"}"', f'mosaic = ["{d / "mosaic_20m.tif"}"]',
        f'terminus = "{d / "terminus.geojson"}"', f'geoid = "{d / "geoid_3413.tif"}"',
        f'tide = "{d / "tide.csv"}"', "", "[profile]", 'z0_stat = "mean"', "z0_within = 1000.0"]))
    invoke("run", laz, "--terminus-config", cfg, "-o", tmp_path / "fused", "--no-plot")
    reg = ["register", laz, "--mosaic", d / "mosaic_20m.tif", "--rock", d / "rock_segments.geojson",
           "--fjord", d / "fjord.geojson", "--geoid", d / "geoid_3413.tif", "--tide", d / "tide.csv",
           "-o", tmp_path / "steps" / "registration.json"]
    prof = ["profile", laz, "--registration", tmp_path / "steps" / "registration.json",
            "--terminus", d / "terminus.geojson", "--fjord", d / "fjord.geojson",
            "--seaward", ",".join(sea), "-o", tmp_path / "steps" / "profile.nc"]
    compare(tmp_path / "fused", steps(tmp_path / "steps", laz, reg_args=reg, prof_args=prof))
    got = json.loads((tmp_path / "fused" / "registration.json").read_text())
    assert got["registered"] and got["offset_m"] == pytest.approx(0.5, abs=0.1)


@pytest.mark.skipif(not (SAMPLE / "truth.json").exists(), reason="no sample scene")
def test_run_from_the_fjord_polygon_alone(tmp_path):
    """Terminus and stable rock found in the strip: the hand-made lines' accuracy, without them."""
    cfg = (ROOT / "config" / "termini" / "sample_helheim.toml").read_text()
    cfg = "\n".join('rock = "auto"' if ln.startswith("rock =") else
                    'terminus = "auto"' if ln.startswith("terminus =") else ln
                    for ln in cfg.splitlines())
    (tmp_path / "cfg").mkdir()
    auto = tmp_path / "cfg" / "auto.toml"
    auto.write_text(cfg.replace('"../../', f'"{ROOT}/'))
    truth = json.loads((SAMPLE / "truth.json").read_text())
    got = json.loads(invoke("run", strip_path(), "--terminus-config", auto, "-o", tmp_path / "a",
                            "--json", "--no-plot").stdout)
    hand = json.loads(invoke("run", strip_path(), "--terminus-config",
                             ROOT / "config" / "termini" / "sample_helheim.toml", "-o", tmp_path / "h",
                             "--json", "--no-plot").stdout)
    assert got["terminus"] == "detected" and not got["terminus_flag"]
    assert abs(got["offset_m"] - truth["offset_m"]) <= abs(hand["offset_m"] - truth["offset_m"]) + 0.01
    assert abs(got["z0_m"] - truth["z0_m"]) <= abs(hand["z0_m"] - truth["z0_m"]) + 0.05


def test_run_writes_the_proposed_rock_and_the_line_it_used(tmp_path):
    """--write-rock and --write-terminus on `run`: the rock register would propose, in lon/lat."""
    rock = tmp_path / "rock.geojson"
    line = tmp_path / "front.geojson"
    invoke("run", strip_path(), "--terminus-config", ROOT / "config" / "termini" / "sample_helheim.toml",
           "--rock", "auto", "--terminus", "auto", "--write-rock", rock, "--write-terminus", line,
           "-o", tmp_path / "out", "--no-plot")
    reg = json.loads((tmp_path / "out" / "registration.json").read_text())
    walls = json.loads(rock.read_text())["features"]
    assert reg["rock_source"] == "auto" and len(walls) == 2
    lon, lat = np.asarray(walls[0]["geometry"]["coordinates"][0][0]).T
    assert (-50 < lon).all() and (lon < -30).all() and (60 < lat).all() and (lat < 70).all()
    assert json.loads(line.read_text())["features"][0]["properties"]["terminus"] == "detected"


def test_run_leaves_no_folder_behind_on_bad_input(tmp_path):
    """-o DIR made for the run is removed again when the input is refused; --write-rock
    without a proposed rock is refused before any work."""
    cfg = ROOT / "config" / "termini" / "sample_helheim.toml"
    res = CliRunner().invoke(cli, ["run", str(tmp_path / "missing_dem.tif"), "--terminus-config",
                                   str(cfg), "-o", str(tmp_path / "new")])
    assert res.exit_code == 1 and "missing_dem.tif" in res.output
    assert not (tmp_path / "new").exists()
    res = CliRunner().invoke(cli, ["run", str(strip_path()), "--terminus-config", str(cfg),
                                   "--write-rock", str(tmp_path / "r.geojson"),
                                   "-o", str(tmp_path / "new")])
    assert res.exit_code == 1 and "--rock auto" in res.output
    assert not (tmp_path / "new").exists() and not (tmp_path / "r.geojson").exists()
