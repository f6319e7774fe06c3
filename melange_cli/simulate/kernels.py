"""Compiled (numba) kernels of the DEM time step.

Everything that loops over particles ("bodies"), contact spheres ("sub-spheres") or contacts lives
here; the Python driver only calls these kernels once per step.  Units are SI throughout (m, s, kg,
N, Pa).

Data layout
-----------
Bodies (N): ``pos (N,3)``, ``vel (N,3)``, ``omg (N,3)`` (angular velocity, world frame), ``quat (N,4)``
(w, x, y, z), ``mass (N)``, ``inert (N)`` (cube inertia is isotropic, I = m a^2/6, so there is no
gyroscopic term), ``size (N)`` (cube side a).

Sub-spheres (M): the contact geometry.  In sphere mode there is one sphere per body (M = N, the
volume-equivalent radius); in clump mode each cube carries ``n^3`` (n = 2) or ``n^3 - (n-2)^3`` (n >= 3,
surface only) spheres of radius a/(2n).  ``sbody (M)`` is the owning body, ``soff (M,3)`` the offset
in the body frame, ``srad (M)`` the radius, ``spos (M,3)`` the world position.  Sub-spheres of a body
are contiguous: ``bstart (N+1)``.  In box mode (true cubes) the lists hold one bounding sphere per
body (M = N, radius sqrt(3) a/2) and the contacts are oriented boxes (:mod:`.boxgeom`), with the
body axes in ``rot (N,3,3)``.

Pairs (K): a half neighbour list (i < j, different bodies) in CSR form ``rowptr (M+1)``, ``pj (K)``
with rows sorted, plus ``pi (K)``.  The tangential spring ``hist (K,3)`` travels with a pair across
rebuilds.  Pair forces are summed onto both spheres in per-thread buffers ``acc (T, M, 6)``.

Walls: terminus (plane x = x_t, normal +x, moving at V), end wall (x = x_e, normal -x, removable),
side walls y = 0 and y = W, floor z = -D, and for rugged walls a lattice of cuboid bulges on both
side walls.  Wall tangential springs live in ``whist (M, NWALL, 3)``; bulge springs in
``bhist (M, NBSLOT, 3)`` keyed by bulge id ``bid (M, NBSLOT)``.

Contact law (per contact, identical for pairs and walls)
--------------------------------------------------------
Hertz normal force ``Fn = 4/3 E* sqrt(R* d) d`` with tangent stiffness ``kn = 2 E* sqrt(R* d)``;
viscous dashpot ``cn = 2 beta sqrt(m* kn)`` (beta = critical damping ratio, PFC's Hertz model);
Mindlin tangential spring ``kt = 8 G* sqrt(R* d)`` with the same dashpot law and a Coulomb cap
``|Ft| <= mu Fn`` (LAMMPS gran/hertz/history style: on sliding the spring is reset so that it carries
exactly the capped force).  The normal force is never attractive.
"""

from __future__ import annotations

import math
from pathlib import Path
from types import FunctionType

import numpy as np
from llvmlite import ir
from numba import njit, prange, types
from numba.core import cgutils
from numba.extending import intrinsic

from .. import jitcache
from .boxgeom import box_box, box_box_inline, box_plane, hertz_overlap, patch_damping, quat_matrix

# numba checks only a kernel's own file for changes, so an edit of boxgeom.py alone would leave these
# kernels running the boxgeom they were compiled with: their cache is keyed by both files.
_HERE = Path(__file__).parent
_CACHE = jitcache.begin("kernels", _HERE / "kernels.py", _HERE / "boxgeom.py")

BOX = False  # the templates' contact mode (true cubes); each specialisation binds its own (_specialise)

# ---------------------------------------------------------------- parameter vector indices
P_DT = 0
P_ESTAR = 1  # particle-particle effective modulus E* (Pa)
P_GSTAR = 2  # particle-particle effective shear modulus G* (Pa)
P_ESTAR_W = 3  # particle-wall (rigid wall)
P_GSTAR_W = 4
P_BETA = 5  # critical damping ratio of the contact dashpots
P_MU_P = 6
P_MU_W = 7
P_GX = 8  # gravity vector (m/s2)
P_GY = 9
P_GZ = 10
P_RHOW = 11  # sea-water density (kg/m3)
P_G = 12  # |g| used by buoyancy (m/s2)
P_XT = 13  # terminus position x (m)
P_VT = 14  # terminus velocity (m/s)
P_XE = 15  # end wall position x (m)
P_ENDON = 16  # 1: end wall present
P_WIDTH = 17  # fjord width W (m); side walls at y = 0 and y = W
P_ZFLOOR = 18  # floor height (m, negative)
P_RUGGED = 19  # 1: bulges on the side walls
P_BSIZE = 20  # bulge side a_r (m) in x and z
P_BTHICK = 21  # bulge thickness h_r (m) in y
P_BSPACE = 22  # bulge spacing d_r (m) in x and z
P_BX0 = 23  # x of the first bulge centre (m)
P_BZ0 = 24  # z of a bulge-row centre (m)
P_SETTLE = 25  # 1/tau of the extra settling damping (1/s), 0 = off
P_TERMON = 26  # 1: terminus wall present
P_SIDEON = 27  # 1: side walls present
P_FLOORON = 28  # 1: floor present
P_DRAG = 29  # drag multiplier (0 = off, 1 = on)
P_BXMAX = 30  # bulges exist for centre x <= this (m)
P_BZMIN = 31  # bulges exist for centre z in [BZMIN, BZMAX] (m)
P_BZMAX = 32
P_BCLEAR = 33  # a bulge is dropped once its upstream face is closer than this to the terminus (m)
P_DRAGH = 34  # factor on the horizontal drag (1/speedup while pushing; heave drag unchanged)
P_LOCAL = 35  # local (non-viscous) damping coefficient alpha, 0 = off
NPARAM = 36

# the step's kernels let LLVM fuse a*b + c into one FMA instruction (rounding differs from separate
# multiply and add; results stay reproducible): 7-10 % off the pair kernel, measured
FMA = {"contract"}

NWALL = 5  # wall slots: 0 terminus, 1 end wall, 2 side y=0, 3 side y=W, 4 floor
BULGE_SIDE_KEY = 100_000_000  # bulge ids: side * BULGE_SIDE_KEY + column * 1000 + (row + 500)
NBSLOT = 4  # bulge contact slots per sub-sphere or box (_old_ids / _old_springs read the four as tuples)


# ---------------------------------------------------------------- small helpers
@njit(cache=True, inline="always")
def _cross(ax, ay, az, bx, by, bz):
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


@njit(cache=True, inline="always")
def _rotate(q, vx, vy, vz):
    """Rotate a vector by the unit quaternion q = (w, x, y, z)."""
    w, ux, uy, uz = q[0], q[1], q[2], q[3]
    tx, ty, tz = _cross(ux, uy, uz, vx, vy, vz)
    tx *= 2.0
    ty *= 2.0
    tz *= 2.0
    cx, cy, cz = _cross(ux, uy, uz, tx, ty, tz)
    return vx + w * tx + cx, vy + w * ty + cy, vz + w * tz + cz


@njit(cache=True, inline="always")
def _contact(nx, ny, nz, delta, rstar, mstar, vrx, vry, vrz, x0, x1, x2, estar, ktc, cnc, ctc, mu, dt):
    """Force on body i of one Hertz-Mindlin contact.

    ``n`` points from i towards the other body, ``delta`` > 0 is the overlap (m), ``vr`` the
    velocity of i relative to the other at the contact point (m/s), ``x`` the tangential spring (m).
    ``ktc = 8 G*``, ``cnc = 2 beta sqrt(2 E*)`` and ``ctc = 2 beta sqrt(8 G*)`` are the per-call
    constants of ``kt = ktc sqrt(R* d)``, ``cn = 2 beta sqrt(m* kn) = cnc sqrt(m* sqrt(R* d))`` and
    the same for ``ct``.  Returns the force (N) on i, the normal force magnitude, the elastic normal
    energy (J) and the updated spring.  Written without branches (selects only), so that a loop over
    a block of contacts vectorizes.
    """
    sq = math.sqrt(rstar * delta)
    root = math.sqrt(mstar * sq)  # dashpots: sqrt(m* k) = sqrt(2 E*) or sqrt(8 G*) times this
    vn = vrx * nx + vry * ny + vrz * nz  # > 0: approaching
    fn = 4.0 / 3.0 * estar * sq * delta + cnc * root * vn
    fn = fn if fn > 0.0 else 0.0
    # tangential relative velocity
    vtx = vrx - vn * nx
    vty = vry - vn * ny
    vtz = vrz - vn * nz
    # rotate the stored spring into the current tangent plane, keeping its length
    old2 = x0 * x0 + x1 * x1 + x2 * x2
    dn = x0 * nx + x1 * ny + x2 * nz
    x0 -= dn * nx
    x1 -= dn * ny
    x2 -= dn * nz
    new2 = x0 * x0 + x1 * x1 + x2 * x2
    s = math.sqrt(old2 / new2) if new2 > 0.0 else 1.0
    x0 = x0 * s + vtx * dt
    x1 = x1 * s + vty * dt
    x2 = x2 * s + vtz * dt
    kt = ktc * sq
    ct = ctc * root
    ftx = -kt * x0 - ct * vtx
    fty = -kt * x1 - ct * vty
    ftz = -kt * x2 - ct * vtz
    ft2 = ftx * ftx + fty * fty + ftz * ftz
    cap = mu * fn
    slide = ft2 > cap * cap  # sliding: cap the force and reset the spring to carry exactly the cap
    s = cap / math.sqrt(ft2) if slide else 1.0
    ftx *= s
    fty *= s
    ftz *= s
    reset = slide & (kt > 0.0)
    ikt = 1.0 / kt if reset else 0.0
    x0 = -(ftx + ct * vtx) * ikt if reset else x0
    x1 = -(fty + ct * vty) * ikt if reset else x1
    x2 = -(ftz + ct * vtz) * ikt if reset else x2
    energy = 8.0 / 15.0 * estar * sq * delta * delta
    return -fn * nx + ftx, -fn * ny + fty, -fn * nz + ftz, fn, energy, x0, x1, x2


