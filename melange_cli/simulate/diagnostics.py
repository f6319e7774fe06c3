"""Melange diagnostics of a DEM state (paper §3.5): thickness H(x), H0, packing density phi(x), phi0.

These run at the sampling cadence, not inside the time step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numba import njit, prange

from .. import jitcache

_CACHE = jitcache.begin("diagnostics", Path(__file__))


@njit(parallel=True, cache=True)
def cylinder_thickness(x, y, top, bot, radius):
    """Thickness (m) at every iceberg: in a vertical cylinder of ``radius`` (m) around its centre,
    the highest iceberg top minus the lowest iceberg bottom (paper §3.5, radius 80 m)."""
    n = x.size
    out = np.zeros(n)
    if n == 0:
        return out
    x0 = x.min()
    y0 = y.min()
    nx = int((x.max() - x0) / radius) + 1
    ny = int((y.max() - y0) / radius) + 1
    cell = np.empty(n, np.int64)
    counts = np.zeros(nx * ny + 1, np.int64)
    for i in range(n):
        c = int((y[i] - y0) / radius) * nx + int((x[i] - x0) / radius)
        cell[i] = c
        counts[c + 1] += 1
    for c in range(nx * ny):
        counts[c + 1] += counts[c]
    fill = counts[:-1].copy()
    idx = np.empty(n, np.int64)
    for i in range(n):
        idx[fill[cell[i]]] = i
        fill[cell[i]] += 1
    r2 = radius * radius
    for i in prange(n):
        cx = int((x[i] - x0) / radius)
        cy = int((y[i] - y0) / radius)
        hi = top[i]
        lo = bot[i]
        for yy in range(max(cy - 1, 0), min(cy + 1, ny - 1) + 1):
            for xx in range(max(cx - 1, 0), min(cx + 1, nx - 1) + 1):
                c = yy * nx + xx
                for q in range(counts[c], counts[c + 1]):
                    j = idx[q]
                    dx = x[j] - x[i]
                    dy = y[j] - y[i]
                    if dx * dx + dy * dy <= r2:
                        hi = max(hi, top[j])
                        lo = min(lo, bot[j])
        out[i] = hi - lo
    return out


jitcache.end(_CACHE)


@dataclass
class Diagnostics:
    """One sample of the melange state.

    Attributes
    ----------
    H0, H0_min, H0_max : float
        Mean, min and max cylinder thickness (m) of icebergs within ``near`` m of the terminus.
    phi0 : float
        Packing density at the terminus: mean of phi(x) over the first three intervals.
    length : float
        Melange length (m): 99th percentile of the distance of iceberg centres from the terminus.
    x_edges : ndarray
        Interval edges (m from the terminus) of H(x) and phi(x).
    H_x, phi_x, u_x : ndarray
        Mean thickness (m), packing density and mean along-fjord speed (m/s) per interval
        (NaN where empty).
    """

    H0: float
    H0_min: float
    H0_max: float
    phi0: float
    length: float
    x_edges: np.ndarray
    H_x: np.ndarray
    phi_x: np.ndarray
    u_x: np.ndarray


def melange_profile(
    pos, vel, size, half_height, x_t, width, *, dx=67.0, nbins=150, radius=80.0, near=200.0
) -> Diagnostics:
    """Thickness and packing-density profiles from the terminus seaward (paper §3.5).

    Parameters
    ----------
    pos, vel : (N, 3) arrays
        Iceberg centres (m) and velocities (m/s).
    size : (N,) array
        Cube sides (m); an iceberg's volume is a^3.
    half_height : (N,) array
        Vertical half-extent of each iceberg (m), for the tops and bottoms capping the cylinders.
    x_t : float
        Terminus position (m).
    width : float
        Fjord width W (m).
    dx : float
        Interval of phi(x) (m, paper 67).
    nbins : int
        Number of intervals.
    radius : float
        Sampling cylinder radius (m, paper 80).
    near : float
        H0 is averaged over icebergs within this distance of the terminus (m, paper 200).
    """
    xr = pos[:, 0] - x_t
    thick = cylinder_thickness(
        pos[:, 0].copy(), pos[:, 1].copy(), pos[:, 2] + half_height, pos[:, 2] - half_height, radius
    )
    sel = xr < near
    if np.any(sel):
        h0, h0min, h0max = float(thick[sel].mean()), float(thick[sel].min()), float(thick[sel].max())
    else:
        h0 = h0min = h0max = float("nan")
    edges = np.arange(nbins + 1) * dx
    k = np.floor(xr / dx).astype(np.int64)
    ok = (k >= 0) & (k < nbins)
    cnt = np.bincount(k[ok], minlength=nbins)
    hsum = np.bincount(k[ok], weights=thick[ok], minlength=nbins)
    vsum = np.bincount(k[ok], weights=size[ok] ** 3, minlength=nbins)
    usum = np.bincount(k[ok], weights=vel[ok, 0], minlength=nbins)
    with np.errstate(invalid="ignore", divide="ignore"):
        hx = np.where(cnt > 0, hsum / cnt, np.nan)
        phix = np.where(cnt > 0, vsum / (hx * width * dx), np.nan)
        ux = np.where(cnt > 0, usum / cnt, np.nan)
    first = phix[:3]
    phi0 = float(np.mean(first[np.isfinite(first)])) if np.any(np.isfinite(first)) else float("nan")
    length = float(np.percentile(xr, 99)) if xr.size else float("nan")
    return Diagnostics(h0, h0min, h0max, phi0, length, edges, hx, phix, ux)


def eq5_force(phi0: float, h0: float, rho_i: float = 910.0, rho_w: float = 1028.0, g: float = 9.81) -> float:
    """Paper Eq. 5, F/W = 1/2 rho_i (1 - rho_i/rho_w) g phi0 H0^2 (N/m)."""
    return 0.5 * rho_i * (1.0 - rho_i / rho_w) * g * phi0 * h0 * h0


def inertial_number(strain_rate: float, d: float, pressure: float, rho_i: float) -> float:
    """I = gamma_dot d / sqrt(P / rho) (dimensionless); NaN for non-positive pressure."""
    if not pressure > 0:
        return float("nan")
    return strain_rate * d / math.sqrt(pressure / rho_i)


def side_wall_stress_ratio(
    x_edges, h_x, phi_x, side_force: float, mu_wall: float, rho_i: float = 910.0, rho_w: float = 1028.0,
    g: float = 9.81,
) -> tuple[float, float]:  # fmt: skip
    """Lateral stress ratio K of the side walls and the glaciostatic force integral along the fjord.

    Both walls' friction on a melange sliding along them is ``2 mu_wall K I``, with
    ``I = integral of Eq. 5 (phi(x), H(x)) dx`` (N): K is the walls' normal stress over the
    glaciostatic (isotropic) stress that Eq. 5 assumes.  So at the terminus
    ``F/W / Eq. 5 = (F/F_side) K 2 mu_wall (I / Eq. 5(phi0, H0)) / W``.

    Parameters
    ----------
    x_edges : (n + 1,) bin edges along the fjord (m); h_x, phi_x : (n,) thickness (m) and packing
        density per bin, NaN where no ice; side_force : x-force magnitude of both side walls (N);
        mu_wall : particle-wall friction coefficient.

    Returns
    -------
    K (dimensionless; NaN without ice or wall friction) and I (N).
    """
    dx = np.diff(np.asarray(x_edges, float))
    phi = np.nan_to_num(np.asarray(phi_x, float))
    f5 = eq5_force(phi, np.nan_to_num(np.asarray(h_x, float)), rho_i, rho_w, g)
    integral = float(np.sum(f5 * dx))
    if not (integral > 0 and mu_wall > 0):
        return float("nan"), integral
    return abs(side_force) / (2.0 * mu_wall * integral), integral


def glaciostatic_force(x, z, net_weight, x_t: float, width: float, zone: float = 200.0) -> float:
    """Eq. 5 evaluated on the particles: the glaciostatic force per width near the terminus (N/m).

    ``sum(w_i z_i) / (zone width)`` over the icebergs with ``x_t <= x < x_t + zone``, where
    ``w_i`` = weight - buoyancy (N) and ``z_i`` the height of the centre above sea level (m).  For
    floating columns (sum of w = 0) this is the depth integral of the vertical stress, the force an
    isotropic stress state (the fluid-like state Eq. 5 assumes) would put on the terminus; for a
    layer of uniform packing phi and thickness H it is exactly 1/2 rho_i (1 - rho_i/rho_w) g phi H^2,
    without the choices of H0 and phi0, up to the waterline layer's own moment, of relative size
    (a/H)^2 for icebergs of size a.  The model applies weight and buoyancy at each iceberg's centre,
    so an iceberg floating alone carries no glaciostatic stress to its neighbours and adds nothing:
    G is the stress the icebergs pass on to each other and to the terminus.  The measured F/W over
    it is the terminus's lateral stress ratio.  NaN where no iceberg is in the zone.
    """
    x = np.asarray(x, float)
    sel = (x >= x_t) & (x < x_t + zone)
    if not sel.any():
        return float("nan")
    return float(np.sum(np.asarray(net_weight, float)[sel] * np.asarray(z, float)[sel]) / (zone * width))


def overlap_distribution(overlaps) -> dict:
    """Median, 95th percentile and largest of the contact overlaps (fractions of the contact radius)
    and the number of contacts; NaN (and 0) without contacts.

    In the soft regime (Table 1's E = 2.6 MPa) a thick pile's spheres overlap by a sizeable part of
    their radius, and phi from iceberg volumes counts the overlapped ice twice: these numbers say by
    how much to read phi0 down.
    """
    ov = np.asarray(overlaps, float)
    ov = ov[ov > 0]
    if ov.size == 0:
        return {"median": float("nan"), "p95": float("nan"), "max": float("nan"), "n": 0}
    return {
        "median": float(np.median(ov)),
        "p95": float(np.percentile(ov, 95)),
        "max": float(ov.max()),
        "n": int(ov.size),
    }
