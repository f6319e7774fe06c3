"""Batch catalogs: failure isolation, early skipping, resume, identical results in parallel and on
a Dask LocalCluster, check-config, summaries."""

import json
import shutil

import numpy as np
import pandas as pd
import pytest
import rasterio
from click.testing import CliRunner

from melange_cli.catalog import COLUMNS, read_catalog, run_catalog, write_catalog
from melange_cli.cli import cli
from melange_cli.io.configs import read_terminus_config
from tests.conftest import ROOT, SAMPLE

CONFIG = ROOT / "config" / "termini" / "sample_helheim.toml"
STRIP = next(SAMPLE.glob("SETSM_*_dem.tif"), None)
pytestmark = pytest.mark.skipif(STRIP is None, reason="no sample scene")
VOLATILE = ["run_time_s", "records"]


def _renamed(date: str) -> str:
    return STRIP.name.replace("20190615", date)


@pytest.fixture(scope="module")
def strips(tmp_path_factory):
    """Two good strips (one with a meta.txt), a broken file and a strip far from the fjord."""
    d = tmp_path_factory.mktemp("strips")
    (d / "a").mkdir()
    shutil.copy(STRIP, d / "a" / STRIP.name)
    shutil.copy(next(SAMPLE.glob("*_meta.txt")), d / "a")
    with rasterio.open(STRIP) as src:
        prof, arr = src.profile, src.read(1)
    with rasterio.open(d / _renamed("20190616"), "w", **prof) as dst:  # no meta, no time tag:
        dst.write(arr, 1)                                              # the name's date, 12:00
    (d / _renamed("20190614")).write_bytes(b"II*\x00 definitely not a GeoTIFF")
    t = prof["transform"]
    prof["transform"] = rasterio.Affine(t.a, t.b, t.c + 200_000, t.d, t.e, t.f)
    with rasterio.open(d / _renamed("20190617"), "w", **prof) as dst:
        dst.write(arr, 1)
    return d


@pytest.fixture(scope="module")
def serial(strips, tmp_path_factory):
    out = tmp_path_factory.mktemp("serial") / "cat.csv"
    rows = run_catalog([strips], read_terminus_config(CONFIG), out)
    return out, rows


def _frame(path):
    return pd.read_csv(path).drop(columns=VOLATILE)


def test_rows_statuses_and_records(serial):
    out, rows = serial
    df = pd.read_csv(out)
    assert list(df.columns) == list(COLUMNS)
    by = {r["strip_id"][18:26]: r for r in rows}
    assert by["20190615"]["status"] == "ok" and by["20190616"]["status"] == "ok"
    assert by["20190614"]["status"] == "failed" and "cannot read" in by["20190614"]["reason"]
    assert by["20190617"]["status"] == "skipped"
    assert by["20190615"]["time_source"].endswith("(mean of image acquisition times)")
    assert by["20190616"]["time_source"].startswith("strip name (date only")
    assert by["20190615"]["state"] == "advance"
    assert abs(by["20190615"]["z0_m"] - json.loads((SAMPLE / "truth.json").read_text())["z0_m"]) <= 0.5
    rec = out.parent / "cat_records" / by["20190615"]["strip_id"]
    assert {p.name for p in rec.iterdir()} >= {"registration.json", "profile.nc", "thickness.json",
                                               "force.json", "profile.png"}
    assert not (out.parent / "cat_records" / by["20190617"]["strip_id"]).exists()


def test_existing_catalog_needs_resume_or_force(serial, strips):
    out, _ = serial
    r = CliRunner().invoke(cli, ["catalog", str(strips), "--terminus", str(CONFIG), "-o", str(out)])
    assert r.exit_code != 0 and "--resume" in r.output and len(r.output.strip().splitlines()) == 1