@njit(cache=True, inline="always")
def _coefficients(estar, gstar, beta):
    """Per-call constants of :func:`_contact`: ``8 G*``, ``2 beta sqrt(2 E*)``, ``2 beta sqrt(8 G*)``."""
    return 8.0 * gstar, 2.0 * beta * math.sqrt(2.0 * estar), 2.0 * beta * math.sqrt(8.0 * gstar)


# ---------------------------------------------------------------- geometry of the contact spheres
@njit(parallel=True, cache=True)
def update_subspheres(pos, quat, sbody, soff, spos):
    """World positions of the clump spheres from the body pose."""
    for s in prange(sbody.shape[0]):
        b = sbody[s]
        rx, ry, rz = _rotate(quat[b], soff[s, 0], soff[s, 1], soff[s, 2])
        spos[s, 0] = pos[b, 0] + rx
        spos[s, 1] = pos[b, 1] + ry
        spos[s, 2] = pos[b, 2] + rz


@njit(parallel=True, cache=True)
def displacement_top2(spos, spos0, d2):
    """The two largest displacements (m) of contact spheres since the last neighbour build."""
    m = spos.shape[0]
    for s in prange(m):
        dx = spos[s, 0] - spos0[s, 0]
        dy = spos[s, 1] - spos0[s, 1]
        dz = spos[s, 2] - spos0[s, 2]
        d2[s] = dx * dx + dy * dy + dz * dz
    a = 0.0
    b = 0.0
    for s in range(m):
        v = d2[s]
        if v > a:
            b = a
            a = v
        elif v > b:
            b = v
    return math.sqrt(a), math.sqrt(b)


# ---------------------------------------------------------------- neighbour list
@njit(cache=True)
def bin_cells(spos, lo, h, dims):
    """Counting sort of the contact spheres into cubic cells of side h (m)."""
    m = spos.shape[0]
    nx, ny, nz = dims[0], dims[1], dims[2]
    ncell = nx * ny * nz
    cell_of = np.empty(m, np.int64)
    counts = np.zeros(ncell + 1, np.int64)
    for s in range(m):
        cx = min(max(int((spos[s, 0] - lo[0]) / h), 0), nx - 1)
        cy = min(max(int((spos[s, 1] - lo[1]) / h), 0), ny - 1)
        cz = min(max(int((spos[s, 2] - lo[2]) / h), 0), nz - 1)
        c = (cz * ny + cy) * nx + cx
        cell_of[s] = c
        counts[c + 1] += 1
    for c in range(ncell):
        counts[c + 1] += counts[c]
    fill = counts[:-1].copy()
    idx = np.empty(m, np.int64)
    for s in range(m):
        c = cell_of[s]
        idx[fill[c]] = s
        fill[c] += 1
    return counts, idx


@njit(parallel=True, cache=True)
def _pair_search(spos, srad, sbody, cstart, cidx, lo, h, dims, skin, offset, lowj, highj, fill):
    """Count (fill=False) or write (fill=True) the pairs each sphere finds.

    A pair is found once, by its larger sphere (ties: the higher index), which searches the cells
    within ``2 r_i + skin``.  With cells sized for the smallest sphere, the many small spheres look
    at 27 cells and only the few large ones reach further, so any size ratio costs little.  Sphere i
    writes its pairs, as (lower, higher) index, from ``offset[i]``.
    """
    m = spos.shape[0]
    nx, ny, nz = dims[0], dims[1], dims[2]
    counts = np.zeros(m, np.int64)
    for i in prange(m):
        xi = spos[i, 0]
        yi = spos[i, 1]
        zi = spos[i, 2]
        ri = srad[i]
        bi = sbody[i]
        k = int(math.ceil((2.0 * ri + skin) / h))
        cx = min(max(int((xi - lo[0]) / h), 0), nx - 1)
        cy = min(max(int((yi - lo[1]) / h), 0), ny - 1)
        cz = min(max(int((zi - lo[2]) / h), 0), nz - 1)
        n = 0
        base = offset[i] if fill else 0
        for zz in range(max(cz - k, 0), min(cz + k, nz - 1) + 1):
            for yy in range(max(cy - k, 0), min(cy + k, ny - 1) + 1):
                for xx in range(max(cx - k, 0), min(cx + k, nx - 1) + 1):
                    c = (zz * ny + yy) * nx + xx
                    for q in range(cstart[c], cstart[c + 1]):
                        j = cidx[q]
                        rj = srad[j]
                        if rj > ri or (rj == ri and j >= i) or sbody[j] == bi:
                            continue
                        dx = spos[j, 0] - xi
                        dy = spos[j, 1] - yi
                        dz = spos[j, 2] - zi
                        cut = ri + rj + skin
                        if dx * dx + dy * dy + dz * dz < cut * cut:
                            if fill:
                                lowj[base + n] = min(i, j)
                                highj[base + n] = max(i, j)
                            n += 1
        counts[i] = n
    return counts


@njit(parallel=True, cache=True)
def _sort_rows(rowptr, pj):
    """Insertion sort of each CSR row (rows are short)."""
    for i in prange(rowptr.shape[0] - 1):
        for a in range(rowptr[i] + 1, rowptr[i + 1]):
            v = pj[a]
            b = a - 1
            while b >= rowptr[i] and pj[b] > v:
                pj[b + 1] = pj[b]
                b -= 1
            pj[b + 1] = v


@njit(cache=True)
def build_pairs(spos, srad, sbody, h, skin, max_cells):
    """Build the CSR half neighbour list (pairs within r_i + r_j + skin), rows sorted.

    Returns ``rowptr, pj, pi, ncell``.
    """
    m = spos.shape[0]
    lo = np.empty(3)
    hi = np.empty(3)
    for d in range(3):
        lo[d] = spos[0, d]
        hi[d] = spos[0, d]
    for s in range(m):
        for d in range(3):
            v = spos[s, d]
            if v < lo[d]:
                lo[d] = v
            if v > hi[d]:
                hi[d] = v
    dims = np.empty(3, np.int64)
    while True:
        for d in range(3):
            dims[d] = int((hi[d] - lo[d]) / h) + 1
        if dims[0] * dims[1] * dims[2] <= max_cells:
            break
        h *= 1.25
    cstart, cidx = bin_cells(spos, lo, h, dims)
    none = np.zeros(1, np.int64)
    counts = _pair_search(spos, srad, sbody, cstart, cidx, lo, h, dims, skin, none, none, none, False)
    offset = np.zeros(m + 1, np.int64)
    for s in range(m):
        offset[s + 1] = offset[s] + counts[s]
    k = offset[m]
    lowj = np.empty(k, np.int64)
    highj = np.empty(k, np.int64)
    _pair_search(spos, srad, sbody, cstart, cidx, lo, h, dims, skin, offset, lowj, highj, True)
    # counting sort by the lower index into CSR rows
    rowptr = np.zeros(m + 1, np.int64)
    for q in range(k):
        rowptr[lowj[q] + 1] += 1
    for s in range(m):
        rowptr[s + 1] += rowptr[s]
    fill = rowptr[:-1].copy()
    pj = np.empty(k, np.int32)  # int32 halves the index traffic of the pair kernel
    pi = np.empty(k, np.int32)
    for q in range(k):
        i = lowj[q]
        pj[fill[i]] = highj[q]
        pi[fill[i]] = i
        fill[i] += 1
    _sort_rows(rowptr, pj)
    return rowptr, pj, pi, dims[0] * dims[1] * dims[2]


