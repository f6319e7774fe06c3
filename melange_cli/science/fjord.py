"""The fjord in front of a glacier, found from a DEM (pure arrays in, a mask and numbers out).

Heights above sea level on a regular grid (a mosaic less its geoid) and one point on the water
or mélange give:

1. **Fjord surface**: cells within ``iceberg_max`` of sea level (−10 m to ``iceberg_max``) and
   flatter than ``max_slope_deg`` (a rock shore a few metres above the sea is steep; water and
   mélange are flat but for bergs, whose holes are filled in step 3); steep steps narrower than
   ``STEP_BRIDGE_M`` with flat surface on both sides (a mélange front) are bridged.
2. **Along the fjord**: the geodesic distance from the point through fjord-surface cells
   (Dijkstra on blocks of ``route_cell_m``, 8 neighbours); cells further than ``radius_m`` are
   cut off, and of the rest the cells connected to the point (on the fine grid) kept.
3. Holes (bergs, no data) inside the connected surface are filled.
4. **Ice cliff**: cells outside the fjord, within ``CLIFF_RING_M`` of it, standing above
   ``iceberg_max`` (a glacier front stands tens of metres above the mélange in one or two cells;
   rock shores rise from a few metres). Its largest connected cluster is the glacier; none means
   the point is in open sea (or a lake) with no glacier within the radius.
5. **Glacier reach**: the high cells within ``glacier_reach_m`` of the fjord whose nearest fjord
   cell faces the cliff (not the rock walls) are added, so that a terminus found later from a
   strip (``terminus = "auto"``) has its cliff inside the polygon and may have retreated a
   little.
6. **Seaward point**: the fjord cell furthest along the fjord from the cliff, at least two
   cells from the fjord's edge.

Confidence = the cliff's length across the fjord over the fjord's mean width (capped at 1) ×
the fraction of fjord cells with data.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import MelangeError

MAX_SLOPE_DEG = 10.0  # fjord surface is flatter than this (rock shores are steeper)
LOW_M = -10.0  # heights below this are not sea surface (as in the profile step)
CLIFF_RING_M = 40.0  # a cliff stands above iceberg_max this near the fjord (m; at least 2 cells)
GLACIER_REACH_M = 400.0  # glacier kept beyond the cliff (m): a terminus found later has its cliff inside
ROUTE_CELL_M = 50.0  # the grid the along-fjord distance is computed on (m)
SNAP_CELLS = 3  # a point on a berg or a steep patch snaps to fjord surface this near
STEP_BRIDGE_M = 20.0  # steep steps this narrow between flat water or mélange are bridged (m)


@dataclass(frozen=True)
class FoundFjord:
    """A fjord found from a DEM.

    Attributes
    ----------
    mask : ndarray of bool
        The fjord (water and mélange, holes filled), on the DEM's grid.
    polygon_mask : ndarray of bool
        ``mask`` plus the glacier reach: what the fjord polygon outlines.
    cliff : ndarray of bool
        The ice-cliff cells (glacier front) next to the fjord.
    seaward_rc : (int, int)
        Row, column of the seaward point.
    start_rc : (int, int)
        Row, column the search started from (the point, snapped to fjord surface).
    area_m2 : float
        Area of ``mask`` (m²).
    length_m : float
        Along-fjord distance from the cliff to the seaward point (m).
    mean_width_m : float
        ``area_m2 / length_m`` (m).
    cliff_distance_m : float
        Along-fjord distance from the point to the nearest cliff cell (m).
    cliff_length_m : float
        Extent of the cliff across the fjord (m, the longer side of its oriented extent).
    confidence : float
        In [0, 1] (module docstring).
    """

    mask: np.ndarray
    polygon_mask: np.ndarray
    cliff: np.ndarray
    seaward_rc: tuple[int, int]
    start_rc: tuple[int, int]
    area_m2: float
    length_m: float
    mean_width_m: float
    cliff_distance_m: float
    cliff_length_m: float
    confidence: float


def slope_deg(z: np.ndarray, cell_m: float) -> np.ndarray:
    """Slope (degrees) of a height grid (m) with square cells of ``cell_m`` (NaN next to NaN)."""
    gy, gx = np.gradient(np.asarray(z, float), cell_m)
    return np.degrees(np.arctan(np.hypot(gx, gy)))


def _blocks(mask: np.ndarray, k: int) -> np.ndarray:
    """``mask`` as blocks of k × k cells: an array (rows, k, cols, k), padded with False."""
    ny, nx = mask.shape
    m = np.pad(mask, ((0, -ny % k), (0, -nx % k)))
    return m.reshape(m.shape[0] // k, k, m.shape[1] // k, k)


def _pairs(shape: tuple[int, int], dr: int, dc: int):
    """Slices (a, b) of an array of ``shape`` pairing each cell with its (dr, dc) neighbour."""
    ny, nx = shape
    c0, c1 = max(0, -dc), nx - max(0, dc)
    return (slice(0, ny - dr), slice(c0, c1)), (slice(dr, ny), slice(c0 + dc, c1 + dc))


def route_distance(passable: np.ndarray, sources: np.ndarray, cell_m: float,
                   limit_m: float = np.inf) -> np.ndarray:
    """Shortest distance (m) from the ``sources`` cells through ``passable`` cells (8 neighbours,
    diagonal steps √2 cells); inf where not reached within ``limit_m``."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra

    idx = np.arange(passable.size).reshape(passable.shape)
    rows, cols, weights = [], [], []
    for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
        a, b = _pairs(passable.shape, dr, dc)
        both = passable[a] & passable[b]
        rows.append(idx[a][both])
        cols.append(idx[b][both])
        weights.append(np.full(int(both.sum()), np.hypot(dr, dc) * cell_m))
    r, c, w = (np.concatenate(v) for v in (rows, cols, weights))
    graph = coo_matrix((w, (r, c)), shape=(passable.size, passable.size)).tocsr()
    start = idx[sources & passable]
    if start.size == 0:
        return np.full(passable.shape, np.inf)
    dist = dijkstra(graph, directed=False, indices=start, limit=limit_m, min_only=True)
    return dist.reshape(passable.shape)


