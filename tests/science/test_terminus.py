"""The terminus found from the ice cliff: the science on arrays with a known cliff (straight,
oblique, curved, a single profile, a gap at the front), and `profile`/`run`/`timeseries` with
--terminus auto, --detect-terminus, --write-terminus on the sample scene; the messages that say
what is wrong when no point reaches the seaward side or the Z0 window."""

import json
import math

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString, Point, Polygon

from melange_cli.config import ConfigError, terminus_config_from_dict
from melange_cli.errors import MelangeError
from melange_cli.science.profile import seaward_region
from melange_cli.science.terminus import detect_terminus, line_distances, otsu_split
from tests.cli.test_cli import assert_clean_failure, invoke, profile_args, seaward, strip_path
from tests.conftest import ROOT, SAMPLE

X0, Y0 = 300_000.0, -2_500_000.0
ANGLE = math.radians(33.0)  # fjord axis, glacier -> sea
HALF_WIDTH, UP, DOWN = 600.0, 1500.0, 2500.0  # m across, up-glacier and seaward of the front


def _to_xy(u, v):
    c, s = math.cos(ANGLE), math.sin(ANGLE)
    return X0 + u * c - v * s, Y0 + u * s + v * c


def _front(kind: str, v: np.ndarray) -> np.ndarray:
    """Along-fjord position (m) of the cliff at cross position v (m)."""
    if kind == "straight":
        return np.zeros_like(v)
    if kind == "oblique":
        return v * math.tan(math.radians(25.0))
    return v ** 2 / 2000.0 - 90.0  # curved: 180 m of bow over the width


def _fjord() -> Polygon:
    return Polygon([_to_xy(u, v) for u, v in ((-UP, -HALF_WIDTH), (DOWN, -HALF_WIDTH),
                                               (DOWN, HALF_WIDTH), (-UP, HALF_WIDTH))])


def _true_line(kind: str) -> LineString:
    v = np.linspace(-HALF_WIDTH - 50, HALF_WIDTH + 50, 61)
    return LineString(np.column_stack(_to_xy(_front(kind, v), v)))


def _cliff_points(kind: str, spacing: float = 8.0, seed: int = 0, melange_m: float = 12.0,
                  glacier_m: float = 70.0, gap_m: float = 0.0):
    """A gridded strip over the fjord: glacier rising inland of the front, melange with noise,
    a few bergs (one 45 m berg against the front), holes; ``gap_m`` of no data at the front."""
    rng = np.random.default_rng(seed)
    u, v = np.meshgrid(np.arange(-UP, DOWN, spacing), np.arange(-HALF_WIDTH, HALF_WIDTH, spacing))
    u, v = u.ravel() + spacing / 2, v.ravel() + spacing / 2
    f = _front(kind, v)
    z = np.where(u < f, glacier_m + 0.02 * (f - u), melange_m + rng.normal(0, 0.5, u.size))
    for bu, bv, r in ((400, 200, 40), (900, -300, 60), (1500, 100, 50), (60, -100, 30)):
        z[np.hypot(u - bu - (f if bu < 100 else 0), v - bv) < r] = 45.0
    keep = np.ones(u.size, bool)
    for hu, hv, r in ((600, 0, 70), (-700, 250, 80), (1800, -400, 90)):
        keep &= np.hypot(u - hu, v - hv) > r
    if gap_m:
        keep &= ~((u >= f) & (u < f + gap_m))
    x, y = _to_xy(u[keep], v[keep])
    return x, y, z[keep]


def _distances(detected, kind):
    fjord = _fjord()
    sea = _to_xy(1500.0, 0.0)
    _, true_inside = seaward_region(fjord, _true_line(kind), sea)
    region, inside = seaward_region(fjord, detected, sea)
    assert region.contains(Point(sea))
    return line_distances(inside, true_inside)


# --------------------------------------------------------------------------- science
@pytest.mark.parametrize("kind", ["straight", "oblique", "curved"])
def test_detects_a_known_cliff(kind):
    x, y, z = _cliff_points(kind)
    det = detect_terminus(x, y, z, _fjord(), _to_xy(1500.0, 0.0))
    mean_m, max_m = _distances(det.line, kind)
    assert mean_m < 8.0 and max_m < 30.0, (mean_m, max_m)
    assert det.confidence > 0.8 and det.width_fraction > 0.8
    assert 40.0 < det.step_m < 90.0  # glacier ~70 m over melange ~12 m
    assert 25.0 <= det.cell_m <= 50.0 and det.threshold_m == 30.0
    assert det.n_points == x.size and det.n_cells > 0
    record = det.as_record()
    assert record["terminus_confidence"] == det.confidence and "terminus_step_m" in record


