"""Profile tables as a source: sniffing, placing a date column on its flowline, the DEM rule,
`timeseries` over a table (one scan per date) with the terminus state, and the Jakobshavn
ArcticDEM centreline profiles against MaQiT's terminus positions (real data)."""

import csv
import json

import numpy as np
import pytest
import shapely
from click.testing import CliRunner
from shapely.geometry import LineString

from melange_cli.cli import cli
from melange_cli.errors import MelangeError
from melange_cli.io.points import read_head
from melange_cli.io.tables import looks_like_profile_table, read_profile_table
from melange_cli.pipeline.profile import ProfileOptions
from melange_cli.pipeline.run import run_profile
from melange_cli.sources import SourceOptions, detect_kind, open_source
from tests.cli.test_termini import CRS_3413, X0, Y0, write_geojson
from tests.conftest import real

ORIGIN = 5000.0  # flowline distance (m) of the table's distance 0
FRONT = {"20180627": 4000.0, "20180628": 4100.0}  # table distance of the ice cliff
MELANGE = {"20180627": 6.0, "20180628": 20.0}  # freeboard (m) seaward of it


def invoke(*args):
    return CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)


@pytest.fixture
def scene(tmp_path):
    """A straight flowline running east from the sea, a table of two dated profiles and one
    blank column, dated terminus lines from a MaQiT-style file, a fjord box."""
    rng = np.random.default_rng(3)
    d = np.arange(0.0, 8000.0, 2.0)
    table = tmp_path / "profiles.csv"
    with table.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["distance_from_T", *FRONT, "20180705"])
        cols = [np.where(d < FRONT[k], MELANGE[k] + rng.normal(0, 0.05, d.size), 80.0)
                for k in FRONT]
        for i, di in enumerate(d):
            w.writerow([di, *(f"{c[i]:.3f}" for c in cols), ""])
    flow = write_geojson(tmp_path / "flow.geojson", [LineString([(X0, Y0), (X0 + 20_000, Y0)])])
    fjord = write_geojson(tmp_path / "fjord.geojson",
                          [shapely.box(X0 + 1000, Y0 - 1500, X0 + 19_000, Y0 + 1500)])
    maqit = tmp_path / "maqit.csv"  # flowline positions: the front retreats east
    maqit.write_text("Curvilinear Box Method\nYear,Month,Day,Terminus Position on flowline\n"
                     "2018,6,20,8800\n2018,6,27,9000\n2018,6,28,9100\n2018,7,4,9300\n")
    termini = tmp_path / "termini.geojson"
    r = invoke("termini-from-positions", maqit, "--flowline", flow, "--sign", "+1", "-o", termini)
    assert r.exit_code == 0, r.output
    return dict(dir=tmp_path, table=table, flow=flow, fjord=fjord, termini=termini,
                seaward=f"{X0 + 3000:.0f},{Y0:.0f}")


def test_sniffing_a_profile_table(scene, tmp_path):
    assert detect_kind(scene["table"]) == "profile_table"
    assert looks_like_profile_table(read_head(scene["table"]))
    assert looks_like_profile_table(b"s,2018-06-27,2018-06-28\n1,2,3\n")
    assert looks_like_profile_table(b"distance,20180627,2018")  # cut header: last field unread
    for head in (b"x,y,z\n1,2,3\n", b"20180627,20180628\n", b"distance,20180627,foo\n",
                 b"distance\n1\n"):
        assert not looks_like_profile_table(head), head
    cloud = tmp_path / "cloud.csv"
    cloud.write_text("x,y,z\n1,2,3\n")
    assert detect_kind(cloud) == "csv"


def test_reading_one_date_column(scene):
    d, z, date = read_profile_table(scene["table"], "2018-06-28")
    assert date == "20180628" and d.size == 4000 and z[0] == pytest.approx(20, abs=0.3)
    with pytest.raises(MelangeError, match="holds 3 dates .* choose one with --date"):
        read_profile_table(scene["table"], None)
    with pytest.raises(MelangeError, match="no column for 20190101"):
        read_profile_table(scene["table"], "20190101")
    with pytest.raises(MelangeError, match="--date must be"):
        read_profile_table(scene["table"], "June")
    d, _, _ = read_profile_table(scene["table"], "20180705")
    assert d.size == 0


