"""Registration science: offsets along segments, robust spread, tide, geoid, sea-level check."""

import numpy as np
import pandas as pd
import pytest
from pyproj import Transformer
from shapely.geometry import LineString

from melange_cli.errors import MelangeError
from melange_cli.io.tables import read_tide_csv
from melange_cli.pipeline.corrections import geoid_grid
from melange_cli.science.register import (
    estimate_offset,
    nmad,
    sample_points,
    sea_level_check,
    tide_at,
)
from tests.conftest import real


def test_nmad_of_normal():
    x = np.random.default_rng(0).normal(3, 2, 200_000)
    assert nmad(x) == pytest.approx(2, rel=0.01)


def test_sample_points_spacing():
    lines = [LineString([(0, 0), (100, 0)]), LineString([(0, 0), (0, 50)])]
    x, y, idx = sample_points(lines, 2.0)
    assert (idx == 0).sum() == 51 and (idx == 1).sum() == 26
    assert np.allclose(np.diff(x[idx == 0]), 2.0)


def test_offset_recovered_with_noise_and_holes():
    rng = np.random.default_rng(1)
    n = 3000
    idx = np.repeat([0, 1, 2], n // 3)
    mosaic = rng.uniform(100, 900, n)
    strip = mosaic - 1.37 + rng.normal(0, 0.5, n)
    strip[rng.random(n) < 0.1] = np.nan
    mosaic[:300] = np.nan
    off = estimate_offset(strip, mosaic, idx, ["a", "b", "c"])
    assert off.offset_m == pytest.approx(1.37, abs=0.05)
    assert off.offset_std_m == pytest.approx(0.5, rel=0.1)
    assert off.offset_nmad_m == pytest.approx(0.5, rel=0.1)
    assert off.n_samples == int(np.isfinite(strip - mosaic).sum())
    assert [s.used for s in off.segments] == [True, True, True]
    med = estimate_offset(strip, mosaic, idx, ["a", "b", "c"], stat="median")
    assert med.offset_m == pytest.approx(1.37, abs=0.05)


def test_offset_segment_with_too_few_samples_is_not_used():
    idx = np.repeat([0, 1], 100)
    strip = np.zeros(200)
    mosaic = np.ones(200)
    strip[100:195] = np.nan  # segment b keeps 5 samples
    mosaic[195:] = 50.0
    off = estimate_offset(strip, mosaic, idx, ["a", "b"])
    assert off.offset_m == pytest.approx(1.0) and not off.segments[1].used


def test_offset_too_few_samples_fails():
    idx = np.zeros(100, int)
    strip = np.full(100, np.nan)
    with pytest.raises(MelangeError, match="too few valid"):
        estimate_offset(strip, np.ones(100), idx, ["a"])


def test_tide_interpolation_and_coverage():
    t = np.arange(0, 10 * 3600, 3600.0)
    v = np.sin(t / 3600)
    assert tide_at(t, v, 5400.0) == pytest.approx((np.sin(1) + np.sin(2)) / 2)
    with pytest.raises(MelangeError, match="does not cover"):
        tide_at(t, v, 11 * 3600.0)
    with pytest.raises(MelangeError, match="gap"):
        tide_at(np.array([0.0, 86400.0]), np.zeros(2), 43200.0)


def test_sea_level_check():
    rng = np.random.default_rng(2)
    water = rng.normal(0.0, 0.05, 10_000)
    assert sea_level_check(water).ok
    assert not sea_level_check(water - 1.0).ok
    melange = np.concatenate([water, rng.normal(12, 0.3, 50_000)])
    c = sea_level_check(melange)
    assert c.ok and c.peak_m == pytest.approx(12, abs=0.25)


def test_helheim_tide_series(realdata, tmp_path):
    """The real TMD prediction at Helheim, converted to the CSV form."""
    out = real(realdata, "tide/helheim_shahin/helheim_tides.out")
    rows = [ln.split() for ln in out.read_text().splitlines() if ln[:2].isdigit() and "-" in ln[:7]]
    df = pd.DataFrame({"time": pd.to_datetime([f"{a} {b}" for a, b, _ in rows],
                                              format="%d-%b-%Y %H:%M:%S", utc=True),
                       "tide_m": [float(c) for *_, c in rows]})
    assert len(df) == 75912
    df["time"] = df["time"].dt.strftime("%Y-%m-%dT%H:%M:%SZ")
    csv = tmp_path / "helheim_tide.csv"
    df.to_csv(csv, index=False)
    secs, vals = read_tide_csv(csv)
    when = pd.Timestamp("2019-11-30T12:30:00Z").timestamp()
    # the file's clock drifts (…11:59:59, 12:59:59): weight by the actual sample times
    i = int(np.searchsorted(secs, when))
    w = (when - secs[i - 1]) / (secs[i] - secs[i - 1])
    assert tide_at(secs, vals, when) == pytest.approx((1 - w) * vals[i - 1] + w * vals[i])
    assert vals[i - 1] == pytest.approx(0.4555) and vals[i] == pytest.approx(-0.1514)
    assert 1.0 < np.ptp(vals) < 5.0  # a few metres of range in Sermilik fjord
    with pytest.raises(MelangeError, match="does not cover"):
        tide_at(secs, vals, pd.Timestamp("2024-01-01T00:00:00Z").timestamp())


@pytest.mark.parametrize(
    "name, expected",
    [("EGM2008_geoid_h_greenland_2.5min.tif", 49.59),
     ("EGM2008_geoid_h_greenland_2.5min.nc", 49.59),
     ("EGM96_geoid_greenland_5min.tif", None)],
)
def test_real_geoid_grids_at_helheim(realdata, name, expected):
    path = real(realdata, f"geoid/{name}")
    x, y = Transformer.from_crs(4326, 3413, always_xy=True).transform(-38.2, 66.35)
    grid, _ = geoid_grid((x - 2000, y - 2000, x + 2000, y + 2000), str(path), None)
    n = float(grid.bilinear(np.array([x]), np.array([y]))[0])
    if expected is not None:
        assert n == pytest.approx(expected, abs=0.05)
    else:
        assert 48.5 < n < 51.5  # EGM96 differs from EGM2008 by decimetres here


def test_geoid_grid_not_covering(realdata):
    path = real(realdata, "geoid/EGM2008_geoid_h_greenland_2.5min.tif")
    with pytest.raises(MelangeError, match="does not cover"):
        geoid_grid((-3.0e6, -3.0e6, -2.99e6, -2.99e6), str(path), None)  # south of 59 N