def test_no_data_gap_at_the_front_still_gives_a_line():
    x, y, z = _cliff_points("oblique", gap_m=40.0)
    det = detect_terminus(x, y, z, _fjord(), _to_xy(1500.0, 0.0))
    mean_m, _ = _distances(det.line, "oblique")
    assert mean_m < 30.0  # the cliff lies somewhere in the 40 m gap


def test_a_single_profile_across_the_front():
    """Points every 2 m along one line, crossing the front obliquely to the grid: the line goes
    through the crossing; the confidence is low over the width but high where the data are."""
    s = np.arange(-1400.0, 2400.0, 2.0)
    u, v = s, 0.15 * s
    f = _front("oblique", v)
    z = np.where(u < f, 70.0, 12.0) + np.random.default_rng(1).normal(0, 0.3, s.size)
    x, y = _to_xy(u, v)
    det = detect_terminus(x, y, z, _fjord(), _to_xy(1500.0, 0.0))
    profile = LineString(np.column_stack([x, y]))
    crossing = profile.intersection(det.line)
    true_crossing = profile.intersection(_true_line("oblique"))
    assert crossing.distance(true_crossing) < 15.0
    assert det.confidence < 0.3 and det.where_data >= 0.5


def test_melange_above_the_cut_off_needs_the_split_threshold():
    """Winter melange at 33 m: every cell is above 30 m, so the seaward point lies on 'glacier';
    the two-class split of the cell heights finds the cliff."""
    x, y, z = _cliff_points("straight", melange_m=33.0, glacier_m=95.0)
    with pytest.raises(MelangeError, match="seaward point lies on the glacier"):
        detect_terminus(x, y, z, _fjord(), _to_xy(1500.0, 0.0))
    det = detect_terminus(x, y, z, _fjord(), _to_xy(1500.0, 0.0), threshold_m="split")
    assert 34.0 < det.threshold_m < 95.0
    assert _distances(det.line, "straight")[0] < 8.0


def test_no_cliff_is_an_error():
    x, y, z = _cliff_points("straight")
    with pytest.raises(MelangeError, match="no ice cliff"):
        detect_terminus(x, y, np.minimum(z, 20.0), _fjord(), _to_xy(1500.0, 0.0))
    with pytest.raises(MelangeError, match="too few points"):
        detect_terminus(x[:5], y[:5], z[:5], _fjord(), _to_xy(1500.0, 0.0))


def test_otsu_split_between_two_modes():
    v = np.r_[np.random.default_rng(2).normal(10, 1, 500), np.random.default_rng(3).normal(80, 5, 300)]
    assert 30.0 < otsu_split(v) < 60.0  # the middle of the gap between the two


# --------------------------------------------------------------------------- the commands
@pytest.fixture(scope="module")
def truth():
    return json.loads((SAMPLE / "truth.json").read_text())


def _profile_json(reg, *extra, **over):
    r = invoke(*profile_args(None, reg, **over)[:-2], "--json", *extra)
    assert r.exit_code == 0, r.output
    return json.loads(r.stdout[r.stdout.index("{"):])


def _shifted_terminus(tmp_path, truth, along_m: float):
    """The true terminus moved ``along_m`` along the fjord axis (+: seaward)."""
    c = np.asarray(truth["fjord"]["terminus_xy"])
    sea = np.asarray(truth["seaward_xy"])
    axis = sea - c.mean(axis=0)
    axis /= np.hypot(*axis)
    moved = c + along_m * axis
    path = tmp_path / f"terminus_{along_m:+.0f}.geojson"
    path.write_text(json.dumps({"type": "FeatureCollection",
                                "crs": {"type": "name", "properties": {"name": "EPSG:3413"}},
                                "features": [{"type": "Feature", "properties": {"date": "2019-06-15"},
                                              "geometry": {"type": "LineString",
                                                           "coordinates": moved.tolist()}}]}))
    return path


