"""Melange thickness and buttressing force with correlated worst-case bounds.

Pure functions, no I/O. Paper Eq. 5 and docs/design.md "Uncertainty: correlated, not stacked":
every bound is taken at the extremes of the *input* ranges (Z0 ± error, rho_i, rho_w, phi0),
with the densities shared between thickness and force, so

    H0  = Z0 / (1 - rho_i / rho_w)
    F/W = 1/2 rho_i (1 - rho_i/rho_w) g phi0 H0**2 = 1/2 g phi0 Z0**2 rho_i rho_w / (rho_w - rho_i)

and H0's own bounds are never propagated into F/W a second time.
"""

from __future__ import annotations

import itertools
from dataclasses import asdict, dataclass

import numpy as np

from ..config import BOUNDS, PHI0, RHO_I, RHO_W, Z0_ERROR_M, G, Ranged, check_ranged
from ..errors import MelangeError


def thickness(z0: np.ndarray | float, rho_i: float, rho_w: float) -> np.ndarray | float:
    """Hydrostatic melange thickness H0 (m) from freeboard ``z0`` (m); densities in kg m-3."""
    return z0 / (1.0 - rho_i / rho_w)


def freeboard(h0: np.ndarray | float, rho_i: float, rho_w: float) -> np.ndarray | float:
    """Freeboard Z0 (m) of melange of thickness ``h0`` (m) in hydrostatic equilibrium."""
    return h0 * (1.0 - rho_i / rho_w)


def force_per_width(
    z0: np.ndarray | float, rho_i: float, rho_w: float, phi0: float, g: float = G
) -> np.ndarray | float:
    """Buttressing force per unit width F/W (N m-1), paper Eq. 5, written in terms of Z0 (m)."""
    return 0.5 * g * phi0 * np.square(z0) * rho_i * rho_w / (rho_w - rho_i)


@dataclass(frozen=True)
class Inputs:
    """Validated inputs of the thickness/force steps, each with its range."""

    z0_m: float
    z0_error_m: float
    rho_i: Ranged
    rho_w: Ranged
    phi0: Ranged

    def z0_range(self) -> tuple[float, float]:
        """Z0 low (clipped at 0) and high (m)."""
        return max(self.z0_m - self.z0_error_m, 0.0), self.z0_m + self.z0_error_m

    def as_dict(self) -> dict:
        return asdict(self)


def make_inputs(
    z0_m: float,
    z0_error_m: float = Z0_ERROR_M,
    rho_i: Ranged = RHO_I,
    rho_w: Ranged = RHO_W,
    phi0: Ranged = PHI0,
) -> Inputs:
    """Check every number and return :class:`Inputs`; raises MelangeError on nonsense.

    Rejects NaN/Inf, values outside the accepted ranges of ``config.BOUNDS`` (Z0, its error,
    the densities and their ranges), rho_i >= rho_w anywhere in the ranges (melange would not
    float), and phi0 outside (0, 1].
    """
    z0 = BOUNDS["z0"].check("Z0", z0_m)
    err = BOUNDS["z0_error"].check("Z0 error", z0_error_m)
    rho_i, rho_w = _checked_densities(rho_i, rho_w)
    for name, v in (("phi0", phi0.value), ("phi0 low", phi0.low), ("phi0 high", phi0.high)):
        BOUNDS["phi0"].check(name, v)
    phi0 = check_ranged("phi0", phi0)
    return Inputs(z0, err, rho_i, rho_w, phi0)


def _checked_densities(rho_i: Ranged, rho_w: Ranged) -> tuple[Ranged, Ranged]:
    """Densities with ranges inside their bounds, ice below sea water over the whole ranges."""
    rho_i = check_ranged("rho_i", rho_i)
    rho_w = check_ranged("rho_w", rho_w)
    if rho_i.high >= rho_w.low:
        raise MelangeError(
            f"ice density must stay below sea-water density: rho_i up to {rho_i.high} "
            f">= rho_w from {rho_w.low} kg/m3"
        )
    for key, r in (("rho_i", rho_i), ("rho_w", rho_w)):
        for name, v in ((key, r.value), (f"{key} low", r.low), (f"{key} high", r.high)):
            BOUNDS[key].check(name, v)
    return rho_i, rho_w


def inputs_from_h0(h0_m: float, **kwargs) -> Inputs:
    """Inputs for a given thickness: Z0 = H0 (1 - rho_i/rho_w) at the central densities."""
    h0 = BOUNDS["h0"].check("H0", h0_m)
    rho_i, rho_w = _checked_densities(kwargs.get("rho_i", RHO_I), kwargs.get("rho_w", RHO_W))
    return make_inputs(float(freeboard(h0, rho_i.value, rho_w.value)), **kwargs)


@dataclass(frozen=True)
class Bounded:
    """A central value and its [low, high] bounds."""

    value: float
    low: float
    high: float


def _interval(fn, inputs: Inputs, use_phi0: bool) -> Bounded:
    """Min/max of a function monotone in each input over the corners of the input box."""
    z0s = inputs.z0_range()
    phis = (inputs.phi0.low, inputs.phi0.high) if use_phi0 else (inputs.phi0.value,)
    corners = np.array(
        list(itertools.product(z0s, (inputs.rho_i.low, inputs.rho_i.high),
                               (inputs.rho_w.low, inputs.rho_w.high), phis))
    )
    vals = fn(*corners.T)
    central = fn(inputs.z0_m, inputs.rho_i.value, inputs.rho_w.value, inputs.phi0.value)
    return Bounded(float(central), float(vals.min()), float(vals.max()))


def _h0_fn(z0, rho_i, rho_w, phi0):
    return thickness(z0, rho_i, rho_w)


def _fw_fn(z0, rho_i, rho_w, phi0):
    return force_per_width(z0, rho_i, rho_w, phi0)


def thickness_bounds(inputs: Inputs) -> Bounded:
    """H0 (m) with worst-case bounds over Z0 ± error and the density ranges."""
    return _interval(_h0_fn, inputs, use_phi0=False)


def force_bounds(
    inputs: Inputs,
    method: str = "interval",
    n_samples: int = 200_000,
    seed: int = 0,
    percentiles: tuple[float, float] = (2.5, 97.5),
) -> Bounded:
    """F/W (N m-1) with bounds.

    ``interval`` (default, the paper's method) evaluates Eq. 5 at the extremes of the input box.
    ``montecarlo`` draws every input from a triangular distribution peaked at its central value
    over its range (Z0 over ± error, clipped at 0) and returns the given percentiles.
    """
    if method == "interval":
        return _interval(_fw_fn, inputs, use_phi0=True)
    if method != "montecarlo":
        raise MelangeError(f"unknown method {method!r} (interval or montecarlo)")
    rng = np.random.default_rng(seed)

    def tri(r: Ranged) -> np.ndarray:
        if r.low == r.high:
            return np.full(n_samples, r.value)
        return rng.triangular(r.low, r.value, r.high, n_samples)

    z0 = tri(Ranged(inputs.z0_m, inputs.z0_m - inputs.z0_error_m, inputs.z0_m + inputs.z0_error_m))
    vals = _fw_fn(np.clip(z0, 0, None), tri(inputs.rho_i), tri(inputs.rho_w), tri(inputs.phi0))
    central = _fw_fn(inputs.z0_m, inputs.rho_i.value, inputs.rho_w.value, inputs.phi0.value)
    lo, hi = np.percentile(vals, percentiles)
    return Bounded(float(central), float(lo), float(hi))
