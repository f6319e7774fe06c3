"""Tides as they come: TMD prediction files (.out) and tide models through pyTMD (the tides extra)."""

from __future__ import annotations

import json
import re
import sys
import warnings
from datetime import UTC, datetime

import numpy as np
import pytest
from click.testing import CliRunner

from melange_cli.cli import cli
from melange_cli.errors import MelangeError
from melange_cli.io.tables import looks_like_tmd_out, read_tide_csv, read_tmd_header
from tests.conftest import SAMPLE, real

HELHEIM_TMD = "tide/helheim_shahin/helheim_tides.out"
STRIP = next(SAMPLE.glob("SETSM_*_dem.tif"), None)
TRUTH = json.loads((SAMPLE / "truth.json").read_text()) if (SAMPLE / "truth.json").exists() else {}


def posix(text: str) -> float:
    return datetime.fromisoformat(text.replace("Z", "+00:00")).astimezone(UTC).timestamp()


def register(*extra, tide=("--tide", str(SAMPLE / "tide.csv"))):
    """`melange register --json` of the sample strip without a mosaic; (exit code, output)."""
    args = ["register", str(STRIP), "--fjord", str(SAMPLE / "fjord.geojson"), "--geoid",
            str(SAMPLE / "geoid_egm_like.tif"), *tide, "--json", *map(str, extra)]
    res = CliRunner().invoke(cli, args)
    return res.exit_code, res.output


def write_tmd(path, rows, parameter="z(m)"):
    head = [f"Lat:    66.3493, Lon:   -37.9773, Parameter: {parameter}", "Depth (m):     455.07",
            "Constituents included: m2  s2  k1  o1  n2  p1  k2  q1  ",
            "Time start: 00:00,  15. 6.2019 ", "Time step (min):      60.00",
            f"Time Series length (hours):{len(rows)}"]
    path.write_text("\n".join(head + rows) + "\n\n")
    return path


# --------------------------------------------------------------------------- TMD .out files
def test_the_real_tmd_file_is_read_as_it_comes(realdata):
    path = real(realdata, HELHEIM_TMD)
    head = read_tmd_header(path)
    assert (head["lat"], head["lon"], head["parameter"]) == (66.3493, -37.9773, "z(m)")
    assert head["constituents"] == ["m2", "s2", "k1", "o1", "n2", "p1", "k2", "q1"]
    assert head["step_min"] == 60.0 and head["length"] == 75912 and head["n_header"] == 6
    secs, tide = read_tide_csv(path)
    assert secs.size == tide.size == 75912
    assert secs[0] == posix("2015-01-01T00:00:00Z") and secs[-1] == posix("2023-08-29T23:00:00Z")
    assert set(np.diff(secs)) == {3600.0}  # MATLAB's "05:59:59" rounded to the whole minute
    # values read by hand in the file
    by_time = dict(zip(secs, tide, strict=True))
    assert by_time[posix("2015-01-01T00:00:00Z")] == -0.3532
    assert by_time[posix("2015-01-01T04:00:00Z")] == 1.0211
    assert by_time[posix("2015-01-07T06:00:00Z")] == 0.5774  # "07-Jan-2015 05:59:59"
    assert by_time[posix("2016-02-29T13:00:00Z")] == 0.2452  # a leap day, "12:59:59"
    assert by_time[posix("2023-08-29T23:00:00Z")] == -0.8376


@pytest.mark.skipif(STRIP is None, reason="no sample scene")
def test_register_takes_the_real_tmd_file(realdata):
    """The sample strip's time (2019-06-15T14:10:11Z) between the rows 13:59:59 (-0.5212 m)
    and 14:59:59 (0.1614 m): interpolated linearly."""
    path = real(realdata, HELHEIM_TMD)
    code, out = register(tide=("--tide", str(path)))
    assert code == 0, out
    rec = json.loads(out)
    expected = -0.5212 + (10 * 60 + 11) / 3600 * (0.1614 + 0.5212)
    assert rec["tide_m"] == pytest.approx(expected, abs=1e-9)
    assert rec["tide_source"] == str(path)


