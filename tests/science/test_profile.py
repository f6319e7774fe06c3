"""Distance from the terminus, the mode profile, Z0 rules and terminus selection."""

from datetime import UTC, datetime

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString, Polygon

from melange_cli.errors import MelangeError
from melange_cli.io.vectors import Feature, read_lines
from melange_cli.science.profile import (
    DEFAULT_MODE,
    HISTOGRAM_BUDGET_BYTES,
    Bins,
    ProfileAccumulator,
    _column_modes,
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



def test_distance_pruned_by_chunks_matches_shapely_on_tiles_of_a_long_line():
    """Pixels in tile order (as the strip path passes them) near a 400-segment line with a
    zero-length segment: the chunks' pruning keeps every segment that can be nearest."""
    xy = np.column_stack([np.linspace(0, 20000, 401), 500 * np.sin(np.linspace(0, 20, 401))])
    xy = np.insert(xy, 200, xy[200], axis=0)
    line = LineString(xy)
    tiles = [np.meshgrid(tx + 4.0 * np.arange(256), ty + 4.0 * np.arange(64))
             for tx in (-3000.0, 9000.0, 19500.0) for ty in (-2500.0, -100.0, 3000.0)]
    x = np.concatenate([gx.ravel() for gx, _ in tiles])
    y = np.concatenate([gy.ravel() for _, gy in tiles])
    d = distance_to_polyline(x, y, segments_of(line))
    ref = shapely.distance(shapely.points(x, y), line)
    np.testing.assert_allclose(d, ref, rtol=0, atol=1e-6)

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


# the paper's binned rule as it was before the sub-bin modes: (dz, Z0, spread, sum of Z(x))
BINNED_GOLDEN = [(0.25, 18.125, 0.05103103630798288, 1079.25),
                 (0.5, 18.25, 0.15590239111558088, 1079.5),
                 (1.0, 18.5, 0.31180478223116176, 1079.0)]


@pytest.mark.parametrize("dz, z0, spread, total", BINNED_GOLDEN)
def test_binned_numbers_unchanged(dz, z0, spread, total):
    d, z = _wedge()
    prof = compute_profile(d, z, Bins(50.0, dz), mode="binned")
    assert prof.mode_rule == "binned"
    assert prof.z0_m == z0
    assert prof.z0_spread_m == pytest.approx(spread, rel=1e-12)
    assert np.isfinite(prof.mode_profile).all() and prof.mode_profile.sum() == total
    assert prof.z0_by_bins[f"dx50_dz{dz:g}"] == z0


def _gaussian_rows(mus, sigma, edges, n=100_000):
    """Expected counts of n draws of N(mu, sigma) in each bin, one row per mu."""
    from scipy.stats import norm

    return n * np.diff(norm.cdf(edges[None, :], np.asarray(mus)[:, None], sigma), axis=1)


@pytest.mark.parametrize("dz", [1.0, 0.5, 0.25, 0.1])
def test_sub_bin_mode_of_a_gaussian(dz):
    edges = np.arange(0.0, 30.0 + dz / 2, dz)
    mus = 15.0 + np.linspace(0, dz, 21)  # the peak anywhere across a bin
    hist = _gaussian_rows(mus, 0.6, edges)
    binned = _column_modes(hist, edges, "binned")
    assert np.abs(binned - mus).max() >= 0.45 * dz  # the bin sets the binned answer
    for mode in ("parabola", "kde"):
        np.testing.assert_allclose(_column_modes(hist, edges, mode), mus, atol=0.01 * dz, rtol=0)


def test_sub_bin_z0_from_points_off_a_bin_centre():
    # exact quantiles of N(18.05, 0.5): the binned rule reads 18.25 (the bin [18, 18.5])
    from scipy.stats import norm

    n = 40_000
    z = 18.05 + 0.5 * norm.ppf((np.arange(n) + 0.5) / n)
    d = np.tile(np.linspace(1, 199, 100), n // 100)
    assert compute_profile(d, z, Bins(50, 0.5), mode="binned").z0_m == 18.25
    for mode in ("parabola", "kde"):
        prof = compute_profile(d, z, Bins(50, 0.5), mode=mode)
        assert prof.mode_rule == mode
        assert prof.z0_m == pytest.approx(18.05, abs=0.01)


@pytest.mark.parametrize("row, expected", [
    ([10, 3, 1, 0, 0], 0.5),      # peak in the first bin: its centre
    ([0, 0, 1, 3, 10], 4.5),      # in the last bin
    ([0, 5, 5, 5, 0], 2.5),       # flat top of three: its middle
    ([1, 5, 5, 1, 0], 2.0),       # flat top of two: the edge between them
    ([0, 0, 7, 0, 0], 2.5),       # a single populated bin
])
def test_sub_bin_edge_cases(row, expected):
    edges = np.arange(6.0)
    hist = np.array([row], np.int64)
    for mode in ("parabola", "kde"):
        assert _column_modes(hist, edges, mode)[0] == pytest.approx(expected, abs=1e-9), mode


def test_separate_equal_peaks():
    edges = np.arange(6.0)
    hist = np.array([[5, 0, 5, 0, 0]])
    assert _column_modes(hist, edges, "parabola")[0] == 0.5  # the first, like the binned rule
    assert _column_modes(hist, edges, "kde")[0] == pytest.approx(1.5)  # the kernel merges them


def test_sub_bin_with_one_empty_neighbour_stays_in_its_bin():
    edges = np.arange(6.0)
    z = _column_modes(np.array([[0, 8, 4, 1, 0]]), edges, "parabola")[0]
    assert 1.5 < z < 2.0  # pulled towards the fuller neighbour, raw counts (no log of 0)


@pytest.mark.parametrize("mode", ["binned", "parabola", "kde"])
def test_min_count_masks_sparse_columns(mode):
    rng = np.random.default_rng(3)
    d = np.r_[rng.uniform(0, 50, 500), [75.0, 76.0, 77.0]]  # 3 points in the second bin
    z = np.r_[rng.normal(10, 0.5, 500), [9.0, 9.0, 9.0]]
    prof = compute_profile(d, z, Bins(50, 0.5), mode=mode, min_count=5)
    assert np.isfinite(prof.mode_profile[0]) and np.isnan(prof.mode_profile[1])
    assert prof.counts[1] == 3


def test_sub_bin_modes_do_not_depend_on_the_bin():
    d, z = _wedge()
    for mode in ("parabola", "kde"):
        z0s = [compute_profile(d, z, Bins(50.0, dz), mode=mode).z0_m for dz in (0.25, 0.5, 1.0)]
        assert np.ptp(z0s) < 0.06, (mode, z0s)


def test_default_mode_is_kde():
    d, z = _wedge(50_000)
    prof = compute_profile(d, z, Bins(50.0, 0.5))
    assert DEFAULT_MODE == "kde" and prof.mode_rule == "kde"
    assert prof.z0_m == compute_profile(d, z, Bins(50.0, 0.5), mode="kde").z0_m


def test_unknown_mode():
    d, z = _wedge(1000)
    with pytest.raises(MelangeError, match="unknown mode rule 'median'"):
        compute_profile(d, z, Bins(50, 0.5), mode="median")


def test_memory_budget_refuses_with_the_number():
    need = Bins(1e-3, 0.5).memory_bytes(15_000.0)
    assert need == 2 * 8 * 30_000_004 * 164  # the int64 counts at (dx/2, dz/2) and a temporary
    assert HISTOGRAM_BUDGET_BYTES == 2**30
    with pytest.raises(MelangeError, match=r"need 73\.3 GiB of histogram \(budget 1 GiB\)") as exc:
        ProfileAccumulator(Bins(1e-3, 0.5), 15_000.0)  # refused before anything is allocated
    assert "0.001 m × 0.5 m over 15 km" in str(exc.value) and "--dx or --dz" in str(exc.value)
    with pytest.raises(MelangeError, match="GiB of histogram"):
        ProfileAccumulator(Bins(1e-300, 0.5), 15_000.0)  # beyond any integer size
    d, z = _wedge(1000)
    # small: the kde smoothing's copies (1.25 x the counts) outweigh adding's temporary
    with pytest.raises(MelangeError, match=r"need 0\.638 MiB of histogram \(budget 0\.25 MiB\)"):
        compute_profile(d, z, Bins(50, 0.5), memory_budget_bytes=2**18)  # 2.55 x 8 B x 200 x 164
    acc = ProfileAccumulator(Bins(0.5, 0.1), 3000.0, memory_budget_bytes=need)
    assert Bins(0.5, 0.1).memory_bytes(3000.0) >= 2 * acc.fine.nbytes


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


def _dated_lines(*dates):
    return [Feature(LineString([(900 + 10 * i, -10), (900 + 10 * i, 1010)]), {"date": d, "id": i})
            for i, d in enumerate(dates)]


def test_select_terminus_date_only_lines_by_calendar_day():
    # a strip dated by its name (12:00) and lines of consecutive days: no tie, its own day wins
    lines = _dated_lines("2018-06-27", "2018-06-28")
    f, rule = select_terminus(lines, FJORD, datetime(2018, 6, 27, 12, tzinfo=UTC))
    assert f.properties["id"] == 0 and rule == "nearest date 2018-06-27 (0.0 days)"
    f, _ = select_terminus(lines, FJORD, datetime(2018, 6, 28, 23, 30, tzinfo=UTC))
    assert f.properties["id"] == 1  # 30 min from the next day's 00:00, but on the 28th
    # date fields read from a file come back as midnight times: still date-only
    lines = _dated_lines("2018-06-27T00:00:00", "2018-06-28T00:00:00")
    f, _ = select_terminus(lines, FJORD, datetime(2018, 6, 28, 18, tzinfo=UTC))
    assert f.properties["id"] == 1


def test_select_terminus_equal_distances_resolve_to_the_earlier_line():
    lines = _dated_lines("2018-06-28", "2018-06-26")
    f, rule = select_terminus(lines, FJORD, datetime(2018, 6, 27, tzinfo=UTC))
    assert f.properties["id"] == 1 and "as near as 2018-06-28: the earlier" in rule
    # timed lines 4 h either side: the one on the acquisition's own day
    lines = _dated_lines("2019-06-14T22:00:00Z", "2019-06-15T06:00:00Z")
    f, rule = select_terminus(lines, FJORD, datetime(2019, 6, 15, 2, tzinfo=UTC))
    assert f.properties["id"] == 1 and "own day" in rule


def test_select_terminus_refuses_two_lines_of_the_same_day():
    lines = _dated_lines("2018-06-26", "2018-06-28", "2018-06-28")
    with pytest.raises(MelangeError, match="2 terminus lines share the nearest date 2018-06-28"):
        select_terminus(lines, FJORD, datetime(2018, 6, 28, 12, tzinfo=UTC))
    f, _ = select_terminus(lines, FJORD, datetime(2018, 6, 26, 12, tzinfo=UTC))
    assert f.properties["id"] == 0  # the tie elsewhere does not matter


def test_measures_shapefile_many_features(realdata):
    shp = real(realdata, "terminus/measures_nsidc0642_2018_2019/termini_2018_2019_v02.0.shp")
    lines = read_lines(shp)
    assert len(lines) == 239
    fjord = shapely.box(307000, -2582000, 313000, -2573000)  # Helheim front, EPSG:3413
    f, rule = select_terminus(lines, fjord, datetime(2019, 3, 1, tzinfo=UTC))
    assert f.properties["Glacier_ID"] == 175
    assert f.properties["SourceDate"] == "2019-02-07"


def test_a_terminus_with_repeated_end_vertices_is_extended():
    from shapely.geometry import LineString, Polygon

    from melange_cli.science.profile import seaward_region

    fjord = Polygon([(0, 0), (1000, 0), (1000, 400), (0, 400)])
    line = LineString([(500, 100), (500, 200), (500, 300), (500, 300)])  # last vertex repeated
    region, inside = seaward_region(fjord, line, (900, 200))
    assert abs(region.area - 500 * 400) < 1.0 and inside.length > 0
