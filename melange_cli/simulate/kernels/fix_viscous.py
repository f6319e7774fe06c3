"""Viscous damping of the bodies (LAMMPS' fix viscous): the water drag and the settling damping.

Drag is linear in velocity, ``-Cw * 2 sqrt(m rho_w g a^2) * f_im * v`` (Cw = fraction of the
critical damping of free heave, f_im = immersed volume fraction); its horizontal part is scaled by
``drag_h`` (1/speedup where the run asks for it), and the same time constant damps rotation
(``a^2 / 6`` times the coefficient).  While depositing, an extra ``m v / tau`` (``settle_rate`` =
1/tau) damps translation and ``I omega / tau`` rotation.
"""

from __future__ import annotations

from numba import njit

from . import _cache
from .params import P_DRAG, P_DRAGH, P_SETTLE

_CACHE = _cache.begin("fix_viscous")


@njit(cache=True, inline="always")
def _drag_coefficient(b, bodies, water, params):
    """Cw x the critical damping of free heave x the immersed fraction of body ``b`` (kg/s)."""
    return params[P_DRAG] * water.cdrag[b] * water.frac[b]


@njit(cache=True, inline="always")
def apply(b, bodies, water, params, load):
    """The force and torque ``load`` (N, N m: a 6-tuple) of body ``b`` with the drag and the
    settling damping added."""
    m = bodies.mass[b]
    c = _drag_coefficient(b, bodies, water, params)
    ct = c * bodies.size[b] * bodies.size[b] / 6.0
    cs = params[P_SETTLE] * m
    cst = params[P_SETTLE] * bodies.inert[b]
    ch = c * params[P_DRAGH]
    vel = bodies.vel
    omg = bodies.omg
    return (
        load[0] - (ch + cs) * vel[b, 0], load[1] - (ch + cs) * vel[b, 1], load[2] - (c + cs) * vel[b, 2],
        load[3] - (ct + cst) * omg[b, 0], load[4] - (ct + cst) * omg[b, 1], load[5] - (ct + cst) * omg[b, 2],
    )  # fmt: skip


@njit(cache=True, inline="always")
def drag_x(b, bodies, water, params):
    """The drag's x-force on body ``b`` (N), as :func:`apply` adds it."""
    return -(_drag_coefficient(b, bodies, water, params) * params[P_DRAGH]) * bodies.vel[b, 0]


_cache.end(_CACHE)
