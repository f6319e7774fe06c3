"""One time rule: `--time` means the same in `register`, `profile` and `run`, over the strip's own
time, and a date alone is 12:00 UTC wherever a time is given (as a date read from a strip name)."""

import json
import shutil

import netCDF4
import numpy as np
import pandas as pd
import pytest
import rasterio
from click.testing import CliRunner

from melange_cli.cli import cli
from melange_cli.times import iso, parse_time
from tests.conftest import ROOT, SAMPLE

pytestmark = pytest.mark.skipif(not (SAMPLE / "truth.json").exists(), reason="no sample scene")

CONFIG = ROOT / "config" / "termini" / "sample_helheim.toml"
LOW_TIDE = "2019-06-15T18:30:00Z"  # the tide CSV falls 0.77 m from noon to here


def invoke(*args):
    return CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)


def tide_at(when: str) -> float:
    """The sample tide CSV interpolated linearly at ``when``, as the tool must."""
    t = pd.read_csv(SAMPLE / "tide.csv")
    secs = np.array([pd.Timestamp(v).timestamp() for v in t["time"]])
    return float(np.interp(parse_time(when), secs, t["tide_m"].to_numpy()))


@pytest.fixture(scope="module")
def bare_strip(tmp_path_factory):
    """The sample strip with no time of its own but its name's date: no ``*_meta.txt`` beside
    it and its ACQUISITION_TIME tag blanked."""
    d = tmp_path_factory.mktemp("bare")
    src = next(SAMPLE.glob("SETSM_*_dem.tif"))
    strip = d / src.name
    shutil.copyfile(src, strip)
    with rasterio.open(strip, "r+") as ds:
        ds.update_tags(ACQUISITION_TIME="")
    return strip


def run(strip, out, *extra):
    r = invoke("run", strip, "--terminus-config", CONFIG, "-o", out, "--no-plot", *extra)
    assert r.exit_code == 0, r.output
    return json.loads((out / "registration.json").read_text())


def test_parse_time_one_rule():
    assert iso(parse_time("2019-06-15")) == "2019-06-15T12:00:00Z"
    assert iso(parse_time("20190615")) == "2019-06-15T12:00:00Z"
    assert iso(parse_time("2019-06-15T00:00")) == "2019-06-15T00:00:00Z"  # a time of day holds
    assert iso(parse_time("2019-06-15T16:30:00+02:00")) == "2019-06-15T14:30:00Z"


def test_run_time_gives_the_tide_and_z0_at_that_time(bare_strip, tmp_path):
    noon = run(bare_strip, tmp_path / "noon")
    assert noon["time_source"] == "strip name (date only, 12:00 UTC assumed)"
    assert noon["acquisition_time"] == "2019-06-15T12:00:00Z"
    assert noon["tide_m"] == pytest.approx(tide_at("2019-06-15T12:00:00Z"), abs=1e-9)

    low = run(bare_strip, tmp_path / "low", "--time", LOW_TIDE)
    assert low["time_source"] == "option --time" and low["acquisition_time"] == LOW_TIDE
    assert low["tide_m"] == pytest.approx(tide_at(LOW_TIDE), abs=1e-9)
    assert noon["tide_m"] - low["tide_m"] > 0.7
    assert low["offset_m"] == noon["offset_m"]  # the rock does not move with the tide

    # every corrected height rises by the tide it no longer loses: so does Z0
    z0 = {k: json.loads((tmp_path / k / "thickness.json").read_text())["z0_m"]
          for k in ("noon", "low")}
    assert z0["low"] - z0["noon"] == pytest.approx(noon["tide_m"] - low["tide_m"], abs=0.05)
    for k, when in (("noon", "2019-06-15T12:00:00Z"), ("low", LOW_TIDE)):
        with netCDF4.Dataset(tmp_path / k / "profile.nc") as nc:
            assert nc.getncattr("acquisition_time") == when

    # a date alone is the name's own rule; register --time is the same time as run --time
    day = run(bare_strip, tmp_path / "day", "--time", "2019-06-15")
    assert day["acquisition_time"] == noon["acquisition_time"] and day["tide_m"] == noon["tide_m"]
    assert day["time_source"] == "option --time (date only, 12:00 UTC assumed)"
    r = invoke("register", bare_strip, "--mosaic", SAMPLE / "mosaic_10m.tif", "--rock",
               SAMPLE / "rock_segments.geojson", "--fjord", SAMPLE / "fjord.geojson", "--geoid",
               SAMPLE / "geoid_egm_like.tif", "--tide", SAMPLE / "tide.csv", "--time", LOW_TIDE,
               "-o", tmp_path / "reg.json")
    assert r.exit_code == 0, r.output
    reg = json.loads((tmp_path / "reg.json").read_text())
    assert reg["tide_m"] == low["tide_m"] and reg["acquisition_time"] == LOW_TIDE


def test_time_over_the_strips_own_and_refused_against_a_record(tmp_path):
    """--time wins over the *_meta.txt; profile refuses a --time its registration was not made at."""
    strip = next(SAMPLE.glob("SETSM_*_dem.tif"))
    low = run(strip, tmp_path / "low", "--time", LOW_TIDE)
    assert low["acquisition_time"] == LOW_TIDE
    r = invoke("profile", strip, "--registration", tmp_path / "low" / "registration.json",
               "--terminus", SAMPLE / "terminus.geojson", "--fjord", SAMPLE / "fjord.geojson",
               "--seaward", (SAMPLE / "seaward.txt").read_text().strip(), "--time",
               "2019-06-15T14:10:11Z", "-o", tmp_path / "p.nc")
    assert r.exit_code == 1 and "differs from the registration record" in r.output
    assert not (tmp_path / "p.nc").exists()


def test_a_raster_tag_far_from_the_strip_name_is_used_and_warned(tmp_path, caplog):
    """A raster tag of 2019-06-18 on a strip named 20190615 (no metadata beside it): the tag
    wins as before, but a warning says so and the record's time_source names the difference."""
    src = next(SAMPLE.glob("SETSM_*_dem.tif"))
    strip = tmp_path / src.name
    shutil.copyfile(src, strip)
    with rasterio.open(strip, "r+") as ds:
        ds.update_tags(ACQUISITION_TIME="2019-06-18T12:00:00Z")
    with caplog.at_level("WARNING", logger="melange_cli"):
        reg = run(strip, tmp_path / "out")
    assert reg["acquisition_time"] == "2019-06-18T12:00:00Z"
    assert "3 days from the strip name's date 2019-06-15" in reg["time_source"]
    assert sum("days from the strip name's date" in r.getMessage() for r in caplog.records) == 1
