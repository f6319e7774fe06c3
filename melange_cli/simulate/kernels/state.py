"""The state arrays the kernels take, grouped by role as typed records (NamedTuples, which numba
passes as one argument and reads field by field at no cost).

Units are SI (m, s, kg, N); shapes use N bodies, M contact spheres and K listed pairs.

numba's parallel loops lose what their bodies write through an array held in a record (the write
is dropped as dead code, silently); reading through one is safe.  So a loop under ``prange``
reads the records and writes only arrays handed to it on their own, taken from the records at
the top of its kernel; kernels that run on one thread, and functions a parallel loop calls without
inlining them, may write through records.

Every kernel module's cache key covers this file (:func:`._cache.sources`): numba's cache tells
records apart by their field types, not their field names.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

NWALL = 5  # wall slots: 0 terminus, 1 end wall, 2 side y = 0, 3 side y = W, 4 floor
NBSLOT = 4  # bulge contact slots per contact sphere or box


class Bodies(NamedTuple):
    """The rigid bodies (icebergs).

    Attributes
    ----------
    pos, vel, omg : (N, 3) arrays
        Centre (m), velocity (m/s) and angular velocity in the world frame (1/s).
    quat : (N, 4) array
        Orientation (w, x, y, z).
    rot : (N, 3, 3) array
        Body axes as columns (world frame; box mode only).
    mass, inert, size : (N,) arrays
        Mass (kg), moment of inertia (kg m2, isotropic for a cube) and cube side a (m).
    force, torque : (N, 3) arrays
        Total force (N) and torque about the centre (N m) of the last force call.
    """

    pos: np.ndarray
    vel: np.ndarray
    omg: np.ndarray
    quat: np.ndarray
    rot: np.ndarray
    mass: np.ndarray
    inert: np.ndarray
    size: np.ndarray
    force: np.ndarray
    torque: np.ndarray


class Spheres(NamedTuple):
    """The contact spheres: one per body (spheres; boxes' bounding spheres) or a clump's.

    Attributes
    ----------
    spos : (M, 3) array
        World position (m); the bodies' ``pos`` itself where each body is one sphere.
    srad : (M,) array
        Radius (m).
    sbody : (M,) int64 array
        Owning body.
    soff : (M, 3) array
        Offset from the body centre in the body frame (m).
    bstart : (N + 1,) int64 array
        The spheres of body b are ``bstart[b]:bstart[b + 1]``.
    spos0 : (M, 3) array
        Positions at the last neighbour build (m).
    d2 : (M,) array
        Squared displacements since then (m2), scratch of the displacement check.
    """

    spos: np.ndarray
    srad: np.ndarray
    sbody: np.ndarray
    soff: np.ndarray
    bstart: np.ndarray
    spos0: np.ndarray
    d2: np.ndarray


class Pairs(NamedTuple):
    """The neighbour pairs and the pair-force buffers.

    Attributes
    ----------
    pi, pj : (K,) int32 arrays
        The two spheres of each pair (pi < pj, rows sorted by pi).
    hist : (K, 3) array
        Tangential spring of each pair (m).
    acc : (T, M, 6) array
        Force (N) and torque (N m) on each sphere, one chunk per thread, cleared when summed.
    stats : (T, 3) array
        Per chunk: largest overlap / smaller radius, elastic energy (J), touching pairs.
    """

    pi: np.ndarray
    pj: np.ndarray
    hist: np.ndarray
    acc: np.ndarray
    stats: np.ndarray


class WallContacts(NamedTuple):
    """The springs of wall and bulge contacts, and what the walls did in the last force call.

    Attributes
    ----------
    whist : (M, NWALL, 3) array
        Tangential spring of each sphere (box) at each wall slot (m).
    wtouch : (M,) uint8 array
        1 where a sphere touched a wall in the last force call (its springs may need clearing).
    bhist : (M, NBSLOT, 3) array
        Tangential springs of the bulge contacts (m), keyed by ``bid``.
    bid : (M, NBSLOT) int64 array
        The bulge of each slot (-1: free; slots fill from 0).
    bwall : (N, 4) array
        x-forces on each body (N): of the terminus, the side walls and bulges, the end wall, the
        bulges alone.
    bov : (N,) array
        Largest wall or bulge overlap / contact radius of each body.
    ben : (N,) array
        Elastic energy of each body's wall and bulge contacts (J).
    """

    whist: np.ndarray
    wtouch: np.ndarray
    bhist: np.ndarray
    bid: np.ndarray
    bwall: np.ndarray
    bov: np.ndarray
    ben: np.ndarray


class Water(NamedTuple):
    """Buoyancy, held between updates, and drag.

    Attributes
    ----------
    fb, tb : (N, 3) arrays
        Buoyant force (N) and torque (N m) of the last update.
    frac : (N,) array
        Immersed volume fraction at the last update.
    cdrag : (N,) array
        Critical damping of free heave, 2 sqrt(m rho_w g a^2) (kg/s); times the drag coefficient
        and ``frac``, the drag coefficient of the body.
    fdrag : (N,) array
        x-force of the drag on each body in the last force call (N).
    """

    fb: np.ndarray
    tb: np.ndarray
    frac: np.ndarray
    cdrag: np.ndarray
    fdrag: np.ndarray