def test_the_source_places_the_column_on_the_flowline(scene):
    opts = SourceOptions(flowline=str(scene["flow"]), date="20180627", flowline_origin=ORIGIN)
    with open_source(scene["table"], opts) as src:
        assert src.kind == "profile_table" and src.dem_like
        b = next(src.batches(None))
        t, how = src.acquisition_time()
        ident = src.identity()
    np.testing.assert_allclose(b.x[:3], X0 + ORIGIN + np.array([0, 2, 4]))
    np.testing.assert_allclose(b.y, Y0)
    assert t == pytest.approx(1530100800.0) and "date only" in how  # 2018-06-27T12:00:00Z
    assert ident["source_kind"] == "profile_table" and ident["strip_id"] == "profiles_20180627"
    # against the flowline from its last vertex: s = 20 km - d
    opts = SourceOptions(flowline=str(scene["flow"]), date="20180627", flowline_sign=-1)
    with open_source(scene["table"], opts) as src:
        b = next(src.batches(None))
    assert b.x[0] == pytest.approx(X0 + 20_000) and b.x[1] == pytest.approx(X0 + 20_000 - 2)
    with open_source(scene["table"], SourceOptions(date="20180627")) as src, \
            pytest.raises(MelangeError, match="needs --flowline"):
        src.bounds()
    with open_source(scene["table"], SourceOptions(flowline=str(scene["flow"]),
                                                   date="20180705")) as src, \
            pytest.raises(MelangeError, match="holds no elevations"):
        src.bounds()


def test_profile_of_a_table_uses_the_dem_rule_and_its_own_days_line(scene):
    opts = SourceOptions(flowline=str(scene["flow"]), date="20180628", flowline_origin=ORIGIN)
    seaward = tuple(float(v) for v in scene["seaward"].split(","))
    rec = run_profile(str(scene["table"]), str(scene["termini"]), str(scene["fjord"]), seaward,
                      None, ProfileOptions(), None, opts)
    assert rec["z0_rule"] == "max" and rec["z0_within_m"] == 200.0
    assert rec["source_kind"] == "profile_table"
    assert rec["z0_m"] == pytest.approx(20.0, abs=0.3)
    # table column at 00:00, lines on 06-27 and 06-28: compared by day, no tie
    assert rec["terminus_properties"]["date"].startswith("2018-06-28")
    assert rec["n_within"] == 100  # 2 m samples over 200 m


def test_profile_command_needs_the_date_of_a_many_date_table(scene):
    base = ("profile", scene["table"], "--flowline", scene["flow"], "--flowline-origin", ORIGIN,
            "--terminus", scene["termini"], "--fjord", scene["fjord"],
            f"--seaward={scene['seaward']}", "--json")
    r = invoke(*base)
    assert r.exit_code == 1 and "choose one with --date" in r.output
    assert len(r.output.strip().splitlines()) == 1
    r = invoke(*base, "--date", "20180627")
    assert r.exit_code == 0, r.output
    assert json.loads(r.output)["z0_m"] == pytest.approx(6.0, abs=0.3)


def test_timeseries_over_a_table_one_row_per_date_with_the_state(scene):
    out = scene["dir"] / "z0.csv"
    r = invoke("timeseries", scene["table"], "--flowline", scene["flow"], "--flowline-origin",
               ORIGIN, "--terminus", scene["termini"], "--fjord", scene["fjord"],
               f"--seaward={scene['seaward']}", "-o", out, "--no-progress", "--json")
    assert r.exit_code == 0, r.output
    rows = {row["date_column"]: row for row in json.loads(r.stdout)["rows"]}
    assert sorted(rows) == ["20180627", "20180628", "20180705"]
    for date in FRONT:
        row = rows[date]
        assert row["kind"] == "profile_table" and row["status"] == "ok"
        assert row["z0_m"] == pytest.approx(MELANGE[date], abs=0.3)
        assert row["terminus_rule"].startswith(f"nearest date {date[:4]}-{date[4:6]}-{date[6:]}")
        assert row["terminus_state"] == "retreat"  # the front moves away from the sea
    assert rows["20180705"]["status"] == "failed"
    assert "holds no elevations" in rows["20180705"]["reason"]
    assert rows["20180705"]["terminus_state"] == "retreat"  # dated, though without Z0
    # a time,position_m series (positive = advance) wins over the lines
    pos = scene["dir"] / "pos.csv"
    pos.write_text("time,position_m\n2018-06-10,0\n2018-06-25,50\n2018-07-10,90\n")
    r = invoke("timeseries", scene["table"], "--flowline", scene["flow"], "--flowline-origin",
               ORIGIN, "--terminus", scene["termini"], "--fjord", scene["fjord"],
               f"--seaward={scene['seaward']}", "--positions", pos, "-o", "-", "--no-progress")
    assert r.exit_code == 0, r.output
    states = {row["date_column"]: row["terminus_state"]
              for row in csv.DictReader(r.stdout.splitlines())}
    assert states == {"20180627": "advance", "20180628": "advance", "20180705": "advance"}


