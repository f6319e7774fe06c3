"""science.fjord on arrays with a known answer: a rectangular fjord between rock walls, a
glacier cliff at one end, open sea at the other."""

import numpy as np
import pytest

from melange_cli.errors import MelangeError
from melange_cli.science.dates import feature_date, feature_when
from melange_cli.science.fjord import find_fjord, mask_polygon, route_distance, slope_deg

CELL = 10.0


def toy(glacier: bool = True, width: int = 40, length: int = 200):
    """Heights (m) on 10 m cells: rock walls rising steeply from 5 m, a fjord `width` cells wide
    and `length` long of mélange (2-8 m, bergs to 25 m) and water, a 70 m glacier at column 0."""
    ny, nx = width + 40, length + 20
    z = np.zeros((ny, nx))
    r = np.arange(ny)[:, None]
    beyond = np.maximum(np.maximum(20 - r, r - (20 + width - 1)), 0) * CELL  # m beyond a shore
    z = np.where(beyond > 0, 5.0 + 0.5 * beyond, 0.0) + 0 * z
    z[20:20 + width, 10:60] = 6.0  # mélange near the glacier
    z[30:34, 30:34] = 25.0  # a berg: steep, filled as a hole
    if glacier:
        z[20:20 + width, :10] = 70.0
    return z


def test_the_fjord_between_rock_and_glacier_is_found():
    z = toy()
    f = find_fjord(z, CELL, (40, 100), iceberg_max=30.0, radius_m=50_000)
    truth = np.zeros_like(z, bool)
    truth[20:60, 10:] = True
    assert (f.mask & truth).sum() / truth.sum() > 0.9  # the cells beside a sheer wall are steep
    assert (f.mask & ~truth).sum() / f.mask.sum() < 0.02  # no rock
    assert f.mask[31, 31]  # the berg is inside (a filled hole)
    assert f.cliff[:, 9].sum() >= 35 and not f.cliff[:, 11:].any()  # the ice front at column 9
    assert f.seaward_rc[1] > 180  # the far end from the glacier
    assert f.cliff_distance_m == pytest.approx(900, abs=60)  # column 100 to the cliff at 9-10
    assert f.mean_width_m == pytest.approx(400, rel=0.1) and f.confidence > 0.9
    assert f.polygon_mask[40, 0] and not f.polygon_mask[5, 0]  # glacier reach, not rock


def test_the_radius_cuts_along_the_water():
    f = find_fjord(toy(), CELL, (40, 150), iceberg_max=30.0, radius_m=1500)
    cols = np.nonzero(f.mask.any(axis=0))[0]
    assert cols.min() >= 10 and cols.max() <= 150 + 150 + 6


def test_refusals():
    z = toy()
    with pytest.raises(MelangeError, match="on land or on the glacier"):
        find_fjord(z, CELL, (40, 3), 30.0, 10_000)  # on the glacier
    with pytest.raises(MelangeError, match="on land or on the glacier"):
        find_fjord(z, CELL, (2, 100), 30.0, 10_000)  # high on the wall
    with pytest.raises(MelangeError, match="no glacier front"):
        find_fjord(toy(glacier=False), CELL, (40, 100), 30.0, 50_000)
    z[35:45, 95:105] = np.nan
    with pytest.raises(MelangeError, match="no data"):
        find_fjord(z, CELL, (40, 100), 30.0, 10_000)


def test_route_distance_counts_diagonals_and_stops_at_walls():
    passable = np.ones((5, 5), bool)
    passable[:, 2] = False
    passable[4, 2] = True  # one gap at the bottom
    src = np.zeros_like(passable)
    src[0, 0] = True
    d = route_distance(passable, src, 1.0)
    assert d[0, 1] == 1.0 and d[1, 1] == pytest.approx(np.sqrt(2))
    assert np.isinf(d[0, 2]) and d[0, 4] == pytest.approx(4 + 4 * np.sqrt(2))  # via the gap


def test_slope_and_polygon():
    z = np.add.outer(np.zeros(5), np.arange(5) * 10.0)  # 10 m rise per 10 m cell: 45°
    assert np.allclose(slope_deg(z, 10.0), 45.0)
    from rasterio.transform import from_origin

    m = np.zeros((10, 10), bool)
    m[2:8, 3:9] = True
    poly = mask_polygon(m, from_origin(0, 100, 10, 10))
    assert poly.area == pytest.approx(36 * 100)


def test_feature_dates():
    assert feature_date({"date": "2019-06-15T14:00:00Z"}).hour == 14
    when, date_only = feature_when({"SourceDate": "2019-06-15"})
    assert date_only and when.day == 15
    assert feature_when({"name": "x"}) is None