@njit(parallel=True, cache=True)
def remap_history(old_rowptr, old_pj, old_hist, rowptr, pj, spos, srad, hist):
    """Carry the tangential springs of surviving pairs into a new list.

    Returns the number of "dangerous" pairs: pairs in contact now that the old list did not hold
    (a contact the old list could have missed).
    """
    m = rowptr.shape[0] - 1
    danger = np.zeros(m, np.int64)
    for i in prange(m):
        a0 = old_rowptr[i]
        a1 = old_rowptr[i + 1]
        for q in range(rowptr[i], rowptr[i + 1]):
            j = pj[q]
            lo = a0
            hi = a1
            found = -1
            while lo < hi:
                mid = (lo + hi) // 2
                v = old_pj[mid]
                if v < j:
                    lo = mid + 1
                elif v > j:
                    hi = mid
                else:
                    found = mid
                    break
            if found >= 0:
                hist[q, 0] = old_hist[found, 0]
                hist[q, 1] = old_hist[found, 1]
                hist[q, 2] = old_hist[found, 2]
            else:
                hist[q, 0] = 0.0
                hist[q, 1] = 0.0
                hist[q, 2] = 0.0
                dx = spos[j, 0] - spos[i, 0]
                dy = spos[j, 1] - spos[i, 1]
                dz = spos[j, 2] - spos[i, 2]
                r = srad[i] + srad[j]
                if dx * dx + dy * dy + dz * dz < r * r:
                    danger[i] += 1
    return danger.sum()


# ---------------------------------------------------------------- forces
PAIR_BLOCK = 128  # pairs gathered into contiguous rows, so that the contact math vectorizes


@njit(cache=True, inline="always")
def _block_contacts(n, D, R, LA, V, W, MS, H, OUT, estar, ktc, cnc, ctc, mu, dt):
    """Contact law on a gathered block of ``n`` pairs (one pair per column; see :func:`pair_forces`)."""
    for q in range(n):
        dx = D[0, q]
        dy = D[1, q]
        dz = D[2, q]
        ri = R[0, q]
        rj = R[1, q]
        rs = ri + rj
        d2 = dx * dx + dy * dy + dz * dz
        dist = math.sqrt(d2)
        touch = (dist < rs) & (d2 > 0.0)
        delta = rs - dist if touch else 0.0
        inv = 1.0 / dist if touch else 0.0
        nx = dx * inv
        ny = dy * inv
        nz = dz * inv
        arm = ri - 0.5 * delta
        # lever arms of the contact point from the two body centres
        rix = LA[0, q] + nx * arm
        riy = LA[1, q] + ny * arm
        riz = LA[2, q] + nz * arm
        rjx = LA[3, q] - dx + nx * arm
        rjy = LA[4, q] - dy + ny * arm
        rjz = LA[5, q] - dz + nz * arm
        wix, wiy, wiz = _cross(W[0, q], W[1, q], W[2, q], rix, riy, riz)
        wjx, wjy, wjz = _cross(W[3, q], W[4, q], W[5, q], rjx, rjy, rjz)
        fx, fy, fz, fn, en, x0, x1, x2 = _contact(
            nx, ny, nz, delta, ri * rj / rs, MS[q],
            V[0, q] + wix - wjx, V[1, q] + wiy - wjy, V[2, q] + wiz - wjz,
            H[0, q], H[1, q], H[2, q], estar, ktc, cnc, ctc, mu, dt,
        )  # fmt: skip
        H[0, q] = x0 if touch else 0.0
        H[1, q] = x1 if touch else 0.0
        H[2, q] = x2 if touch else 0.0
        OUT[0, q] = fx
        OUT[1, q] = fy
        OUT[2, q] = fz
        OUT[3, q], OUT[4, q], OUT[5, q] = _cross(rix, riy, riz, fx, fy, fz)
        OUT[6, q], OUT[7, q], OUT[8, q] = _cross(rjx, rjy, rjz, fx, fy, fz)
        OUT[9, q] = delta / min(ri, rj)
        OUT[10, q] = en
        OUT[11, q] = 1.0 if touch else 0.0


@njit(parallel=True, cache=True, error_model="numpy", fastmath=FMA)
def pair_forces(pi, pj, spos, srad, sbody, pos, vel, omg, mass, hist, params, acc, stats):
    """Contact forces of every pair, summed onto both contact spheres (Newton's third law).

    The pairs are split into ``acc.shape[0]`` contiguous chunks, one per thread; chunk ``t`` adds
    force (N) and torque about the body centre (N m) into its own ``acc[t, sphere, 0:6]``, so there
    are no write races; :func:`body_forces_spheres` adds the chunks up and clears them.  Within a chunk, the
    touching pairs are gathered in blocks of :data:`PAIR_BLOCK` into contiguous rows, the contact
    law runs on the block (vectorized), and the forces are scattered back.  ``stats[t]`` receives
    the chunk's largest overlap / smaller radius, elastic energy (J) and number of touching pairs.
    The result is reproducible for a given thread count.
    """
    dt = params[P_DT]
    estar = params[P_ESTAR]
    ktc, cnc, ctc = _coefficients(estar, params[P_GSTAR], params[P_BETA])
    mu = params[P_MU_P]
    nchunk = acc.shape[0]
    npair = pi.shape[0]
    nb = PAIR_BLOCK
    single = spos.shape[0] == pos.shape[0]  # sphere mode (or 1-sphere clumps): sbody is the identity
    for t in prange(nchunk):
        a = acc[t]  # zero on entry: body_forces clears it as it reads it
        D = np.empty((3, nb))
        R = np.empty((2, nb))
        LA = np.zeros((6, nb))  # sphere centres from their body centres (lever arms)
        V = np.empty((3, nb))
        W = np.empty((6, nb))
        MS = np.empty(nb)
        H = np.empty((3, nb))
        OUT = np.empty((12, nb))
        omax = 0.0
        energy = 0.0
        touching = 0.0
        KK = np.empty(nb, np.int64)
        k1 = npair * (t + 1) // nchunk
        k = npair * t // nchunk
        while k < k1:
            n = 0
            while k < k1 and n < nb:  # gather the touching pairs; a pair out of touch loses its spring
                i = pi[k]
                j = pj[k]
                dx = spos[j, 0] - spos[i, 0]
                dy = spos[j, 1] - spos[i, 1]
                dz = spos[j, 2] - spos[i, 2]
                d2 = dx * dx + dy * dy + dz * dz
                rs = srad[i] + srad[j]
                if d2 >= rs * rs or d2 == 0.0:
                    hist[k, 0] = 0.0
                    hist[k, 1] = 0.0
                    hist[k, 2] = 0.0
                    k += 1
                    continue
                q = n
                KK[q] = k
                if single:  # one sphere per body, at its centre: no lever arms to gather
                    bi = i
                    bj = j
                else:
                    bi = sbody[i]
                    bj = sbody[j]
                    for d in range(3):
                        LA[d, q] = spos[i, d] - pos[bi, d]
                        LA[3 + d, q] = spos[j, d] - pos[bj, d]
                D[0, q] = dx
                D[1, q] = dy
                D[2, q] = dz
                for d in range(3):
                    V[d, q] = vel[bi, d] - vel[bj, d]
                    W[d, q] = omg[bi, d]
                    W[3 + d, q] = omg[bj, d]
                    H[d, q] = hist[k, d]
                R[0, q] = srad[i]
                R[1, q] = srad[j]
                MS[q] = mass[bi] * mass[bj] / (mass[bi] + mass[bj])
                n += 1
                k += 1
            if n == 0:
                continue
            _block_contacts(n, D, R, LA, V, W, MS, H, OUT, estar, ktc, cnc, ctc, mu, dt)
            # scatter; rows are sorted by i, so the i side is summed in registers along a run of
            # pairs and stored once per run
            i = pi[KK[0]]
            f0 = f1 = f2 = t0 = t1 = t2 = 0.0
            for q in range(n):
                kq = KK[q]
                if pi[kq] != i:
                    a[i, 0] += f0
                    a[i, 1] += f1
                    a[i, 2] += f2
                    a[i, 3] += t0
                    a[i, 4] += t1
                    a[i, 5] += t2
                    f0 = f1 = f2 = t0 = t1 = t2 = 0.0
                    i = pi[kq]
                j = pj[kq]
                f0 += OUT[0, q]
                f1 += OUT[1, q]
                f2 += OUT[2, q]
                t0 += OUT[3, q]
                t1 += OUT[4, q]
                t2 += OUT[5, q]
                for d in range(3):
                    hist[kq, d] = H[d, q]
                    a[j, d] -= OUT[d, q]
                    a[j, 3 + d] -= OUT[6 + d, q]
                omax = max(omax, OUT[9, q])
                energy += OUT[10, q]
                touching += OUT[11, q]
            a[i, 0] += f0
            a[i, 1] += f1
            a[i, 2] += f2
            a[i, 3] += t0
            a[i, 4] += t1
            a[i, 5] += t2
        stats[t, 0] = omax
        stats[t, 1] = energy
        stats[t, 2] = touching


