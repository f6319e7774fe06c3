"""A sweep of hostile inputs across every command: each stops with one line, nothing written.

The step records of the sample scene are made once (a module fixture runs register, profile,
thickness and force); every case corrupts a copy of one record or input file in its own
folder and runs one command in-process (click's CliRunner). Each case asserts a non-zero exit,
exactly one message line naming the file (or the option or key), no traceback, no "unexpected
error", and an output folder left empty (``check-config`` lists one line per problem).
tests/sources/test_inputs.py holds the option bounds, rasters, fjords and tides sweep this one
goes beyond.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from melange_cli.cli import cli
from tests.cli.test_cli import profile_args, register_args
from tests.conftest import SAMPLE

pytestmark = pytest.mark.skipif(not (SAMPLE / "truth.json").exists(), reason="no sample scene")

STRIP = next(SAMPLE.glob("SETSM_*_dem.tif"), None)
DROP = object()  # a key removed from a record


def invoke(*args):
    return CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)


def assert_refused(result, *needles, out_dir=None, lines: int | None = 1):
    """A non-zero exit, ``lines`` message lines (None: any number, each naming the needles'
    first one), every needle in the text, no traceback, nothing in ``out_dir``."""
    text = result.output.strip()
    assert result.exit_code not in (0, None), text
    assert "Traceback" not in text and "unexpected error" not in text, text
    if result.exit_code == 2:  # a usage error: click's "Usage:" and "Try" lines, then one Error
        text = "\n".join(line for line in text.splitlines()
                         if line and not line.startswith(("Usage:", "Try ")))
    if lines is not None:
        assert len(text.splitlines()) == lines, text
    for n in needles:
        assert str(n) in text, (n, text)
    if out_dir is not None:
        left = sorted(p.name for p in Path(out_dir).iterdir())
        assert left == [], f"output left behind: {left}"


@pytest.fixture(scope="module")
def steps(tmp_path_factory) -> Path:
    """registration.json, profile.nc, thickness.json and force.json of the sample scene."""
    d = tmp_path_factory.mktemp("steps")
    r = invoke(*register_args(d / "registration.json"))
    assert r.exit_code == 0, r.output
    r = invoke(*profile_args(d / "profile.nc", d / "registration.json"))
    assert r.exit_code == 0, r.output
    assert invoke("thickness", d / "profile.nc", "-o", d / "thickness.json").exit_code == 0
    assert invoke("force", d / "thickness.json", "-o", d / "force.json").exit_code == 0
    return d


@pytest.fixture
def out(tmp_path) -> Path:
    d = tmp_path / "out"
    d.mkdir()
    return d


def _set(rec: dict, key: str, value) -> dict:
    """``rec`` with ``key`` (dotted for nested keys: ``rho_i.value``) set to ``value`` (DROP:
    removed)."""
    *parents, last = key.split(".")
    node = rec
    for k in parents:
        node = node[k]
    if value is DROP:
        node.pop(last, None)
    else:
        node[last] = value
    return rec


def corrupt_json(src: Path, dst: Path, key: str | None, value) -> Path:
    """A copy of the JSON record ``src`` with one key changed (``key`` None: ``value`` is the
    whole file's bytes or text)."""
    if key is None:
        dst.write_bytes(value if isinstance(value, bytes) else value.encode())
        return dst
    rec = _set(json.loads(src.read_text()), key, value)
    dst.write_text(json.dumps(rec, allow_nan=True))
    return dst


def corrupt_netcdf(src: Path, dst: Path, attr: str | None, value) -> Path:
    """A copy of the netCDF record ``src`` with one global attribute changed (DROP: removed;
    ``attr`` None: ``value`` is the file's bytes, or a callable of the original bytes)."""
    if attr is None:
        data = src.read_bytes()
        dst.write_bytes(value(data) if callable(value) else value)
        return dst
    import netCDF4

    shutil.copy(src, dst)
    with netCDF4.Dataset(dst, "a") as ds:
        if value is DROP:
            ds.delncattr(attr)
        else:
            ds.setncattr(attr, value)
    return dst


# --------------------------------------------------------------------------- 1. registration.json
GRID = "geoid_grid"
REGISTRATION_CASES = [
    ("offset_m", "-1.06", "offset_m"),
    ("offset_m", "abc", "offset_m"),
    ("offset_m", float("nan"), "offset_m"),
    ("offset_m", float("inf"), "offset_m"),
    ("offset_m", -9999.0, "offset_m"),
    ("offset_m", 1e308, "offset_m"),
    ("offset_m", True, "offset_m"),
    ("offset_m", None, "offset_m"),
    ("offset_m", DROP, "offset_m"),
    ("offset_m", [1.0], "offset_m"),
    ("tide_m", "0.4", "tide_m"),
    ("tide_m", float("nan"), "tide_m"),
    ("tide_m", -9999.0, "tide_m"),
    ("tide_m", 40.0, "tide_m"),
    ("tide_m", DROP, "tide_m"),
    (f"{GRID}.values", "abc", GRID),
    (f"{GRID}.values", [[38.5, "x"]], GRID),
    (f"{GRID}.values", [[38.5, float("nan")], [38.4, 38.6]], GRID),
    (f"{GRID}.values", [[-9999.0, -9999.0], [-9999.0, -9999.0]], GRID),
    (f"{GRID}.values", [[38.5, 38.6], [38.4]], GRID),
    (f"{GRID}.values", [], GRID),
    (f"{GRID}.dx", 0.0, GRID),
    (f"{GRID}.dx", "250", GRID),
    (f"{GRID}.dy", float("nan"), GRID),
    (f"{GRID}.x0", None, GRID),
    (f"{GRID}.crs", "EPSG:999999", GRID),
    (GRID, "EGM2008", GRID),
    (GRID, DROP, GRID),
    ("acquisition_time", "yesterday", "acquisition_time"),
    ("acquisition_time", 1560607811, "acquisition_time"),
    ("shift_x_m", "2", "shift_x_m"),
    ("shift_y_m", float("nan"), "shift_y_m"),
    ("strip_checksum", "blake2b:1:00000000000000000000000000000000", "not of SOURCE"),
    ("strip_checksum", 42, "strip_checksum"),
]
REGISTRATION_FILES = [
    (b"", "registration"),
    (b"{\"offset_m\": -1.0,", "registration"),
    (b"[1, 2, 3]", "registration"),
    (b"\x89HDF\r\n\x1a\n\x00\x00garbage", "registration"),
    ("{\"offset_m\": NaN}", "registration"),
]


@pytest.mark.parametrize("key, value, needle", REGISTRATION_CASES,
                         ids=[f"{k}={v!r}"[:40] for k, v, _ in REGISTRATION_CASES])
def test_registration_record_refused(steps, tmp_path, out, key, value, needle):
    reg = corrupt_json(steps / "registration.json", tmp_path / "registration.json", key, value)
    assert_refused(invoke(*profile_args(out / "p.nc", reg)), reg, needle, out_dir=out)


@pytest.mark.parametrize("content, needle", REGISTRATION_FILES,
                         ids=["empty", "truncated", "a list", "binary", "only NaN"])
def test_unreadable_registration_refused(steps, tmp_path, out, content, needle):
    reg = corrupt_json(steps / "registration.json", tmp_path / "registration.json", None, content)
    assert_refused(invoke(*profile_args(out / "p.nc", reg)), reg, needle, out_dir=out)


def test_registration_of_another_strip_by_name_refused(steps, tmp_path, out):
    """A record without a checksum but naming another strip is refused, not applied."""
    rec = json.loads((steps / "registration.json").read_text())
    rec.pop("strip_checksum")
    rec["strip"] = rec["source"] = str(tmp_path / "SETSM_s2s041_WV02_20200101_other_dem.tif")
    rec["strip_id"] = "SETSM_s2s041_WV02_20200101_other"
    reg = tmp_path / "registration.json"
    reg.write_text(json.dumps(rec))
    assert_refused(invoke(*profile_args(out / "p.nc", reg)), reg, "other", out_dir=out)


# --------------------------------------------------------------------------- 2. profile.nc
PROFILE_CASES = [
    ("z0_m", "16.4", "z0_m"),
    ("z0_m", "abc", "z0_m"),
    ("z0_m", np.nan, "z0_m"),
    ("z0_m", np.inf, "z0_m"),
    ("z0_m", -9999.0, "z0_m"),
    ("z0_m", -2.5, "z0_m"),
    ("z0_m", 1e6, "z0_m"),
    ("z0_m", DROP, "z0_m"),
    ("z0_m", np.array([1.0, 2.0]), "z0_m"),
]
PROFILE_FILES = [
    (b"", "empty"),
    (lambda data: data[: len(data) // 2], "truncated"),
    (b"{\"z0_m\": 16.4}", "JSON"),
    (b"CDF\x01" + bytes(200), "CDF"),
]


@pytest.mark.parametrize("attr, value, needle", PROFILE_CASES,
                         ids=[f"{k}={v!r}"[:40] for k, v, _ in PROFILE_CASES])
def test_profile_record_refused_by_thickness(steps, tmp_path, out, attr, value, needle):
    prof = corrupt_netcdf(steps / "profile.nc", tmp_path / "profile.nc", attr, value)
    assert_refused(invoke("thickness", prof, "-o", out / "t.json"), prof, needle, out_dir=out)


@pytest.mark.parametrize("content, kind", PROFILE_FILES, ids=[k for _, k in PROFILE_FILES])
def test_unreadable_profile_refused_by_thickness(steps, tmp_path, out, content, kind):
    prof = corrupt_netcdf(steps / "profile.nc", tmp_path / "profile.nc", None, content)
    assert_refused(invoke("thickness", prof, "-o", out / "t.json"), prof, out_dir=out)


# --------------------------------------------------------------------------- 3. thickness.json
THICKNESS_CASES = [
    ("z0_m", "16.4", "z0_m"),
    ("z0_m", float("nan"), "z0_m"),
    ("z0_m", -9999.0, "z0_m"),
    ("z0_m", -1.0, "z0_m"),
    ("z0_m", DROP, "z0_m"),
    ("h0_m", "143", "h0_m"),
    ("h0_m", -9999.0, "h0_m"),
    ("h0_m", None, "h0_m"),
    ("rho_i.value", 1200.0, "rho_i"),
    ("rho_i.value", "910", "rho_i"),
    ("rho_i.value", float("nan"), "rho_i"),
    ("rho_i.low", -9999.0, "rho_i"),
    ("rho_i.high", DROP, "rho_i"),
    ("rho_i", 910.0, "rho_i"),
    ("rho_i", {"value": 910.0, "low": 870.0, "high": 920.0, "extra": 1}, "rho_i"),
    ("rho_w.value", 900.0, "rho_w"),
    ("rho_w.high", 5000.0, "rho_w"),
    ("rho_w", "1028", "rho_w"),
    ("rho_w", DROP, "rho_w"),
    ("rho_i.value", 1025.0, "rho_i"),  # heavier than the record's sea water
    ("z0_error_m", -1.0, "z0_error_m"),
    ("z0_error_m", "1.06", "z0_error_m"),
    ("z0_error_m", float("nan"), "z0_error_m"),
    ("z0_error_m", 100.0, "z0_error_m"),
]


@pytest.mark.parametrize("key, value, needle", THICKNESS_CASES,
                         ids=[f"{k}={v!r}"[:40] for k, v, _ in THICKNESS_CASES])
def test_thickness_record_refused_by_force(steps, tmp_path, out, key, value, needle):
    th = corrupt_json(steps / "thickness.json", tmp_path / "thickness.json", key, value)
    assert_refused(invoke("force", th, "-o", out / "f.json"), th, needle, out_dir=out)


@pytest.mark.parametrize("content", [b"", b"null", b"\"thickness\"", b"{\"z0_m\": 16.4"],
                         ids=["empty", "null", "a string", "truncated"])
def test_unreadable_thickness_refused_by_force(steps, tmp_path, out, content):
    th = corrupt_json(steps / "thickness.json", tmp_path / "thickness.json", None, content)
    assert_refused(invoke("force", th, "-o", out / "f.json"), th, out_dir=out)


# --------------------------------------------------------------------------- 4. report
def _report_dir(steps: Path, tmp_path: Path) -> Path:
    d = tmp_path / "records"
    d.mkdir()
    for name in ("registration.json", "profile.nc", "thickness.json", "force.json"):
        shutil.copy(steps / name, d / name)
    return d


REPORT_CASES = [
    ("force.json", "fw_n_per_m", "2.1e6", "fw_n_per_m"),
    ("force.json", "fw_n_per_m", float("nan"), "fw_n_per_m"),
    ("force.json", "fw_n_per_m", -9999.0, "fw_n_per_m"),
    ("force.json", "fw_n_per_m", DROP, "fw_n_per_m"),
    ("force.json", "h0_m", "143", "h0_m"),
    ("thickness.json", "h0_m", float("inf"), "h0_m"),
    ("thickness.json", "h0_m", -5.0, "h0_m"),
    ("thickness.json", "rho_i.value", 1200.0, "rho_i"),
    ("registration.json", "offset_m", "x", "offset_m"),
    ("registration.json", "tide_m", -9999.0, "tide_m"),
    ("profile.nc", "z0_m", "abc", "z0_m"),
    ("profile.nc", "z0_m", -9999.0, "z0_m"),
]


@pytest.mark.parametrize("name, key, value, needle", REPORT_CASES,
                         ids=[f"{n}:{k}={v!r}"[:50] for n, k, v, _ in REPORT_CASES])
def test_report_refuses_a_bad_record(steps, tmp_path, out, name, key, value, needle):
    d = _report_dir(steps, tmp_path)
    bad = d / name
    if name.endswith(".nc"):
        corrupt_netcdf(steps / name, bad, key, value)
    else:
        corrupt_json(steps / name, bad, key, value)
    assert_refused(invoke("report", d, "-o", out / "row.csv"), name, needle, out_dir=out)


TRUTH_CASES = [
    ("strip_file", "SETSM_s2s041_WV02_20200704_other_seg1_dem.tif", "strip"),
    ("acquisition_time", "2020-07-04T12:00:00Z", "acquisition_time"),
    ("z0_m", "16.5", "z0_m"),
    ("z0_m", float("nan"), "z0_m"),
    ("offset_m", "abc", "offset_m"),
    ("z0_m", DROP, "z0_m"),
]


@pytest.mark.parametrize("key, value, needle", TRUTH_CASES,
                         ids=[f"{k}={v!r}"[:40] for k, v, _ in TRUTH_CASES])
def test_report_refuses_a_bad_truth(steps, tmp_path, out, key, value, needle):
    d = _report_dir(steps, tmp_path)
    truth = corrupt_json(SAMPLE / "truth.json", tmp_path / "truth.json", key, value)
    r = invoke("report", d, "--truth", truth, "-o", out / "row.csv")
    assert_refused(r, truth.name, needle, out_dir=out)


def test_report_with_the_right_truth_runs(steps, tmp_path, out):
    d = _report_dir(steps, tmp_path)
    r = invoke("report", d, "--truth", SAMPLE / "truth.json", "-o", out / "row.csv")
    assert r.exit_code == 0, r.output


# --------------------------------------------------------------------------- 5. register's inputs
def _tide_with(tmp_path: Path, row_value: str, rows: int = 3) -> Path:
    """The sample tide series with its first ``rows`` values replaced by ``row_value``."""
    header, *body = (SAMPLE / "tide.csv").read_text().splitlines()
    body = [f"{r.split(',')[0]},{row_value}" if i < rows else r for i, r in enumerate(body)]
    tide = tmp_path / "tide.csv"
    tide.write_text("\n".join([header, *body]) + "\n")
    return tide


def _geoid_tif(tmp_path: Path, values) -> Path:
    import rasterio

    with rasterio.open(SAMPLE / "geoid_egm_like.tif") as s:
        prof, arr = s.profile, s.read(1)
    geoid = tmp_path / "geoid.tif"
    with rasterio.open(geoid, "w", **prof) as d:
        d.write(np.full_like(arr, values) if np.isscalar(values) else values(arr), 1)
    return geoid


REGISTER_INPUTS = {
    "tide text values": lambda t: {"--tide": _tide_with(t, "high")},
    "tide all text": lambda t: {"--tide": _tide_with(t, "high", 10_000)},
    "tide fill value": lambda t: {"--tide": _tide_with(t, "-9999")},
    "tide in cm": lambda t: {"--tide": _tide_with(t, "40.0", 10_000)},
    "tide semicolons": lambda t: {"--tide": _write(t / "tide.csv", (SAMPLE / "tide.csv")
                                                   .read_text().replace(",", ";"))},
    "tide one row": lambda t: {"--tide": _write(t / "tide.csv", "time,tide_m\n"
                                                "2019-06-15T14:00:00Z,0.4\n")},
    "tide binary": lambda t: {"--tide": _write(t / "tide.csv", b"\x00\xff" * 300)},
    "geoid holding text": lambda t: {"--geoid": _write(t / "geoid.tif", "38.5 38.6\n38.4 38.7\n")},
    "geoid of fill values": lambda t: {"--geoid": _geoid_tif(t, -9999.0)},
    "geoid in cm": lambda t: {"--geoid": _geoid_tif(t, lambda a: a * 100)},
    "geoid NaN": lambda t: {"--geoid": _geoid_tif(t, np.nan)},
    "geoid netCDF of text": lambda t: {"--geoid": _write(t / "geoid.nc", "netcdf geoid {}\n")},
    "rock empty collection": lambda t: {"--rock": _write(t / "rock.geojson", json.dumps(
        {"type": "FeatureCollection", "features": []}))},
    "rock polygons": lambda t: {"--rock": _copy(SAMPLE / "fjord.geojson", t / "rock.geojson")},
    "rock not JSON": lambda t: {"--rock": _write(t / "rock.geojson", "{rock")},
}


def _mkdir(path: Path) -> Path:
    path.mkdir()
    return path


def _write(path: Path, content) -> Path:
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    return path


def _copy(src: Path, dst: Path) -> Path:
    shutil.copy(src, dst)
    return dst


@pytest.mark.parametrize("case", list(REGISTER_INPUTS))
def test_register_refuses_a_bad_input(case, tmp_path, out):
    over = REGISTER_INPUTS[case](tmp_path)
    (bad,) = over.values()
    assert_refused(invoke(*register_args(out / "r.json", **over)), bad.name, out_dir=out)


# --------------------------------------------------------------------------- 6. point sources
@pytest.fixture(scope="module")
def tls(tmp_path_factory) -> Path:
    """A small TLS scene: a LAS scan, the same points as EPSG:3413 CSV, an ATL06 granule."""
    from melange_cli.synthetic.tls import TLSSpec
    from melange_cli.synthetic.write_tls import write_tls_scene

    d = tmp_path_factory.mktemp("tls")
    write_tls_scene(d, TLSSpec(seed=3, n_points=20_000), formats=("las", "csv3413"), atl06=True)
    return d


def _tls_profile(d: Path, src: Path, out: Path, *extra):
    return invoke("profile", src, "--terminus", d / "terminus.geojson", "--fjord",
                  d / "fjord.geojson", "--seaward", (d / "seaward.txt").read_text().strip(),
                  "--min-count", "1", "--z0-within", "1000", "-o", out / "p.nc", *extra)


def _csv_rows(d: Path, edit) -> str:
    lines = next(d.glob("*_3413.csv")).read_text().splitlines()
    return "\n".join(lines[:2] + [",".join(edit(r.split(","))) for r in lines[2:400]]) + "\n"


def _h5_edit(d: Path, dst: Path, edit) -> Path:
    import h5py

    shutil.copy(d / "ATL06_synthetic.h5", dst)
    with h5py.File(dst, "a") as f:
        for beam in [k for k in f if k.startswith("gt")]:
            edit(f[beam]["land_ice_segments"])
    return dst


def _shorten(g, name="h_li"):
    v = g[name][...]
    del g[name]
    g[name] = v[: len(v) // 2]


def _as_text(g, name="h_li"):
    n = len(g[name])
    del g[name]
    g[name] = np.array([b"high"] * n)


def _drop(g, name):
    del g[name]


POINT_CASES = {
    "LAS cut in half": lambda d, t: _write(t / "scan.las", (lambda b: b[: len(b) // 2])(
        next(d.glob("*.las")).read_bytes())),
    "LAS header only": lambda d, t: _write(t / "scan.las", next(d.glob("*.las")).read_bytes()[:227]),
    "LAS zero bytes": lambda d, t: _write(t / "scan.las", b""),
    "LAZ of noise": lambda d, t: _write(t / "scan.laz", bytes(range(256)) * 20),
    "CSV header only": lambda d, t: _write(t / "scan.csv", "# crs: EPSG:3413\nx,y,z,time\n"),
    "CSV z all NaN": lambda d, t: _write(t / "scan.csv", _csv_rows(d, lambda r: [r[0], r[1], "nan", r[3]])),
    "CSV z text": lambda d, t: _write(t / "scan.csv", _csv_rows(d, lambda r: [r[0], r[1], "high", r[3]])),
    "CSV x, y NaN": lambda d, t: _write(t / "scan.csv", _csv_rows(d, lambda r: ["nan", "nan", *r[2:]])),
    "CSV off the Earth": lambda d, t: _write(t / "scan.csv", _csv_rows(d, lambda r: ["1e9", "1e9", *r[2:]])),
    "CSV lon/lat as EPSG:3413": lambda d, t: _write(t / "scan.csv", _csv_rows(
        d, lambda r: ["-38.2", "66.35", *r[2:]])),
    "CSV no columns": lambda d, t: _write(t / "scan.csv", "hello world\n1 2\n"),
    "ATL06 cut in half": lambda d, t: _write(t / "ATL06_x.h5", (lambda b: b[: len(b) // 2])(
        (d / "ATL06_synthetic.h5").read_bytes())),
    "ATL06 truncated h_li": lambda d, t: _h5_edit(d, t / "ATL06_x.h5", _shorten),
    "ATL06 truncated latitude": lambda d, t: _h5_edit(d, t / "ATL06_x.h5",
                                                      lambda g: _shorten(g, "latitude")),
    "ATL06 h_li as text": lambda d, t: _h5_edit(d, t / "ATL06_x.h5", _as_text),
    "ATL06 no delta_time": lambda d, t: _h5_edit(d, t / "ATL06_x.h5",
                                                 lambda g: _drop(g, "delta_time")),
    "ATL06 no beams": lambda d, t: _h5_edit(d, t / "ATL06_x.h5",
                                            lambda g: _drop(g.parent.parent, g.parent.name)),
}


@pytest.mark.parametrize("case", list(POINT_CASES))
def test_profile_refuses_a_bad_point_file(case, tls, tmp_path, out):
    bad = POINT_CASES[case](tls, tmp_path)
    assert_refused(_tls_profile(tls, bad, out), bad.name, out_dir=out)


@pytest.mark.parametrize("case", ["CSV z all NaN", "CSV off the Earth", "ATL06 truncated h_li",
                                  "LAS cut in half"])
def test_register_refuses_a_bad_point_file(case, tls, tmp_path, out):
    bad = POINT_CASES[case](tls, tmp_path)
    r = invoke("register", bad, "--mosaic", tls / "mosaic_20m.tif", "--rock",
               tls / "rock_segments.geojson", "--fjord", tls / "fjord.geojson", "--geoid",
               tls / "geoid_3413.tif", "--tide", tls / "tide.csv", "--time",
               "2019-11-30T12:00:00Z", "-o", out / "r.json")
    assert_refused(r, bad.name, out_dir=out)


# --------------------------------------------------------------------------- 7. timeseries
def _timeseries(d: Path, scans: Path, out: Path, **over):
    opts = {"--terminus": d / "terminus.geojson", "--fjord": d / "fjord.geojson",
            "--seaward": (d / "seaward.txt").read_text().strip(), "--geoid": d / "geoid_3413.tif",
            "--tide": d / "tide.csv", "--min-count": "1", "-o": out / "z0.csv"}
    opts.update(over)
    args = ["timeseries", scans]
    for k, v in opts.items():
        if v is not None:
            args += [k, v]
    return invoke(*args, "--no-progress")


def _scans(tls: Path, tmp_path: Path, extra: dict[str, bytes | str] | None = None) -> Path:
    d = tmp_path / "scans"
    d.mkdir()
    shutil.copy(next(tls.glob("*.las")), d)
    for name, content in (extra or {}).items():
        _write(d / name, content)
    return d


TIMESERIES_CASES = {
    "no scans": lambda tls, t: (None, {"scans": _mkdir(t / "no_scans")}),
    "a file not a table": lambda tls, t: (None, {"scans": _write(t / "notes.csv", "a,b\n1,2\n")}),
    "positions as text": lambda tls, t: (None, {"--positions": _write(
        t / "positions.csv", "time,position_m\n2019-11-29T00:00:00Z,far\n2019-12-01T00:00:00Z,near\n")}),
    "positions without column": lambda tls, t: (None, {"--positions": _write(
        t / "positions.csv", "time,pos\n2019-11-29T00:00:00Z,1\n2019-12-01T00:00:00Z,2\n")}),
    "calving bad period": lambda tls, t: (None, {"--calving": _write(
        t / "calving.csv", "start,end\n2019-12-01T00:00:00Z,2019-11-01T00:00:00Z\n")}),
    "calving unreadable times": lambda tls, t: (None, {"--calving": _write(
        t / "calving.csv", "start,end\nsoon,later\n")}),
    "tide as text": lambda tls, t: (None, {"--tide": _write(
        t / "tide.csv", "time,tide_m\n2019-11-29T00:00:00Z,low\n2019-12-01T00:00:00Z,high\n")}),
    "fjord of lines": lambda tls, t: (None, {"--fjord": _copy(tls / "terminus.geojson",
                                                              t / "fjord.geojson")}),
}


@pytest.mark.parametrize("case", list(TIMESERIES_CASES))
def test_timeseries_refuses_a_bad_series_input(case, tls, tmp_path, out):
    _, over = TIMESERIES_CASES[case](tls, tmp_path)
    scans = over.pop("scans", None) or _scans(tls, tmp_path)
    bad = next(iter(over.values()), scans)
    assert_refused(_timeseries(tls, scans, out, **over), Path(bad).name, out_dir=out)


BAD_SCANS = {
    "empty.csv": b"",
    "empty.las": b"",
    "noise.laz": bytes(range(256)) * 10,
    "header_only.csv": "# crs: EPSG:3413\nx,y,z,time\n",
    "words.csv": "hello world\n",
    "empty.h5": b"",
    "table_twice.csv": "distance,20191130,20191130\n0,1,2\n",
}


@pytest.mark.parametrize("name", list(BAD_SCANS))
def test_timeseries_gives_a_failed_row_and_goes_on(name, tls, tmp_path, out):
    import pandas as pd

    scans = _scans(tls, tmp_path, {name: BAD_SCANS[name]})
    r = _timeseries(tls, scans, out)
    assert r.exit_code == 0, r.output
    rows = pd.read_csv(out / "z0.csv")
    by_file = dict(zip(rows.file, rows.status, strict=True))
    assert by_file[name] == "failed" and list(by_file.values()).count("ok") == 1, by_file
    assert name in rows.set_index("file").reason[name]
    assert "z0.csv: 2 scans: 1 ok, 0 flagged, 1 failed" in r.output
    assert "unexpected error" not in r.output


def test_timeseries_flags_a_z0_below_sea_level(tls, tmp_path, out):
    """A geoid 20 m too high: Z0 is negative and the row flagged, never ok."""
    import pandas as pd

    scans = _scans(tls, tmp_path)
    r = _timeseries(tls, scans, out, **{"--geoid": None, "--geoid-height": "66"})
    assert r.exit_code == 0, r.output
    row = pd.read_csv(out / "z0.csv").iloc[0]
    assert row.z0_m < 0 and row.status == "flagged" and "below sea level" in row.reason
    assert "1 scans: 0 ok, 1 flagged, 0 failed" in r.output


# --------------------------------------------------------------------------- 8. terminus configs
BASE_CONFIG = {
    "id": '"hostile"', "name": '"Hostile"', "region": '"SE"',
    "fjord": f'"{SAMPLE / "fjord.geojson"}"',
    "seaward": "[312165.7, -2577327.0]",
    "rock": f'"{SAMPLE / "rock_segments.geojson"}"',
    "mosaic": f'["{SAMPLE / "mosaic_10m.tif"}"]',
    "terminus": f'"{SAMPLE / "terminus.geojson"}"',
    "geoid": f'"{SAMPLE / "geoid_egm_like.tif"}"',
    "tide": f'"{SAMPLE / "tide.csv"}"',
}


def write_config(path: Path, top: dict | None = None, tables: dict | None = None,
                 drop: tuple = ()) -> Path:
    """A terminus config of the sample scene (absolute paths) with keys changed (TOML text)."""
    keys = {**BASE_CONFIG, **(top or {})}
    lines = [f"{k} = {v}" for k, v in keys.items() if k not in drop]
    for table, entries in (tables or {}).items():
        lines += [f"[{table}]", *(f"{k} = {v}" for k, v in entries.items())]
    path.write_text("\n".join(lines) + "\n")
    return path


CONFIG_CASES = {
    "rho_i as text": ({}, {"physics": {"rho_i": '"910"'}}, "physics.rho_i"),
    "rho_i NaN": ({}, {"physics": {"rho_i": "nan"}}, "physics.rho_i"),
    "rho_i 1200": ({}, {"physics": {"rho_i": "1200.0"}}, "physics.rho_i"),
    "rho_w fill": ({}, {"physics": {"rho_w": "-9999.0"}}, "physics.rho_w"),
    "phi0 negative": ({}, {"physics": {"phi0": "-0.5"}}, "physics.phi0"),
    "phi0 range reversed": ({}, {"physics": {"phi0_range": "[0.9, 0.6]"}}, "physics.phi0_range"),
    "z0_error inf": ({}, {"physics": {"z0_error": "inf"}}, "physics.z0_error"),
    "dx as text": ({}, {"profile": {"dx": '"50"'}}, "profile.dx"),
    "dz zero": ({}, {"profile": {"dz": "0.0"}}, "profile.dz"),
    "method unknown": ({}, {"physics": {"method": '"guess"'}}, "physics.method"),
    "window negative": ({}, {"classify": {"window_days": "-5.0"}}, "classify.window_days"),
    "unknown key": ({"colour": '"blue"'}, {}, "colour"),
    "unknown table": ({}, {"magic": {"x": "1"}}, "magic"),
    "seaward as text": ({"seaward": '"312165,-2577327"'}, {}, "seaward"),
    "seaward NaN": ({"seaward": "[nan, nan]"}, {}, "seaward"),
    "seaward off the fjord": ({"seaward": "[300000.0, -2500000.0]"}, {}, "seaward",
                              ("fjord.geojson", "seaward in the terminus config")),
    "fjord missing": ({"fjord": '"no_such_fjord.geojson"'}, {}, "fjord"),
    "fjord a tide table": ({"fjord": f'"{SAMPLE / "tide.csv"}"'}, {}, "fjord",
                           ("tide.csv", "fjord polygon")),
    "geoid height and grid": ({"geoid_height": "40.0"}, {}, "geoid"),
    "crs unknown": ({"crs": '"EPSG:999999"'}, {}, "crs"),
    "mosaic empty": ({"mosaic": "[]"}, {}, "mosaic"),
    "id missing": ({}, {}, "id"),
}


@pytest.fixture(params=list(CONFIG_CASES))
def bad_config(request, tmp_path) -> tuple[Path, str, tuple]:
    """(config, the key check-config names, what run and catalog name: the config and the key,
    or the file the problem is in)."""
    top, tables, key, *named = CONFIG_CASES[request.param]
    cfg = write_config(tmp_path / "hostile.toml", top, tables,
                       drop=("id",) if request.param == "id missing" else ())
    return cfg, key, tuple(named[0]) if named else (cfg.name, key)


def test_check_config_lists_the_problem(bad_config):
    cfg, key, _ = bad_config
    r = invoke("check-config", cfg)
    assert_refused(r, f"{cfg}: {key}", lines=None)
    assert all(line.startswith(f"{cfg}: ") for line in r.output.strip().splitlines()), r.output


def test_run_refuses_a_bad_config(bad_config, out):
    cfg, _, named = bad_config
    r = invoke("run", STRIP, "--terminus-config", cfg, "-o", out / "records", "--no-plot")
    assert_refused(r, *named, out_dir=out)


def test_catalog_refuses_a_bad_config(bad_config, out):
    cfg, _, named = bad_config
    r = invoke("catalog", STRIP, "--terminus", cfg, "-o", out / "catalog.csv")
    assert_refused(r, *named, out_dir=out)


@pytest.mark.parametrize("text", ["id = \"x\"\nfjord = [", "\x00\x01binary", "= 3\n"],
                         ids=["cut", "binary", "no key"])
@pytest.mark.parametrize("command", ["check-config", "run", "catalog"])
def test_unreadable_config_refused(text, command, tmp_path, out):
    cfg = _write(tmp_path / "broken.toml", text)
    args = {"check-config": ["check-config", cfg],
            "run": ["run", STRIP, "--terminus-config", cfg, "-o", out / "records"],
            "catalog": ["catalog", STRIP, "--terminus", cfg, "-o", out / "c.csv"]}[command]
    assert_refused(invoke(*args), cfg.name, "TOML", out_dir=out)


# --------------------------------------------------------------------------- 9. summarize
def _catalog_row(steps: Path, tmp_path: Path):
    """A one-row catalog (pandas DataFrame) of the sample scene's records."""
    import pandas as pd

    d = _report_dir(steps, tmp_path)
    assert invoke("report", d, "-o", tmp_path / "row.csv").exit_code == 0
    row = pd.read_csv(tmp_path / "row.csv")
    row["terminus_id"], row["state"], row["status"] = "hostile", "advance", "ok"
    return row


SUMMARIZE_CASES = {
    "empty": lambda row: b"",
    "binary": lambda row: bytes(range(256)) * 4,
    "z0 as text": lambda row: row.assign(z0_m="high").to_csv(index=False),
    "F/W as text": lambda row: row.assign(fw_n_per_m="big").to_csv(index=False),
    "status unknown": lambda row: row.assign(status="great").to_csv(index=False),
    "a cell short": lambda row: row.to_csv(index=False).rstrip("\n").rsplit(",", 1)[0] + "\n",
}


@pytest.mark.parametrize("case", list(SUMMARIZE_CASES))
def test_summarize_refuses_a_bad_catalog(case, steps, tmp_path, out):
    cat = _write(tmp_path / "catalog.csv", SUMMARIZE_CASES[case](_catalog_row(steps, tmp_path)))
    assert_refused(invoke("summarize", cat, "-o", out / "summary.csv"), cat.name, out_dir=out)


# --------------------------------------------------------------------------- 10. termini init
SEAWARD_LONLAT = "-38.094,66.362"  # the sample scene's seaward point


def _init(out: Path, *args):
    return invoke("termini", "init", *args, "-o", out)


INIT_CASES = {
    "mosaic of noise": (lambda t: ["--at", SEAWARD_LONLAT, "--mosaic", _write(
        t / "mosaic.tif", b"II*\x00" + bytes(range(256)) * 12), "--tide-height", "0"], "mosaic.tif"),
    "point as words": (lambda t: ["--at", "west,north", "--mosaic", SAMPLE / "mosaic_10m.tif",
                                  "--tide-height", "0"], "--at"),
    "latitude beyond 90": (lambda t: ["--at", "-38.2,166.35", "--mosaic",
                                      SAMPLE / "mosaic_10m.tif", "--tide-height", "0"], "--at"),
    "points with words": (lambda t: ["--points", _write(t / "points.csv", "id,name,lon,lat\n"
                                                        "h,Helheim,west,66.3\n"),
                                     "--mosaic", SAMPLE / "mosaic_10m.tif", "--tide-height", "0"],
                          "points.csv"),
    "points without lat": (lambda t: ["--points", _write(t / "points.csv", "id,lon\nh,1\n"),
                                      "--mosaic", SAMPLE / "mosaic_10m.tif", "--tide-height", "0"],
                           "points.csv"),
    "points empty": (lambda t: ["--points", _write(t / "points.csv", ""), "--mosaic",
                                SAMPLE / "mosaic_10m.tif", "--tide-height", "0"], "points.csv"),
    "traces a table": (lambda t: ["--measures", _write(t / "traces.csv", "id,x\n3,1\n"),
                                  "--glacier-id", "3", "--mosaic", SAMPLE / "mosaic_10m.tif",
                                  "--tide-height", "0"], "traces.csv"),
    "geoid a table": (lambda t: ["--at", SEAWARD_LONLAT, "--mosaic", SAMPLE / "mosaic_10m.tif",
                                 "--geoid", _copy(SAMPLE / "tide.csv", t / "geoid.tif"),
                                 "--tide-height", "0"], "geoid.tif"),
}


@pytest.mark.parametrize("case", list(INIT_CASES))
def test_termini_init_refuses_a_bad_input(case, tmp_path, out):
    args, needle = INIT_CASES[case]
    assert_refused(_init(out / "cfg", *args(tmp_path)), needle, out_dir=out)


# --------------------------------------------------------------------------- 11. strips search
@pytest.mark.parametrize("index", ["noise.parquet", "text.parquet", "tide.csv", "fjord.geojson",
                                   "empty.parquet"])
def test_strips_search_refuses_a_bad_index(index, tmp_path, out):
    made = {"noise.parquet": b"PAR1" + bytes(range(256)), "text.parquet": b"not parquet",
            "empty.parquet": b""}
    idx = (_write(tmp_path / index, made[index]) if index in made
           else _copy(SAMPLE / index, tmp_path / index))
    r = invoke("strips", "search", "--index", idx, "--fjord", SAMPLE / "fjord.geojson",
               "-o", out / "strips.csv")
    assert_refused(r, idx.name, out_dir=out)


# --------------------------------------------------------------------------- 12. synth
@pytest.mark.parametrize("args, needle", [
    (["--offset", "nan"], "offset"),
    (["--z0", "-5"], "--z0"),
    (["--z0", "1e9"], "--z0"),
    (["--seed", "x"], "--seed"),
    (["--size", "huge"], "--size"),
])
def test_synth_refuses_a_bad_option(args, needle, out):
    assert_refused(invoke("synth", "strips", out / "scene", *args), needle, out_dir=out)


def test_synth_into_a_file_refused(tmp_path, out):
    f = _write(out / "afile", "x")
    assert_refused(invoke("synth", "strips", f), "afile")
    assert [p.name for p in out.iterdir()] == ["afile"]


# --------------------------------------------------------------------------- 13. simulate's config
SIM_CONFIG = Path(__file__).resolve().parents[2] / "config" / "simulate" / "small_demo.toml"
SIMULATE_CASES = {
    "count as text": (("count = 300", 'count = "300"'), "particles.count"),
    "count negative": (("count = 300", "count = -3"), "particles.count"),
    "width NaN": (("width = 400.0", "width = nan"), "geometry.width"),
    "floor as text": (("floor_depth = 400.0", 'floor_depth = "deep"'), "geometry.floor_depth"),
    "dt zero": (("dt = 0.05", "dt = 0.0"), "numerics.dt"),
    "speedup infinite": (("speedup = 40.0", "speedup = inf"), "protocol.speedup"),
    "walls unknown": (('walls = "rugged"', 'walls = "wavy"'), "geometry.walls"),
    "unknown key": (("seed = 1", 'seed = 1\ncolour = "red"'), "colour"),
    "duration negative": (("duration_days = 16.0", "duration_days = -1.0"), "duration_days"),
    "cut": (("[numerics]", "[numerics"), "TOML"),
}


@pytest.mark.parametrize("case", list(SIMULATE_CASES))
def test_simulate_refuses_a_bad_config(case, tmp_path, out):
    (old, new), needle = SIMULATE_CASES[case]
    text = SIM_CONFIG.read_text()
    assert old in text
    cfg = _write(tmp_path / "run.toml", text.replace(old, new))
    r = invoke("simulate", cfg, "-o", out / "run.nc")
    assert_refused(r, cfg.name, needle, out_dir=out)


@pytest.mark.parametrize("args, needle", [
    (["--set", "particles.count=abc"], "particles.count"),
    (["--set", "nokey"], "--set"),
    (["--set", "magic.x=1"], "magic"),
])
def test_simulate_refuses_a_bad_set(args, needle, out):
    assert_refused(invoke("simulate", SIM_CONFIG, *args, "-o", out / "run.nc"), needle,
                   out_dir=out)


def test_simulate_resume_of_noise_refused(tmp_path, out):
    junk = _write(tmp_path / "run.nc", bytes(range(256)) * 2)
    assert_refused(invoke("simulate", "--resume", junk, "-o", out / "run.nc"), junk.name,
                   out_dir=out)


# --------------------------------------------------------------------------- 14. Ctrl-C and --write-dem
def test_ctrl_c_while_the_corrected_dem_is_written_leaves_nothing(monkeypatch, out):
    """SIGINT as GDAL's COG copy of --write-dem ends (its overview temporary still there):
    exit 1, no record, no DEM, no temporary."""
    import signal
    import threading

    import rasterio.shutil

    copy = rasterio.shutil.copy

    def copy_then_interrupt(src, dst, **kw):
        copy(src, dst, **kw)
        Path(f"{dst}.ovr.tmp").touch()  # what a COG copy leaves when it stops half-way
        # to the main thread: a signal to the process may land on an idle worker thread, and
        # the main thread then sees it microseconds later, when the renames may have begun
        signal.pthread_kill(threading.main_thread().ident, signal.SIGINT)

    monkeypatch.setattr(rasterio.shutil, "copy", copy_then_interrupt)
    r = invoke(*register_args(out / "registration.json"), "--write-dem", out / "corrected.tif")
    assert_refused(r, "interrupted", out_dir=out)


def test_the_record_is_renamed_after_the_dem(monkeypatch, out):
    """A process killed between the renames leaves a DEM without its record, never a record
    naming a DEM that is not there."""
    import os

    renamed = []
    replace = os.replace

    def recording(src, dst):
        renamed.append(Path(dst).name)
        replace(src, dst)

    monkeypatch.setattr(os, "replace", recording)
    r = invoke(*register_args(out / "registration.json"), "--write-dem", out / "corrected.tif")
    assert r.exit_code == 0, r.output
    assert renamed == ["corrected.tif", "registration.json"]


def test_sigint_to_register_write_dem_leaves_all_or_nothing(out):
    """A real Ctrl-C (SIGINT) to ``melange register --write-dem`` once its temporaries exist:
    either nothing is left (exit 1) or, had it finished first, the record and its DEM."""
    import signal
    import subprocess
    import sys
    import time

    melange = Path(sys.executable).with_name("melange")
    p = subprocess.Popen([str(melange), *map(str, register_args(out / "registration.json")),
                          "--write-dem", str(out / "corrected.tif")],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while p.poll() is None and time.time() < deadline and not any(
            ".partial" in f.name for f in out.iterdir()):
        time.sleep(0.01)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    left = sorted(f.name for f in out.iterdir())
    if p.returncode == 0:
        assert left == ["corrected.tif", "registration.json"], left
    else:
        assert p.returncode == 1 and "interrupted" in err, (p.returncode, err)
        assert left == [], left


# --------------------------------------------------------------------------- 15. Z0 below sea level
def test_run_refuses_a_z0_below_sea_level(tmp_path, out):
    """A geoid 20 m too high puts the mélange below sea level: refused, nothing written."""
    cfg = write_config(tmp_path / "low.toml", {"geoid_height": "58.0"}, drop=("geoid",))
    r = invoke("run", STRIP, "--terminus-config", cfg, "-o", out / "records", "--no-plot")
    assert_refused(r, "below sea level", out_dir=out)


def test_catalog_row_of_a_z0_below_sea_level_is_failed(tmp_path, out):
    import pandas as pd

    cfg = write_config(tmp_path / "low.toml", {"geoid_height": "58.0"}, drop=("geoid",))
    r = invoke("catalog", STRIP, "--terminus", cfg, "-o", out / "catalog.csv")
    assert r.exit_code == 0, r.output
    row = pd.read_csv(out / "catalog.csv").iloc[0]
    assert row.status == "failed" and "below sea level" in row.reason, row.to_dict()