def test_a_tmd_file_is_told_by_its_content_not_its_suffix(tmp_path):
    rows = ["15-Jun-2019 12:59:59    -0.1000", "15-Jun-2019 14:00:00     0.2000",
            "15-Jun-2019 14:59:59        NaN", "15-Jun-2019 16:00:00     0.4000"]
    for name in ("tide.csv", "tide.txt", "tide"):
        secs, tide = read_tide_csv(write_tmd(tmp_path / name, rows))
        assert list(secs) == [posix(f"2019-06-15T{h}:00:00Z") for h in ("13", "14", "16")]
        assert list(tide) == [-0.1, 0.2, 0.4]  # the NaN row (land in the model) dropped
    # rows alone, without the header, are TMD's too
    (tmp_path / "rows.out").write_text("\n".join(rows) + "\n")
    assert looks_like_tmd_out((tmp_path / "rows.out").read_bytes())
    assert read_tide_csv(tmp_path / "rows.out")[1].tolist() == [-0.1, 0.2, 0.4]
    # a CSV stays a CSV
    assert not looks_like_tmd_out((SAMPLE / "tide.csv").read_bytes())


@pytest.mark.parametrize(("parameter", "rows", "message"), [
    ("u(m/s)", ["15-Jun-2019 14:00:00     0.2"], "holds u(m/s), not tide heights"),
    ("z(m)", ["15-Jun-2019 14:00:00     NaN", "15-Jun-2019 15:00:00     NaN"],
     "holds 0 tide values"),
    ("z(m)", ["15-Jun-2019 14:00:00     0.1", "15-Jun-2019 15:00:00     35.0"], "outside [-10, 10]"),
    ("z(m)", ["15-Jun-2019 14:00:00     0.1", "15-Foo-2019 15:00:00     0.3"], "unreadable time"),
])  # fmt: skip
def test_a_bad_tmd_file_is_refused_in_one_line(tmp_path, parameter, rows, message):
    path = write_tmd(tmp_path / "bad.out", rows, parameter)
    with pytest.raises(MelangeError, match=re.escape(message)) as err:
        read_tide_csv(path)
    assert "\n" not in str(err.value) and str(path) in str(err.value)


# --------------------------------------------------------------------------- pyTMD tide models
def write_tiny_model(folder, amplitude_cm=100.0, phase_deg=45.0):
    """A one-constituent (M2) FES-netCDF model over SE Greenland and its pyTMD definition file."""
    import netCDF4

    (folder / "tiny").mkdir(parents=True)
    lon, lat = np.arange(-45.0, -30.0 + 1e-9, 0.5), np.arange(60.0, 72.0 + 1e-9, 0.5)
    with netCDF4.Dataset(folder / "tiny" / "m2.nc", "w") as nc:
        nc.createDimension("lon", lon.size)
        nc.createDimension("lat", lat.size)
        nc.createVariable("lon", "f8", ("lon",))[:] = lon
        nc.createVariable("lat", "f8", ("lat",))[:] = lat
        amp = nc.createVariable("amplitude", "f4", ("lat", "lon"))
        amp.units = "cm"
        amp[:] = amplitude_cm
        nc.createVariable("phase", "f4", ("lat", "lon"))[:] = phase_deg
    (folder / "tiny.json").write_text(json.dumps({
        "name": "tiny", "format": "FES-netcdf",
        "projection": {"datum": "WGS84", "ellps": "WGS84", "proj": "longlat", "type": "crs"},
        "z": {"model_file": ["tiny/m2.nc"], "units": "cm", "variable": "tide_ocean"}}))


@pytest.mark.skipif(STRIP is None, reason="no sample scene")
def test_a_tide_model_needs_pytmd_and_says_which_extra(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "pyTMD", None)  # as in an install without the extra
    code, out = register(tide=("--tide-model", str(tmp_path), "--tide-model-name", "AOTIM-5-2018"))
    assert code == 1
    assert out.strip() == "Error: --tide-model needs pyTMD: pip install 'melange_cli[tides]'"