@njit(parallel=True, cache=True)
def box_frames(quat, rot):
    """Rotation matrices (columns = body axes, world frame) of every body, for box contacts."""
    for b in prange(quat.shape[0]):
        quat_matrix(quat[b], rot[b])


@njit(parallel=True, cache=True, error_model="numpy", fastmath=FMA)
def box_pair_forces(pi, pj, pos, rot, size, vel, omg, mass, hist, params, acc, stats):
    """Contact forces of every pair of oriented boxes (true cubes, ``shape = "box"``).

    The lists hold bodies (their bounding spheres); a pair whose bounding spheres overlap is tested
    with :func:`.boxgeom.box_box`.  The contact law is :func:`_contact` at the contact point, with
    the Hertz radius ``R* = r_i r_j / (r_i + r_j)`` of the cubes' inscribed spheres (r = a/2).
    Forces and torques go to ``acc`` per chunk as in :func:`pair_forces`; ``stats`` receives the
    largest overlap / smaller inscribed radius, the elastic energy (J) and the touching pairs.
    """
    nchunk = acc.shape[0]
    for t in prange(nchunk):
        _box_pair_chunk(t, nchunk, pi, pj, pos, rot, size, vel, omg, mass, hist, params, acc[t], stats)


@njit(cache=True, error_model="numpy", fastmath=FMA)
def _box_pair_chunk(t, nchunk, pi, pj, pos, rot, size, vel, omg, mass, hist, params, a, stats):
    """The pairs of chunk ``t`` of :func:`box_pair_forces` (serial, so the box test is inlined)."""
    dt = params[P_DT]
    estar = params[P_ESTAR]
    ktc, cnc, ctc = _coefficients(estar, params[P_GSTAR], params[P_BETA])
    mu = params[P_MU_P]
    npair = pi.shape[0]
    bound = 0.5 * math.sqrt(3.0)
    omax = 0.0
    energy = 0.0
    touching = 0.0
    for k in range(npair * t // nchunk, npair * (t + 1) // nchunk):
        i = pi[k]
        j = pj[k]
        dx = pos[j, 0] - pos[i, 0]
        dy = pos[j, 1] - pos[i, 1]
        dz = pos[j, 2] - pos[i, 2]
        reach = bound * (size[i] + size[j])
        touch = False
        if dx * dx + dy * dy + dz * dz < reach * reach:
            hi = 0.5 * size[i]
            hj = 0.5 * size[j]
            touch, nx, ny, nz, delta, cx, cy, cz, s15, s25, l2 = box_box_inline(
                pos[i], rot[i], (hi, hi, hi), pos[j], rot[j], (hj, hj, hj)
            )
        if not touch:
            hist[k, 0] = 0.0
            hist[k, 1] = 0.0
            hist[k, 2] = 0.0
            continue
        rix = cx - pos[i, 0]
        riy = cy - pos[i, 1]
        riz = cz - pos[i, 2]
        rjx = cx - pos[j, 0]
        rjy = cy - pos[j, 1]
        rjz = cz - pos[j, 2]
        wix, wiy, wiz = _cross(omg[i, 0], omg[i, 1], omg[i, 2], rix, riy, riz)
        wjx, wjy, wjz = _cross(omg[j, 0], omg[j, 1], omg[j, 2], rjx, rjy, rjz)
        rstar = hi * hj / (hi + hj)
        mstar = mass[i] * mass[j] / (mass[i] + mass[j])
        d_eff, e_fac = hertz_overlap(s15, s25)
        fx, fy, fz, fn, en, x0, x1, x2 = _contact(
            nx, ny, nz, d_eff, rstar, mstar,
            vel[i, 0] + wix - vel[j, 0] - wjx, vel[i, 1] + wiy - vel[j, 1] - wjy,
            vel[i, 2] + wiz - vel[j, 2] - wjz,
            hist[k, 0], hist[k, 1], hist[k, 2], estar, ktc, cnc, ctc, mu, dt,
        )  # fmt: skip
        hist[k, 0] = x0
        hist[k, 1] = x1
        hist[k, 2] = x2
        tix, tiy, tiz = _cross(rix, riy, riz, fx, fy, fz)
        tjx, tjy, tjz = _cross(rjx, rjy, rjz, fx, fy, fz)
        if l2 > 0.0:  # a face: its points' dashpots resist rocking and twisting (equal, opposite)
            root = math.sqrt(mstar * math.sqrt(rstar * d_eff))
            px_, py_, pz_ = patch_damping(
                omg[i, 0] - omg[j, 0], omg[i, 1] - omg[j, 1], omg[i, 2] - omg[j, 2], nx, ny, nz, l2,
                cnc * root, ctc * root,
            )  # fmt: skip
            tix += px_
            tiy += py_
            tiz += pz_
            tjx += px_
            tjy += py_
            tjz += pz_
        a[i, 0] += fx
        a[i, 1] += fy
        a[i, 2] += fz
        a[i, 3] += tix
        a[i, 4] += tiy
        a[i, 5] += tiz
        a[j, 0] -= fx
        a[j, 1] -= fy
        a[j, 2] -= fz
        a[j, 3] -= tjx
        a[j, 4] -= tjy
        a[j, 5] -= tjz
        omax = max(omax, delta / min(hi, hj))
        energy += 8.0 / 15.0 * estar * math.sqrt(rstar) * e_fac
        touching += 1.0
    stats[t, 0] = omax
    stats[t, 1] = energy
    stats[t, 2] = touching


@njit(cache=True)
def pair_overlaps(pi, pj, spos, srad, pos, rot, size, box):
    """Overlap / smaller radius of every listed pair (0 apart), as the pair kernels measure it: the
    contact spheres' (``box`` False) or the oriented cubes' (inscribed radius a/2).  Serial; for
    guard messages, not for the time step."""
    out = np.zeros(pi.shape[0])
    for k in range(pi.shape[0]):
        i = pi[k]
        j = pj[k]
        dx = spos[j, 0] - spos[i, 0]
        dy = spos[j, 1] - spos[i, 1]
        dz = spos[j, 2] - spos[i, 2]
        d = math.sqrt(dx * dx + dy * dy + dz * dz)
        if d >= srad[i] + srad[j]:
            continue
        if box:
            hi = 0.5 * size[i]
            hj = 0.5 * size[j]
            res = box_box(pos[i], rot[i], (hi, hi, hi), pos[j], rot[j], (hj, hj, hj))
            if res[0]:
                out[k] = res[4] / min(hi, hj)
        else:
            out[k] = (srad[i] + srad[j] - d) / min(srad[i], srad[j])
    return out


@njit(cache=True, inline="always")
def _wall_at(b, cx, cy, cz, nx, ny, nz, delta, rstar, vwx, pos, vel, omg, mass, xi, coef, mu, dt):
    """One contact of body ``b`` with a rigid wall at the point ``c``; ``n`` points from the body
    into the wall, ``rstar`` is the Hertz radius (m), ``xi`` the spring (updated).

    ``coef`` = (E*, 8 G*, 2 beta sqrt(2 E*), 2 beta sqrt(8 G*)) of ice on a rigid wall.  Returns
    force (N), torque about the body centre (N m) and elastic energy (J).
    """
    rx = cx - pos[b, 0]
    ry = cy - pos[b, 1]
    rz = cz - pos[b, 2]
    wx, wy, wz = _cross(omg[b, 0], omg[b, 1], omg[b, 2], rx, ry, rz)
    fx, fy, fz, fn, en, x0, x1, x2 = _contact(
        nx, ny, nz, delta, rstar, mass[b], vel[b, 0] + wx - vwx, vel[b, 1] + wy, vel[b, 2] + wz,
        xi[0], xi[1], xi[2], coef[0], coef[1], coef[2], coef[3], mu, dt,
    )
    xi[0] = x0
    xi[1] = x1
    xi[2] = x2
    tx, ty, tz = _cross(rx, ry, rz, fx, fy, fz)
    return fx, fy, fz, tx, ty, tz, en


@njit(cache=True, inline="always")
def _wall(b, px, py, pz, r, nx, ny, nz, delta, vwx, pos, vel, omg, mass, xi, coef, mu, dt):
    """One sphere-wall contact (sphere centre ``p``, radius ``r``): :func:`_wall_at` at the middle
    of the overlap.  Returns force (N), torque (N m), overlap / radius and elastic energy (J)."""
    arm = r - 0.5 * delta
    fx, fy, fz, tx, ty, tz, en = _wall_at(
        b, px + nx * arm, py + ny * arm, pz + nz * arm, nx, ny, nz, delta, r, vwx, pos, vel, omg, mass,
        xi, coef, mu, dt,
    )  # fmt: skip
    return fx, fy, fz, tx, ty, tz, delta / r, en


@njit(cache=True, inline="always")
def _needs_walls(s, spos, srad, wtouch, bid, params):
    """Whether contact sphere ``s`` may touch a wall or bulge, or holds wall springs to clear; most
    spheres do not, and :func:`body_forces_spheres` finishes them without the wall code."""
    px = spos[s, 0]
    py = spos[s, 1]
    pz = spos[s, 2]
    r = srad[s]
    width = params[P_WIDTH]
    sideon = params[P_SIDEON] > 0.5
    rug = params[P_RUGGED] > 0.5
    reach = r + params[P_BTHICK] if rug else r
    return (
        wtouch[s] != 0
        or (rug and bid[s, 0] >= 0)
        or (params[P_TERMON] > 0.5 and px - params[P_XT] < r)
        or (params[P_ENDON] > 0.5 and params[P_XE] - px < r)
        or (sideon and (py < reach or width - py < reach))
        or (params[P_FLOORON] > 0.5 and pz - params[P_ZFLOOR] < r)
    )


@njit(cache=True, inline="always")
def _old_ids(s, bid):
    """The bulge ids of slot holder ``s``, read once (with :func:`_old_springs`): the new contacts
    are written over the slots in place (no allocation)."""
    return bid[s, 0], bid[s, 1], bid[s, 2], bid[s, 3]


@njit(cache=True, inline="always")
def _old_springs(s, d, bhist):
    """Component ``d`` of the four bulge springs of ``s``."""
    return bhist[s, 0, d], bhist[s, 1, d], bhist[s, 2, d], bhist[s, 3, d]


@njit(cache=True, inline="always")
def _take_slot(s, nslot, ident, oid, ox, oy, oz, bid, bhist):
    """Put bulge ``ident`` in slot ``nslot`` of ``s``, with its spring if an old slot held it."""
    hx = hy = hz = 0.0
    for t in range(NBSLOT):
        if oid[t] == ident:
            hx = ox[t]
            hy = oy[t]
            hz = oz[t]
    bid[s, nslot] = ident
    bhist[s, nslot, 0] = hx
    bhist[s, nslot, 1] = hy
    bhist[s, nslot, 2] = hz


@njit(cache=True, inline="always")
def _free_slots(s, nslot, bid, bhist):
    """Clear the bulge slots of ``s`` from ``nslot`` on."""
    for t in range(nslot, NBSLOT):
        bid[s, t] = -1
        bhist[s, t, 0] = 0.0
        bhist[s, t, 1] = 0.0
        bhist[s, t, 2] = 0.0


@njit(cache=True, inline="always")
def _bulge_id(side, kk, mm):
    """The key of bulge (kk, mm) on side wall ``side`` (0: y = 0, 1: y = W); key // BULGE_SIDE_KEY
    gives the side back."""
    return side * BULGE_SIDE_KEY + kk * 1000 + (mm + 500)


@njit(cache=True, inline="always")
def _wall_x_forces(w, fx, fterm, fside, fend):
    """Book the x-force ``fx`` of wall ``w`` (0 terminus, 1 end, 2-3 sides, 4 floor)."""
    if w == 0:
        fterm = fx
    elif w == 1:
        fend = fx
    elif w == 2 or w == 3:
        fside += fx
    return fterm, fside, fend


@njit(cache=True, inline="always")
def _sphere_walls(s, b, spos, srad, pos, vel, omg, mass, whist, wtouch, bhist, bid, params, coef):
    """The wall and bulge contacts of contact sphere ``s`` of body ``b``.

    Returns force (N), torque about the body centre (N m), the largest wall overlap / radius, the
    wall elastic energy (J), and the x-forces on the sphere (N) of the terminus, of the side walls
    and bulges, of the end wall, and of the bulges alone.
    """
    mu = params[P_MU_W]
    dt = params[P_DT]
    width = params[P_WIDTH]
    rug = params[P_RUGGED] > 0.5
    sideon = params[P_SIDEON] > 0.5
    hr = params[P_BTHICK]
    half = 0.5 * params[P_BSIZE]
    dr = params[P_BSPACE]
    bx0 = params[P_BX0]
    bz0 = params[P_BZ0]
    Fx = 0.0
    Fy = 0.0
    Fz = 0.0
    Tx = 0.0
    Ty = 0.0
    Tz = 0.0
    ov = 0.0
    en = 0.0
    px = spos[s, 0]
    py = spos[s, 1]
    pz = spos[s, 2]
    r = srad[s]
    fterm = 0.0
    fside = 0.0
    fend = 0.0
    fbulge = 0.0
    touched = 0
    for w in range(NWALL):
        nx = 0.0
        ny = 0.0
        nz = 0.0
        d = 0.0
        vw = 0.0
        if w == 0 and params[P_TERMON] > 0.5:  # terminus x = XT, moving at VT
            d = r - (px - params[P_XT])
            nx = -1.0
            vw = params[P_VT]
        elif w == 1 and params[P_ENDON] > 0.5:  # end wall x = XE
            d = r - (params[P_XE] - px)
            nx = 1.0
        elif w == 2 and sideon:  # side wall y = 0
            d = r - py
            ny = -1.0
        elif w == 3 and sideon:  # side wall y = W
            d = r - (width - py)
            ny = 1.0
        elif w == 4 and params[P_FLOORON] > 0.5:  # floor
            d = r - (pz - params[P_ZFLOOR])
            nz = -1.0
        if d > 0.0:
            touched = 1
            fx, fy, fz, tx, ty, tz, o, e = _wall(
                b, px, py, pz, r, nx, ny, nz, d, vw, pos, vel, omg, mass, whist[s, w], coef, mu, dt
            )
            Fx += fx
            Fy += fy
            Fz += fz
            Tx += tx
            Ty += ty
            Tz += tz
            ov = max(ov, o)
            en += e
            fterm, fside, fend = _wall_x_forces(w, fx, fterm, fside, fend)
        else:
            whist[s, w, 0] = 0.0
            whist[s, w, 1] = 0.0
            whist[s, w, 2] = 0.0
    if wtouch[s] != touched:
        wtouch[s] = touched
    # rugged walls: axis-aligned cuboid bulges on both side walls
    if rug and sideon and (py < hr + r or py > width - hr - r):
        oid = _old_ids(s, bid)
        ox = _old_springs(s, 0, bhist)
        oy = _old_springs(s, 1, bhist)
        oz = _old_springs(s, 2, bhist)
        side = 0 if py < 0.5 * width else 1
        ylo = 0.0 if side == 0 else width - hr
        yhi = hr if side == 0 else width
        kc = int(math.floor((px - bx0) / dr + 0.5))
        mc = int(math.floor((pz - bz0) / dr + 0.5))
        nslot = 0
        for kk in range(kc - 1, kc + 2):
            xc = bx0 + kk * dr
            if kk < 0 or xc > params[P_BXMAX] or xc - half < params[P_XT] + params[P_BCLEAR]:
                continue
            for mm in range(mc - 1, mc + 2):
                zc = bz0 + mm * dr
                if zc < params[P_BZMIN] or zc > params[P_BZMAX]:
                    continue
                qx = min(max(px, xc - half), xc + half)
                qy = min(max(py, ylo), yhi)
                qz = min(max(pz, zc - half), zc + half)
                dx = qx - px
                dy = qy - py
                dz = qz - pz
                dist = math.sqrt(dx * dx + dy * dy + dz * dz)
                if dist >= r or nslot >= NBSLOT:
                    continue
                if dist > 1e-9:
                    nx = dx / dist
                    ny = dy / dist
                    nz = dz / dist
                    d = r - dist
                else:  # centre inside the bulge: push out towards the fjord
                    nx = 0.0
                    ny = -1.0 if side == 0 else 1.0
                    nz = 0.0
                    d = r + (yhi - py if side == 0 else py - ylo)
                _take_slot(s, nslot, _bulge_id(side, kk, mm), oid, ox, oy, oz, bid, bhist)
                fx, fy, fz, tx, ty, tz, o, e = _wall(
                    b, px, py, pz, r, nx, ny, nz, d, 0.0, pos, vel, omg, mass, bhist[s, nslot], coef, mu, dt
                )
                Fx += fx
                Fy += fy
                Fz += fz
                Tx += tx
                Ty += ty
                Tz += tz
                ov = max(ov, o)
                en += e
                fside += fx
                fbulge += fx
                nslot += 1
        _free_slots(s, nslot, bid, bhist)
    elif rug and bid[s, 0] >= 0:  # slots fill from 0: slot 0 free means all are
        _free_slots(s, 0, bid, bhist)
    return Fx, Fy, Fz, Tx, Ty, Tz, ov, en, fterm, fside, fend, fbulge


_IDENTITY = np.eye(3)
_APART_PLANE = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)  # what box_plane returns for a wall that is off


