"""Pair forces of contact spheres (sphere mode, and the sub-spheres of clumps): LAMMPS' pair style,
in mixed precision (the contact law in float32, positions, springs and force sums in float64).

Pair forces are summed onto both spheres in per-thread buffers ``acc (T, M, 6)``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from . import _cache
from .contact import FMA, add_load, contact_coefficients, contact_force32, cross3
from .params import P_BETA, P_DT, P_ESTAR, P_GSTAR, P_MU_P
from .specialise import specialise
from .threads import threaded

_CACHE = _cache.begin("pair_sphere")

PAIR_BLOCK = 128  # pairs gathered into contiguous rows, so that the contact math vectorizes
F32 = np.float32
LEVER = True  # template constant: clump spheres sit off their body centres; lone spheres (False) do not


def _block_contacts(n, D, G, LA, V, W, M, H, OUT, estar, ktc, cnc, ctc, mu, dt):
    """Contact law on a gathered block of ``n`` touching pairs in float32 (one pair per column; see
    :func:`pair_forces`).  ``G`` holds ``(ri + rj)^2 - d^2`` (from float64 positions, so that the
    overlap keeps its digits where it is a small part of the radii), ``ri`` and ``rj``."""
    for q in range(n):
        dx = D[0, q]
        dy = D[1, q]
        dz = D[2, q]
        ri = G[1, q]
        rj = G[2, q]
        dist = math.sqrt(dx * dx + dy * dy + dz * dz)
        delta = G[0, q] / (ri + rj + dist)  # = ri + rj - dist
        inv = F32(1.0) / dist
        nx = dx * inv
        ny = dy * inv
        nz = dz * inv
        arm = ri - F32(0.5) * delta  # body centres to the middle of the overlap
        if LEVER:
            rix = LA[0, q] + nx * arm
            riy = LA[1, q] + ny * arm
            riz = LA[2, q] + nz * arm
            rjx = LA[3, q] - dx + nx * arm
            rjy = LA[4, q] - dy + ny * arm
            rjz = LA[5, q] - dz + nz * arm
        else:
            armj = rj - F32(0.5) * delta
            rix = nx * arm
            riy = ny * arm
            riz = nz * arm
            rjx = -nx * armj
            rjy = -ny * armj
            rjz = -nz * armj
        wix, wiy, wiz = cross3(W[0, q], W[1, q], W[2, q], rix, riy, riz)
        wjx, wjy, wjz = cross3(W[3, q], W[4, q], W[5, q], rjx, rjy, rjz)
        mi = M[0, q]
        mj = M[1, q]
        fx, fy, fz, fn, en, d0, d1, d2 = contact_force32(
            nx, ny, nz, delta, ri * rj / (ri + rj), mi * mj / (mi + mj),
            V[0, q] + wix - wjx, V[1, q] + wiy - wjy, V[2, q] + wiz - wjz,
            H[0, q], H[1, q], H[2, q], estar, ktc, cnc, ctc, mu, dt,
        )  # fmt: skip
        OUT[0, q] = fx
        OUT[1, q] = fy
        OUT[2, q] = fz
        if LEVER:
            OUT[3, q], OUT[4, q], OUT[5, q] = cross3(rix, riy, riz, fx, fy, fz)
            OUT[6, q], OUT[7, q], OUT[8, q] = cross3(rjx, rjy, rjz, fx, fy, fz)
        else:  # both lever arms lie along n: one cross product
            cx, cy, cz = cross3(nx, ny, nz, fx, fy, fz)
            OUT[3, q] = arm * cx
            OUT[4, q] = arm * cy
            OUT[5, q] = arm * cz
            OUT[6, q] = -armj * cx
            OUT[7, q] = -armj * cy
            OUT[8, q] = -armj * cz
        OUT[9, q] = delta / min(ri, rj)
        OUT[10, q] = en
        OUT[11, q] = d0
        OUT[12, q] = d1
        OUT[13, q] = d2


_block_clumps = njit(cache=True, inline="always", fastmath=FMA)(
    specialise(_block_contacts, "_block_clumps", LEVER=True)
)
_block_spheres = njit(cache=True, inline="always", fastmath=FMA)(
    specialise(_block_contacts, "_block_spheres", LEVER=False)
)


def _pair_forces(bodies, spheres, pairs, params, threads):
    """Contact forces of every pair, summed onto both contact spheres (Newton's third law).

    The pairs are split into ``pairs.acc.shape[0]`` contiguous chunks, one per thread; chunk ``t``
    adds force (N) and torque about the body centre (N m) into its own ``acc[t, sphere, 0:6]``, so
    there are no write races; :func:`.integrate.body_forces_spheres` adds the chunks up and clears
    them.  Within a chunk, the touching pairs are gathered in blocks of :data:`PAIR_BLOCK` into
    contiguous float32 rows (offsets taken in float64), the contact law runs on the block
    (vectorized, eight pairs per AVX2 instruction), and the forces are scattered back and summed in
    float64; each spring adds its float32 change to its float64 value.  ``pairs.stats[t]`` receives
    the chunk's largest overlap / smaller radius, elastic energy (J) and number of touching pairs.
    The result is reproducible for a given chunk count; ``threads``: see :func:`.threads.serial`.
    """
    for t in prange(pairs.acc.shape[0]):
        _pair_chunk(t, bodies, spheres, pairs, params)


@njit(cache=True, error_model="numpy", fastmath=FMA)
def _pair_chunk(t, bodies, spheres, pairs, params):
    """The pairs of chunk ``t`` of :func:`pair_forces`, summed into ``pairs.acc[t]`` (a call, not
    inlined: it writes through the records, see :mod:`.state`)."""
    pos, vel, omg, mass = bodies.pos, bodies.vel, bodies.omg, bodies.mass
    spos, srad, sbody = spheres.spos, spheres.srad, spheres.sbody
    pi, pj, hist, stats = pairs.pi, pairs.pj, pairs.hist, pairs.stats
    a = pairs.acc[t]
    nchunk = pairs.acc.shape[0]
    dt = F32(params[P_DT])
    estar = F32(params[P_ESTAR])
    k8, c2, c8 = contact_coefficients(params[P_ESTAR], params[P_GSTAR], params[P_BETA])
    ktc, cnc, ctc = F32(k8), F32(c2), F32(c8)
    mu = F32(params[P_MU_P])
    npair = pi.shape[0]
    nb = PAIR_BLOCK
    single = spos.shape[0] == pos.shape[0]  # sphere mode (or 1-sphere clumps): sbody is the identity
    D = np.empty((3, nb), F32)
    G = np.empty((3, nb), F32)
    LA = np.zeros((6, nb), F32)  # sphere centres from their body centres (lever arms; clumps)
    V = np.empty((3, nb), F32)
    W = np.empty((6, nb), F32)
    M = np.empty((2, nb), F32)
    H = np.empty((3, nb), F32)
    OUT = np.empty((14, nb), F32)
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
            G[0, q] = rs * rs - d2
            G[1, q] = srad[i]
            G[2, q] = srad[j]
            M[0, q] = mass[bi]
            M[1, q] = mass[bj]
            n += 1
            k += 1
        if n == 0:
            continue
        if single:
            _block_spheres(n, D, G, LA, V, W, M, H, OUT, estar, ktc, cnc, ctc, mu, dt)
        else:
            _block_clumps(n, D, G, LA, V, W, M, H, OUT, estar, ktc, cnc, ctc, mu, dt)
        # scatter; rows are sorted by i, so the i side is summed in registers along a run of
        # pairs and stored once per run
        i = pi[KK[0]]
        f0 = f1 = f2 = t0 = t1 = t2 = 0.0
        for q in range(n):
            kq = KK[q]
            if pi[kq] != i:
                add_load(a, i, f0, f1, f2, t0, t1, t2)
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
                hist[kq, d] += OUT[11 + d, q]
                a[j, d] -= OUT[d, q]
                a[j, 3 + d] -= OUT[6 + d, q]
            omax = max(omax, OUT[9, q])
            energy += OUT[10, q]
        touching += n
        add_load(a, i, f0, f1, f2, t0, t1, t2)
    stats[t, 0] = omax
    stats[t, 1] = energy
    stats[t, 2] = touching


pair_forces = threaded(_pair_forces, "pair_forces", error_model="numpy", fastmath=FMA)


_cache.end(_CACHE)