@pytest.mark.skipif(STRIP is None, reason="no sample scene")
def test_a_missing_tide_model_directory_is_one_line(tmp_path):
    missing = tmp_path / "no_such_models"
    code, out = register(tide=("--tide-model", str(missing), "--tide-model-name", "AOTIM-5-2018"))
    assert code == 1 and out.strip() == f"Error: {missing}: tide model directory not found"
    code, out = register(tide=("--tide-model", str(tmp_path)))
    assert code == 1 and "give --tide-model DIR and --tide-model-name NAME together" in out
    code, out = register("--tide-height", 0.1,
                         tide=("--tide-model", str(tmp_path), "--tide-model-name", "x"))
    assert code == 1 and "tide would be applied twice" in out


@pytest.mark.skipif(STRIP is None, reason="no sample scene")
def test_a_tide_model_without_its_files_names_the_missing_one(tmp_path):
    pytest.importorskip("pyTMD")
    code, out = register(tide=("--tide-model", str(tmp_path), "--tide-model-name", "AOTIM-5-2018"))
    assert code == 1 and len(out.strip().splitlines()) == 1, out
    assert "tide model AOTIM-5-2018: file not found" in out and str(tmp_path) in out
    code, out = register(tide=("--tide-model", str(tmp_path), "--tide-model-name", "NoSuchModel"))
    assert code == 1 and "not in pyTMD's database" in out


@pytest.mark.skipif(STRIP is None, reason="no sample scene")
def test_a_tide_model_predicts_at_the_fjords_centroid_and_the_acquisition_time(tmp_path):
    """A one-constituent model (M2, 1 m): the record's tide is pyTMD's at the fjord centroid
    and the strip's time, and over a day the prediction swings about ±1 m."""
    pytest.importorskip("pyTMD")
    import pyTMD.compute
    import shapely

    from melange_cli.geo import to_crs
    from melange_cli.io.vectors import read_polygon

    write_tiny_model(tmp_path)
    code, out = register(tide=("--tide-model", str(tmp_path), "--tide-model-name", "tiny.json"))
    assert code == 0, out
    rec = json.loads(out)
    c = read_polygon(SAMPLE / "fjord.geojson").centroid
    assert read_polygon(SAMPLE / "fjord.geojson").contains(shapely.Point(c.x, c.y))
    lon, lat = (float(v[0]) for v in to_crs([c.x], [c.y], "EPSG:3413", "EPSG:4326"))
    when = posix(TRUTH["acquisition_time"])
    hours = when + 900.0 * np.arange(100)  # 25 h every 15 min, from the acquisition
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "You will likely lose important projection", UserWarning)
        day = np.asarray(pyTMD.compute.tide_elevations(
            np.array([lon]), np.array([lat]), hours, directory=tmp_path,
            definition_file=tmp_path / "tiny.json", crs=4326, epoch=(1970, 1, 1, 0, 0, 0),
            type="time series", standard="UTC"), float).ravel()
    assert rec["tide_m"] == pytest.approx(day[0], abs=1e-6)
    assert 0.9 < day.max() < 1.1 and -1.1 < day.min() < -0.9
    assert f"{lat:.4f}N, {lon:.4f}E (fjord centroid)" in rec["tide_source"]
    assert "pyTMD model tiny.json" in rec["tide_source"]


def test_a_terminus_config_takes_a_tide_model(tmp_path):
    from melange_cli.config import ConfigError, terminus_config_from_dict

    base = {"id": "t", "fjord": str(SAMPLE / "fjord.geojson"), "seaward": [312165.7, -2577327.0],
            "rock": str(SAMPLE / "rock_segments.geojson"),
            "mosaic": [str(SAMPLE / "mosaic_10m.tif")], "terminus": str(SAMPLE / "terminus.geojson"),
            "geoid_height": 40.0}
    cfg = terminus_config_from_dict({**base, "tide_model": str(tmp_path),
                                     "tide_model_name": "AOTIM-5-2018"}, tmp_path)
    assert (cfg.tide_model, cfg.tide_model_name) == (str(tmp_path), "AOTIM-5-2018")
    with pytest.raises(ConfigError) as err:
        terminus_config_from_dict({**base, "tide_model": str(tmp_path), "tide_height": 0.0}, tmp_path)
    keys = {k for k, _ in err.value.problems}
    assert keys == {"tide", "tide_model"}