@njit(cache=True, inline="always")
def _box_wall_contact(b, cx, cy, cz, nx, ny, nz, h, s15, s25, l2, vwx, pos, vel, omg, mass, xi, coef, mu, dt):
    """A box's contact with a wall or bulge at point ``c`` (``n`` into the wall): its points' Hertz
    forces as one contact (:func:`.boxgeom.hertz_overlap`, radius h = a/2) and their dashpots'
    resistance to rocking and twisting.  Returns force (N), torque (N m) and elastic energy (J)."""
    d_eff, e_fac = hertz_overlap(s15, s25)
    fx, fy, fz, tx, ty, tz, _ = _wall_at(
        b, cx, cy, cz, nx, ny, nz, d_eff, h, vwx, pos, vel, omg, mass, xi, coef, mu, dt
    )
    if l2 > 0.0:
        root = math.sqrt(mass[b] * math.sqrt(h * d_eff))
        px, py, pz = patch_damping(
            omg[b, 0], omg[b, 1], omg[b, 2], nx, ny, nz, l2, coef[2] * root, coef[3] * root
        )
        tx += px
        ty += py
        tz += pz
    return fx, fy, fz, tx, ty, tz, 8.0 / 15.0 * coef[0] * math.sqrt(h) * e_fac


@njit(cache=True, inline="always")
def _box_walls(b, pos, rot, size, vel, omg, mass, whist, wtouch, bhist, bid, params, coef):
    """The wall and bulge contacts of box body ``b`` (``shape = "box"``); returns what
    :func:`_sphere_walls` returns.

    Each plane is one contact (:func:`.boxgeom.box_plane`: at the depth-weighted centre of the
    vertices beyond it, so a face flat on a wall is held at its centre); each bulge is an axis-aligned
    box (:func:`.boxgeom.box_box`).  The Hertz radius is the inscribed sphere's, a/2, and overlaps
    are reported as fractions of it.
    """
    mu = params[P_MU_W]
    dt = params[P_DT]
    width = params[P_WIDTH]
    h = 0.5 * size[b]
    e = (h, h, h)
    c = pos[b]
    R = rot[b]
    Fx = Fy = Fz = Tx = Ty = Tz = 0.0
    ov = 0.0
    en = 0.0
    fterm = fside = fend = fbulge = 0.0
    touched = 0
    for w in range(NWALL):
        on = (
            (w == 0 and params[P_TERMON] > 0.5)
            or (w == 1 and params[P_ENDON] > 0.5)
            or ((w == 2 or w == 3) and params[P_SIDEON] > 0.5)
            or (w == 4 and params[P_FLOORON] > 0.5)
        )
        # the wall as the half-space x . n > offset, n pointing into it
        nx = -1.0 if w == 0 else (1.0 if w == 1 else 0.0)
        ny = -1.0 if w == 2 else (1.0 if w == 3 else 0.0)
        nz = -1.0 if w == 4 else 0.0
        offset = (
            -params[P_XT] if w == 0 else params[P_XE] if w == 1 else 0.0 if w == 2 else width if w == 3
            else -params[P_ZFLOOR]
        )  # fmt: skip
        d, cx, cy, cz, s15, s25, l2 = box_plane(c, R, e, nx, ny, nz, offset) if on else _APART_PLANE
        if d > 0.0:
            touched = 1
            fx, fy, fz, tx, ty, tz, eng = _box_wall_contact(
                b, cx, cy, cz, nx, ny, nz, h, s15, s25, l2, params[P_VT] if w == 0 else 0.0, pos, vel, omg,
                mass, whist[b, w], coef, mu, dt,
            )  # fmt: skip
            Fx += fx
            Fy += fy
            Fz += fz
            Tx += tx
            Ty += ty
            Tz += tz
            ov = max(ov, d / h)
            en += eng
            fterm, fside, fend = _wall_x_forces(w, fx, fterm, fside, fend)
        else:
            whist[b, w, 0] = 0.0
            whist[b, w, 1] = 0.0
            whist[b, w, 2] = 0.0
    if wtouch[b] != touched:
        wtouch[b] = touched
    hr = params[P_BTHICK]
    reach = math.sqrt(3.0) * h
    py = c[1]
    if params[P_RUGGED] > 0.5 and params[P_SIDEON] > 0.5 and (py < hr + reach or py > width - hr - reach):
        oid = _old_ids(b, bid)
        ox = _old_springs(b, 0, bhist)
        oy = _old_springs(b, 1, bhist)
        oz = _old_springs(b, 2, bhist)
        half = 0.5 * params[P_BSIZE]
        dr = params[P_BSPACE]
        bx0 = params[P_BX0]
        bz0 = params[P_BZ0]
        side = 0 if py < 0.5 * width else 1
        eb = (half, 0.5 * hr, half)
        yc = 0.5 * hr if side == 0 else width - 0.5 * hr
        span = half + reach
        nslot = 0
        k0 = int(math.floor((c[0] - span - bx0) / dr))
        m0 = int(math.floor((c[2] - span - bz0) / dr))
        for kk in range(k0, int(math.ceil((c[0] + span - bx0) / dr)) + 1):
            xc = bx0 + kk * dr
            if kk < 0 or xc > params[P_BXMAX] or xc - half < params[P_XT] + params[P_BCLEAR]:
                continue
            for mm in range(m0, int(math.ceil((c[2] + span - bz0) / dr)) + 1):
                zc = bz0 + mm * dr
                if zc < params[P_BZMIN] or zc > params[P_BZMAX] or nslot >= NBSLOT:
                    continue
                touch, nx, ny, nz, d, cx, cy, cz, s15, s25, l2 = box_box((xc, yc, zc), _IDENTITY, eb, c, R, e)
                if not touch:
                    continue
                _take_slot(b, nslot, _bulge_id(side, kk, mm), oid, ox, oy, oz, bid, bhist)
                # box_box's normal points from the bulge to the body; the wall's, into the bulge
                fx, fy, fz, tx, ty, tz, eng = _box_wall_contact(
                    b, cx, cy, cz, -nx, -ny, -nz, h, s15, s25, l2, 0.0, pos, vel, omg, mass, bhist[b, nslot],
                    coef, mu, dt,
                )  # fmt: skip
                Fx += fx
                Fy += fy
                Fz += fz
                Tx += tx
                Ty += ty
                Tz += tz
                ov = max(ov, d / h)
                en += eng
                fside += fx
                fbulge += fx
                nslot += 1
        _free_slots(b, nslot, bid, bhist)
    elif params[P_RUGGED] > 0.5 and bid[b, 0] >= 0:
        _free_slots(b, 0, bid, bhist)
    return Fx, Fy, Fz, Tx, Ty, Tz, ov, en, fterm, fside, fend, fbulge