def test_profile_auto_on_the_sample_scene(reg, truth, tmp_path):
    front = tmp_path / "front.geojson"
    auto = _profile_json(reg, "--write-terminus", front, **{"--terminus": "auto"})
    assert auto["terminus"] == "detected"
    assert abs(auto["z0_m"] - truth["z0_m"]) <= 0.5
    assert auto["terminus_confidence"] > 0.9 and auto["terminus_flag"] is False
    assert 0 < auto["n_window"] < auto["n_points"]
    lines = _profile_json(reg)
    assert lines["terminus"] == "nearest date" and set(lines) == {
        "z0_m", "z0_spread_m", "n_points", "n_window", "terminus"}
    assert auto["z0_m"] == pytest.approx(lines["z0_m"], abs=0.05)

    # RFC 7946: a FeatureCollection, no crs member, lon/lat, near the true terminus
    doc = json.loads(front.read_text())
    assert doc["type"] == "FeatureCollection" and "crs" not in doc
    (feat,) = doc["features"]
    assert feat["properties"]["terminus"] == "detected" and feat["properties"]["date"] == "2019-06-15"
    lonlat = np.asarray(feat["geometry"]["coordinates"])
    assert feat["geometry"]["type"] == "LineString"
    assert np.all((lonlat[:, 0] > -39) & (lonlat[:, 0] < -37) & (lonlat[:, 1] > 66) & (lonlat[:, 1] < 67))
    from melange_cli.geo import geometry_to_crs
    from melange_cli.io.vectors import read_polygon

    line = geometry_to_crs(shapely.LineString(lonlat), "EPSG:3413", "EPSG:4326")
    fjord = read_polygon(SAMPLE / "fjord.geojson")
    _, inside = seaward_region(fjord, line, tuple(truth["seaward_xy"]))
    _, true_inside = seaward_region(fjord, LineString(truth["fjord"]["terminus_xy"]),
                                    tuple(truth["seaward_xy"]))
    mean_m, max_m = line_distances(inside, true_inside)
    assert mean_m < 10.0 and max_m < 30.0

    # the written line serves as --terminus again, giving the same Z0
    again = _profile_json(reg, "--detect-terminus", "check", **{"--terminus": front})
    assert again["z0_m"] == pytest.approx(auto["z0_m"], abs=0.01)
    assert again["terminus_distance_mean_m"] < 1.0 and again["terminus_flag"] is False


def test_record_keys_of_a_detected_terminus(reg, tmp_path):
    out = tmp_path / "p.nc"
    r = invoke(*profile_args(out, reg, **{"--terminus": "auto"}))
    assert r.exit_code == 0, r.output
    import netCDF4

    with netCDF4.Dataset(out) as ds:
        attrs = {k: ds.getncattr(k) for k in ds.ncattrs()}
    assert attrs["terminus"] == "detected" and attrs["n_window"] == attrs["n_within"]
    assert attrs["terminus_wkt"].startswith("LINESTRING") and 0 < attrs["terminus_confidence"] <= 1


def test_a_shifted_line_is_flagged(reg, truth, tmp_path):
    shifted = _shifted_terminus(tmp_path, truth, 300.0)
    check = _profile_json(reg, "--detect-terminus", "check", **{"--terminus": shifted})
    assert check["terminus"] == "only line"
    assert check["terminus_flag"] is True and "apart" in check["terminus_flag_reason"]
    assert check["terminus_distance_mean_m"] == pytest.approx(300.0, abs=25.0)
    assert check["terminus_offset_m"] == pytest.approx(-300.0, abs=25.0)  # detected: landward
    loose = _profile_json(reg, "--detect-terminus", "check", "--terminus-tolerance", 400,
                          **{"--terminus": shifted})
    assert loose["terminus_flag"] is False and loose["z0_m"] == check["z0_m"]
    use = _profile_json(reg, "--detect-terminus", "use", **{"--terminus": shifted})
    auto = _profile_json(reg, **{"--terminus": "auto"})
    assert use["terminus"] == "detected" and use["z0_m"] == auto["z0_m"]
    assert use["terminus_flag"] is True


def test_run_and_config_with_terminus_auto(tmp_path, truth):
    doc = {"id": "auto_sample", "fjord": str(SAMPLE / "fjord.geojson"),
           "seaward": truth["seaward_xy"], "rock": str(SAMPLE / "rock_segments.geojson"),
           "mosaic": [str(SAMPLE / "mosaic_10m.tif")], "terminus": "auto",
           "geoid": str(SAMPLE / "geoid_egm_like.tif"), "tide": str(SAMPLE / "tide.csv")}
    assert terminus_config_from_dict(doc, tmp_path).terminus == "auto"
    with pytest.raises(ConfigError, match="detect_terminus"):
        terminus_config_from_dict({**doc, "profile": {"detect_terminus": "check"}}, tmp_path)
    cfg = ROOT / "config" / "termini" / "sample_helheim.toml"
    front = tmp_path / "front.geojson"
    r = invoke("run", strip_path(), "--terminus-config", cfg, "--terminus", "auto",
               "--write-terminus", front, "-o", tmp_path / "rec", "--json")
    assert r.exit_code == 0, r.output
    summary = json.loads(r.stdout[r.stdout.index("{"):])
    assert summary["terminus"] == "detected" and summary["terminus_flag"] is False
    assert abs(summary["z0_m"] - truth["z0_m"]) <= 0.5
    assert json.loads(front.read_text())["features"][0]["properties"]["terminus"] == "detected"