def test_resume_after_interruption(serial, strips, tmp_path):
    out, rows = serial
    partial = tmp_path / "cat.csv"
    write_catalog(partial, [r for r in rows if r["status"] == "ok"][:1])  # as if killed after 1
    before = read_catalog(partial)
    r = CliRunner().invoke(cli, ["catalog", str(strips), "--terminus", str(CONFIG), "-o", str(partial),
                                 "--resume"])
    assert r.exit_code == 0, r.output
    assert "3 strips" not in r.output and "4 strips" in r.output
    after = read_catalog(partial)
    kept = next(a for a in after if a["strip"] == before[0]["strip"])
    assert kept["run_time_s"] == before[0]["run_time_s"]  # not re-run
    pd.testing.assert_frame_equal(_frame(partial), _frame(out))


def test_parallel_processes_identical(serial, strips, tmp_path):
    out, _ = serial
    par = tmp_path / "cat.csv"
    run_catalog([strips], read_terminus_config(CONFIG), par, jobs=2)
    pd.testing.assert_frame_equal(_frame(par), _frame(out))


def test_dask_local_cluster_identical(serial, strips, tmp_path):
    distributed = pytest.importorskip("distributed")
    out, _ = serial
    dk = tmp_path / "cat.csv"
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as c:
        run_catalog([strips], read_terminus_config(CONFIG), dk, scheduler=c)
    pd.testing.assert_frame_equal(_frame(dk), _frame(out))


def test_summarize_cli(serial, tmp_path):
    out, _ = serial
    r = CliRunner().invoke(cli, ["summarize", str(out), "-o", str(tmp_path / "s.csv"), "--plot",
                                 str(tmp_path / "f.png")])
    assert r.exit_code == 0, r.output
    s = pd.read_csv(tmp_path / "s.csv")
    allrow = s[(s.terminus_id == "ALL") & (s.state == "advance")].iloc[0]
    cat = pd.read_csv(out)
    ok = cat[(cat.status == "ok") & (cat.state == "advance")]
    assert allrow.n_strips == len(ok) == 2
    assert allrow.z0_mean_m == pytest.approx(ok.z0_m.mean())
    assert allrow.h0_low_m < allrow.h0_m < allrow.h0_high_m
    assert (tmp_path / "f.png").stat().st_size > 5000


def test_summary_reproduces_paper_averages():
    """Mean H0 = 119 m (advance) and 34 m (retreat) give the paper's averaged F/W and bounds."""
    from melange_cli import physics
    from melange_cli.summary import summarize

    z_adv = physics.freeboard(np.array([100.0, 138.0]), 910, 1028)
    z_ret = physics.freeboard(np.array([30.0, 37.1]), 910, 1028)
    df = pd.DataFrame({
        "terminus_id": "t1", "terminus_name": "t", "region": "SE", "status": "ok",
        "state": ["advance", "advance", "retreat", "retreat"],
        "z0_m": np.r_[z_adv, z_ret], "h0_m": [100, 138, 30, 37.1], "h0_low_m": 0, "h0_high_m": 0,
        "fw_n_per_m": 1.0, "acquisition_time": "2019-01-01T00:00:00Z", "strip_id": list("abcd")})
    s = summarize(df).set_index(["terminus_id", "state"])
    adv, ret = s.loc[("ALL", "advance")], s.loc[("ALL", "retreat")]
    assert round(adv.h0_m) == 119 and round(adv.h0_high_m - adv.h0_m) == 31
    assert round(adv.h0_m - adv.h0_low_m) == 37
    assert round(adv.fw_n_per_m / 1e6, 1) == 6.5
    assert round((adv.fw_high_n_per_m - adv.fw_n_per_m) / 1e6, 1) == 3.4
    assert round(ret.h0_m) == 34 and round(ret.h0_high_m - ret.h0_m) == 17
    assert round(ret.h0_m - ret.h0_low_m) == 15
    assert round(ret.fw_n_per_m / 1e5, 1) == 5.2
    assert adv.h0_extreme_m == 138 and ret.h0_extreme_m == 30


