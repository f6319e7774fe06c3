"""The Python API (melange_cli.run, catalog, simulate, load_terminus_config, open_source):
the numbers of `melange run` and `melange catalog`, nothing written without an output, errors
naming the file; docs/api.md's doctests and docs/examples/quickstart.ipynb run."""

import doctest
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest
from click.testing import CliRunner

import melange_cli
from melange_cli.cli import cli
from tests.conftest import ROOT, SAMPLE
from tests.pipeline.test_run import assert_same_record

CONFIG = ROOT / "config" / "termini" / "sample_helheim.toml"
STRIP = next(SAMPLE.glob("SETSM_*_dem.tif"))
TIME = "2019-06-15T14:10:11Z"
RECORDS = ("registration", "thickness", "force")
# profile attributes that name files or the moment and command line of the run
NOT_PROFILE_NUMBERS = {"provenance", "history", "registration"}


def melange(*args):
    res = CliRunner().invoke(cli, [str(a) for a in args])
    assert res.exit_code == 0, res.output
    return res


@pytest.fixture(scope="module")
def cli_run(tmp_path_factory) -> Path:
    """`melange run` of the sample strip with the sample config, at TIME."""
    out = tmp_path_factory.mktemp("cli") / "run"
    melange("run", STRIP, "--terminus-config", CONFIG, "--time", TIME, "-o", out, "--no-plot")
    return out


def assert_same_profile(ds, path: Path) -> None:
    """The in-memory Dataset holds profile.nc's variables, coordinates and attributes."""
    import xarray as xr

    with xr.open_dataset(path) as f:
        disk = f.load()
    assert set(ds.attrs) == set(disk.attrs)
    for k in set(ds.attrs) - NOT_PROFILE_NUMBERS:
        assert ds.attrs[k] == disk.attrs[k], k
    xr.testing.assert_identical(ds.drop_attrs(deep=False), disk.drop_attrs(deep=False))
    for name in ds.variables:
        assert ds[name].dtype == disk[name].dtype, name


