"""Vector helpers and the contact law that every pair and wall contact shares.

Hertz normal force ``Fn = 4/3 E* sqrt(R* d) d`` with tangent stiffness ``kn = 2 E* sqrt(R* d)``;
viscous dashpot ``cn = 2 beta sqrt(m* kn)`` (beta = critical damping ratio, PFC's Hertz model);
Mindlin tangential spring ``kt = 8 G* sqrt(R* d)`` with the same dashpot law and a Coulomb cap
``|Ft| <= mu Fn`` (LAMMPS gran/hertz/history style: on sliding the spring is reset so that it carries
exactly the capped force).  The normal force is never attractive.  The law comes in float64 (walls,
true cubes) and float32 (sphere pairs: LAMMPS' GPU and KOKKOS packages' "mixed" precision).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import _cache
from .specialise import specialise

_CACHE = _cache.begin("contact")

# the step's kernels let LLVM fuse a*b + c into one FMA instruction (rounding differs from separate
# multiply and add; results stay reproducible): 7-10 % off the pair kernel, measured
FMA = {"contract"}


@njit(cache=True, inline="always")
def cross3(ax, ay, az, bx, by, bz):
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


@njit(cache=True, inline="always")
def rotate_vector(q, vx, vy, vz):
    """Rotate a vector by the unit quaternion q = (w, x, y, z)."""
    w, ux, uy, uz = q[0], q[1], q[2], q[3]
    tx, ty, tz = cross3(ux, uy, uz, vx, vy, vz)
    tx *= 2.0
    ty *= 2.0
    tz *= 2.0
    cx, cy, cz = cross3(ux, uy, uz, tx, ty, tz)
    return vx + w * tx + cx, vy + w * ty + cy, vz + w * tz + cz


def _contact_law(nx, ny, nz, delta, rstar, mstar, vrx, vry, vrz, x0, x1, x2, estar, ktc, cnc, ctc, mu, dt):
    """Force on body i of one Hertz-Mindlin contact, in the precision ``F`` of the copy.

    ``n`` points from i towards the other body, ``delta`` > 0 is the overlap (m), ``vr`` the
    velocity of i relative to the other at the contact point (m/s), ``x`` the tangential spring (m).
    ``ktc = 8 G*``, ``cnc = 2 beta sqrt(2 E*)`` and ``ctc = 2 beta sqrt(8 G*)`` are the per-call
    constants of ``kt = ktc sqrt(R* d)``, ``cn = 2 beta sqrt(m* kn) = cnc sqrt(m* sqrt(R* d))`` and
    the same for ``ct``.  Returns the force (N) on i, the normal force magnitude, the elastic normal
    energy (J) and the change of the spring (m), which the caller adds to the spring it keeps in
    float64: a spring held in float32 would drop a slow shear's increments (below 6e-8 of its
    length).  Written without branches (selects only), so that a loop over a block of contacts
    vectorizes.
    """
    sq = math.sqrt(rstar * delta)
    root = math.sqrt(mstar * sq)  # dashpots: sqrt(m* k) = sqrt(2 E*) or sqrt(8 G*) times this
    vn = vrx * nx + vry * ny + vrz * nz  # > 0: approaching
    fn = F(4.0 / 3.0) * estar * sq * delta + cnc * root * vn
    fn = fn if fn > F(0.0) else F(0.0)
    # tangential relative velocity
    vtx = vrx - vn * nx
    vty = vry - vn * ny
    vtz = vrz - vn * nz
    # rotate the stored spring into the current tangent plane, keeping its length: p = x - (x.n) n,
    # scaled by s = |x| / |p| = sqrt(1 + t), t = (x.n)^2 / |p|^2; s - 1 = t / (1 + s) keeps the
    # change exact where the rotation is tiny
    dn = x0 * nx + x1 * ny + x2 * nz
    p0 = x0 - dn * nx
    p1 = x1 - dn * ny
    p2 = x2 - dn * nz
    new2 = p0 * p0 + p1 * p1 + p2 * p2
    t = dn * dn / new2 if new2 > F(0.0) else F(0.0)
    sm1 = t / (F(1.0) + math.sqrt(F(1.0) + t))
    d0 = -dn * nx + sm1 * p0 + vtx * dt
    d1 = -dn * ny + sm1 * p1 + vty * dt
    d2 = -dn * nz + sm1 * p2 + vtz * dt
    kt = ktc * sq
    ct = ctc * root
    ftx = -kt * (x0 + d0) - ct * vtx
    fty = -kt * (x1 + d1) - ct * vty
    ftz = -kt * (x2 + d2) - ct * vtz
    ft2 = ftx * ftx + fty * fty + ftz * ftz
    cap = mu * fn
    slide = ft2 > cap * cap  # sliding: cap the force and reset the spring to carry exactly the cap
    s = cap / math.sqrt(ft2) if slide else F(1.0)
    ftx *= s
    fty *= s
    ftz *= s
    reset = slide & (kt > F(0.0))
    ikt = F(1.0) / kt if reset else F(0.0)
    d0 = -(ftx + ct * vtx) * ikt - x0 if reset else d0
    d1 = -(fty + ct * vty) * ikt - x1 if reset else d1
    d2 = -(ftz + ct * vtz) * ikt - x2 if reset else d2
    energy = F(8.0 / 15.0) * estar * sq * delta * delta
    return -fn * nx + ftx, -fn * ny + fty, -fn * nz + ftz, fn, energy, d0, d1, d2


F = np.float64  # the precision of _contact_law's constants; each copy below binds its own
# float64 for walls and true cubes; float32 for the sphere pairs, whose blocks then vectorize twice as
# wide (positions, the springs and the force sums stay float64)
contact_force = njit(cache=True, inline="always")(_contact_law)
contact_force32 = njit(cache=True, inline="always")(specialise(_contact_law, "contact_force32", F=np.float32))


@njit(cache=True, inline="always")
def add_load(a, i, fx, fy, fz, tx, ty, tz):
    """Add a force (N) and a torque (N m) to row ``i`` of a buffer ``a (M, 6)`` of them."""
    a[i, 0] += fx
    a[i, 1] += fy
    a[i, 2] += fz
    a[i, 3] += tx
    a[i, 4] += ty
    a[i, 5] += tz


@njit(cache=True, inline="always")
def contact_coefficients(estar, gstar, beta):
    """Per-call constants of :func:`contact_force`: ``8 G*``, ``2 beta sqrt(2 E*)``, ``2 beta sqrt(8 G*)``."""
    return 8.0 * gstar, 2.0 * beta * math.sqrt(2.0 * estar), 2.0 * beta * math.sqrt(8.0 * gstar)


_cache.end(_CACHE)
