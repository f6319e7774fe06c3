"""Outputs: whole or not at all, never an input, modes from the umask, COG, CF netCDF, checksums."""

import hashlib
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import netCDF4
import numpy as np
import pytest
import rasterio
from click.testing import CliRunner

from melange_cli.cli import cli
from melange_cli.errors import MelangeError
from melange_cli.geo import geoid_on_block
from melange_cli.io import records
from melange_cli.io.rasters import Grid
from melange_cli.pipeline.corrections import grid_from_record
from tests.conftest import ROOT, SAMPLE

pytestmark = pytest.mark.skipif(not (SAMPLE / "truth.json").exists(), reason="no sample scene")

STRIP = next(SAMPLE.glob("SETSM_*_dem.tif"), None)
REGISTER = ["register", STRIP, "--mosaic", SAMPLE / "mosaic_10m.tif",
            "--rock", SAMPLE / "rock_segments.geojson", "--fjord", SAMPLE / "fjord.geojson",
            "--geoid", SAMPLE / "geoid_egm_like.tif", "--tide", SAMPLE / "tide.csv"]


def invoke(*args):
    return CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)


def profile_args(source=None, registration=None):
    args = ["profile", source or STRIP, "--terminus", SAMPLE / "terminus.geojson",
            "--fjord", SAMPLE / "fjord.geojson",
            "--seaward", (SAMPLE / "seaward.txt").read_text().strip()]
    return args + (["--registration", registration] if registration else [])


def error_line(r) -> str:
    """The one line a refused command prints."""
    lines = r.output.strip().splitlines()
    assert r.exit_code == 1 and len(lines) == 1, r.output
    return lines[0]


