"""Terminus advance/retreat state around an acquisition date (paper §3.3).

The paper kept a strip when the terminus "kept advancing (or retreating)" within a two-month
window centred on its acquisition date, and discarded it when the terminus alternated.

Rule ``monotonic`` (default, the paper's): take the terminus positions inside the window
(positive = advance), in time order; ignore steps smaller than ``tolerance_m``; the state is
``advance`` if every remaining step is positive, ``retreat`` if every one is negative,
``alternating`` if both signs occur and ``stationary`` if no step exceeds the tolerance. Rule
``net``: the sign of the last minus the first position (beyond ``tolerance_m``), whatever happens
in between. Fewer than ``min_samples`` positions in the window gives ``unknown``. Only
``advance`` and ``retreat`` enter the summaries; every strip stays in the catalog.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import MelangeError

STATES = ("advance", "retreat", "alternating", "stationary", "unknown")
DAY_S = 86400.0


@dataclass(frozen=True)
class State:
    """Terminus state around one date."""

    state: str
    n_samples: int
    change_m: float  # last − first position in the window (m), NaN when unknown
    detail: str


def classify(
    times_s: np.ndarray,
    positions_m: np.ndarray,
    when_s: float,
    window_days: float = 60.0,
    tolerance_m: float = 0.0,
    min_samples: int = 3,
    rule: str = "monotonic",
) -> State:
    """Classify the terminus motion in a window centred on ``when_s`` (POSIX s).

    Parameters
    ----------
    times_s, positions_m : ndarray
        Terminus-position series (POSIX s; m, positive = advance).
    window_days : float
        Full window width (days), centred on the acquisition.
    tolerance_m : float
        Steps (m) at or below this size count as no motion (position noise).
    min_samples : int
        Fewest positions needed in the window.
    rule : {"monotonic", "net"}
        See the module docstring.
    """
    if rule not in ("monotonic", "net"):
        raise MelangeError(f"unknown classification rule {rule!r} (monotonic or net)")
    if window_days <= 0 or tolerance_m < 0 or min_samples < 2:
        raise MelangeError("window must be > 0 days, tolerance >= 0 m and min_samples >= 2")
    t = np.asarray(times_s, float)
    p = np.asarray(positions_m, float)
    half = window_days * DAY_S / 2
    inside = np.isfinite(t) & np.isfinite(p) & (np.abs(t - when_s) <= half)
    order = np.argsort(t[inside], kind="stable")
    pw = p[inside][order]
    n = int(pw.size)
    if n < min_samples:
        return State("unknown", n, float("nan"),
                     f"{n} positions within ±{window_days / 2:g} days (need {min_samples})")
    change = float(pw[-1] - pw[0])
    if rule == "net":
        state = ("advance" if change > tolerance_m else "retreat" if change < -tolerance_m
                 else "stationary")
        return State(state, n, change, f"net {change:+.0f} m over {n} positions")
    steps = np.diff(pw)
    moving = steps[np.abs(steps) > tolerance_m]
    if moving.size == 0:
        state = "stationary"
    elif np.all(moving > 0):
        state = "advance"
    elif np.all(moving < 0):
        state = "retreat"
    else:
        state = "alternating"
    return State(state, n, change,
                 f"{int((moving > 0).sum())} advancing and {int((moving < 0).sum())} retreating "
                 f"steps over {n} positions, net {change:+.0f} m")


def positions_from_lines(lines: list, flowline) -> np.ndarray:
    """Terminus positions (m) along a flowline from terminus lines.

    The position of a line is the distance along ``flowline`` (digitised from upstream to the
    sea, so larger = advanced) of its first crossing with the flowline; NaN if they do not cross.
    """
    out = np.full(len(lines), np.nan)
    for i, line in enumerate(lines):
        hit = line.intersection(flowline)
        if hit.is_empty:
            continue
        pts = [hit] if hit.geom_type == "Point" else list(getattr(hit, "geoms", [hit]))
        out[i] = min(flowline.project(g.centroid) for g in pts)
    return out
