"""Distance from the terminus, the mode profile, Z0 rules and terminus selection."""

from datetime import UTC, datetime

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString, Polygon

from melange_cli.errors import MelangeError
from melange_cli.io.vectors import Feature, read_lines
from melange_cli.profile import (
    Bins,
    compute_profile,
    distance_to_polyline,
    seaward_region,
    segments_of,
    select_terminus,
)
from tests.conftest import real


def test_distance_matches_shapely_exactly():
    rng = np.random.default_rng(0)
    line = LineString(np.column_stack([np.linspace(0, 4000, 17), 300 * np.sin(np.linspace(0, 3, 17))]))
    x = rng.uniform(-2000, 6000, 20000)
    y = rng.uniform(-3000, 3000, 20000)
    d = distance_to_polyline(x, y, segments_of(line))
    ref = shapely.distance(shapely.points(x, y), line)
    np.testing.assert_allclose(d, ref, rtol=0, atol=1e-6)


def test_distance_multilinestring():
    ml = shapely.MultiLineString([[(0, 0), (10, 0)], [(20, 0), (30, 0)]])
    d = distance_to_polyline(np.array([15.0, 5.0]), np.array([0.0, 3.0]), segments_of(ml))
    np.testing.assert_allclose(d, [5.0, 3.0])


def _wedge(n=400_000, z0=18.3, lam=4000.0, seed=1):
    rng = np.random.default_rng(seed)
    d = rng.uniform(0, 5000, n)
    z = 0.8 + (z0 - 0.8) * np.exp(-d / lam) + rng.normal(0, 0.5, n)
    bergs = rng.random(n) < 0.12
    z[bergs] += rng.uniform(2, 40, bergs.sum())  # small bergs and some above 30 m
    return d, z


@pytest.mark.parametrize("dz", [0.25, 0.5, 1.0])
def test_z0_max_rule_within_one_bin(dz):
    d, z = _wedge()
    prof = compute_profile(d, z, Bins(50.0, dz))
    assert abs(prof.z0_m - 18.3) <= dz
    assert 0 <= prof.z0_spread_m < 0.5
    assert len(prof.z0_by_bins) == 9
    assert prof.density.sum() == prof.n_points
    assert np.all(z[(z <= 30)].size == prof.n_points)
    # profile decays seaward
    assert np.nanmean(prof.mode_profile[:5]) > np.nanmean(prof.mode_profile[-5:]) + 5


def test_coarsened_histograms_equal_direct_histograms():
    d, z = _wedge(50_000)
    prof = compute_profile(d, z, Bins(40.0, 0.5), z_min_m=-10.0)
    keep = (z <= 30) & (z >= -10)
    h, _, _ = np.histogram2d(d[keep], z[keep], bins=[prof.distance_edges, prof.elevation_edges])
    np.testing.assert_array_equal(h.astype(int), prof.density)


def test_z0_mean_rule():
    d, z = _wedge(100_000)
    prof = compute_profile(d, z, Bins(50, 0.5), z0_rule="mean", z0_within_m=1000)
    keep = (d < 1000) & (z <= 30) & (z >= -10)
    assert prof.z0_m == pytest.approx(z[keep].mean())
    assert prof.z0_spread_m == pytest.approx(z[keep].std() / np.sqrt(keep.sum()))


def test_icebergs_excluded():
    d, z = _wedge(100_000)
    z[:5000] = 45.0
    prof = compute_profile(d, z, Bins(50, 0.5))
    above = prof.elevation_edges[:-1] >= 30.0
    assert prof.density[:, above].sum() == 0
    assert prof.n_points == int(((z <= 30) & (z >= -10)).sum())


@pytest.mark.parametrize(
    "kwargs, msg",
    [
        (dict(bins=Bins(0, 0.5)), "positive"),
        (dict(bins=Bins(50, 0.5), z0_within_m=-5), "positive"),
        (dict(bins=Bins(50, 0.5), z0_rule="median"), "unknown Z0 rule"),
    ],
)
def test_bad_parameters(kwargs, msg):
    d, z = _wedge(1000)
    with pytest.raises(MelangeError, match=msg):
        compute_profile(d, z, **kwargs)


def test_no_points_near_terminus():
    d = np.linspace(500, 3000, 1000)
    with pytest.raises(MelangeError, match="within 200 m"):
        compute_profile(d, np.ones_like(d), Bins(50, 0.5))


FJORD = Polygon([(0, 0), (5000, 0), (5000, 1000), (0, 1000)])


def test_seaward_region_and_wrong_side():
    term = LineString([(1000, -100), (1200, 1100)])
    region, inside = seaward_region(FJORD, term, (3000, 500))
    assert region.contains(shapely.Point(3000, 500)) and not region.contains(shapely.Point(500, 500))
    assert inside.length == pytest.approx(np.hypot(200 * 1000 / 1200, 1000), rel=1e-6)
    with pytest.raises(MelangeError, match="outside the fjord"):
        seaward_region(FJORD, term, (3000, 2000))
    with pytest.raises(MelangeError, match="outside the fjord polygon"):
        seaward_region(FJORD, LineString([(8000, 0), (8000, 1000)]), (3000, 500))


def test_short_terminus_is_extended():
    term = LineString([(1000, 50), (1000, 950)])  # stops 50 m short of both walls
    region, _ = seaward_region(FJORD, term, (3000, 500))
    assert region.area == pytest.approx(4000 * 1000)


def test_select_terminus_by_date_and_where():
    lines = [Feature(LineString([(x, -10), (x, 1010)]), {"date": d, "id": i})
             for i, (x, d) in enumerate([(900, "2019-04-01"), (1000, "2019-06-10"), (1200, "2019-08-20")])]
    lines.append(Feature(LineString([(9000, 0), (9000, 1000)]), {"date": "2019-06-15", "id": 9}))
    f, rule = select_terminus(lines, FJORD, datetime(2019, 6, 15, tzinfo=UTC))
    assert f.properties["id"] == 1 and "2019-06-10" in rule
    f, _ = select_terminus(lines, FJORD, None, "id=2")
    assert f.properties["id"] == 2
    with pytest.raises(MelangeError, match="acquisition time is unknown"):
        select_terminus(lines, FJORD, None)
    with pytest.raises(MelangeError, match="0 terminus lines"):
        select_terminus(lines, FJORD, None, "id=9")


def test_measures_shapefile_many_features(realdata):
    shp = real(realdata, "terminus/measures_nsidc0642_2018_2019/termini_2018_2019_v02.0.shp")
    lines = read_lines(shp)
    assert len(lines) == 239
    fjord = shapely.box(307000, -2582000, 313000, -2573000)  # Helheim front, EPSG:3413
    f, rule = select_terminus(lines, fjord, datetime(2019, 3, 1, tzinfo=UTC))
    assert f.properties["Glacier_ID"] == 175
    assert f.properties["SourceDate"] == "2019-02-07"