# ---------------------------------------------------------------- buoyancy
_CUBE_FACES = np.array(
    [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]], np.int64
)
_CUBE_NORMALS = np.array(
    [[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [0.0, 0.0, 1.0]]
)


@njit(cache=True)
def cube_immersed(cx, cy, cz, q, a, faces, normals):
    """Exact immersed volume (m3) and centre of buoyancy of an oriented cube below z = 0.

    Each face is clipped to z <= 0 (Sutherland-Hodgman) and the divergence theorem is applied with
    fields (0,0,z), (0,0,xz), (0,0,yz), (0,0,z^2/2): their flux through the water-plane cap (z = 0)
    vanishes, so the clipped faces alone give the volume and its first moments exactly.
    """
    h = 0.5 * a
    vx = np.empty(8)
    vy = np.empty(8)
    vz = np.empty(8)
    for k in range(8):
        lx = h if (k & 4) else -h
        ly = h if (k & 2) else -h
        lz = h if (k & 1) else -h
        rx, ry, rz = _rotate(q, lx, ly, lz)
        vx[k] = cx + rx
        vy[k] = cy + ry
        vz[k] = cz + rz
    vol = 0.0
    mx = 0.0
    my = 0.0
    mz = 0.0
    px = np.empty(8)
    py = np.empty(8)
    pz = np.empty(8)
    for f in range(6):
        _, _, nzw = _rotate(q, normals[f, 0], normals[f, 1], normals[f, 2])
        if abs(nzw) < 1e-14:
            continue
        # clip the face polygon to z <= 0
        npnt = 0
        for e in range(4):
            a0 = faces[f, e]
            a1 = faces[f, (e + 1) % 4]
            z0 = vz[a0]
            z1 = vz[a1]
            if z0 <= 0.0:
                px[npnt] = vx[a0]
                py[npnt] = vy[a0]
                pz[npnt] = z0
                npnt += 1
            if (z0 <= 0.0) != (z1 <= 0.0):
                t = z0 / (z0 - z1)
                px[npnt] = vx[a0] + t * (vx[a1] - vx[a0])
                py[npnt] = vy[a0] + t * (vy[a1] - vy[a0])
                pz[npnt] = 0.0
                npnt += 1
        if npnt < 3:
            continue
        for t in range(1, npnt - 1):
            ax_ = px[t] - px[0]
            ay_ = py[t] - py[0]
            az_ = pz[t] - pz[0]
            bx_ = px[t + 1] - px[0]
            by_ = py[t + 1] - py[0]
            bz_ = pz[t + 1] - pz[0]
            sx, sy, sz = _cross(ax_, ay_, az_, bx_, by_, bz_)
            area = 0.5 * math.sqrt(sx * sx + sy * sy + sz * sz)
            w = area * nzw  # n_z dA of this triangle
            x0, x1, x2 = px[0], px[t], px[t + 1]
            y0, y1, y2 = py[0], py[t], py[t + 1]
            z0, z1, z2 = pz[0], pz[t], pz[t + 1]
            sz_ = z0 + z1 + z2
            vol += w * sz_ / 3.0
            mx += w * (x0 * z0 + x1 * z1 + x2 * z2 + (x0 + x1 + x2) * sz_) / 12.0
            my += w * (y0 * z0 + y1 * z1 + y2 * z2 + (y0 + y1 + y2) * sz_) / 12.0
            mz += 0.5 * w * (z0 * z0 + z1 * z1 + z2 * z2 + sz_ * sz_) / 12.0
    if vol <= 0.0:
        return 0.0, cx, cy, cz
    return vol, mx / vol, my / vol, mz / vol


@njit(parallel=True, cache=True)
def buoyancy(pos, quat, size, mode, params, fb, tb, frac):
    """Buoyant force (N) and torque (N m) on every body; ``frac`` = immersed volume fraction.

    mode 0: the paper's surrogate sphere of equal volume (force at the centre, no torque);
    mode 1: the exact immersed volume of the oriented cube, applied at its centre of buoyancy.
    """
    rhow_g = params[P_RHOW] * params[P_G]
    faces = _CUBE_FACES
    normals = _CUBE_NORMALS
    for b in prange(pos.shape[0]):
        a = size[b]
        v = a * a * a
        if mode == 0:
            r = (3.0 * v / (4.0 * math.pi)) ** (1.0 / 3.0)
            d = min(max(r - pos[b, 2], 0.0), 2.0 * r)
            vim = math.pi * d * d * (3.0 * r - d) / 3.0
            fb[b, 0] = 0.0
            fb[b, 1] = 0.0
            fb[b, 2] = rhow_g * vim
            tb[b, 0] = 0.0
            tb[b, 1] = 0.0
            tb[b, 2] = 0.0
        else:
            vim, bx, by, bz = cube_immersed(pos[b, 0], pos[b, 1], pos[b, 2], quat[b], a, faces, normals)
            f = rhow_g * vim
            fb[b, 0] = 0.0
            fb[b, 1] = 0.0
            fb[b, 2] = f
            tx, ty, tz = _cross(bx - pos[b, 0], by - pos[b, 1], bz - pos[b, 2], 0.0, 0.0, f)
            tb[b, 0] = tx
            tb[b, 1] = ty
            tb[b, 2] = tz
        frac[b] = vim / v


# ---------------------------------------------------------------- integration
@njit(parallel=True, cache=True, fastmath=FMA)
def kick_drift(pos, vel, omg, quat, force, torque, mass, inert, dt):
    """First half of velocity Verlet: half kick, full drift, orientation update."""
    for b in prange(pos.shape[0]):
        im = 0.5 * dt / mass[b]
        ii = 0.5 * dt / inert[b]
        for d in range(3):
            vel[b, d] += im * force[b, d]
            omg[b, d] += ii * torque[b, d]
            pos[b, d] += dt * vel[b, d]
        wx = omg[b, 0]
        wy = omg[b, 1]
        wz = omg[b, 2]
        w = math.sqrt(wx * wx + wy * wy + wz * wz)
        if w > 0.0:
            ang = 0.5 * w * dt
            if ang < 1e-3:  # series of cos and sin(ang)/w, exact to rounding here and cheaper
                a2 = ang * ang
                c = 1.0 - a2 * (0.5 - a2 / 24.0)
                s = 0.5 * dt * (1.0 - a2 * (1.0 / 6.0 - a2 / 120.0))
            else:
                c = math.cos(ang)
                s = math.sin(ang) / w
            dw = c
            dx = s * wx
            dy = s * wy
            dz = s * wz
            q0, q1, q2, q3 = quat[b, 0], quat[b, 1], quat[b, 2], quat[b, 3]
            n0 = dw * q0 - dx * q1 - dy * q2 - dz * q3
            n1 = dw * q1 + dx * q0 + dy * q3 - dz * q2
            n2 = dw * q2 - dx * q3 + dy * q0 + dz * q1
            n3 = dw * q3 + dx * q2 - dy * q1 + dz * q0
            inn = 1.0 / math.sqrt(n0 * n0 + n1 * n1 + n2 * n2 + n3 * n3)
            quat[b, 0] = n0 * inn
            quat[b, 1] = n1 * inn
            quat[b, 2] = n2 * inn
            quat[b, 3] = n3 * inn


@njit(cache=True, inline="always")
def _finish_body(
    b, fx, fy, fz, tx, ty, tz, pos, vel, omg, mass, inert, size, fb, tb, frac, cdrag, params, force, torque,
    fdrag, hdt,
):  # fmt: skip
    """Add gravity, buoyancy, drag and settling damping to the contact force and torque of body
    ``b``, apply local damping, store them, and kick over ``hdt`` (s; 0 = no kick)."""
    m = mass[b]
    c = params[P_DRAG] * cdrag[b] * frac[b]
    ct = c * size[b] * size[b] / 6.0
    cs = params[P_SETTLE] * m
    cst = params[P_SETTLE] * inert[b]
    ch = c * params[P_DRAGH]
    fdrag[b] = -ch * vel[b, 0]
    force[b, 0] = fx + m * params[P_GX] + fb[b, 0] - (ch + cs) * vel[b, 0]
    force[b, 1] = fy + m * params[P_GY] + fb[b, 1] - (ch + cs) * vel[b, 1]
    force[b, 2] = fz + m * params[P_GZ] + fb[b, 2] - (c + cs) * vel[b, 2]
    torque[b, 0] = tx + tb[b, 0] - (ct + cst) * omg[b, 0]
    torque[b, 1] = ty + tb[b, 1] - (ct + cst) * omg[b, 1]
    torque[b, 2] = tz + tb[b, 2] - (ct + cst) * omg[b, 2]
    local = params[P_LOCAL]
    if local > 0.0:
        for d in range(3):
            force[b, d] -= local * abs(force[b, d]) * np.sign(vel[b, d])
            torque[b, d] -= local * abs(torque[b, d]) * np.sign(omg[b, d])
    if hdt > 0.0:
        im = hdt / m
        ii = hdt / inert[b]
        for d in range(3):
            vel[b, d] += im * force[b, d]
            omg[b, d] += ii * torque[b, d]


def _body_forces(
    bstart,
    acc,
    spos,
    srad,
    rot,
    pos,
    vel,
    omg,
    mass,
    inert,
    size,
    whist,
    wtouch,
    bhist,
    bid,
    fb,
    tb,
    frac,
    cdrag,
    params,
    force,
    torque,
    fdrag,
    bwall,
    bov,
    ben,
    hdt,
):
    """Total force and torque on each body, then the closing half kick of velocity Verlet.

    Sums what acts on the body's contact spheres (the pair-force chunks of :func:`pair_forces`, and
    the walls and bulges of :func:`_sphere_walls`) and adds gravity, buoyancy, drag and the settling
    damping; then kicks over ``hdt`` = dt/2 (s; 0 = no kick).  Drag is linear in velocity,
    ``-Cw * 2 sqrt(m rho_w g a^2) * f_im * v`` (Cw = fraction of the critical damping of free heave,
    f_im = immersed volume fraction); the same time constant damps rotation.  ``fdrag`` receives the
    drag x-force (N); ``bwall`` the x-forces on the body (N) of the terminus, the side walls and
    bulges, the end wall, and the bulges alone; ``bov`` the largest wall overlap / radius and
    ``ben`` the wall elastic energy (J).  With a local damping coefficient alpha > 0 (PFC's
    non-viscous "local damping"), each component of the total force and torque loses ``alpha |F|``
    against the body's velocity: ``F - alpha |F| sign(v)``.

    Two passes: the first sums the chunks and finishes every body none of whose spheres is near a
    wall (most of them); the second adds the wall contacts of the rest and finishes them.  Keeping
    the wall code out of the first loop makes it 1.5-2x faster (measured on 15,360 spheres).
    """
    ew = params[P_ESTAR_W]
    ktc, cnc, ctc = _coefficients(ew, params[P_GSTAR_W], params[P_BETA])
    coef = (ew, ktc, cnc, ctc)
    nb = mass.shape[0]
    walled = np.zeros(nb, np.bool_)
    for b in prange(nb):
        fx = 0.0
        fy = 0.0
        fz = 0.0
        tx = 0.0
        ty = 0.0
        tz = 0.0
        near = False
        for s in range(bstart[b], bstart[b + 1]):
            for t in range(acc.shape[0]):  # the chunks, cleared for the next step as they are read
                fx += acc[t, s, 0]
                fy += acc[t, s, 1]
                fz += acc[t, s, 2]
                tx += acc[t, s, 3]
                ty += acc[t, s, 4]
                tz += acc[t, s, 5]
                for c in range(6):
                    acc[t, s, c] = 0.0
            near = near or _needs_walls(s, spos, srad, wtouch, bid, params)
        if near:  # the second pass finishes it
            walled[b] = True
            force[b, 0] = fx
            force[b, 1] = fy
            force[b, 2] = fz
            torque[b, 0] = tx
            torque[b, 1] = ty
            torque[b, 2] = tz
        else:
            bwall[b, 0] = 0.0
            bwall[b, 1] = 0.0
            bwall[b, 2] = 0.0
            bwall[b, 3] = 0.0
            bov[b] = 0.0
            ben[b] = 0.0
            _finish_body(
                b, fx, fy, fz, tx, ty, tz, pos, vel, omg, mass, inert, size, fb, tb, frac, cdrag, params,
                force, torque, fdrag, hdt,
            )  # fmt: skip
    for b in prange(nb):
        if not walled[b]:
            continue
        fx = force[b, 0]
        fy = force[b, 1]
        fz = force[b, 2]
        tx = torque[b, 0]
        ty = torque[b, 1]
        tz = torque[b, 2]
        ov = 0.0
        en = 0.0
        wt = 0.0
        ws = 0.0
        we = 0.0
        wb = 0.0
        for s in range(bstart[b], bstart[b + 1]):
            if BOX:  # one bounding sphere per body: s == b
                f0, f1, f2, t0, t1, t2, o, e, w0, w1, w2, w3 = _box_walls(
                    b, pos, rot, size, vel, omg, mass, whist, wtouch, bhist, bid, params, coef
                )
            else:
                f0, f1, f2, t0, t1, t2, o, e, w0, w1, w2, w3 = _sphere_walls(
                    s, b, spos, srad, pos, vel, omg, mass, whist, wtouch, bhist, bid, params, coef
                )
            fx += f0
            fy += f1
            fz += f2
            tx += t0
            ty += t1
            tz += t2
            ov = max(ov, o)
            en += e
            wt += w0
            ws += w1
            we += w2
            wb += w3
        bwall[b, 0] = wt
        bwall[b, 1] = ws
        bwall[b, 2] = we
        bwall[b, 3] = wb
        bov[b] = ov
        ben[b] = en
        _finish_body(
            b, fx, fy, fz, tx, ty, tz, pos, vel, omg, mass, inert, size, fb, tb, frac, cdrag, params,
            force, torque, fdrag, hdt,
        )  # fmt: skip


@njit(parallel=True, cache=True)
def health(pos, vel, omg, mass, inert):
    """Kinetic energy (J), largest speed (m/s) and whether every state value is finite."""
    n = pos.shape[0]
    ke = np.zeros(n)
    sp = np.zeros(n)
    bad = np.zeros(n, np.int64)
    for b in prange(n):
        v2 = vel[b, 0] ** 2 + vel[b, 1] ** 2 + vel[b, 2] ** 2
        w2 = omg[b, 0] ** 2 + omg[b, 1] ** 2 + omg[b, 2] ** 2
        ke[b] = 0.5 * mass[b] * v2 + 0.5 * inert[b] * w2
        sp[b] = math.sqrt(v2)
        for d in range(3):
            if not (math.isfinite(pos[b, d]) and math.isfinite(vel[b, d]) and math.isfinite(omg[b, d])):
                bad[b] = 1
    return ke.sum(), sp.max(), bad.sum() == 0


# ---------------------------------------------------------------- the step loop
@intrinsic
def _cycles(typingctx):
    """The CPU's time-stamp counter (LLVM ``readcyclecounter``), to split a loop's time by section."""

    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(ir.IntType(64), [])
        fn = cgutils.get_or_insert_function(builder.module, fnty, "llvm.readcyclecounter")
        return builder.call(fn, [])

    return types.int64(), codegen


SECTIONS = ("integrate", "neighbour", "buoyancy", "pair", "body")  # the slots of ``advance``'s cycles


def _advance(
    nsteps, steps0, check_every, buoyancy_every, buoyancy_mode, skin, move_terminus,
    pos, vel, omg, quat, rot, force, torque, mass, inert, size, sbody, soff, spos, spos0, d2,
    pi, pj, srad, hist, acc, pstats, bstart, whist, wtouch, bhist, bid, fb, tb, frac, cdrag, params,
    fdrag, bwall, bov, ben, cycles,
):  # fmt: skip
    """Up to ``nsteps`` velocity-Verlet steps in one call, so that Python dispatches no kernel per step.

    Each step is :func:`kick_drift` (and :func:`update_subspheres` for clumps), the terminus move,
    the displacement check every ``check_every`` steps (counted from ``steps0``), :func:`buoyancy`
    every ``buoyancy_every`` steps (``buoyancy_mode`` -1 = off), :func:`pair_forces` and
    :func:`body_forces_spheres` with the closing half kick.  Returns the steps done and whether the last of
    them stopped after its drift because the neighbour list must be rebuilt (the caller rebuilds and
    finishes that step).  ``cycles[k]`` accumulates the time-stamp-counter ticks of section
    :data:`SECTIONS` [k].
    """
    dt = params[P_DT]
    single = spos.shape[0] == pos.shape[0]
    for k in range(nsteps):
        c0 = _cycles()
        kick_drift(pos, vel, omg, quat, force, torque, mass, inert, dt)
        if BOX:
            box_frames(quat, rot)
        elif not single:
            update_subspheres(pos, quat, sbody, soff, spos)
        if move_terminus:
            params[P_XT] = params[P_XT] + params[P_VT] * dt
        c1 = _cycles()
        cycles[0] += c1 - c0
        step = steps0 + k + 1
        if step % check_every == 0:
            a, b = displacement_top2(spos, spos0, d2)
            c0 = _cycles()
            cycles[1] += c0 - c1
            c1 = c0
            if a + b > skin:
                return k + 1, True
        if buoyancy_mode >= 0 and step % buoyancy_every == 0:
            buoyancy(pos, quat, size, buoyancy_mode, params, fb, tb, frac)
            c0 = _cycles()
            cycles[2] += c0 - c1
            c1 = c0
        if BOX:
            box_pair_forces(pi, pj, pos, rot, size, vel, omg, mass, hist, params, acc, pstats)
        else:
            pair_forces(pi, pj, spos, srad, sbody, pos, vel, omg, mass, hist, params, acc, pstats)
        c0 = _cycles()
        cycles[3] += c0 - c1
        if BOX:
            body_forces_boxes(
                bstart, acc, spos, srad, rot, pos, vel, omg, mass, inert, size, whist, wtouch, bhist, bid,
                fb, tb, frac, cdrag, params, force, torque, fdrag, bwall, bov, ben, 0.5 * dt,
            )  # fmt: skip
        else:
            body_forces_spheres(
                bstart, acc, spos, srad, rot, pos, vel, omg, mass, inert, size, whist, wtouch, bhist, bid,
                fb, tb, frac, cdrag, params, force, torque, fdrag, bwall, bov, ben, 0.5 * dt,
            )  # fmt: skip
        cycles[4] += _cycles() - c0
    return nsteps, False


# ---------------------------------------------------------------- compile-time specialisation
def _specialise(template, name: str, **constants):
    """A copy of the Python function ``template`` whose globals bind ``constants`` (e.g. ``BOX``),
    named ``name`` (its own numba cache entry).  numba reads globals as compile-time constants and
    prunes the branches they decide before typing, so each copy compiles only the code its mode
    runs, as LAMMPS templates a pair style's inner loop on its flags."""
    scope = dict(template.__globals__, **constants)
    fn = FunctionType(template.__code__, scope, name, template.__defaults__, template.__closure__)
    fn.__qualname__ = name
    fn.__module__ = template.__module__
    fn.__doc__ = template.__doc__
    return fn


# BOX: oriented-box (true cube) contacts; otherwise spheres or clumps of spheres.  A run calls only
# the pair of its mode, so a sphere run never compiles the box code (and the reverse).
body_forces_spheres = njit(parallel=True, cache=True, fastmath=FMA)(
    _specialise(_body_forces, "body_forces_spheres", BOX=False)
)
body_forces_boxes = njit(parallel=True, cache=True, fastmath=FMA)(
    _specialise(_body_forces, "body_forces_boxes", BOX=True)
)
advance_spheres = njit(cache=True)(_specialise(_advance, "advance_spheres", BOX=False))
advance_boxes = njit(cache=True)(_specialise(_advance, "advance_boxes", BOX=True))


def step_kernels(box: bool):
    """The (``advance``, ``body_forces``) kernels of a run's contact mode."""
    return (advance_boxes, body_forces_boxes) if box else (advance_spheres, body_forces_spheres)


def step_kernels_cached(box: bool) -> bool:
    """Whether the step loop of this contact mode is compiled already, in this process or in the
    on-disk cache (a first run otherwise spends a minute or two compiling it)."""
    loop = step_kernels(box)[0]
    return bool(loop.overloads) or any(Path(loop._cache._cache_path).glob(f"*.{loop.__name__}-*.nbi"))


jitcache.end(_CACHE)