def test_import_is_cheap():
    code = ("import sys, melange_cli; heavy = {'numpy', 'pandas', 'rasterio', 'xarray', 'numba'}; "
            "print(sorted(heavy & set(sys.modules)))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
    assert {"run", "catalog", "simulate", "load_terminus_config", "open_source", "RunResult",
            "MelangeError"} <= set(dir(melange_cli))


def test_run_in_memory_is_melange_run(cli_run, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    before = sorted(SAMPLE.iterdir())
    res = melange_cli.run(STRIP, CONFIG, time=TIME)
    assert list(tmp_path.iterdir()) == [] and sorted(SAMPLE.iterdir()) == before  # nothing written
    for name in RECORDS:
        disk = json.loads((cli_run / f"{name}.json").read_text())
        assert_same_record(getattr(res, name), disk, name)
    assert res.registration["acquisition_time"] == TIME
    assert res.thickness["source"] == "in-memory record"
    assert_same_profile(res.profile, cli_run / "profile.nc")
    assert res.summary == {"z0_m": res.force["z0_m"], "h0_m": res.force["h0_m"],
                           "fw_n_per_m": res.force["fw_n_per_m"],
                           "offset_m": res.registration["offset_m"], "status": "ok"}
    assert repr(res).startswith("RunResult(Z0 16.44 m")
    with pytest.raises(AttributeError):
        res.force = {}  # frozen


def test_run_out_dir_writes_what_melange_run_writes(cli_run, tmp_path):
    cfg = melange_cli.load_terminus_config(CONFIG)
    out = tmp_path / "run"
    res = melange_cli.run(str(STRIP), cfg, time=TIME, out_dir=out)
    assert sorted(p.name for p in out.iterdir()) == sorted(p.name for p in cli_run.iterdir())
    for name in RECORDS:
        written = json.loads((out / f"{name}.json").read_text())
        assert_same_record(getattr(res, name), written, name)
        assert_same_record(written, json.loads((cli_run / f"{name}.json").read_text()), name)
    assert_same_profile(res.profile, out / "profile.nc")
    with pytest.raises(melange_cli.MelangeError, match="exists"):
        melange_cli.run(STRIP, cfg, time=TIME, out_dir=out)
    melange_cli.run(STRIP, cfg, time=TIME, out_dir=out, overwrite=True, plot=True)
    assert (out / "profile.png").is_file()


def test_errors_name_the_file(tmp_path):
    bad = tmp_path / "no_such.toml"
    with pytest.raises(melange_cli.MelangeError) as exc:
        melange_cli.run(STRIP, bad)
    assert exc.value.path == str(bad) and "not found" in exc.value.message
    broken = tmp_path / "broken.toml"
    broken.write_text("id = 'x'\nfjord = 'missing.geojson'\n")
    with pytest.raises(melange_cli.MelangeError) as exc:
        melange_cli.load_terminus_config(broken)
    assert exc.value.path == str(broken)
    missing = tmp_path / "missing_dem.tif"
    with pytest.raises(melange_cli.MelangeError) as exc:
        melange_cli.run(missing, CONFIG)
    assert exc.value.path == str(missing)
    with pytest.raises(melange_cli.MelangeError) as exc:
        melange_cli.open_source(STRIP, colour="red")
    assert exc.value.path == str(STRIP) and "colour" in exc.value.message
    with pytest.raises(melange_cli.MelangeError, match="out_dir"):
        melange_cli.run(STRIP, CONFIG, plot=True)
    with pytest.raises(melange_cli.MelangeError, match="resume"):
        melange_cli.catalog(None, CONFIG, resume=True)
    assert list(tmp_path.iterdir()) == [broken]


def test_open_source():
    with melange_cli.open_source(STRIP, subsample=4) as src:
        assert src.kind == "raster" and src.options.subsample == 4


def test_catalog_returns_the_csv_rows(tmp_path, monkeypatch):
    from melange_cli.pipeline.catalog import (
        BOOL_COLUMNS,
        COLUMNS,
        INT_COLUMNS,
        TEXT_COLUMNS,
        catalog_frame,
        read_catalog,
    )

    csv = tmp_path / "cat.csv"
    df = melange_cli.catalog(SAMPLE, CONFIG, out=csv)
    assert list(df.columns) == list(COLUMNS) and len(df) == 1 and df.loc[0, "status"] == "ok"
    on_disk = catalog_frame(read_catalog(csv))
    import pandas as pd

    pd.testing.assert_frame_equal(df, on_disk)
    for c in df.columns:
        want = ("Int64" if c in INT_COLUMNS else "boolean" if c in BOOL_COLUMNS
                else "object" if c in TEXT_COLUMNS else "float64")
        assert str(df.dtypes[c]) == want, c
    assert Path(df.loc[0, "records"]).is_dir()
    # the config's strips, in a temporary folder that is gone afterwards
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    rows = melange_cli.catalog(None, CONFIG)
    assert list((tmp_path / "tmp").iterdir()) == [] and rows.loc[0, "records"] is None
    keep = [c for c in COLUMNS if c not in ("records", "run_time_s")]
    pd.testing.assert_frame_equal(rows[keep], df[keep])


def test_api_md_doctests(tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    res = doctest.testfile(str(ROOT / "docs" / "api.md"), module_relative=False,
                           optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert res.attempted > 10 and res.failed == 0, res


def test_quickstart_notebook_runs(tmp_path, monkeypatch):
    """Every code cell of docs/examples/quickstart.ipynb, in order, in one fresh namespace (as a
    kernel would run them; no Jupyter needed), from the notebook's folder."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = ROOT / "docs" / "examples" / "quickstart.ipynb"
    nb = json.loads(path.read_text())
    assert nb["nbformat"] == 4
    cells = [c for c in nb["cells"] if c["cell_type"] == "code"]
    assert cells and all(not c["outputs"] for c in cells)
    monkeypatch.chdir(path.parent)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    before = sorted(path.parent.iterdir())
    ns = {"__name__": "__main__"}
    try:
        for i, cell in enumerate(cells):
            source = "".join(cell["source"])
            try:
                exec(compile(source, f"{path.name}, code cell {i + 1}", "exec"), ns)
            except Exception as exc:
                pytest.fail(f"{path.name}: code cell {i + 1} failed: {type(exc).__name__}: {exc}")
        assert ns["result"].summary["status"] == "ok" and len(ns["df"]) == 1
        assert plt.get_fignums()
    finally:
        plt.close("all")
    assert list(tmp_path.iterdir()) == [] and sorted(path.parent.iterdir()) == before


def test_simulate_overrides_checked_before_a_step():
    from melange_cli.api import _simulate_overrides

    assert _simulate_overrides({"protocol.duration_days": 2, "numerics__dt": 0.05,
                                "output": {"steady_window": (1, 2)}}) == {
        "protocol.duration_days": 2, "numerics.dt": 0.05, "output.steady_window": [1, 2]}
    with pytest.raises(melange_cli.MelangeError, match="SECTION.KEY"):
        melange_cli.simulate({}, duration_days=2)
    with pytest.raises(melange_cli.MelangeError, match="unknown key 'colour'"):
        melange_cli.simulate({}, particles__colour=1)
    with pytest.raises(melange_cli.MelangeError, match="run configuration not found") as exc:
        melange_cli.simulate("no_such_run.toml")
    assert exc.value.path == "no_such_run.toml"


@pytest.mark.simulate
def test_simulate_tiny_run():
    import tomllib

    from tests.simulate.test_cli import TINY

    ds = melange_cli.simulate(tomllib.loads(TINY), **{"protocol.duration_days": 0.25})
    assert ds.attrs["status"] == "complete" and "F_W" in ds and ds["F_W"].attrs["units"] == "N m-1"
    assert json.loads(ds.attrs["config_json"])["protocol"]["duration_days"] == 0.25
    assert float(ds["days"].max()) == pytest.approx(0.25, abs=0.06)
