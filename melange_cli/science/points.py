"""Science on point arrays that the raster path does not need (pure numpy, no I/O).

* where a 1-D track (ICESat-2 ATL06 beam) crosses the terminus line, and the along-track
  distance of its segments to that crossing (the profile's distance for tracks);
* which rock segment (if any) a point lies next to, for registering a cloud to a mosaic;
* a fine histogram of corrected elevations that can be shifted by the registration offset
  after the pass, so that a cloud is read once for offset, geoid and the sea-level check.

Distances and coordinates in EPSG:3413 metres, heights in metres.
"""

from __future__ import annotations

import numpy as np

from ..config import SEA_LEVEL_BIN_M
from ..errors import MelangeError
from .register import SeaLevelCheck, SeaLevelHistogram


# --------------------------------------------------------------------------- tracks
def track_crossings(tx: np.ndarray, ty: np.ndarray, ts: np.ndarray, segs: np.ndarray,
                    block: int = 200_000) -> np.ndarray:
    """Along-track positions (m) where a track crosses a polyline.

    Parameters
    ----------
    tx, ty : ndarray
        Track vertices (EPSG:3413 m), ordered by ``ts``.
    ts : ndarray
        Along-track coordinate of each vertex (m, e.g. ATL06 ``x_atc``), increasing.
    segs : ndarray, shape (k, 4)
        The polyline as segments x0, y0, x1, y1 (:func:`melange_cli.science.profile.segments_of`).

    Returns
    -------
    ndarray
        Sorted unique along-track positions of the crossings (m); empty if the track misses.
        Between two vertices the track is taken as straight, so the crossing is interpolated
        linearly in ``ts``.
    """
    tx, ty, ts = (np.asarray(v, float) for v in (tx, ty, ts))
    segs = np.asarray(segs, float)
    if tx.size < 2 or segs.size == 0:
        return np.empty(0)
    ax, ay = segs[:, 0][None, :], segs[:, 1][None, :]
    sx, sy = (segs[:, 2] - segs[:, 0])[None, :], (segs[:, 3] - segs[:, 1])[None, :]
    out = []
    for i0 in range(0, tx.size - 1, block):
        i1 = min(i0 + block, tx.size - 1)
        px, py = tx[i0:i1, None], ty[i0:i1, None]
        rx, ry = tx[i0 + 1:i1 + 1, None] - px, ty[i0 + 1:i1 + 1, None] - py
        den = rx * sy - ry * sx
        qx, qy = ax - px, ay - py
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (qx * sy - qy * sx) / den
            u = (qx * ry - qy * rx) / den
        hit = (den != 0) & (t >= 0) & (t <= 1) & (u >= 0) & (u <= 1)
        ii, _ = np.nonzero(hit)
        if ii.size:
            tt = t[hit]
            k = ii + i0
            out.append(ts[k] + tt * (ts[k + 1] - ts[k]))
    if not out:
        return np.empty(0)
    c = np.sort(np.concatenate(out))
    return c[np.r_[True, np.diff(c) > 1e-6]]  # a crossing at a vertex is found twice


def along_track_distance(s: np.ndarray, crossings: np.ndarray) -> np.ndarray:
    """Distance (m) along the track from each position ``s`` (m) to the nearest crossing."""
    s = np.asarray(s, float)
    c = np.sort(np.asarray(crossings, float))
    if c.size == 0:
        raise MelangeError("the track does not cross the terminus line")
    k = np.searchsorted(c, s)
    lo = c[np.clip(k - 1, 0, c.size - 1)]
    hi = c[np.clip(k, 0, c.size - 1)]
    return np.minimum(np.abs(s - lo), np.abs(s - hi))


# --------------------------------------------------------------------------- rock segments
def nearest_segment(x: np.ndarray, y: np.ndarray, lines_segs: list[np.ndarray],
                    buffer_m: float) -> np.ndarray:
    """Index of the rock line nearest to each point if within ``buffer_m`` (m), else -1.

    ``lines_segs`` holds one (k, 4) segment array per line. Distances are exact
    (:func:`melange_cli.science.profile.distance_to_polyline`).
    """
    from .profile import distance_to_polyline

    x = np.asarray(x, float)
    y = np.asarray(y, float)
    best = np.full(x.size, np.inf)
    idx = np.full(x.size, -1, np.int64)
    for i, segs in enumerate(lines_segs):
        lo = np.minimum(segs[:, [0, 1]], segs[:, [2, 3]]).min(axis=0) - buffer_m
        hi = np.maximum(segs[:, [0, 1]], segs[:, [2, 3]]).max(axis=0) + buffer_m
        near = np.flatnonzero((x >= lo[0]) & (x <= hi[0]) & (y >= lo[1]) & (y <= hi[1]))
        if near.size == 0:
            continue
        d = distance_to_polyline(x[near], y[near], segs)
        take = (d <= buffer_m) & (d < best[near])
        best[near[take]] = d[take]
        idx[near[take]] = i
    return idx


