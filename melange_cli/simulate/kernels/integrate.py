"""The time step: velocity-Verlet kick and drift, the body forces (contact sums, walls, gravity,
buoyancy, drag, damping) with the closing half kick, the compiled step loop with its section
timers, the state check, and the loop's specialisations per contact mode.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from llvmlite import ir
from numba import njit, prange, types
from numba.core import cgutils
from numba.extending import intrinsic

from . import _cache
from .contact import FMA, contact_coefficients
from .fix_buoyancy import buoyancy
from .fix_wall import box_walls, needs_walls, sphere_walls
from .neighbor import displacement_top2, update_subspheres
from .pair_box import box_frames, box_pair_forces
from .pair_sphere import pair_forces
from .params import (
    P_BETA,
    P_DRAG,
    P_DRAGH,
    P_DT,
    P_ESTAR_W,
    P_GSTAR_W,
    P_GX,
    P_GY,
    P_GZ,
    P_LOCAL,
    P_SETTLE,
    P_VT,
    P_XT,
)
from .specialise import specialise
from .threads import serial

_CACHE = _cache.begin("integrate")

BOX = False  # the templates' contact mode (true cubes); each specialisation binds its own


@njit(parallel=True, cache=True, fastmath=FMA)
def kick_drift(pos, vel, omg, quat, force, torque, mass, inert, dt, threads):
    """First half of velocity Verlet: half kick, full drift, orientation update (on ``threads``
    threads: see :func:`.threads.serial`)."""
    n = pos.shape[0]
    if serial(threads):
        for b in range(n):
            _kick_drift(b, pos, vel, omg, quat, force, torque, mass, inert, dt)
    else:
        for b in prange(n):
            _kick_drift(b, pos, vel, omg, quat, force, torque, mass, inert, dt)


@njit(cache=True, inline="always", fastmath=FMA)
def _kick_drift(b, pos, vel, omg, quat, force, torque, mass, inert, dt):
    """:func:`kick_drift` of body ``b``."""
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
    bstart, acc, spos, srad, rot, pos, vel, omg, mass, inert, size, whist, wtouch, bhist, bid, fb, tb, frac,
    cdrag, params, force, torque, fdrag, bwall, bov, ben, hdt,
):  # fmt: skip
    """Total force and torque on each body, then the closing half kick of velocity Verlet.

    Sums what acts on the body's contact spheres (the pair-force chunks of
    :func:`.pair_sphere.pair_forces`, and the walls and bulges of :func:`.fix_wall.sphere_walls`) and
    adds gravity, buoyancy, drag and the settling damping; then kicks over ``hdt`` = dt/2 (s; 0 = no
    kick).  Drag is linear in velocity, ``-Cw * 2 sqrt(m rho_w g a^2) * f_im * v`` (Cw = fraction of the
    critical damping of free heave, f_im = immersed volume fraction); the same time constant damps
    rotation.  ``fdrag`` receives the drag x-force (N); ``bwall`` the x-forces on the body (N) of the
    terminus, the side walls and bulges, the end wall, and the bulges alone; ``bov`` the largest wall
    overlap / radius and ``ben`` the wall elastic energy (J).  With a local damping coefficient alpha > 0
    (PFC's non-viscous "local damping"), each component of the total force and torque loses ``alpha |F|``
    against the body's velocity: ``F - alpha |F| sign(v)``.

    Two passes: the first sums the chunks and finishes every body none of whose spheres is near a
    wall (most of them); the second adds the wall contacts of the rest and finishes them.  Keeping
    the wall code out of the first loop makes it 1.5-2x faster (measured on 15,360 spheres).  Both
    loop on the calling thread where :func:`.threads.serial` says so.
    """
    ew = params[P_ESTAR_W]
    ktc, cnc, ctc = contact_coefficients(ew, params[P_GSTAR_W], params[P_BETA])
    coef = (ew, ktc, cnc, ctc)
    nb = mass.shape[0]
    walled = np.zeros(nb, np.bool_)
    if serial(acc.shape[0]):
        for b in range(nb):
            walled[b] = _contact_pass(
                b, bstart, acc, spos, srad, pos, vel, omg, mass, inert, size, wtouch, bid, fb, tb, frac,
                cdrag, params, force, torque, fdrag, bwall, bov, ben, hdt,
            )  # fmt: skip
        for b in range(nb):
            if walled[b]:
                _wall_pass(
                    b, bstart, spos, srad, rot, pos, vel, omg, mass, inert, size, whist, wtouch, bhist, bid,
                    fb, tb, frac, cdrag, params, force, torque, fdrag, bwall, bov, ben, hdt, coef,
                )  # fmt: skip
    else:
        for b in prange(nb):
            walled[b] = _contact_pass(
                b, bstart, acc, spos, srad, pos, vel, omg, mass, inert, size, wtouch, bid, fb, tb, frac,
                cdrag, params, force, torque, fdrag, bwall, bov, ben, hdt,
            )  # fmt: skip
        for b in prange(nb):
            if walled[b]:
                _wall_pass(
                    b, bstart, spos, srad, rot, pos, vel, omg, mass, inert, size, whist, wtouch, bhist, bid,
                    fb, tb, frac, cdrag, params, force, torque, fdrag, bwall, bov, ben, hdt, coef,
                )  # fmt: skip


@njit(cache=True, inline="always", fastmath=FMA)
def _contact_pass(
    b, bstart, acc, spos, srad, pos, vel, omg, mass, inert, size, wtouch, bid, fb, tb, frac, cdrag, params,
    force, torque, fdrag, bwall, bov, ben, hdt,
):  # fmt: skip
    """First pass of :func:`_body_forces` on body ``b``: sum its chunks (clearing them) and finish it,
    unless one of its spheres is near a wall: then store the sums and return True."""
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
        near = near or needs_walls(s, spos, srad, wtouch, bid, params)
    if near:  # the second pass finishes it
        force[b, 0] = fx
        force[b, 1] = fy
        force[b, 2] = fz
        torque[b, 0] = tx
        torque[b, 1] = ty
        torque[b, 2] = tz
        return True
    if bov[b] != 0.0:  # off the walls since the last step (no wall force without overlap)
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
    return False


def _wall_pass_template(
    b, bstart, spos, srad, rot, pos, vel, omg, mass, inert, size, whist, wtouch, bhist, bid, fb, tb, frac,
    cdrag, params, force, torque, fdrag, bwall, bov, ben, hdt, coef,
):  # fmt: skip
    """Second pass of :func:`_body_forces` on body ``b``: add its wall and bulge contacts to the
    sums the first pass stored, and finish it."""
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
            f0, f1, f2, t0, t1, t2, o, e, w0, w1, w2, w3 = box_walls(
                b, pos, rot, size, vel, omg, mass, whist, wtouch, bhist, bid, params, coef
            )
        else:
            f0, f1, f2, t0, t1, t2, o, e, w0, w1, w2, w3 = sphere_walls(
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

    Each step is :func:`kick_drift` (and :func:`.neighbor.update_subspheres` for clumps), the terminus
    move, the displacement check every ``check_every`` steps (counted from ``steps0``),
    :func:`.fix_buoyancy.buoyancy` every ``buoyancy_every`` steps (``buoyancy_mode`` -1 = off),
    :func:`.pair_sphere.pair_forces` and :func:`body_forces_spheres` with the closing half kick.  Returns
    the steps done and whether the last of them stopped after its drift because the neighbour list must be
    rebuilt (the caller rebuilds and finishes that step).  ``cycles[k]`` accumulates the
    time-stamp-counter ticks of section :data:`SECTIONS` [k].
    """
    dt = params[P_DT]
    single = spos.shape[0] == pos.shape[0]
    threads = acc.shape[0]  # one pair-force chunk per thread
    for k in range(nsteps):
        c0 = _cycles()
        kick_drift(pos, vel, omg, quat, force, torque, mass, inert, dt, threads)
        if BOX:
            box_frames(quat, rot, threads)
        elif not single:
            update_subspheres(pos, quat, sbody, soff, spos, threads)
        if move_terminus:
            params[P_XT] = params[P_XT] + params[P_VT] * dt
        c1 = _cycles()
        cycles[0] += c1 - c0
        step = steps0 + k + 1
        if step % check_every == 0:
            a, b = displacement_top2(spos, spos0, d2, threads)
            c0 = _cycles()
            cycles[1] += c0 - c1
            c1 = c0
            if a + b > skin:
                return k + 1, True
        if buoyancy_mode >= 0 and step % buoyancy_every == 0:
            buoyancy(pos, quat, size, buoyancy_mode, params, fb, tb, frac, threads)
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


# BOX: oriented-box (true cube) contacts; otherwise spheres or clumps of spheres.  A run calls only
# the pair of its mode, so a sphere run never compiles the box code (and the reverse).
_wall_pass_spheres = njit(cache=True, inline="always", fastmath=FMA)(
    specialise(_wall_pass_template, "_wall_pass_spheres", BOX=False)
)
_wall_pass_boxes = njit(cache=True, inline="always", fastmath=FMA)(
    specialise(_wall_pass_template, "_wall_pass_boxes", BOX=True)
)
_wall_pass = _wall_pass_spheres  # the template's; each body-forces specialisation binds its mode's
body_forces_spheres = njit(parallel=True, cache=True, fastmath=FMA)(
    specialise(_body_forces, "body_forces_spheres", BOX=False, _wall_pass=_wall_pass_spheres)
)
body_forces_boxes = njit(parallel=True, cache=True, fastmath=FMA)(
    specialise(_body_forces, "body_forces_boxes", BOX=True, _wall_pass=_wall_pass_boxes)
)
advance_spheres = njit(cache=True)(specialise(_advance, "advance_spheres", BOX=False))
advance_boxes = njit(cache=True)(specialise(_advance, "advance_boxes", BOX=True))


def step_kernels(box: bool):
    """The (``advance``, ``body_forces``) kernels of a run's contact mode."""
    return (advance_boxes, body_forces_boxes) if box else (advance_spheres, body_forces_spheres)


def step_kernels_cached(box: bool) -> bool:
    """Whether the step loop of this contact mode is compiled already, in this process or in the
    on-disk cache (a first run otherwise spends a minute or two compiling it)."""
    loop = step_kernels(box)[0]
    return bool(loop.overloads) or any(Path(loop._cache._cache_path).glob(f"*.{loop.__name__}-*.nbi"))


_cache.end(_CACHE)