def test_run_registers_a_table_on_rock_its_flowline_crosses(scene):
    """`run --date` with the config's flowline: the samples within 10 m of a rock segment
    (on the glacier part, 80 m) against a mosaic at 82 m give the offset, +2 m."""
    import rasterio
    from rasterio.transform import from_origin

    d = scene["dir"]
    write_geojson(d / "rock.geojson", [LineString([(X0 + 11_500, Y0 - 300), (X0 + 11_500, Y0 + 300)])])
    with rasterio.open(d / "mosaic.tif", "w", driver="GTiff", width=2200, height=200, count=1,
                       dtype="float32", crs="EPSG:3413", transform=from_origin(X0, Y0 + 1000, 10, 10)
                       ) as ds:
        ds.write(np.full((200, 2200), 82.0, np.float32), 1)
    cfg = d / "t.toml"
    cfg.write_text(f'id = "synth"\nfjord = "fjord.geojson"\nseaward = [{X0 + 3000}, {Y0}]\n'
                   'rock = "rock.geojson"\nmosaic = ["mosaic.tif"]\nterminus = "termini.geojson"\n'
                   'geoid_height = 0.0\ntide_height = 0.0\nflowline = "flow.geojson"\n'
                   "[register]\nmin_samples = 5\n")  # 2 m samples: 11 within 10 m of the segment
    r = invoke("run", scene["table"], "--terminus-config", cfg, "--date", "20180628",
               "--flowline-origin", ORIGIN, "-o", d / "out", "--no-plot", "--json")
    assert r.exit_code == 0, r.output
    reg = json.loads((d / "out" / "registration.json").read_text())
    assert reg["source_kind"] == "profile_table" and reg["strip_id"] == "profiles_20180628"
    assert reg["offset_m"] == pytest.approx(2.0, abs=0.05) and reg["n_samples"] == 11
    assert json.loads(r.stdout)["z0_m"] == pytest.approx(MELANGE["20180628"] + 2.0, abs=0.3)


def test_timeseries_folder_expands_tables_among_other_scans(scene):
    from melange_cli.pipeline.timeseries import find_scans

    folder = scene["dir"] / "scans"
    folder.mkdir()
    (folder / "profiles.csv").write_bytes(scene["table"].read_bytes())
    (folder / "cloud.csv").write_text("x,y,z\n1,2,3\n")
    items = find_scans(folder)
    assert [(p.name, d) for p, d in items] == [("cloud.csv", None), ("profiles.csv", "20180627"),
                                               ("profiles.csv", "20180628"),
                                               ("profiles.csv", "20180705")]
    with pytest.raises(MelangeError, match="not a folder of scans nor a profile table"):
        find_scans(folder / "cloud.csv")


# --------------------------------------------------------------------------- real data
PAPER_WINTER = (19.2, 26.8)  # Z0 (m) at Jakobshavn, paper §1.6: winter (advance)
PAPER_SUMMER = (2.8, 3.9)  # summer (retreat)
# The table is one centreline (100 samples in the 200 m window, against millions of pixels in
# the paper), its strips are not co-registered (open water sits at -0.9 m on 2018-06-27 and
# +3.1 m the next day) and MaQiT's position is a box-method average over the fjord width, so
# a mean may miss the paper's range by up to this much (m):
TOLERANCE_M = 5.0
T_ON_CENTRELINE_M = 58_000.0  # "T": MaQiT position - table distance of the ice cliff (median)


def test_jakobshavn_profiles_against_maqit(realdata, tmp_path):
    """The acceptance run of issue 17 with the tool's own commands: MaQiT positions to dated
    lines, then Z0 of every date column of the ArcticDEM centreline table."""
    base = "terminus/jakobshavn_picton/"
    table = real(realdata, "profiles/jakobshavn_picton/jakobshavn_isbrae_ArcticDEM_2M.csv")
    maqit = real(realdata, base + "MaQiT_output_2018_2023.csv")
    centre = real(realdata, base + "jakobshavn_centreline.shp")
    # fjord: the centreline from 45 to 75 km (the melange and the lowest glacier), 2 km either side
    from shapely.ops import substring

    from melange_cli.io.vectors import read_lines

    line = read_lines(centre)[0].geometry
    fjord_poly = substring(line, 45_000, 75_000).buffer(2000)
    fjord = tmp_path / "fjord.geojson"
    fjord.write_text(json.dumps({"type": "FeatureCollection", "crs": CRS_3413, "features": [
        {"type": "Feature", "properties": {}, "geometry": shapely.geometry.mapping(fjord_poly)}]}))
    sea = line.interpolate(T_ON_CENTRELINE_M - 1000)  # 1 km seaward of T, in the melange
    termini = tmp_path / "termini.geojson"
    r = invoke("termini-from-positions", maqit, "--flowline", centre, "--sign", "+1",
               "--fjord", fjord, "-o", termini)
    assert r.exit_code == 0, r.output
    out = tmp_path / "z0.csv"
    r = invoke("timeseries", table, "--flowline", centre, "--flowline-origin", T_ON_CENTRELINE_M,
               "--terminus", termini, "--fjord", fjord, f"--seaward={sea.x:.0f},{sea.y:.0f}",
               "--state-rule", "net", "-o", out, "--no-progress")
    assert r.exit_code == 0, r.output
    rows = list(csv.DictReader(out.read_text().splitlines()))
    assert len(rows) == 26 and {r["kind"] for r in rows} == {"profile_table"}
    ok = [r for r in rows if r["z0_m"]]
    assert len(ok) >= 15
    z0 = {s: np.array([float(r["z0_m"]) for r in ok if r["terminus_state"] == s])
          for s in ("advance", "retreat")}
    assert z0["advance"].size >= 5 and z0["retreat"].size >= 5
    adv, ret = z0["advance"].mean(), z0["retreat"].mean()
    assert adv > ret + 5.0
    assert PAPER_WINTER[0] - TOLERANCE_M <= adv <= PAPER_WINTER[1] + TOLERANCE_M
    assert PAPER_SUMMER[0] - TOLERANCE_M <= ret <= PAPER_SUMMER[1] + TOLERANCE_M