def test_check_config_reports_every_problem(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('id = "x"\nfjord = "nope.geojson"\ncolour = "blue"\nseaward = [1]\n'
                   'geoid_height = 40\ntide_height = 0\n[profile]\ndx = -5\n')
    r = CliRunner().invoke(cli, ["check-config", str(bad)])
    assert r.exit_code != 0
    line = r.output.strip()
    assert len(line.splitlines()) == 1
    for needle in ("unknown key 'colour'", "missing required key 'rock'", "fjord file not found",
                   "'seaward' must be", "dx must be a positive number"):
        assert needle in line, needle
    ok = CliRunner().invoke(cli, ["check-config", str(CONFIG)])
    assert ok.exit_code == 0 and "ok" in ok.output


def test_bitmask_is_applied(tmp_path):
    """A SETSM *_bitmask.tif beside the strip blanks its non-zero pixels."""
    from melange_cli.steps import run_register

    shutil.copy(STRIP, tmp_path / STRIP.name)
    shutil.copy(next(SAMPLE.glob("*_meta.txt")), tmp_path)
    with rasterio.open(STRIP) as src:
        prof = src.profile
        mask = np.zeros((src.height, src.width), np.uint8)
    mask[:, : src.width // 2] = 1  # blank the western half
    prof.update(dtype="uint8", nodata=None)
    with rasterio.open(tmp_path / STRIP.name.replace("_dem.tif", "_bitmask.tif"), "w", **prof) as dst:
        dst.write(mask, 1)
    args = (str(SAMPLE / "mosaic_10m.tif"), str(SAMPLE / "rock_segments.geojson"),
            str(SAMPLE / "fjord.geojson"), None)
    kw = dict(geoid=str(SAMPLE / "geoid_egm_like.tif"), tide=str(SAMPLE / "tide.csv"))
    full = run_register(str(STRIP), *args, **kw)
    half = run_register(str(tmp_path / STRIP.name), *args, **kw)
    assert half["bitmask"].endswith("_bitmask.tif") and full["bitmask"] is None
    assert 0 < half["n_fjord_pixels"] < 0.8 * full["n_fjord_pixels"]
    assert half["n_samples"] < full["n_samples"]


def test_positions_from_dated_lines_along_a_flowline(tmp_path):
    """The config's positions_lines + flowline path: dated fronts measured along a flowline."""
    import shapely
    from shapely.geometry import LineString, shape

    from melange_cli.catalog import load_positions
    from melange_cli.classify import classify
    from melange_cli.config import terminus_config_from_dict

    truth = json.loads((SAMPLE / "truth.json").read_text())
    fjord = shape(json.loads((SAMPLE / "fjord.geojson").read_text())["features"][0]["geometry"])
    sea = shapely.Point(truth["seaward_xy"])
    far = max(shapely.get_coordinates(fjord.exterior), key=lambda c: sea.distance(shapely.Point(c)))
    flow = tmp_path / "flowline.geojson"
    flow.write_text(json.dumps({
        "type": "FeatureCollection",
        "crs": {"type": "name", "properties": {"name": "urn:ogc:def:crs:EPSG::3413"}},
        "features": [{"type": "Feature", "properties": {},
                      "geometry": shapely.geometry.mapping(LineString([far, (sea.x, sea.y)]))}]}))
    doc = {"id": "x", "fjord": str(SAMPLE / "fjord.geojson"), "seaward": list(truth["seaward_xy"]),
           "rock": str(SAMPLE / "rock_segments.geojson"), "mosaic": str(SAMPLE / "mosaic_10m.tif"),
           "terminus": str(SAMPLE / "terminus.geojson"), "geoid_height": 40.0, "tide_height": 0.0,
           "positions_lines": str(SAMPLE / "terminus.geojson"), "flowline": str(flow)}
    pos = load_positions(terminus_config_from_dict(doc, tmp_path))
    assert pos.positions_m.size == 3 and np.all(np.isfinite(pos.positions_m))
    # dated 04-15 (advanced), 06-15 (true), 08-15 (retreated): positions fall with time
    assert np.all(np.diff(pos.positions_m) < 0)
    when = pd.Timestamp(truth["acquisition_time"]).timestamp()
    assert classify(pos.times_s, pos.positions_m, when, window_days=150).state == "retreat"
    assert classify(pos.times_s, pos.positions_m, when, window_days=60).state == "unknown"
