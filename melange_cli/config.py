"""Physical constants with their plausible ranges (paper §1.6, §3.3; DESIGN.md)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from .errors import MelangeError

G = 9.81  # m s-2


@dataclass(frozen=True)
class Ranged:
    """A central value with a plausible [low, high] range."""

    value: float
    low: float
    high: float

    def as_dict(self) -> dict:
        return asdict(self)


RHO_I = Ranged(910.0, 870.0, 920.0)  # kg m-3, iceberg density
RHO_W = Ranged(1028.0, 1020.0, 1029.0)  # kg m-3, sea-water density
PHI0 = Ranged(0.9, 0.64, 1.0)  # melange packing density at the terminus
Z0_ERROR_M = 1.06  # m, registered ArcticDEM strip vertical accuracy (paper §3.3)
ICEBERG_MAX_M = 30.0  # m, freeboards above this are icebergs, not melange
SEA_LEVEL_BIN_M = 0.25  # m, histogram bin for the sea-level check


def check_finite(name: str, value: float, *, positive: bool = False) -> float:
    """Return ``value`` as float, raising MelangeError if it is NaN/Inf (or not > 0)."""
    value = float(value)
    if not math.isfinite(value):
        raise MelangeError(f"{name} must be a finite number, got {value}")
    if positive and value <= 0:
        raise MelangeError(f"{name} must be positive, got {value}")
    return value


def check_ranged(name: str, r: Ranged, *, positive: bool = True) -> Ranged:
    """Validate that low <= value <= high, all finite (and positive)."""
    v = check_finite(name, r.value, positive=positive)
    lo = check_finite(f"{name} low", r.low, positive=positive)
    hi = check_finite(f"{name} high", r.high, positive=positive)
    if not lo <= v <= hi:
        raise MelangeError(f"{name} range [{lo}, {hi}] does not contain its value {v}")
    return Ranged(v, lo, hi)
