"""The neighbour list: contact-sphere positions, the displacement check, cells, the pair search, the
CSR half list and the carrying of tangential springs across rebuilds (LAMMPS' neigh_* and the
``dangerous builds`` count).

Pairs (K): a half neighbour list (i < j, different bodies) in CSR form ``rowptr (M+1)``, ``pj (K)``
with rows sorted, plus ``pi (K)``.  The tangential spring ``hist (K,3)`` travels with a pair across
rebuilds.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from . import _cache
from .contact import rotate_vector
from .threads import threaded

_CACHE = _cache.begin("neighbor")


@njit(cache=True, inline="always")
def _place_subsphere(s, bodies, spheres, spos):
    b = spheres.sbody[s]
    soff = spheres.soff
    rx, ry, rz = rotate_vector(bodies.quat[b], soff[s, 0], soff[s, 1], soff[s, 2])
    pos = bodies.pos
    spos[s, 0] = pos[b, 0] + rx
    spos[s, 1] = pos[b, 1] + ry
    spos[s, 2] = pos[b, 2] + rz


def _update_subspheres(bodies, spheres, threads):
    """World positions of the clump spheres from the body pose (on ``threads`` threads: see
    :func:`.threads.serial`)."""
    spos = spheres.spos  # written in the loop: handed to it on its own (see .state)
    for s in prange(spos.shape[0]):
        _place_subsphere(s, bodies, spheres, spos)


update_subspheres = threaded(_update_subspheres, "update_subspheres")


@njit(cache=True, inline="always")
def _displacement2(s, spos, spos0, d2):
    dx = spos[s, 0] - spos0[s, 0]
    dy = spos[s, 1] - spos0[s, 1]
    dz = spos[s, 2] - spos0[s, 2]
    d2[s] = dx * dx + dy * dy + dz * dz


def _displacement_top2(spheres, threads):
    """The two largest displacements (m) of contact spheres since the last neighbour build (on
    ``threads`` threads: see :func:`.threads.serial`)."""
    d2 = spheres.d2  # written in the loop: handed to it on its own (see .state)
    m = d2.shape[0]
    for s in prange(m):
        _displacement2(s, spheres.spos, spheres.spos0, d2)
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


displacement_top2 = threaded(_displacement_top2, "displacement_top2")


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


_cache.end(_CACHE)