def _along_fjord(surface: np.ndarray, sources: np.ndarray, cell_m: float, route_cell_m: float,
                 limit_m: float = np.inf) -> np.ndarray:
    """:func:`route_distance` on blocks of about ``route_cell_m`` (a block is passable when any
    of its cells is, a source when any is), back on the fine grid (m): each cell gets its
    block's distance, so a narrow margin along a cliff or a shore is reached too."""
    k = max(1, int(round(route_cell_m / cell_m)))
    coarse_sources = _blocks(sources, k).any(axis=(1, 3))
    coarse_surface = _blocks(surface, k).any(axis=(1, 3)) | coarse_sources
    d = route_distance(coarse_surface, coarse_sources, cell_m * k, limit_m)
    return np.repeat(np.repeat(d, k, axis=0), k, axis=1)[:surface.shape[0], :surface.shape[1]]


def _snap(surface: np.ndarray, rc: tuple[int, int], cells: int) -> tuple[int, int] | None:
    r, c = rc
    r0, c0 = max(r - cells, 0), max(c - cells, 0)
    win = surface[r0:r + cells + 1, c0:c + cells + 1]
    if not win.any():
        return None
    rr, cc = np.nonzero(win)
    best = np.argmin((rr + r0 - r) ** 2 + (cc + c0 - c) ** 2)
    return int(rr[best] + r0), int(cc[best] + c0)


def _extent(cells: np.ndarray, cell_m: float) -> float:
    """The longer side (m) of the oriented extent of a set of cells (principal axes)."""
    rc = np.argwhere(cells).astype(float)
    if len(rc) < 2:
        return cell_m
    rc -= rc.mean(0)
    _, vecs = np.linalg.eigh(rc.T @ rc)
    proj = rc @ vecs[:, -1]
    return float((proj.max() - proj.min() + 1.0) * cell_m)


