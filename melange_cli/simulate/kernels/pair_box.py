"""Pair forces of true cubes (``shape = "box"``): oriented-box contacts
(:mod:`melange_cli.simulate.boxgeom`) on the list of the cubes' bounding spheres, the body frames
they need, and the overlaps of listed pairs for guard messages.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ..boxgeom import box_box, box_box_inline, hertz_overlap, patch_damping, quat_matrix
from . import _cache
from .contact import FMA, add_load, contact_coefficients, contact_force, cross3
from .params import P_BETA, P_DT, P_ESTAR, P_GSTAR, P_MU_P
from .threads import threaded

_CACHE = _cache.begin("pair_box")


def _box_frames(bodies, threads):
    """Rotation matrices (columns = body axes, world frame) of every body, for box contacts (on
    ``threads`` threads: see :func:`.threads.serial`)."""
    rot = bodies.rot  # written in the loop: handed to it on its own (see .state)
    for b in prange(rot.shape[0]):
        quat_matrix(bodies.quat[b], rot[b])


box_frames = threaded(_box_frames, "box_frames")


def _box_pair_forces(bodies, spheres, pairs, params, threads):
    """Contact forces of every pair of oriented boxes (true cubes, ``shape = "box"``).

    The lists hold bodies (their bounding spheres); a pair whose bounding spheres overlap is tested
    with :func:`.boxgeom.box_box`.  The contact law is :func:`.contact.contact_force` at the
    contact point, with the Hertz radius ``R* = r_i r_j / (r_i + r_j)`` of the cubes' inscribed
    spheres (r = a/2).  Forces and torques go to ``pairs.acc`` per chunk as in
    :func:`.pair_sphere.pair_forces`; ``pairs.stats`` receives the largest overlap / smaller
    inscribed radius, the elastic energy (J) and the touching pairs.  ``threads``: see
    :func:`.threads.serial`.
    """
    for t in prange(pairs.acc.shape[0]):
        _box_pair_chunk(t, bodies, pairs, params)


@njit(cache=True, error_model="numpy", fastmath=FMA)
def _box_pair_chunk(t, bodies, pairs, params):
    """The pairs of chunk ``t`` of :func:`box_pair_forces` (a call, so the box test is inlined in
    serial code and the chunk may write through the records, see :mod:`.state`)."""
    pos, rot, size = bodies.pos, bodies.rot, bodies.size
    vel, omg, mass = bodies.vel, bodies.omg, bodies.mass
    pi, pj, hist, stats = pairs.pi, pairs.pj, pairs.hist, pairs.stats
    a = pairs.acc[t]
    nchunk = pairs.acc.shape[0]
    dt = params[P_DT]
    estar = params[P_ESTAR]
    ktc, cnc, ctc = contact_coefficients(estar, params[P_GSTAR], params[P_BETA])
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
        wix, wiy, wiz = cross3(omg[i, 0], omg[i, 1], omg[i, 2], rix, riy, riz)
        wjx, wjy, wjz = cross3(omg[j, 0], omg[j, 1], omg[j, 2], rjx, rjy, rjz)
        rstar = hi * hj / (hi + hj)
        mstar = mass[i] * mass[j] / (mass[i] + mass[j])
        d_eff, e_fac = hertz_overlap(s15, s25)
        fx, fy, fz, fn, en, d0, d1, d2 = contact_force(
            nx, ny, nz, d_eff, rstar, mstar,
            vel[i, 0] + wix - vel[j, 0] - wjx, vel[i, 1] + wiy - vel[j, 1] - wjy,
            vel[i, 2] + wiz - vel[j, 2] - wjz,
            hist[k, 0], hist[k, 1], hist[k, 2], estar, ktc, cnc, ctc, mu, dt,
        )  # fmt: skip
        hist[k, 0] += d0
        hist[k, 1] += d1
        hist[k, 2] += d2
        tix, tiy, tiz = cross3(rix, riy, riz, fx, fy, fz)
        tjx, tjy, tjz = cross3(rjx, rjy, rjz, fx, fy, fz)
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
        add_load(a, i, fx, fy, fz, tix, tiy, tiz)
        reaction = (fx, fy, fz, tjx, tjy, tjz)  # on j: subtracted, as the sphere pairs' scatter does
        for c in range(6):
            a[j, c] -= reaction[c]
        omax = max(omax, delta / min(hi, hj))
        energy += 8.0 / 15.0 * estar * math.sqrt(rstar) * e_fac
        touching += 1.0
    stats[t, 0] = omax
    stats[t, 1] = energy
    stats[t, 2] = touching


box_pair_forces = threaded(_box_pair_forces, "box_pair_forces", error_model="numpy", fastmath=FMA)


@njit(cache=True)
def pair_overlaps(bodies, spheres, pairs, box):
    """Overlap / smaller radius of every listed pair (0 apart), as the pair kernels measure it: the
    contact spheres' (``box`` False) or the oriented cubes' (inscribed radius a/2).  Serial; for
    guard messages, not for the time step."""
    pos, rot, size = bodies.pos, bodies.rot, bodies.size
    spos, srad = spheres.spos, spheres.srad
    pi, pj = pairs.pi, pairs.pj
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


_cache.end(_CACHE)
