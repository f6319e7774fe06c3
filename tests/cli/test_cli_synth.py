"""`melange synth strips` and `melange synth tls` driven through click's CliRunner."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner

from melange_cli.cli import cli
from melange_cli.synthetic.tls import seasonal_series


def invoke(*args):
    return CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)


def one_line_error(result, *needles) -> str:
    assert result.exit_code == 1, result.output
    text = result.output.strip()
    assert len(text.splitlines()) == 1 and text.startswith("Error: ") and "Traceback" not in text, text
    for needle in needles:
        assert str(needle) in text, text
    return text


def no_staging_left(parent: Path) -> None:
    assert not [p.name for p in parent.iterdir() if p.name.startswith(".")], "staging directory left behind"


@pytest.mark.parametrize("command", [["synth"], ["synth", "strips"], ["synth", "tls"]])
def test_help_has_examples_and_units(command):
    r = invoke(*command, "--help")
    assert r.exit_code == 0 and "Examples:" in r.output and "--overwrite" in r.output, r.output
    if len(command) == 2:
        assert "(m)" in r.output and "-v, --verbose" in r.output


# --------------------------------------------------------------------------- strips
def test_strips_writes_a_scene_with_its_truth(tmp_path):
    out = tmp_path / "scene"
    r = invoke("synth", "strips", out, "--seed", "3", "--strip-resolution", "8", "--angle", "50",
               "--obliquity", "-10", "--noise", "0.3", "--offset", "1.25", "--z0", "12", "-v")
    assert r.exit_code == 0, r.output
    assert r.output.strip() == f"scene written to {out}"
    truth = json.loads((out / "truth.json").read_text())
    spec = truth["spec"]
    assert (spec["seed"], spec["strip_resolution_m"], spec["fjord_angle_deg"]) == (3, 8.0, 50.0)
    assert (spec["terminus_obliquity_deg"], spec["noise_m"]) == (-10.0, 0.3)
    assert truth["offset_m"] == 1.25 and truth["z0_m"] == 12.0
    assert truth["strip_file"].endswith("_8m_lsf_seg1_dem.tif")
    assert truth["generator"]["module"] == "melange_cli.synthetic.strips"
    assert all((out / name).is_file() for name in truth["files"].values()), truth["files"]
    no_staging_left(tmp_path)


def test_strips_refuses_a_non_empty_dir_and_replaces_it_with_overwrite(tmp_path):
    out = tmp_path / "scene"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    one_line_error(invoke("synth", "strips", out, "--resolution", "8"), out, "not empty", "--overwrite")
    assert [p.name for p in out.iterdir()] == ["notes.txt"]

    r = invoke("synth", "strips", out, "--resolution", "8", "--seed", "5", "--overwrite")
    assert r.exit_code == 0, r.output
    assert json.loads((out / "truth.json").read_text())["spec"]["seed"] == 5
    assert not (out / "notes.txt").exists()
    no_staging_left(tmp_path)


def test_strips_refuses_a_file_as_dir(tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("x")
    r = invoke("synth", "strips", afile, "--resolution", "8", "--overwrite")
    assert r.exit_code == 2 and str(afile) in r.output and "is a file" in r.output, r.output
    assert afile.read_text() == "x"


@pytest.mark.parametrize("args, option", [
    (["--strip-resolution", "3"], "--strip-resolution"),
    (["--angle", "400"], "--angle"),
    (["--curvature", "0.5"], "--curvature"),
    (["--z0", "40"], "--z0"),
    (["--noise", "-1"], "--noise"),
    (["--size", "huge"], "--size"),
])  # fmt: skip
def test_strips_bad_options_are_usage_errors(tmp_path, args, option):
    r = invoke("synth", "strips", tmp_path / "scene", *args)
    assert r.exit_code == 2 and option in r.output, r.output
    assert not (tmp_path / "scene").exists()


# --------------------------------------------------------------------------- tls
def test_tls_writes_a_scan_in_several_formats_with_dem_and_atl06(tmp_path):
    pytest.importorskip("laspy")
    pytest.importorskip("h5py")
    out = tmp_path / "tls"
    r = invoke("synth", "tls", out, "--seed", "2", "--n-points", "3000", "--z0", "12",
               "--offset", "0.5", "--time", "2020-02-01T06:30:00Z", "--formats", "laz,csv,csv3413",
               "--grid-dem", "--atl06")
    assert r.exit_code == 0, r.output
    truth = json.loads((out / "truth.json").read_text())
    assert r.output.strip() == f"scene written to {out} (Z0 truth {truth['z0_m']:.3f} m)"
    assert set(truth["files"]) == {"laz", "csv", "csv3413", "dem100m"}
    for path in truth["files"].values():
        assert Path(path).parent == out and Path(path).is_file(), path
    assert truth["scan"].startswith("helheim_tls_20200201_0630")
    assert truth["spec"]["offset_m"] == 0.5 and truth["spec"]["z0_m"] == 12.0
    atl06 = json.loads((out / "truth_atl06.json").read_text())
    assert (out / "ATL06_synthetic.h5").is_file() and atl06["n_within_strong"] > 0
    for name in ("fjord.geojson", "terminus.geojson", "rock_segments.geojson", "seaward.txt",
                 "mosaic_20m.tif", "geoid_3413.tif", "tide.csv"):
        assert (out / name).is_file(), name
    no_staging_left(tmp_path)

    one_line_error(invoke("synth", "tls", out, "--n-points", "1000"), out, "--overwrite")
    assert json.loads((out / "truth.json").read_text()) == truth
    r = invoke("synth", "tls", out, "--n-points", "1000", "--formats", "csv", "--overwrite")
    assert r.exit_code == 0, r.output
    assert sorted(p.suffix for p in out.glob("helheim_tls_*")) == [".csv"]
    assert not (out / "ATL06_synthetic.h5").exists()


def test_tls_series(tmp_path):
    pytest.importorskip("laspy")
    out = tmp_path / "scans"
    r = invoke("synth", "tls", out, "--series", "3", "--n-points", "2000", "--z0", "14",
               "--time", "2019-12-01T00:00:00Z")
    assert r.exit_code == 0, r.output
    assert r.output.strip() == f"3 scans written to {out}"
    scans = json.loads((out / "truth_series.json").read_text())["scans"]
    times, z0s = seasonal_series("2019-12-01T00:00:00Z", 3, 14.0)
    assert [s["acquisition_time"][:13] for s in scans] == [t[:13] for t in times]
    assert len(list(out.glob("helheim_tls_*.laz"))) == 3
    assert z0s == pytest.approx([14.0, 11.0, 14.0])
    no_staging_left(tmp_path)


@pytest.mark.parametrize("args, needle", [
    (["--series", "2", "--atl06"], "--atl06"),
    (["--series", "2", "--grid-dem"], "--grid-dem"),
    (["--series", "2", "--formats", "laz,csv"], "--formats"),
    (["--formats", "laz,e57"], "--formats"),
    (["--time", "yesterday"], "--time"),
    (["--n-points", "0"], "--n-points"),
])  # fmt: skip
def test_tls_bad_options_are_usage_errors(tmp_path, args, needle):
    r = invoke("synth", "tls", tmp_path / "tls", *args)
    assert r.exit_code == 2 and needle in r.output, r.output
    assert not (tmp_path / "tls").exists()


def test_a_failed_write_leaves_the_old_scene_and_no_staging(tmp_path, monkeypatch):
    pytest.importorskip("laspy")
    import melange_cli.synthetic.write_tls as write_tls

    out = tmp_path / "tls"
    assert invoke("synth", "tls", out, "--n-points", "1000").exit_code == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}

    def broken(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(write_tls, "write_scan", broken)
    again = invoke("synth", "tls", out, "--n-points", "1000", "--seed", "4", "--overwrite")
    one_line_error(again, "disk full")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    no_staging_left(tmp_path)
    one_line_error(invoke("synth", "tls", tmp_path / "new", "--n-points", "1000"), "disk full")
    assert not (tmp_path / "new").exists()
    no_staging_left(tmp_path)