@pytest.fixture
def no_work(monkeypatch):
    """Fail the test if a step starts reading pixels."""
    def boom(*a, **k):
        raise AssertionError("the command started work before refusing its outputs")

    from melange_cli.pipeline import run

    monkeypatch.setattr(run, "feed", boom)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The pipeline (with --write-dem, --plot and report) under umask 0o022 and 0o002."""
    out = {}
    for mask in (0o022, 0o002):
        d = tmp_path_factory.mktemp(f"umask{mask:03o}")
        old = os.umask(mask)
        try:
            r = invoke(*REGISTER, "-o", d / "registration.json", "--write-dem", d / "dem.tif")
            assert r.exit_code == 0, r.output
            r = invoke(*profile_args(registration=d / "registration.json"), "-o", d / "profile.nc",
                       "--plot", d / "profile.png")
            assert r.exit_code == 0, r.output
            assert invoke("thickness", d / "profile.nc", "-o", d / "thickness.json").exit_code == 0
            assert invoke("force", d / "thickness.json", "-o", d / "force.json").exit_code == 0
            r = invoke("report", d, "-o", d / "report.csv")
            assert r.exit_code == 0, r.output
        finally:
            os.umask(old)
        out[mask] = d
    return out


# ----------------------------------------------------------------------------- modes
@pytest.mark.parametrize("mask", [0o022, 0o002])
def test_every_output_has_the_mode_open_would_give(runs, mask):
    d = runs[mask]
    names = {"registration.json", "dem.tif", "profile.nc", "profile.png", "thickness.json",
             "force.json", "report.csv"}
    assert {p.name for p in d.iterdir()} == names  # and no temporaries left
    for name in names:
        assert (d / name).stat().st_mode & 0o777 == 0o666 & ~mask, name


def test_output_mode_reads_the_umask_without_changing_it():
    old = os.umask(0o027)
    try:
        assert records.output_mode() == 0o640
        assert os.umask(0o027) == 0o027
    finally:
        os.umask(old)


# ----------------------------------------------------------------------------- refusals
def test_unsupported_figure_format_is_refused_before_any_work(tmp_path, no_work):
    r = invoke(*profile_args(), "-o", tmp_path / "p.nc", "--plot", tmp_path / "p.xyz")
    line = error_line(r)
    assert "p.xyz" in line and "--plot" in line and ".xyz" in line
    assert ".png" in line and ".pdf" in line and ".svg" in line  # the formats matplotlib writes
    assert list(tmp_path.iterdir()) == []


def test_a_failing_figure_leaves_no_data_file(runs, tmp_path, monkeypatch):
    from melange_cli.io import figures

    def fail(*a, **k):
        raise MelangeError("figure failed")

    dem = tmp_path / "dem.tif"
    dem.write_bytes((runs[0o022] / "dem.tif").read_bytes())  # heights above sea level already
    monkeypatch.setattr(figures, "plot_profile", fail)
    r = invoke(*profile_args(source=dem), "-o", tmp_path / "p.nc", "--plot", tmp_path / "p.png")
    assert error_line(r) == "Error: figure failed"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dem.tif"]


@pytest.mark.parametrize("dem", ["same.tif", "sub/../same.tif"])
def test_two_outputs_that_are_one_file_are_refused_before_any_work(tmp_path, no_work, dem):
    (tmp_path / "sub").mkdir()
    r = invoke(*REGISTER, "-o", tmp_path / "same.tif", "--write-dem", tmp_path / dem)
    line = error_line(r)
    assert "--write-dem and -o are the same file" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sub"]


def test_an_input_is_never_replaced_even_with_overwrite(tmp_path, no_work):
    strip = tmp_path / STRIP.name
    strip.write_bytes(STRIP.read_bytes())
    before = hashlib.sha256(strip.read_bytes()).hexdigest()
    r = invoke(*profile_args(source=strip), "-o", strip, "--overwrite")
    assert "-o is the input" in error_line(r)
    os.link(strip, tmp_path / "link.tif")  # the same file under another name
    r = invoke(*profile_args(source=strip), "-o", tmp_path / "link.tif", "--overwrite")
    assert "-o is the input" in error_line(r)
    r = invoke(*profile_args(source=strip), "-o", tmp_path / "p.nc", "--plot", strip,
               "--overwrite")
    assert "--plot is the input" in error_line(r)
    assert hashlib.sha256(strip.read_bytes()).hexdigest() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["link.tif", strip.name])


def test_thickness_and_force_refuse_their_input_as_output(tmp_path):
    assert invoke("thickness", "--z0", 5, "-o", tmp_path / "t.json").exit_code == 0
    r = invoke("force", tmp_path / "t.json", "-o", tmp_path / "t.json", "--overwrite")
    assert "-o is the input" in error_line(r)
    assert json.loads((tmp_path / "t.json").read_text())["z0_m"] == 5


def test_report_refuses_to_replace_a_record_it_reads(runs):
    d = runs[0o022]
    r = invoke("report", d, "-o", d / "force.json", "--overwrite")
    assert "-o is the input" in error_line(r)
    assert json.loads((d / "force.json").read_text())["fw_n_per_m"] > 0


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write in a read-only directory")
def test_read_only_directory_is_named(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir(mode=0o555)
    r = invoke("thickness", "--z0", 5, "-o", ro / "t.json")
    assert error_line(r) == f"Error: {ro}: cannot write in this directory (permission denied)"


def test_read_only_directory_is_named_when_access_is_denied(tmp_path, monkeypatch):
    ro = tmp_path / "ro"
    ro.mkdir()
    real_access = os.access
    monkeypatch.setattr(records.os, "access",
                        lambda p, mode, **kw: Path(p) != ro and real_access(p, mode, **kw))
    r = invoke("thickness", "--z0", 5, "-o", ro / "t.json")
    assert error_line(r) == f"Error: {ro}: cannot write in this directory (permission denied)"


def test_a_temporary_that_cannot_be_made_is_one_line(tmp_path, monkeypatch):
    def denied(*a, **k):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(records.tempfile, "mkstemp", denied)
    r = invoke("thickness", "--z0", 5, "-o", tmp_path / "t.json")
    assert error_line(r) == f"Error: {tmp_path}: cannot write in this directory (Permission denied)"
    assert list(tmp_path.iterdir()) == []


# ----------------------------------------------------------------------------- OutputSet
def test_output_set_renames_all_or_nothing(tmp_path):
    a, b = tmp_path / "a.json", tmp_path / "b.nc"
    outs = records.OutputSet({"-o": a, "--other": b})
    with pytest.raises(RuntimeError):
        with outs as tmp:
            Path(tmp["-o"]).write_text("{}")
            assert {Path(t).parent for t in tmp.values()} == {tmp_path}
            assert all(".partial" in Path(t).name for t in tmp.values())
            outs.scratch("--other")
            raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []
    outs = records.OutputSet({"-o": a, "--other": b, "--none": None})
    with outs as tmp:
        Path(tmp["-o"]).write_text("1")
        Path(tmp["--other"]).write_text("2")
        outs.scratch("-o")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json", "b.nc"]
    assert a.read_text() == "1" and b.read_text() == "2"
    with pytest.raises(MelangeError, match="--overwrite"):
        records.OutputSet({"-o": a})


def test_output_set_restores_signal_handlers(tmp_path):
    before = signal.getsignal(signal.SIGTERM)
    if before is not signal.SIG_DFL:
        pytest.skip("a SIGTERM handler is installed already (an OutputSet leaves it alone)")
    with records.OutputSet({"-o": tmp_path / "x"}):
        assert signal.getsignal(signal.SIGTERM) is not before
    assert signal.getsignal(signal.SIGTERM) is before


_SLOW_REGISTER = """
import signal, sys, time
# a shell that starts a job in the background ignores SIGINT for it, and Python keeps an ignored
# SIGINT; a user's Ctrl-C reaches a foreground command, so restore the handler Python installs
signal.signal(signal.SIGINT, signal.default_int_handler)
from melange_cli.io.cog import CogBlockWriter
write = CogBlockWriter.write
def slow(self, block, values):
    time.sleep(0.3)
    write(self, block, values)