def test_catalog_with_a_config_of_terminus_auto(tmp_path, truth):
    lines = (ROOT / "config" / "termini" / "sample_helheim.toml").read_text().splitlines()
    text = "\n".join('terminus = "auto"' if ln.startswith("terminus =") else ln for ln in lines)
    cfg = tmp_path / "auto.toml"
    cfg.write_text(text.replace('"../../', f'"{ROOT}/'))
    assert invoke("check-config", cfg).exit_code == 0
    out = tmp_path / "cat.csv"
    r = invoke("catalog", SAMPLE, "--terminus", cfg, "-o", out)
    assert r.exit_code == 0, r.output
    import netCDF4
    import pandas as pd

    (row,) = pd.read_csv(out).to_dict("records")
    assert row["status"] == "ok" and abs(row["z0_m"] - truth["z0_m"]) <= 0.5
    with netCDF4.Dataset(next((tmp_path / "cat_records").glob("*/profile.nc"))) as ds:
        assert ds.getncattr("terminus") == "detected"


def test_timeseries_with_terminus_auto(tmp_path, truth):
    scans = tmp_path / "scans"
    scans.mkdir()
    for f in SAMPLE.glob("SETSM_*"):
        (scans / f.name).symlink_to(f)
    out = tmp_path / "z0.csv"
    r = invoke("timeseries", scans, "--pattern", "*_dem.tif", "--terminus", "auto",
               "--fjord", SAMPLE / "fjord.geojson", f"--seaward={seaward()}",
               "--geoid", SAMPLE / "geoid_egm_like.tif", "--tide", SAMPLE / "tide.csv",
               "--mosaic", SAMPLE / "mosaic_10m.tif", "--rock", SAMPLE / "rock_segments.geojson",
               "-o", out, "--no-progress")
    assert r.exit_code == 0, r.output
    import pandas as pd

    (row,) = pd.read_csv(out).to_dict("records")
    assert row["terminus"] == "detected" and row["status"] == "ok"
    assert abs(row["z0_m"] - truth["z0_m"]) <= 0.5 and row["terminus_confidence"] > 0.9


# --------------------------------------------------------------------------- the messages
def test_window_emptied_by_the_iceberg_cut_off(reg, truth, tmp_path):
    """A line 300 m up-glacier: its 200 m window holds only glacier, dropped as icebergs."""
    up = _shifted_terminus(tmp_path, truth, -300.0)
    out = tmp_path / "p.nc"
    r = invoke(*profile_args(out, reg, **{"--terminus": up}))
    assert_clean_failure(r, strip_path().name, "no valid elevations within 200 m",
                         "dropped as icebergs", "--iceberg-max 30 m", "up-glacier",
                         "--terminus auto", out=out)


def _cloud(tmp_path, name, keep):
    """The sample strip's corrected heights as a CSV cloud (EPSG:3413), the pixels ``keep``
    selects (a function of x, y)."""
    import rasterio

    from melange_cli.synthetic.write_tls import CsvWriter

    with rasterio.open(strip_path()) as src:
        z = src.read(1)[::4, ::4]
        rows, cols = np.nonzero(z != src.nodata)
        x, y = rasterio.transform.xy(src.transform, rows * 4, cols * 4)
    x, y, z = np.asarray(x), np.asarray(y), z[rows, cols].astype(float)
    sel = keep(x, y)
    w = CsvWriter(tmp_path / name, "EPSG:3413")
    if sel.any():
        w.write(x[sel], y[sel], z[sel], np.full(sel.sum(), 1560607811.0))
    w.close()
    return tmp_path / name