def find_fjord(z: np.ndarray, cell_m: float, start_rc: tuple[int, int], iceberg_max: float,
               radius_m: float, *, max_slope: float = MAX_SLOPE_DEG,
               glacier_reach_m: float = GLACIER_REACH_M, route_cell_m: float = ROUTE_CELL_M
               ) -> FoundFjord:
    """Find the fjord connected to ``start_rc`` (module docstring).

    Parameters
    ----------
    z : ndarray
        Heights above sea level (m) on a north-up grid of square cells; NaN = no data.
    cell_m : float
        Cell size (m).
    start_rc : (int, int)
        Row, column of the point given (on the water or mélange).
    iceberg_max : float
        Freeboards above this (m) are icebergs, glacier or land.
    radius_m : float
        The fjord is cut this far from the point, along the fjord (m).

    Raises
    ------
    MelangeError
        The point has no data, lies on land or glacier, or no glacier front is found within
        the radius (open sea, a lake).
    """
    from scipy import ndimage

    z = np.asarray(z, float)
    r, c = start_rc
    if not (0 <= r < z.shape[0] and 0 <= c < z.shape[1]):
        raise MelangeError("the point lies outside the DEM")
    here = z[r, c]
    if not np.isfinite(here):
        near = z[max(r - SNAP_CELLS, 0):r + SNAP_CELLS + 1, max(c - SNAP_CELLS, 0):c + SNAP_CELLS + 1]
        if not np.isfinite(near).any():
            raise MelangeError("the DEM has no data at the point")
    elif here > iceberg_max:
        raise MelangeError(f"the point is on land or on the glacier: {here:.1f} m above sea level "
                           f"(the fjord's water and mélange lie below iceberg_max {iceberg_max:g} "
                           "m); give a point on the mélange")
    with np.errstate(invalid="ignore"):
        low = (z >= LOW_M) & (z <= iceberg_max)
        surface = low & (slope_deg(z, cell_m) <= max_slope)
    # a steep step inside the fjord (a mélange front, a berg's edge) is bridged where it lies
    # between flat surface on both sides; a rock shore, flat on one side only, is not
    bridge = max(1, int(math.ceil(STEP_BRIDGE_M / cell_m)))
    surface = low & ndimage.binary_closing(surface, np.ones((3, 3)), iterations=bridge,
                                           border_value=1)
    start = _snap(surface, (r, c), SNAP_CELLS)
    if start is None:
        raise MelangeError(f"no flat water or mélange within {SNAP_CELLS * cell_m:g} m of the "
                           "point (a steep shore, an iceberg?); give a point on the mélange")
    seed = np.zeros_like(surface)
    seed[start] = True
    from_point = _along_fjord(surface, seed, cell_m, route_cell_m, radius_m)
    reached = surface & np.isfinite(from_point)
    labels, _ = ndimage.label(reached, structure=np.ones((3, 3)))
    fjord = labels == labels[start] if labels[start] else reached
    fjord = ndimage.binary_fill_holes(fjord)
    ring_cells = max(2, int(math.ceil(CLIFF_RING_M / cell_m)))
    ring = ndimage.binary_dilation(fjord, np.ones((3, 3)), iterations=ring_cells) & ~fjord
    with np.errstate(invalid="ignore"):
        high = z > iceberg_max
    cliff = ring & high
    cl, n = ndimage.label(cliff, structure=np.ones((3, 3)))
    if n == 0:
        raise MelangeError(f"no glacier front within {radius_m / 1000:g} km along the water from "
                           "the point (open sea or a lake?): give a point on the mélange in front "
                           "of the glacier, or a larger --radius")
    sizes = ndimage.sum(cliff, cl, index=np.arange(1, n + 1))
    cliff = cl == 1 + int(np.argmax(sizes))
    from_cliff = _along_fjord(fjord, cliff, cell_m, route_cell_m)
    from_cliff = np.where(fjord, from_cliff, np.inf)
    inner = ndimage.binary_erosion(fjord, np.ones((3, 3)), iterations=2)
    pick = np.where(inner & np.isfinite(from_cliff), from_cliff, -1.0)
    if pick.max() < 0:
        pick = np.where(fjord & np.isfinite(from_cliff), from_cliff, -1.0)
    sr, sc = np.unravel_index(int(np.argmax(pick)), pick.shape)
    length = float(pick[sr, sc]) + cell_m
    # the glacier beyond the cliff: high cells whose nearest fjord cell faces the cliff (not
    # the rock walls beside it), within the reach
    facing = fjord & ndimage.binary_dilation(cliff, np.ones((3, 3)), iterations=ring_cells + 1)
    d, (ir, ic) = ndimage.distance_transform_edt(~fjord, return_indices=True)
    glacier = high & (d * cell_m <= glacier_reach_m) & facing[ir, ic]
    gl, gn = ndimage.label(glacier | cliff, structure=np.ones((3, 3)))
    keep = np.unique(gl[cliff])
    glacier = np.isin(gl, keep[keep > 0])
    polygon_mask = ndimage.binary_fill_holes(fjord | glacier)
    area = float(fjord.sum()) * cell_m ** 2
    width = area / max(length, cell_m)
    cliff_len = _extent(cliff, cell_m)
    valid = float(np.isfinite(z[fjord]).mean()) if fjord.any() else 0.0
    d_cliff = float(from_cliff[start]) if np.isfinite(from_cliff[start]) else float("nan")
    return FoundFjord(fjord, polygon_mask, cliff, (int(sr), int(sc)), start, area, length, width,
                      d_cliff, cliff_len, float(min(1.0, cliff_len / max(width, cell_m)) * valid))


def mask_polygon(mask: np.ndarray, transform, simplify_m: float = 0.0):
    """The largest polygon outlining ``mask`` (True cells) on a grid with an affine
    ``transform`` (rasterio's), holes dropped, simplified to ``simplify_m`` (CRS units)."""
    import shapely
    from rasterio.features import shapes
    from shapely.geometry import Polygon, shape

    polys = [shape(g) for g, v in shapes(mask.astype(np.uint8), mask=mask, transform=transform)
             if v == 1]
    if not polys:
        raise MelangeError("the fjord mask is empty")
    big = max(polys, key=lambda p: p.area)
    out = Polygon(big.exterior)
    if simplify_m > 0:
        out = shapely.simplify(out, simplify_m, preserve_topology=True)
    return out