CogBlockWriter.write = slow
from melange_cli.cli import main
sys.argv = ["melange", *sys.argv[1:]]
main()
"""


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_during_write_dem_leaves_nothing(tmp_path, sig):
    out = tmp_path / "out"
    out.mkdir()
    args = [str(a) for a in REGISTER] + ["-o", str(out / "reg.json"),
                                         "--write-dem", str(out / "dem.tif")]
    proc = subprocess.Popen([sys.executable, "-c", _SLOW_REGISTER, *args], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not any(".partial" in p.name for p in out.iterdir()):
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "no temporary appeared"
            time.sleep(0.01)
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1, err
    assert "interrupted; no output was written" in err
    assert list(out.iterdir()) == []


# ----------------------------------------------------------------------------- formats
def test_write_dem_is_a_cloud_optimized_geotiff_of_the_corrected_dem(runs):
    d = runs[0o022]
    reg = json.loads((d / "registration.json").read_text())
    with rasterio.open(d / "dem.tif") as c:
        assert c.tags(ns="IMAGE_STRUCTURE").get("LAYOUT") == "COG"
        assert c.profile["tiled"] and c.block_shapes[0] == (512, 512)
        assert c.overviews(1), "no overviews"
        assert c.compression.name.lower() == "deflate"
        assert c.tags()["ACQUISITION_TIME"] == reg["acquisition_time"]
        got = c.read(1, masked=True)
    from rio_cogeo.cogeo import cog_validate  # `rio cogeo validate` (the dev extra)

    valid, errors, warnings = cog_validate(str(d / "dem.tif"), strict=True)
    assert valid and not errors and not warnings, (errors, warnings)
    with rasterio.open(d / "dem.tif") as c:
        bounds, res, crs = c.bounds, c.res[0], c.crs.to_string()
    with rasterio.open(STRIP) as s:
        win = rasterio.windows.from_bounds(*bounds, transform=s.transform)
        z = s.read(1, window=win.round_offsets().round_lengths()).astype(float)
        z[z == s.nodata] = np.nan
    block = Grid(z, bounds.left, bounds.top, res, res, crs)
    n = geoid_on_block(grid_from_record(reg["geoid_grid"]), block)
    expected = z + reg["offset_m"] - n - reg["tide_m"]
    valid = np.isfinite(expected)
    np.testing.assert_array_equal(~got.mask, valid)
    np.testing.assert_allclose(got.data[valid], expected[valid], rtol=1e-6, atol=1e-3)


def test_profile_netcdf_is_cf(runs):
    d = runs[0o022]
    with netCDF4.Dataset(d / "profile.nc") as ds:
        dist, elev = ds["distance"], ds["elevation"]
        assert dist.units == "m" and "terminus" in dist.long_name
        assert "standard_name" not in dist.ncattrs()
        for name in ("elevation", "mode_profile", "z0"):
            assert ds[name].standard_name == "height_above_mean_sea_level"
            assert ds[name].units == "m"
        assert elev.positive == "up"
        for coord in ("distance", "elevation"):
            bounds = ds[ds[coord].bounds][:]
            assert ds[coord].bounds == f"{coord}_bounds" and bounds.shape == (ds[coord].size, 2)
            np.testing.assert_allclose(bounds.mean(axis=1), ds[coord][:])
            np.testing.assert_allclose(bounds[1:, 0], bounds[:-1, 1])
        np.testing.assert_allclose(np.diff(ds["distance_bounds"][:], axis=1), ds.dx_m)
        z0 = ds["z0"]
        assert z0.ndim == 0 and float(z0[...]) == ds.z0_m
        assert z0.ancillary_variables == "z0_spread"
        assert float(ds["z0_spread"][...]) == ds.z0_spread_m and ds["z0_spread"].units == "m"
        prov = json.loads(ds.provenance)
        assert ds.history == f"{prov['created']}: {prov['command']}"
        assert re.match(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ: ", ds.history)
        assert ds.Conventions == "CF-1.8"
        for key in ("z0_m", "z0_spread_m", "n_points", "z0_rule", "provenance", "title"):
            assert key in ds.ncattrs()


# ----------------------------------------------------------------------------- checksums
def _ends_checksum(path: Path) -> str:
    """The rule of records.input_files, computed here independently."""
    data, mib = path.read_bytes(), 1 << 20
    h = hashlib.blake2b(digest_size=16)
    h.update(len(data).to_bytes(8, "little"))
    h.update(data if len(data) <= 2 * mib else data[:mib] + data[-mib:])
    return f"blake2b:{len(data)}:{h.hexdigest()}"


def test_provenance_has_size_and_checksum_of_every_input_file(runs):
    d = runs[0o022]
    assert STRIP.stat().st_size > 2 << 20  # the ends rule, not the whole file
    files = json.loads((d / "registration.json").read_text())["provenance"]["input_files"]
    assert set(files) == {"source", "mosaic", "rock", "fjord", "geoid", "tide"}
    for f in files.values():
        p = Path(f["path"])
        assert f["size_bytes"] == p.stat().st_size
        assert f["checksum"] == _ends_checksum(p)
        assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ", f["mtime"])
    thick = json.loads((d / "thickness.json").read_text())["provenance"]["input_files"]
    assert thick["profile"]["checksum"] == _ends_checksum(d / "profile.nc")


def test_checksum_sees_the_ends_and_the_size(tmp_path):
    p = tmp_path / "big.bin"

    def checksum():
        return records.input_files({"big": p})["big"]["checksum"]

    data = bytearray(np.random.default_rng(0).bytes(3 << 20))
    p.write_bytes(data)
    first = checksum()
    assert first == _ends_checksum(p)
    data[-1] ^= 1
    p.write_bytes(data)
    assert checksum() != first
    data[-1] ^= 1
    data[len(data) // 2] ^= 1  # the middle is not read (the documented limit)
    p.write_bytes(data)
    assert checksum() == first
    p.write_bytes(data + b"x")
    assert checksum() != first
    assert records.input_files({"dir": tmp_path, "none": None}) == {}
