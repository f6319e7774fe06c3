"""The walls (LAMMPS' fix wall): terminus, end wall, side walls, floor and the bulges of rugged side
walls, for contact spheres and for true cubes, with their tangential springs.

Walls: terminus (plane x = x_t, normal +x, moving at V), end wall (x = x_e, normal -x, removable),
side walls y = 0 and y = W, floor z = -D, and for rugged walls a lattice of cuboid bulges on both
side walls.  Wall tangential springs live in ``whist (M, NWALL, 3)``; bulge springs in
``bhist (M, NBSLOT, 3)`` keyed by bulge id ``bid (M, NBSLOT)``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..boxgeom import box_box, box_plane, hertz_overlap, patch_damping
from . import _cache
from .contact import contact_force, cross3
from .params import (
    P_BCLEAR,
    P_BSIZE,
    P_BSPACE,
    P_BTHICK,
    P_BX0,
    P_BXMAX,
    P_BZ0,
    P_BZMAX,
    P_BZMIN,
    P_DT,
    P_ENDON,
    P_FLOORON,
    P_MU_W,
    P_RUGGED,
    P_SIDEON,
    P_TERMON,
    P_VT,
    P_WIDTH,
    P_XE,
    P_XT,
    P_ZFLOOR,
)

_CACHE = _cache.begin("fix_wall")

NWALL = 5  # wall slots: 0 terminus, 1 end wall, 2 side y=0, 3 side y=W, 4 floor
BULGE_SIDE_KEY = 100_000_000  # bulge ids: side * BULGE_SIDE_KEY + column * 1000 + (row + 500)
NBSLOT = 4  # bulge contact slots per sub-sphere or box (_old_ids / _old_springs read the four as tuples)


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
    wx, wy, wz = cross3(omg[b, 0], omg[b, 1], omg[b, 2], rx, ry, rz)
    fx, fy, fz, fn, en, d0, d1, d2 = contact_force(
        nx, ny, nz, delta, rstar, mass[b], vel[b, 0] + wx - vwx, vel[b, 1] + wy, vel[b, 2] + wz,
        xi[0], xi[1], xi[2], coef[0], coef[1], coef[2], coef[3], mu, dt,
    )
    xi[0] += d0
    xi[1] += d1
    xi[2] += d2
    tx, ty, tz = cross3(rx, ry, rz, fx, fy, fz)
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
def needs_walls(s, spos, srad, wtouch, bid, params):
    """Whether contact sphere ``s`` may touch a wall or bulge, or holds wall springs to clear; most
    spheres do not, and :func:`.integrate.body_forces_spheres` finishes them without the wall code."""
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
def sphere_walls(s, b, spos, srad, pos, vel, omg, mass, whist, wtouch, bhist, bid, params, coef):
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
def box_walls(b, pos, rot, size, vel, omg, mass, whist, wtouch, bhist, bid, params, coef):
    """The wall and bulge contacts of box body ``b`` (``shape = "box"``); returns what
    :func:`sphere_walls` returns.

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


_cache.end(_CACHE)