def test_points_all_on_the_glacier_side(reg, truth, tmp_path):
    from melange_cli.io.vectors import read_polygon

    fjord = read_polygon(SAMPLE / "fjord.geojson")
    region, _ = seaward_region(fjord, LineString(truth["fjord"]["terminus_xy"]),
                               tuple(truth["seaward_xy"]))
    glacier_side = fjord.difference(region.buffer(30.0))
    cloud = _cloud(tmp_path, "glacier.csv", lambda x, y: shapely.contains_xy(glacier_side, x, y))
    out = tmp_path / "p.nc"
    r = invoke(*profile_args(out, None, source=cloud, **{"--registration": None}),
               "--z0-within", 200)
    assert_clean_failure(r, "glacier.csv", "all on the glacier side", "may be misplaced",
                         "seaward point on the wrong side", out=out)
    # the same for a strip whose melange is nodata
    import rasterio

    strip = tmp_path / strip_path().name
    with rasterio.open(strip_path()) as src:
        prof, z = src.profile, src.read(1)
        rr, cc = np.mgrid[0:z.shape[0], 0:z.shape[1]]
        x, y = rasterio.transform.xy(src.transform, rr.ravel(), cc.ravel())
    seaward_px = shapely.contains_xy(region.buffer(30.0), np.asarray(x), np.asarray(y))
    z.ravel()[seaward_px] = prof["nodata"]
    with rasterio.open(strip, "w", **prof) as dst:
        dst.write(z, 1)
    r = invoke(*profile_args(out, None, source=strip, **{"--registration": None}))
    assert_clean_failure(r, strip.name, "valid pixels", "all on the glacier side", out=out)


def test_an_empty_cloud_and_one_outside_the_fjord(tmp_path):
    empty = _cloud(tmp_path, "empty.csv", lambda x, y: np.zeros(x.size, bool))
    out = tmp_path / "p.nc"
    when = ("--time", "2019-06-15T14:10:11Z")  # an empty file has no time to choose a line by
    r = invoke(*profile_args(out, None, source=empty, **{"--registration": None}), *when)
    assert_clean_failure(r, "empty.csv", "holds no points (0 read)", out=out)
    r = invoke(*profile_args(out, None, source=empty, **{"--registration": None,
                                                          "--terminus": "auto"}))
    assert_clean_failure(r, "empty.csv", "holds no points (0 read)", out=out)


# --------------------------------------------------------------------------- real data
def test_jakobshavn_detected_against_maqit(realdata, tmp_path):
    """The ArcticDEM centreline profiles of Jakobshavn 2018-2022: the terminus detected in each
    date column against MaQiT's (nearest date), and Z0 with the detected line."""
    import csv

    from shapely.ops import substring

    from melange_cli.io.vectors import read_lines
    from tests.conftest import real

    base = "terminus/jakobshavn_picton/"
    table = real(realdata, "profiles/jakobshavn_picton/jakobshavn_isbrae_ArcticDEM_2M.csv")
    maqit = real(realdata, base + "MaQiT_output_2018_2023.csv")
    centre = real(realdata, base + "jakobshavn_centreline.shp")
    line = read_lines(centre)[0].geometry
    fjord = tmp_path / "fjord.geojson"
    fjord.write_text(json.dumps({"type": "FeatureCollection", "crs": {
        "type": "name", "properties": {"name": "EPSG:3413"}}, "features": [{
            "type": "Feature", "properties": {},
            "geometry": shapely.geometry.mapping(substring(line, 45_000, 75_000).buffer(2000))}]}))
    sea = line.interpolate(57_000)  # 1 km seaward of the table's distance 0, in the melange
    termini = tmp_path / "termini.geojson"
    r = invoke("termini-from-positions", maqit, "--flowline", centre, "--sign", "+1",
               "--fjord", fjord, "-o", termini)
    assert r.exit_code == 0, r.output
    out = tmp_path / "z0.csv"
    r = invoke("timeseries", table, "--flowline", centre, "--flowline-origin", 58_000,
               "--terminus", termini, "--detect-terminus", "use", "--fjord", fjord,
               f"--seaward={sea.x:.0f},{sea.y:.0f}", "--state-rule", "net", "-o", out,
               "--no-progress")
    assert r.exit_code == 0, r.output
    rows = [r for r in csv.DictReader(out.read_text().splitlines()) if r["z0_m"]]
    assert len(rows) >= 20 and {r["terminus"] for r in rows} == {"detected"}
    offsets = np.array([float(r["terminus_offset_m"]) for r in rows])
    assert np.median(np.abs(offsets)) < 150.0  # MaQiT: a box average over the width, ±days
    z0 = {s: np.mean([float(r["z0_m"]) for r in rows if r["terminus_state"] == s])
          for s in ("advance", "retreat")}
    assert z0["advance"] > z0["retreat"] + 5.0
    # the paper's own strips among these dates (Fig. 6c-e): winter Z0 19.2-26.8 m, summer 2.8-3.9 m
    by_date = {r["date_column"]: float(r["z0_m"]) for r in rows}
    assert 19.2 - 1.0 <= by_date["20180918"] <= 26.8 + 1.0
    assert 19.2 - 1.0 <= by_date["20190327"] <= 26.8 + 1.0
    assert by_date["20180627"] < 5.0  # unregistered: this strip's open water sits near -0.9 m
