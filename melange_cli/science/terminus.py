"""The terminus line of a strip or cloud, found from its ice cliff (pure arrays in, a line out).

The glacier front stands tens of metres above the mélange (freeboards below ~30 m): gridded on
cells of a few tens of metres, the median height of each cell tells glacier from mélange, and
the terminus is where the glacier region meets the mélange, across the fjord.

1. Points (EPSG:3413 m, heights above sea level m) inside the fjord are gridded on square cells
   (``cell_m``, by default four times the mean point spacing, within 25–50 m); each cell with
   at least ``min_points`` gets the median height.
2. Glacier cells lie above ``threshold_m`` (the iceberg cut-off, 30 m) or, with ``"split"``,
   above the two-class (Otsu) split of the cell heights. Holes in the glacier (no data, a
   crevassed patch) are filled; the glacier region is its largest connected part that touches
   the fjord outline (icebergs float free of it; 8-connectivity). Empty cells between it and
   the mélange (up to three) are split between the two, nearest first.
3. Edges: every pair of neighbouring cells (8 neighbours), one in the glacier region and one
   mélange cell, its midpoint and the height step across it (the highest of three glacier
   cells inland minus the lowest of three mélange cells seaward).
4. A frame aligned with the fjord at the front: the principal axis of the fjord cells within
   one fjord width of the edges' median point is "along"; "across" is normal to it, and the
   along coordinate grows towards the mélange.
5. In each strip of the across coordinate one cell wide, the most seaward edge; those points,
   smoothed by a running median of five strips, continued straight from the ends (the trend
   of the last strips) to beyond both walls, clipped to the fjord and simplified, are the line.

Confidence = (fraction of the fjord's width at the line where an edge with a step of at least
``min_step_m`` was found) × min(1, median step / (2 ``min_step_m``)).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import ICEBERG_MAX_M
from ..errors import MelangeError
from .register import nmad

MIN_CELL_M, MAX_CELL_M = 25.0, 50.0
MIN_STEP_M = 15.0  # a cliff: at least this much higher than the mélange next to it (m)
SIMPLIFY_CELLS = 0.25  # the line is simplified to within this fraction of a cell
SMOOTH_STRIPS = 5  # running median across the fjord, in strips one cell wide
GAP_CELLS = 3  # glacier and mélange this many cells apart across no data still meet
# the 8 neighbours: a single profile crossing the grid diagonally is still one line of cells
NEIGHBOURS = ((0, 1), (0, -1), (1, 0), (-1, 0), (1, 1), (1, -1), (-1, 1), (-1, -1))
GOOD_CONFIDENCE = 0.5  # below this, a coarser grid is tried
MAX_CELL_FALLBACK_M = 200.0  # the coarsest grid tried (m)


@dataclass(frozen=True)
class TerminusDetection:
    """A terminus line found from the data, with how sure the detection is.

    Attributes
    ----------
    line : shapely LineString
        The terminus (EPSG:3413 m), reaching one cell beyond both fjord walls so that it
        splits the fjord polygon (:func:`melange_cli.science.profile.seaward_region`).
    confidence : float
        In [0, 1]: ``width_fraction × min(1, step_m / (2 min_step_m))``.
    width_fraction : float
        Fraction of the fjord's width at the line where a sharp step was found.
    step_m : float
        Median height step across the line (m) over the strips where an edge was found.
    residual_m : float
        NMAD (m) of the most seaward edge of each strip about the smoothed line.
    n_cells : int
        Grid cells with data used; ``n_points`` the points they hold.
    cell_m, threshold_m : float
        Grid cell size (m) and the height (m) above which a cell is glacier.
    n_points : int
    n_strips : int
        Strips across the fjord where a sharp step was found (of the width's ``n_strips_width``).
    n_strips_width : int
    coverage : float
        Fraction of the fjord's width at the line where the data reach it (cells with data
        within two cells of it): ``confidence / coverage`` tells how sure the detection is
        where there are data (a single profile: its crossing).
    seen : shapely LineString or MultiLineString
        The part of ``line`` across the strips where a sharp step was found (where the data
        show the cliff; the rest is continued from it); ``line`` itself where none was.
    """

    line: object
    confidence: float
    width_fraction: float
    step_m: float
    residual_m: float
    n_cells: int
    cell_m: float
    threshold_m: float
    n_points: int
    n_strips: int
    n_strips_width: int
    coverage: float = 1.0
    seen: object = None

    @property
    def where_data(self) -> float:
        """The confidence where the data reach the line: ``confidence / coverage`` (in [0, 1])."""
        return min(self.confidence / self.coverage, 1.0) if self.coverage > 0 else 0.0

    def as_record(self) -> dict:
        """The numbers (not the line) as record keys ``terminus_*``."""
        return {"terminus_confidence": self.confidence,
                "terminus_width_fraction": self.width_fraction,
                "terminus_step_m": self.step_m, "terminus_residual_m": self.residual_m,
                "terminus_coverage": self.coverage,
                "terminus_cells": self.n_cells, "terminus_cell_m": self.cell_m,
                "terminus_threshold_m": self.threshold_m, "terminus_detect_points": self.n_points}


def default_cell(n_points: int, area_m2: float) -> float:
    """Cell size (m): four times the mean spacing of ``n_points`` over ``area_m2``, in 25–50 m."""
    spacing = np.sqrt(area_m2 / max(n_points, 1))
    return float(np.clip(4.0 * spacing, MIN_CELL_M, MAX_CELL_M))


def otsu_split(values: np.ndarray, bin_m: float = 0.5) -> float:
    """The two-class (Otsu) split (m) of ``values``: the edge of a ``bin_m`` histogram that
    maximises the between-class variance (the middle of the edges that do, when the classes
    are apart)."""
    v = values[np.isfinite(values)]
    if v.size < 2 or v.max() - v.min() < bin_m:
        raise MelangeError("too few distinct heights to split into glacier and mélange")
    edges = np.arange(np.floor(v.min() / bin_m) * bin_m, v.max() + 2 * bin_m, bin_m)
    hist, _ = np.histogram(v, edges)
    centres = 0.5 * (edges[:-1] + edges[1:])
    w0 = np.cumsum(hist)[:-1].astype(float)
    s0 = np.cumsum(hist * centres)[:-1]
    w1 = v.size - w0
    s1 = (hist * centres).sum() - s0
    with np.errstate(divide="ignore", invalid="ignore"):
        between = w0 * w1 * (s0 / w0 - s1 / w1) ** 2
    between[~np.isfinite(between)] = -1.0
    # across an empty gap between the classes every edge splits alike: take the gap's middle
    top = np.flatnonzero(between >= between.max() * (1 - 1e-12))
    run = top[: 1 + int(np.argmax(np.diff(np.r_[top, top[-1] + 2]) > 1))]
    return float(0.5 * (edges[1 + run[0]] + edges[1 + run[-1]]))


def _cell_medians(ix: np.ndarray, iy: np.ndarray, z: np.ndarray, shape: tuple[int, int],
                  min_points: int) -> tuple[np.ndarray, np.ndarray]:
    """(median height per cell, NaN where fewer than ``min_points``; points per cell)."""
    cell = iy * shape[1] + ix
    order = np.lexsort((z, cell))
    cs, zs = cell[order], z[order]
    start = np.flatnonzero(np.r_[True, cs[1:] != cs[:-1]])
    count = np.diff(np.r_[start, cs.size])
    med = 0.5 * (zs[start + (count - 1) // 2] + zs[start + count // 2])
    grid = np.full(shape[0] * shape[1], np.nan)
    counts = np.zeros(shape[0] * shape[1], np.int64)
    keep = count >= min_points
    grid[cs[start[keep]]] = med[keep]
    counts[cs[start]] = count
    return grid.reshape(shape), counts.reshape(shape)


def _glacier_region(glacier: np.ndarray, empty: np.ndarray, fjord_mask: np.ndarray,
                    seaward_cell) -> np.ndarray:
    """The largest 8-connected part of the glacier cells touching the fjord outline, after
    bridging gaps of one empty cell between glacier cells and filling holes; of it, the largest
    4-connected part where that holds most of it (so that a berg touching the front only at
    a corner is left out, while a single profile crossing the grid diagonally is kept)."""
    from scipy import ndimage

    bridged = glacier | (ndimage.binary_closing(glacier, np.ones((3, 3), bool)) & empty)
    filled = ndimage.binary_fill_holes(bridged)
    labels, n = ndimage.label(filled, np.ones((3, 3), bool))
    if n == 0:
        return np.zeros_like(glacier)
    outline = fjord_mask & ~ndimage.binary_erosion(fjord_mask, border_value=0)
    touching = np.unique(labels[outline & filled])
    touching = touching[touching > 0]
    sizes = np.bincount(labels.ravel(), minlength=n + 1)
    pick = touching if touching.size else np.arange(1, n + 1)
    best = int(pick[np.argmax(sizes[pick])])
    region = labels == best
    parts, m = ndimage.label(region)
    if m > 1:
        counts = np.bincount(parts.ravel())[1:]
        if counts.max() >= 0.5 * counts.sum():
            region = parts == 1 + int(np.argmax(counts))
    if region[seaward_cell]:
        raise MelangeError("the seaward point lies on the glacier: the cells around it are "
                           "above the glacier threshold")
    return region


def _shift(a: np.ndarray, dr: int, dc: int, fill) -> np.ndarray:
    """``a`` moved by (dr, dc) cells: out[r, c] = a[r - dr, c - dc], ``fill`` where undefined."""
    out = np.full_like(a, fill)
    rs = slice(max(dr, 0), a.shape[0] + min(dr, 0))
    cs = slice(max(dc, 0), a.shape[1] + min(dc, 0))
    rs0 = slice(max(-dr, 0), a.shape[0] + min(-dr, 0))
    cs0 = slice(max(-dc, 0), a.shape[1] + min(-dc, 0))
    out[rs, cs] = a[rs0, cs0]
    return out


def _split_gaps(region: np.ndarray, melange: np.ndarray, empty: np.ndarray,
                max_gap: int = GAP_CELLS) -> tuple[np.ndarray, np.ndarray]:
    """Glacier and mélange grown into the empty cells between them (each empty cell within
    ``max_gap`` cells of both goes to the nearer), so that a front seen across a strip of no
    data (a shadow, an occluded cliff) still has an edge, midway across the gap."""
    from scipy import ndimage

    to_glacier = ndimage.distance_transform_edt(~region)
    to_melange = ndimage.distance_transform_edt(~melange)
    gap = empty & (to_glacier <= max_gap) & (to_melange <= max_gap)
    return region | (gap & (to_glacier < to_melange)), melange | (gap & (to_melange <= to_glacier))


def _edges(region: np.ndarray, melange: np.ndarray, zg: np.ndarray, zm: np.ndarray):
    """Midpoints (row, col, fractional) and height steps (m) of side-by-side glacier|mélange
    cells: the highest glacier height within three cells inland minus the lowest mélange height
    within three cells seaward (``zg``: glacier heights, -inf elsewhere; ``zm``: mélange
    heights, +inf elsewhere); NaN where neither side has a height that near."""
    rows, cols, steps = [], [], []
    for dr, dc in NEIGHBOURS:
        # neighbour q of glacier cell p = (r, c) at (r + dr, c + dc)
        r, c = np.nonzero(region & _shift(melange, -dr, -dc, False))
        if r.size == 0:
            continue
        high = np.fmax.reduce([_shift(zg, k * dr, k * dc, -np.inf)[r, c] for k in range(3)])
        low = np.fmin.reduce([_shift(zm, -k * dr, -k * dc, np.inf)[r, c] for k in (1, 2, 3)])
        with np.errstate(invalid="ignore"):
            step = high - low
        rows.append(r + 0.5 * dr)
        cols.append(c + 0.5 * dc)
        steps.append(np.where(np.isfinite(step), step, np.nan))
    if not rows:
        return np.empty(0), np.empty(0), np.empty(0)
    return np.concatenate(rows), np.concatenate(cols), np.concatenate(steps)


def _refine(strips: np.ndarray, coarse_n: np.ndarray, point_strip: np.ndarray,
            point_n: np.ndarray, high: np.ndarray, half_window: float
            ) -> tuple[np.ndarray, np.ndarray]:
    """The cliff's along position (m) in each strip, to within the point spacing.

    In each strip, among the points within ``half_window`` of the strip's coarse edge
    ``coarse_n``, the position that best splits high points (glacier, inland: smaller along
    coordinate) from low ones: the fewest high points beyond it plus low points before it.
    A strip whose points there are all high or all low keeps its coarse position. Returns the
    positions and which strips were refined.
    """
    lo = int(strips.min())
    lookup = np.full(int(strips.max()) - lo + 1, np.nan)
    lookup[strips - lo] = coarse_n
    j = point_strip - lo
    inside = (j >= 0) & (j < lookup.size)
    ref = np.full(point_n.shape, np.nan)
    ref[inside] = lookup[j[inside]]
    near = np.abs(point_n - ref) <= half_window  # NaN: False
    if not near.any():
        return coarse_n.copy(), np.zeros(coarse_n.size, bool)
    g, n, h = j[near], point_n[near], high[near]
    order = np.lexsort((n, g))
    g, n, h = g[order], n[order], h[order]
    start = np.flatnonzero(np.r_[True, g[1:] != g[:-1]])
    first = np.repeat(start, np.diff(np.r_[start, g.size]))
    low_before = np.cumsum(~h)
    high_incl = np.cumsum(h)
    base_low = np.where(first > 0, low_before[first - 1], 0)
    base_high = np.where(first > 0, high_incl[first - 1], 0)
    group_end = np.r_[start[1:], g.size] - 1
    total_high = np.repeat(high_incl[group_end] - np.where(start > 0, high_incl[start - 1], 0),
                           np.diff(np.r_[start, g.size]))
    # split after point i: low points up to i on the glacier side, high ones after i seaward
    errors = (low_before - base_low) + (total_high - (high_incl - base_high))
    pick = np.lexsort((np.arange(g.size), errors, g))
    best = pick[np.r_[True, g[pick][1:] != g[pick][:-1]]]
    after = np.minimum(best + 1, g.size - 1)
    same = g[after] == g[best]
    split = np.where(same, 0.5 * (n[best] + n[after]), n[best])
    size = np.diff(np.r_[start, g.size])
    both = (total_high[start] > 0) & (total_high[start] < size)  # a strip showing both sides
    out, refined = coarse_n.copy(), np.zeros(coarse_n.size, bool)
    at = np.searchsorted(strips - lo, g[best][both])
    out[at], refined[at] = split[both], True
    return out, refined


def _running_median(v: np.ndarray, window: int) -> np.ndarray:
    """Running median over ``window`` samples. The straight-line trend (fitted to a first,
    end-padded pass) is taken out first and the ends are mirrored, so that an oblique front
    keeps its ends and one odd sample at an end is outvoted like any other."""
    if v.size < 3:
        return v.copy()
    w = min(window, v.size if v.size % 2 else v.size - 1)
    h = w // 2
    i = np.arange(v.size, dtype=float)

    def median(u, mode):
        return np.median(np.lib.stride_tricks.sliding_window_view(np.pad(u, h, mode=mode), w),
                         axis=1)

    trend = np.polyval(np.polyfit(i, median(v, "edge"), 1), i)
    return trend + median(v - trend, "reflect")


def _end_trend(a: np.ndarray, n: np.ndarray, k: int = 5) -> float:
    """Slope dn/da of a least-squares line through the first ``k`` samples (0 for fewer than 2),
    kept within ±2 (a front at most ~63° from the cross-section)."""
    if a.size < 2:
        return 0.0
    a, n = a[:k], n[:k]
    da = a - a.mean()
    den = float((da * da).sum())
    return float(np.clip((da * (n - n.mean())).sum() / den, -2.0, 2.0)) if den > 0 else 0.0


def detect_terminus(x: np.ndarray, y: np.ndarray, z: np.ndarray, fjord, seaward: tuple[float, float],
                    threshold_m: float | str = ICEBERG_MAX_M, cell_m: float | None = None,
                    min_points: int | None = None, min_step_m: float = MIN_STEP_M
                    ) -> TerminusDetection:
    """Find the terminus line from the ice cliff in points inside the fjord (module docstring).

    Parameters
    ----------
    x, y : ndarray
        Point positions (EPSG:3413 m), inside ``fjord``; NaN heights are ignored.
    z : ndarray
        Heights above sea level (m).
    fjord : shapely Polygon
        The fjord polygon (EPSG:3413).
    seaward : (float, float)
        A point in the mélange (EPSG:3413 m).
    threshold_m : float or "split"
        Cells whose median height is above this (m) are glacier; ``"split"``: the Otsu split.
    cell_m : float, optional
        Grid cell size (m). Default: :func:`default_cell`, doubled (up to
        :data:`MAX_CELL_FALLBACK_M`) while no cliff is found or the confidence where the data
        reach the line (:attr:`TerminusDetection.where_data`) stays below
        :data:`GOOD_CONFIDENCE` (sparse or uneven clouds); the most confident try is kept.
    min_points : int, optional
        Fewest points a cell needs to count; default 3, or 1 where the median occupied cell
        holds fewer than 9 (sparse clouds, tracks).
    min_step_m : float
        Height step (m) across an edge that counts as a cliff.

    Returns
    -------
    TerminusDetection

    Raises
    ------
    MelangeError
        No glacier region in the fjord, none facing the mélange, or the seaward point on it.
    """
    x, y, z = (np.asarray(v, float).ravel() for v in (x, y, z))
    ok = np.isfinite(x) & np.isfinite(y) & np.isfinite(z)
    x, y, z = x[ok], y[ok], z[ok]
    if x.size < 30:
        raise MelangeError(f"too few points in the fjord to find the terminus ({x.size})")
    if cell_m:
        return _detect_at(x, y, z, fjord, seaward, threshold_m, float(cell_m), min_points,
                          min_step_m)
    cell, best, failure = default_cell(x.size, fjord.area), None, None
    while cell <= MAX_CELL_FALLBACK_M:
        try:
            found = _detect_at(x, y, z, fjord, seaward, threshold_m, cell, min_points, min_step_m)
        except MelangeError as exc:
            failure = failure or exc
        else:
            if best is None or found.where_data > best.where_data:
                best = found
            if found.where_data >= GOOD_CONFIDENCE:
                break
        cell *= 2
    if best is None:
        raise failure
    return best


def _detect_at(x, y, z, fjord, seaward, threshold_m, cell: float, min_points: int | None,
               min_step_m: float) -> TerminusDetection:
    """:func:`detect_terminus` on cells of ``cell`` m."""
    import shapely
    from shapely.geometry import LineString, Point

    x0, y0, x1, y1 = fjord.bounds
    shape = (int(np.ceil((y1 - y0) / cell)) + 1, int(np.ceil((x1 - x0) / cell)) + 1)
    ix = np.clip(((x - x0) // cell).astype(np.int64), 0, shape[1] - 1)
    iy = np.clip(((y - y0) // cell).astype(np.int64), 0, shape[0] - 1)
    if min_points is None:
        occupied = np.bincount(iy * shape[1] + ix)
        min_points = 3 if np.median(occupied[occupied > 0]) >= 9 else 1
    zmed, counts = _cell_medians(ix, iy, z, shape, min_points)
    valid = np.isfinite(zmed)
    cx = x0 + (np.arange(shape[1]) + 0.5) * cell
    cy = y0 + (np.arange(shape[0]) + 0.5) * cell
    gx, gy = np.meshgrid(cx, cy)
    fjord_mask = shapely.contains_xy(fjord, gx, gy) | valid
    if threshold_m == "split":
        threshold = otsu_split(zmed[valid])
    else:
        threshold = float(threshold_m)
    glacier = valid & (zmed > threshold)
    if not glacier.any():
        raise MelangeError(f"no ice cliff in the fjord: no {cell:g} m cell has a median height "
                           f"above {threshold:g} m (heights above sea level?)")
    sc = (int(np.clip((seaward[1] - y0) // cell, 0, shape[0] - 1)),
          int(np.clip((seaward[0] - x0) // cell, 0, shape[1] - 1)))
    region = _glacier_region(glacier, ~valid, fjord_mask, sc)
    melange = valid & ~region & (zmed <= threshold)
    zg = np.where(region, zmed, -np.inf)
    zm = np.where(melange, zmed, np.inf)
    region, melange = _split_gaps(region, melange, fjord_mask & ~valid)
    er, ec, steps = _edges(region, melange, zg, zm)
    if er.size == 0:
        raise MelangeError(f"no ice cliff in the fjord: the glacier cells (above {threshold:g} m) "
                           "nowhere border mélange cells")
    ex, ey = x0 + (ec + 0.5) * cell, y0 + (er + 0.5) * cell

    # the fjord's axis near the front: principal axis of the fjord cells within a width
    centre = np.array([np.median(ex), np.median(ey)])
    width = 2.0 * max(shapely.distance(fjord.exterior, shapely.points(ex, ey)).max(), cell)
    near = fjord_mask & ((gx - centre[0]) ** 2 + (gy - centre[1]) ** 2 <= width ** 2)
    pts = np.column_stack([gx[near], gy[near]]) - centre
    _, _, vt = np.linalg.svd(pts - pts.mean(axis=0), full_matrices=False)
    along = vt[0]
    rc, cc = np.nonzero(melange & near)
    rg, cg = np.nonzero(region & near)
    toward_sea = (np.column_stack([cx[cc], cy[rc]]).mean(axis=0)
                  - np.column_stack([cx[cg], cy[rg]]).mean(axis=0)) if rc.size and rg.size \
        else np.asarray(seaward) - centre
    if float(along @ toward_sea) < 0:
        along = -along
    across = np.array([-along[1], along[0]])
    ea = (np.column_stack([ex, ey]) - centre) @ across
    en = (np.column_stack([ex, ey]) - centre) @ along

    sa, sstep, smooth, residual = _front_profile(ea, en, steps, x, y, z, centre, across, along,
                                                 threshold, cell)
    # continue straight beyond both walls, clip to the fjord, keep the piece through the front
    reach = 2.0 * (width + cell) + float(np.hypot(x1 - x0, y1 - y0))
    lo_slope = _end_trend(sa, smooth)
    hi_slope = _end_trend(sa[::-1], smooth[::-1])
    a_all = np.r_[sa[0] - reach, sa, sa[-1] + reach]
    n_all = np.r_[smooth[0] - reach * lo_slope, smooth, smooth[-1] + reach * hi_slope]
    xy = centre + a_all[:, None] * across + n_all[:, None] * along
    inside = shapely.intersection(LineString(xy), fjord)
    mid = Point(*(centre + sa[sa.size // 2] * across + smooth[sa.size // 2] * along))
    pieces = [g for g in getattr(inside, "geoms", [inside]) if g.geom_type == "LineString"]
    if not pieces:
        raise MelangeError("the detected terminus does not cross the fjord polygon")
    piece = min(pieces, key=lambda g: g.distance(mid))
    coords = np.asarray(piece.simplify(SIMPLIFY_CELLS * cell).coords)
    d0, d1 = coords[0] - coords[1], coords[-1] - coords[-2]
    coords = np.vstack([coords[0] + d0 / np.hypot(*d0) * cell, coords,
                        coords[-1] + d1 / np.hypot(*d1) * cell])
    line = LineString(coords)

    fraction, coverage, seen, step, confidence, n_sharp, n_width = _line_quality(
        piece, line, centre, across, along, sa, sstep, smooth, valid, cx, cy, cell, reach,
        min_step_m)
    return TerminusDetection(line=line, confidence=float(confidence), width_fraction=fraction,
                             step_m=step, residual_m=residual, n_cells=int(valid.sum()),
                             cell_m=cell, threshold_m=threshold, n_points=int(x.size),
                             n_strips=n_sharp, n_strips_width=n_width,
                             coverage=coverage, seen=seen)


def _front_profile(ea, en, steps, x, y, z, centre, across, along, threshold: float, cell: float):
    """The most seaward glacier/mélange edge in each strip one cell wide across the fjord,
    refined on the points and smoothed: (strip centres across (m), their steps (m), the
    smoothed along-fjord positions (m), the NMAD of the residual (m))."""
    strip = np.floor(ea / cell).astype(np.int64)
    order = np.lexsort((en, strip))
    last = order[np.r_[strip[order][1:] != strip[order][:-1], True]]
    sa = (strip[last] + 0.5) * cell
    sstep = steps[last]
    pa = (x - centre[0]) * across[0] + (y - centre[1]) * across[1]
    pn = (x - centre[0]) * along[0] + (y - centre[1]) * along[1]
    pstrip = np.floor(pa / cell).astype(np.int64)
    sn, refined = _refine(strip[last], en[last], pstrip, pn, z > threshold, 1.5 * cell)
    if not refined.all():  # again with the points of the strips on either side (sparse data)
        lo = int(strip.min()) - 1
        wanted = np.zeros(int(strip.max()) - lo + 2, bool)
        wanted[strip[last][~refined] - lo] = True
        j = pstrip - lo
        k = np.flatnonzero(np.logical_or.reduce([wanted[np.clip(j + o, 0, wanted.size - 1)]
                                                 for o in (-1, 0, 1)]))
        wide = np.repeat(pstrip[k], 3) + np.tile([-1, 0, 1], k.size)
        sn2, refined2 = _refine(strip[last][~refined], en[last][~refined], wide,
                                np.repeat(pn[k], 3), np.repeat(z[k] > threshold, 3), 1.5 * cell)
        sn[~refined], refined[~refined] = sn2, refined2
    smooth = _running_median(sn, SMOOTH_STRIPS)
    resid = sn - smooth
    residual = nmad(resid)
    return sa, sstep, smooth, residual


def _line_quality(piece, line, centre, across, along, sa, sstep, smooth, valid, cx, cy,
                  cell: float, reach: float, min_step_m: float):
    """How much of the width at the line shows a sharp step, and how much the data reach:
    (width fraction, coverage, the part of the line seen, median step (m), confidence,
    sharp strips, strips across the width)."""
    import shapely

    pa = (np.asarray(piece.coords) - centre) @ across
    span_lo, span_hi = float(pa.min()), float(pa.max())
    n_width = max(int(np.ceil((span_hi - span_lo) / cell)), 1)
    inside_span = (sa >= span_lo - cell / 2) & (sa <= span_hi + cell / 2)
    with np.errstate(invalid="ignore"):
        sharp = inside_span & (sstep >= min_step_m)
    fraction = min(float(sharp.sum()) / n_width, 1.0)
    ra, cb = np.nonzero(valid)
    va = (cx[cb] - centre[0]) * across[0] + (cy[ra] - centre[1]) * across[1]
    vn = (cx[cb] - centre[0]) * along[0] + (cy[ra] - centre[1]) * along[1]
    at_line = (np.abs(vn - np.interp(va, sa, smooth)) <= 2 * cell) & (va >= span_lo - cell / 2) \
        & (va <= span_hi + cell / 2)
    covered = np.unique(np.floor(va[at_line] / cell)).size
    coverage = min(max(covered, int(sharp.sum())) / n_width, 1.0)
    seen = line
    if sharp.any():
        lo, hi = sa[sharp].min() - cell / 2, sa[sharp].max() + cell / 2
        corners = [centre + a * across + n * along for a, n in
                   ((lo, -reach), (hi, -reach), (hi, reach), (lo, reach))]
        part = shapely.intersection(line, shapely.Polygon(corners))
        seen = part if not part.is_empty else line
    finite = np.isfinite(sstep)
    pool = sstep[inside_span & finite] if (inside_span & finite).any() else sstep[finite]
    step = float(np.median(pool)) if pool.size else float("nan")
    confidence = fraction * min(1.0, max(step, 0.0) / (2.0 * min_step_m)) if np.isfinite(step) \
        else 0.0
    return fraction, coverage, seen, step, confidence, int(sharp.sum()), n_width


def line_distances(a, b, spacing_m: float = 10.0) -> tuple[float, float]:
    """(mean, max) distance (m) from points every ``spacing_m`` along line ``a`` to line ``b``."""
    import shapely

    n = max(int(np.ceil(a.length / spacing_m)), 1) + 1
    pts = shapely.line_interpolate_point(a, np.linspace(0.0, a.length, n))
    d = shapely.distance(pts, b)
    return float(d.mean()), float(d.max())