# --------------------------------------------------------------------------- sea-level check
class ShiftableHistogram:
    """Counts of elevations (m) in fine bins, to be shifted by an offset known only later.

    The sea-level check (paper §3.3) wants the histogram of strip + offset − N − tide; for a
    cloud read once, the offset (from the rock points) is known only at the end of the pass.
    Counting z − N − tide at ``fine_m`` (1 cm) and re-binning the fine bin centres + offset into
    the check's 0.25 m bins moves each value by at most ``fine_m / 2``.
    """

    def __init__(self, fine_m: float = 0.01, lower: float = -80.0, upper: float = 140.0):
        self.fine_m, self.lower = float(fine_m), float(lower)
        self.counts = np.zeros(int(round((upper - lower) / fine_m)), np.int64)

    def add(self, values: np.ndarray) -> None:
        k = np.floor((np.asarray(values, float) - self.lower) / self.fine_m)
        k = k[np.isfinite(k) & (k >= 0) & (k < self.counts.size)].astype(np.int64)
        self.counts += np.bincount(k, minlength=self.counts.size)

    def check(self, offset_m: float = 0.0, bin_m: float = SEA_LEVEL_BIN_M) -> SeaLevelCheck:
        """The sea-level check of the values + ``offset_m`` (see ``SeaLevelHistogram.check``)."""
        h = SeaLevelHistogram(bin_m)
        centres = self.lower + (np.arange(self.counts.size) + 0.5) * self.fine_m + offset_m
        k = np.floor((centres - h.lower) / h.bin_m)
        ok = (self.counts > 0) & (k >= 0) & (k < h.counts.size)
        h.counts += np.bincount(k[ok].astype(np.int64), weights=self.counts[ok],
                                minlength=h.counts.size).astype(np.int64)
        return h.check()


class RunningStats:
    """Count, mean, min and max of a quantity accumulated chunk by chunk."""

    def __init__(self):
        self.n, self.total, self.lo, self.hi = 0, 0.0, np.inf, -np.inf

    def add(self, v: np.ndarray) -> None:
        v = np.asarray(v, float)
        v = v[np.isfinite(v)]
        if v.size:
            self.n += v.size
            self.total += float(v.sum())
            self.lo, self.hi = min(self.lo, float(v.min())), max(self.hi, float(v.max()))

    @property
    def mean(self) -> float:
        return self.total / self.n if self.n else float("nan")


# --------------------------------------------------------------------------- point in polygon
class RegionMask:
    """Exact point-in-polygon test for many points, with a cell raster deciding most of them.

    The polygon is rasterised on cells of ``cell_m``: cells the boundary touches (all-touched,
    dilated by one cell) are "edge", the others are wholly inside or wholly outside (their
    centre decides). Points in edge cells go to ``shapely.contains_xy``, so the answer is the
    same as calling it on every point (boundary points count as outside), at a fraction of the
    cost: only ~(perimeter × 3 cells) / area of the points need the exact test.
    """

    OUTSIDE, INSIDE, EDGE = 0, 1, 2
    MIN_POINTS = 50_000  # smaller batches go straight to shapely (the raster costs ~0.1 s)

    def __init__(self, polygon, cell_m: float | None = None, max_cells: int = 4_000_000):
        import shapely
        from rasterio.features import rasterize
        from rasterio.transform import from_origin

        self.polygon = polygon
        shapely.prepare(polygon)
        x0, y0, x1, y1 = polygon.bounds
        area = max((x1 - x0) * (y1 - y0), 1.0)
        cell = max(float(cell_m or 10.0), float(np.sqrt(area / max_cells)))
        nx = int(np.ceil((x1 - x0) / cell)) + 2
        ny = int(np.ceil((y1 - y0) / cell)) + 2
        self.x0, self.y1, self.cell = x0 - cell, y1 + cell, cell
        transform = from_origin(self.x0, self.y1, cell, cell)
        centre_in = rasterize([polygon], out_shape=(ny, nx), transform=transform, fill=0,
                              default_value=1, dtype="uint8").astype(bool)
        edge = rasterize([polygon.boundary], out_shape=(ny, nx), transform=transform, fill=0,
                         default_value=1, dtype="uint8", all_touched=True).astype(bool)
        grown = edge.copy()  # one cell of margin against rasterisation round-off
        grown[1:] |= edge[:-1]
        grown[:-1] |= edge[1:]
        grown[:, 1:] |= edge[:, :-1]
        grown[:, :-1] |= edge[:, 1:]
        code = np.where(centre_in, self.INSIDE, self.OUTSIDE).astype(np.uint8)
        code[grown] = self.EDGE
        self.code = code
        self.n_exact = 0

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Boolean mask of the points (EPSG:3413 m) strictly inside the polygon."""
        import shapely

        x = np.asarray(x, float)
        y = np.asarray(y, float)
        ny, nx = self.code.shape
        j = np.floor((x - self.x0) / self.cell)
        i = np.floor((self.y1 - y) / self.cell)
        ok = (j >= 0) & (j < nx) & (i >= 0) & (i < ny)  # NaN compares False: outside
        c = np.zeros(x.size, np.uint8)
        c[ok] = self.code[i[ok].astype(np.intp), j[ok].astype(np.intp)]
        out = c == self.INSIDE
        e = np.flatnonzero(c == self.EDGE)
        if e.size:
            out[e] = shapely.contains_xy(self.polygon, x[e], y[e])
            self.n_exact += e.size
        return out


class LazyRegionMask:
    """:class:`RegionMask` built on the first batch of at least MIN_POINTS points; smaller
    batches before that use ``shapely.contains_xy`` directly (same answers)."""

    def __init__(self, polygon):
        import shapely

        self.polygon = polygon
        shapely.prepare(polygon)
        self.mask: RegionMask | None = None

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        import shapely

        if self.mask is None and np.size(x) < RegionMask.MIN_POINTS:
            return shapely.contains_xy(self.polygon, x, y)
        if self.mask is None:
            self.mask = RegionMask(self.polygon)
        return self.mask.contains(x, y)
