"""Advance/retreat classification on synthetic series with known answers."""

import numpy as np
import pytest
from shapely.geometry import LineString

from melange_cli.errors import MelangeError
from melange_cli.science.classify import classify, positions_from_lines

DAY = 86400.0
T = np.arange(0, 365) * DAY  # daily positions over a year


def state(pos, when_day, **kw):
    return classify(T, pos, when_day * DAY, **kw).state


def test_steady_advance_and_retreat():
    seasonal = np.where(T / DAY < 180, T / DAY * 5.0, 900 - (T / DAY - 180) * 8.0)
    assert state(seasonal, 90) == "advance"
    assert state(seasonal, 270) == "retreat"
    assert state(seasonal, 180) == "alternating"  # the turn lies inside the window


def test_window_width_matters():
    seasonal = np.where(T / DAY < 180, T / DAY * 5.0, 900 - (T / DAY - 180) * 8.0)
    assert state(seasonal, 165, window_days=60) == "alternating"
    assert state(seasonal, 165, window_days=20) == "advance"


def test_noise_tolerance():
    rng = np.random.default_rng(0)
    noisy = T / DAY * 5.0 + rng.normal(0, 3, T.size)  # 5 m/day advance, 3 m noise
    assert state(noisy, 100) == "alternating"
    assert state(noisy, 100, tolerance_m=4 * 3.0) in ("advance",)


def test_calving_event_makes_alternating():
    pos = T / DAY * 5.0
    pos[200:] -= 1200.0  # a 1.2 km calving retreat on day 200
    assert state(pos, 190) == "alternating"
    assert state(pos, 190, rule="net") == "retreat"
    assert state(pos, 100, rule="net") == "advance"


def test_stationary_and_unknown():
    assert state(np.zeros(T.size), 100, tolerance_m=1.0) == "stationary"
    sparse_t = np.array([0.0, 100 * DAY])
    st = classify(sparse_t, np.array([0.0, 50.0]), 50 * DAY)
    assert st.state == "unknown" and st.n_samples == 0
    assert np.isnan(st.change_m)


def test_bad_rule():
    with pytest.raises(MelangeError, match="unknown classification rule"):
        classify(T, T, 0.0, rule="vote")


def test_positions_from_lines():
    flow = LineString([(0, 0), (10_000, 0)])  # upstream → sea
    lines = [LineString([(x, -500), (x + 100, 500)]) for x in (3000, 3400, 2800)]
    lines.append(LineString([(0, 5000), (100, 6000)]))  # misses the flowline
    pos = positions_from_lines(lines, flow)
    np.testing.assert_allclose(pos[:3], [3050, 3450, 2850])
    assert np.isnan(pos[3])
