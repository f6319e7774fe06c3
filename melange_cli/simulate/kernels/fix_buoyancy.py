"""Buoyancy: the paper's surrogate sphere of equal volume, or the exact immersed volume of the
oriented cube at its centre of buoyancy.

:func:`update` recomputes it every ``buoyancy_every`` steps (sample and hold); :func:`apply` adds
the held force to a body's.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from . import _cache
from .contact import cross3, rotate_vector
from .params import P_EXACT, P_G, P_RHOW
from .threads import threaded

_CACHE = _cache.begin("fix_buoyancy")

CUBE_FACES = np.array(
    [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]], np.int64
)
CUBE_NORMALS = np.array(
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
        rx, ry, rz = rotate_vector(q, lx, ly, lz)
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
        _, _, nzw = rotate_vector(q, normals[f, 0], normals[f, 1], normals[f, 2])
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
            sx, sy, sz = cross3(ax_, ay_, az_, bx_, by_, bz_)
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


def _update(bodies, water, params, threads):
    """Buoyant force (N) and torque (N m) on every body, held in ``water.fb``, ``water.tb`` until
    the next update; ``water.frac`` = immersed volume fraction.

    ``params``' ``exact_buoyancy`` off: the paper's surrogate sphere of equal volume (force at the
    centre, no torque); on: the exact immersed volume of the oriented cube, applied at its centre
    of buoyancy.  ``threads``: see :func:`.threads.serial`.
    """
    fb = water.fb  # written in the loop: handed to it on their own (see .state)
    tb = water.tb
    frac = water.frac
    for b in prange(bodies.pos.shape[0]):
        _immersed(b, bodies, params, fb, tb, frac)


@njit(cache=True, inline="always")
def _immersed(b, bodies, params, fb, tb, frac):
    """:func:`update` of body ``b``."""
    rhow_g = params[P_RHOW] * params[P_G]
    pos = bodies.pos
    a = bodies.size[b]
    v = a * a * a
    if params[P_EXACT] < 0.5:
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
        x, y, z = pos[b, 0], pos[b, 1], pos[b, 2]
        vim, bx, by, bz = cube_immersed(x, y, z, bodies.quat[b], a, CUBE_FACES, CUBE_NORMALS)
        f = rhow_g * vim
        fb[b, 0] = 0.0
        fb[b, 1] = 0.0
        fb[b, 2] = f
        tx, ty, tz = cross3(bx - pos[b, 0], by - pos[b, 1], bz - pos[b, 2], 0.0, 0.0, f)
        tb[b, 0] = tx
        tb[b, 1] = ty
        tb[b, 2] = tz
    frac[b] = vim / v


update = threaded(_update, "update")


@njit(cache=True, inline="always")
def apply(b, bodies, water, params, load):
    """The force and torque ``load`` (N, N m: a 6-tuple) of body ``b`` with its buoyancy of the
    last :func:`update` added."""
    fb, tb = water.fb, water.tb
    return (
        load[0] + fb[b, 0], load[1] + fb[b, 1], load[2] + fb[b, 2],
        load[3] + tb[b, 0], load[4] + tb[b, 1], load[5] + tb[b, 2],
    )  # fmt: skip


_cache.end(_CACHE)
