"""Refusals that point the way: a seaward point off the fjord says how far the fjord is and in
which direction; terminus lines that all miss it name the nearest and its distance (m). One
helper (melange_cli.science.refusals) says it in profile, run, timeseries, catalog and
check-config."""

import json
from pathlib import Path

import pytest
import shapely
from click.testing import CliRunner
from shapely.geometry import LineString, box, mapping, shape

from melange_cli.cli import cli
from melange_cli.errors import MelangeError
from melange_cli.io.vectors import Feature
from melange_cli.science.profile import seaward_region, select_terminus
from melange_cli.science.refusals import (
    azimuth,
    compass,
    line_label,
    no_line_message,
    seaward_outside_message,
)
from tests.conftest import ROOT, SAMPLE

CRS_3413 = {"type": "name", "properties": {"name": "urn:ogc:def:crs:EPSG::3413"}}
FJORD = box(310_000, -2_580_000, 314_000, -2_578_000)  # 4 km x 2 km near Helheim, EPSG:3413


def invoke(*args):
    return CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)


def one_line_error(r, *needles) -> str:
    """The command failed with one line holding every needle."""
    assert r.exit_code == 1, r.output
    lines = [ln for ln in r.output.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, r.output
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


def write_lines(path: Path, geoms, props) -> Path:
    feats = [{"type": "Feature", "properties": p, "geometry": mapping(g)}
             for g, p in zip(geoms, props, strict=True)]
    path.write_text(json.dumps({"type": "FeatureCollection", "crs": CRS_3413, "features": feats}))
    return path


# --------------------------------------------------------------------------- the helper
def test_compass_points():
    assert [compass(a) for a in (0, 44, 46, 90, 135, 180, 225, 270, 315, 359, -10)] == [
        "north", "north-east", "north-east", "east", "south-east", "south", "south-west", "west",
        "north-west", "north", "north"]


def test_directions_are_true_north_in_either_polar_projection():
    # EPSG:3413 at Helheim (38 W): grid +y is 7 degrees off true north, still "north"
    assert compass(azimuth(311_000, -2_578_000, 311_000, -2_577_000, "EPSG:3413")) == "north"
    assert azimuth(311_000, -2_578_000, 311_000, -2_577_000, "EPSG:3413") == pytest.approx(7.0,
                                                                                         abs=0.5)
    # EPSG:3031 at 180 E: away from the South Pole is grid -y
    assert compass(azimuth(0, -2_000_000, 0, -2_100_000, "EPSG:3031")) == "north"
    assert compass(azimuth(0, -2_000_000, 0, -1_900_000, "EPSG:3031")) == "south"


def test_seaward_outside_says_how_far_and_which_way():
    # 1.4 km grid-west of the fjord's west edge: the fjord lies to the (true) east
    msg = seaward_outside_message(FJORD, (308_600, -2_579_000), "EPSG:3413")
    assert msg.startswith("the seaward point lies outside the fjord polygon")
    assert "the fjord is 1.4 km to the east" in msg
    # 1 km grid-north and 1 km grid-west of the north-west corner: 1.4 km to the south-east
    msg = seaward_outside_message(FJORD, (309_000, -2_577_000), "EPSG:3413")
    assert "the fjord is 1.4 km to the south-east" in msg
    # 300 m: in metres
    assert "the fjord is 300 m to the north" in seaward_outside_message(
        FJORD, (312_000, -2_580_300), "EPSG:3413")
    with pytest.raises(MelangeError, match="1.4 km to the east"):
        seaward_region(FJORD, LineString([(311_000, -2_581_000), (311_000, -2_577_000)]),
                       (308_600, -2_579_000))


def test_no_line_crosses_names_the_nearest_and_its_distance():
    lines = [Feature(LineString([(320_000, -2_581_000), (320_000, -2_577_000)]),
                     {"id": "far", "date": "2019-04-15"}),
             Feature(LineString([(311_000, -2_576_500), (313_000, -2_576_500)]),
                     {"id": "T2", "date": "2019-06-15"}),
             Feature(LineString([(300_000, -2_590_000), (301_000, -2_590_000)]), {})]
    msg = no_line_message(lines, FJORD, "EPSG:3413")
    assert msg == ("no terminus line crosses the fjord polygon: the nearest of 3, line 1 (id T2, "
                   "date 2019-06-15), lies 1500 m from it, to its north")
    with pytest.raises(MelangeError, match="the nearest of 3, line 1 .*1500 m"):
        select_terminus(lines, FJORD)
    assert line_label({}, 4) == "line 4 (no id or date attribute)"
    assert line_label({"SourceDate": "2019-03-02 14:20:00"}, 0) == (
        "line 0 (time 2019-03-02T14:20:00Z)")


# --------------------------------------------------------------------------- every command
needs_sample = pytest.mark.skipif(not (SAMPLE / "truth.json").exists(),
                                       reason="no sample scene")


@pytest.fixture
def far_lines(tmp_path):
    """The sample's three dated lines moved 5 km grid-east and 3 km grid-south: none crosses."""
    doc = json.loads((SAMPLE / "terminus.geojson").read_text())
    geoms = [shapely.affinity.translate(shape(f["geometry"]), 5000, -3000) for f in doc["features"]]
    out = write_lines(tmp_path / "far.geojson", geoms, [f["properties"] for f in doc["features"]])
    fjord = shape(json.loads((SAMPLE / "fjord.geojson").read_text())["features"][0]["geometry"])
    dist = min(g.distance(fjord) for g in geoms)
    return out, f"{dist:.0f} m"


def seaward_off():
    """A seaward point 3 km grid-south of the sample's."""
    x, y = (float(v) for v in (SAMPLE / "seaward.txt").read_text().split(","))
    return f"{x:.1f},{y - 3000:.1f}"


def config(tmp_path, **over) -> Path:
    text = (ROOT / "config" / "termini" / "sample_helheim.toml").read_text()
    text = text.replace('"../../', f'"{ROOT}/')
    for key, value in over.items():
        text = "\n".join(f"{key} = {value}" if ln.startswith(f"{key} =") else ln
                         for ln in text.splitlines())
    p = tmp_path / "cfg.toml"
    p.write_text(text)
    return p


@needs_sample
def test_profile_and_run_refuse_lines_that_miss_the_fjord(far_lines, tmp_path):
    far, dist = far_lines
    strip = next(SAMPLE.glob("SETSM_*_dem.tif"))
    r = invoke("profile", strip, "--terminus", far, "--fjord", SAMPLE / "fjord.geojson",
               "--seaward", (SAMPLE / "seaward.txt").read_text().strip(), "-o", tmp_path / "p.nc")
    one_line_error(r, "far.geojson", "no terminus line crosses the fjord polygon",
                   "the nearest of 3, line 2 (date 2019-08-15)", f"lies {dist} from it",
                   "to its south-east")
    assert not (tmp_path / "p.nc").exists()
    r = invoke("run", strip, "--terminus-config", config(tmp_path, terminus=f'"{far}"'),
               "-o", tmp_path / "rec", "--no-plot")
    one_line_error(r, "no terminus line crosses the fjord polygon", f"lies {dist} from it")
    assert not (tmp_path / "rec").exists()


@needs_sample
def test_every_command_says_where_the_fjord_is_from_the_seaward_point(tmp_path):
    strip = next(SAMPLE.glob("SETSM_*_dem.tif"))
    fjord = shape(json.loads((SAMPLE / "fjord.geojson").read_text())["features"][0]["geometry"])
    x, y = (float(v) for v in seaward_off().split(","))
    expect = seaward_outside_message(fjord, (x, y)).split(": ", 1)[1].split(";")[0]
    assert expect.startswith("the fjord is ") and " km to the " in expect
    r = invoke("profile", strip, "--terminus", SAMPLE / "terminus.geojson", "--fjord",
               SAMPLE / "fjord.geojson", "--seaward", seaward_off(), "-o", tmp_path / "p.nc")
    one_line_error(r, "fjord.geojson", "the seaward point lies outside the fjord polygon", expect)
    cfg = config(tmp_path, seaward=f"[{seaward_off()}]")
    r = invoke("run", strip, "--terminus-config", cfg, "-o", tmp_path / "rec", "--no-plot")
    one_line_error(r, "fjord.geojson", expect)
    r = invoke("catalog", strip, "--terminus", cfg, "-o", tmp_path / "cat.csv")
    one_line_error(r, "fjord.geojson", expect)
    assert not (tmp_path / "cat.csv").exists()
    r = invoke("timeseries", SAMPLE, "--pattern", "SETSM_*_dem.tif", "--terminus",
               SAMPLE / "terminus.geojson", "--fjord", SAMPLE / "fjord.geojson", "--seaward",
               seaward_off(), "-o", tmp_path / "z0.csv", "--no-progress")
    one_line_error(r, "fjord.geojson", expect)
    assert not (tmp_path / "z0.csv").exists()


@needs_sample
def test_check_config_says_both(far_lines, tmp_path):
    far, dist = far_lines
    fjord = shape(json.loads((SAMPLE / "fjord.geojson").read_text())["features"][0]["geometry"])
    x, y = (float(v) for v in seaward_off().split(","))
    expect = seaward_outside_message(fjord, (x, y)).split(": ", 1)[1].split(";")[0]
    cfg = config(tmp_path, seaward=f"[{seaward_off()}]", terminus=f'"{far}"')
    r = invoke("check-config", cfg)
    assert r.exit_code == 1
    lines = r.output.strip().splitlines()
    assert any(ln.startswith(f"{cfg}: seaward: ") and expect in ln for ln in lines), r.output
    assert any(ln.startswith(f"{cfg}: terminus: ") and "no terminus line crosses" in ln
               and f"lies {dist} from it" in ln for ln in lines), r.output
    # the detected line is used: lines that miss the fjord are no problem then
    ok = config(tmp_path, terminus=f'"{far}"')
    ok.write_text(ok.read_text() + '\n[profile]\ndetect_terminus = "use"\n')
    r = invoke("check-config", ok)
    assert r.exit_code == 0, r.output


def test_a_seaward_point_on_the_fjord_edge_says_so():
    msg = seaward_outside_message(FJORD, (310_000, -2_579_000), "EPSG:3413")
    assert "(point 310000,-2579000): the point is on its edge" in msg