def test_jakobshavn_table_distance_runs_with_maqit(realdata):
    """The relation the acceptance run rests on: where each profile jumps from melange
    (< 30 m) to glacier (> 50 m for 500 m) lies at MaQiT's position minus 58.0 km, i.e. the
    table's distance grows up-glacier from T = 58.0 km along the centreline, in the same
    direction as MaQiT's positions (which grow from the centreline's seaward first vertex)."""
    import pandas as pd

    table = real(realdata, "profiles/jakobshavn_picton/jakobshavn_isbrae_ArcticDEM_2M.csv")
    maqit = real(realdata, "terminus/jakobshavn_picton/MaQiT_output_2018_2023.csv")
    from melange_cli.io.tables import profile_table_dates, read_positions_table

    _, secs, pos = read_positions_table(maqit)
    offsets = []
    for date in profile_table_dates(table)[1]:
        d, z, _ = read_profile_table(table, date)
        for i in np.flatnonzero(z > 50):
            after = (d >= d[i]) & (d < d[i] + 500)
            before = (d < d[i]) & (d >= d[i] - 300)
            if after.sum() > 100 and (z[after] > 50).mean() > 0.9 and (
                    before.sum() == 0 or (z[before] < 30).mean() > 0.5):
                t = pd.Timestamp(date, tz="UTC").timestamp()
                offsets.append(np.interp(t, secs, pos) - d[i])
                break
    offsets = np.array(offsets)
    assert offsets.size >= 20
    assert np.median(offsets) == pytest.approx(T_ON_CENTRELINE_M, abs=150)
    q25, q75 = np.percentile(offsets, [25, 75])
    assert q75 - q25 < 400


def test_jakobshavn_dates_registered_on_their_open_water(realdata, tmp_path):
    """A profile table has no mosaic: --sea-level-offset registers each date on the open water
    along the line (the tide at acquisition in the offset); a date without flat open water (a
    packed winter fjord) is a failed row that says so, and the series goes on."""
    from shapely.ops import substring

    from melange_cli.io.vectors import read_lines

    base = "terminus/jakobshavn_picton/"
    table = real(realdata, "profiles/jakobshavn_picton/jakobshavn_isbrae_ArcticDEM_2M.csv")
    centre = real(realdata, base + "jakobshavn_centreline.shp")
    line = read_lines(centre)[0].geometry
    fjord = tmp_path / "fjord.geojson"
    fjord.write_text(json.dumps({"type": "FeatureCollection", "crs": CRS_3413, "features": [
        {"type": "Feature", "properties": {},
         "geometry": shapely.geometry.mapping(substring(line, 45_000, 75_000).buffer(2000))}]}))
    sea = line.interpolate(T_ON_CENTRELINE_M - 1000)
    out = tmp_path / "z0.csv"
    r = invoke("timeseries", table, "--flowline", centre, "--flowline-origin", T_ON_CENTRELINE_M,
               "--terminus", "auto", "--fjord", fjord, f"--seaward={sea.x:.0f},{sea.y:.0f}",
               "--sea-level-offset", "--geoid-height", 0, "-o", out, "--no-progress")
    assert r.exit_code == 0, r.output
    rows = list(csv.DictReader(out.read_text().splitlines()))
    ok = [r for r in rows if r["z0_m"]]
    assert len(ok) >= 15 and all(r["registered"] == "True" for r in ok)
    offsets = np.array([float(r["offset_m"]) for r in ok])
    assert np.all(np.abs(offsets) < 5.0) and np.ptp(offsets) > 2.0  # strips differ by metres
    assert any("no open water" in r["reason"] for r in rows if not r["z0_m"])
    by_date = {r["date_column"]: r for r in ok}
    assert float(by_date["20180627"]["offset_m"]) == pytest.approx(0.8, abs=0.3)
