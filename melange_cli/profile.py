"""Distance from the terminus, distance × elevation density, mode profile Z(x) and Z0.

Pure science on arrays (paper §1.1, §3.3; docs/design.md step 2). For every valid pixel (or point)
inside the fjord on the seaward side of the terminus: its Euclidean distance to the terminus
line; a 2-D histogram of (distance, elevation); in each distance bin the fullest elevation bin is
the profile Z(x); Z0 = max Z(x) within 200 m (DEM strips) or the mean of all points within 1 km
(TLS). Icebergs above 30 m are dropped first.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

import numpy as np

from .config import ICEBERG_MAX_M
from .errors import MelangeError

DATE_FIELDS = ("date", "Date", "DATE", "SourceDate", "source_date", "acq_date", "datetime", "time")


# --------------------------------------------------------------------------- terminus & geometry
def _feature_date(props: dict) -> datetime | None:
    for name in DATE_FIELDS:
        v = props.get(name)
        if v in (None, ""):
            continue
        try:
            import pandas as pd

            ts = pd.Timestamp(str(v))
        except ValueError:
            continue
        if ts is not pd.NaT:
            return ts.tz_localize("UTC").to_pydatetime() if ts.tzinfo is None else ts.to_pydatetime()
    return None


def select_terminus(features: list, fjord, when: datetime | None = None, where: str | None = None):
    """Pick the terminus line for a scene from a file of many lines.

    Only lines that cross the fjord polygon are candidates. ``where`` (``FIELD=VALUE``) selects by
    attribute; otherwise the line whose date (field ``date``, ``SourceDate``, …) is nearest ``when``;
    a single candidate is taken as is.

    Returns
    -------
    (feature, note) : the chosen Feature and a short description of the rule used.
    """
    cands = [f for f in features if f.geometry.intersects(fjord)]
    if where:
        if "=" not in where:
            raise MelangeError(f"--terminus-where must be FIELD=VALUE, got {where!r}")
        key, val = (s.strip() for s in where.split("=", 1))
        cands = [f for f in cands if str(f.properties.get(key)) == val]
        if len(cands) != 1:
            raise MelangeError(
                f"{len(cands)} terminus lines crossing the fjord have {key}={val} (need exactly one)"
            )
        return cands[0], f"{key}={val}"
    if not cands:
        raise MelangeError("no terminus line crosses the fjord polygon")
    if len(cands) == 1:
        return cands[0], "only line crossing the fjord"
    dates = [_feature_date(f.properties) for f in cands]
    if when is None or any(d is None for d in dates):
        why = "the acquisition time is unknown (--time)" if when is None else "not all are dated"
        raise MelangeError(
            f"{len(cands)} terminus lines cross the fjord and {why}; "
            "choose one with --time or --terminus-where FIELD=VALUE"
        )
    gaps = np.array([abs((d - when).total_seconds()) for d in dates])
    best = np.flatnonzero(gaps == gaps.min())
    if len(best) > 1:
        raise MelangeError(
            f"{len(best)} terminus lines share the nearest date {dates[best[0]]:%Y-%m-%d}; "
            "choose one with --terminus-where FIELD=VALUE"
        )
    chosen = cands[int(best[0])]
    return chosen, f"nearest date {dates[best[0]]:%Y-%m-%d} ({gaps.min() / 86400:.1f} days)"


def _extend(line, length: float):
    """The line with both end segments extended by ``length`` metres."""
    from shapely.geometry import LineString

    c = np.asarray(line.coords, float)
    d0 = c[0] - c[1]
    d1 = c[-1] - c[-2]
    c = np.vstack([c[0] + d0 / np.hypot(*d0) * length, c, c[-1] + d1 / np.hypot(*d1) * length])
    return LineString(c)


def seaward_region(fjord, terminus, seaward_xy: tuple[float, float], extend_m: float = 1000.0):
    """Split the fjord by the terminus; return (part holding ``seaward_xy``, terminus inside fjord).

    A terminus that stops short of the fjord walls is extended by ``extend_m`` at both ends.
    """
    import shapely
    from shapely.geometry import Point
    from shapely.ops import linemerge, split

    pt = Point(seaward_xy)
    if not fjord.contains(pt):
        raise MelangeError("the seaward point lies outside the fjord polygon")
    line = terminus
    if line.geom_type == "MultiLineString":
        merged = linemerge(line)
        line = merged if merged.geom_type == "LineString" else max(line.geoms, key=lambda g: g.length)
    if not line.intersects(fjord):
        raise MelangeError("the terminus line lies outside the fjord polygon")
    for candidate in (line, _extend(line, extend_m)):
        parts = split(fjord, candidate)
        pieces = [g for g in parts.geoms if g.area > 0]
        if len(pieces) >= 2:
            break
    else:
        raise MelangeError("the terminus line does not cut across the fjord polygon")
    holding = [g for g in pieces if g.buffer(1e-6).contains(pt)]
    if not holding:
        raise MelangeError("the seaward point lies on the terminus line")
    region = holding[0]
    inside = shapely.intersection(candidate, fjord)
    return region, inside


def segments_of(line) -> np.ndarray:
    """(k, 4) array of segments x0, y0, x1, y1 of a (Multi)LineString."""
    import shapely

    parts = [line] if line.geom_type == "LineString" else list(getattr(line, "geoms", []))
    segs = []
    for part in parts:
        if part.geom_type != "LineString":
            continue
        c = shapely.get_coordinates(part)
        if len(c) >= 2:
            segs.append(np.hstack([c[:-1], c[1:]]))
    if not segs:
        raise MelangeError("the terminus line has no segment inside the fjord")
    return np.vstack(segs)


def _min_dist_kernel():
    """Compiled kernel: distance from each point to the nearest segment, parallel over points.

    Segments whose bounding box is already farther than the best distance found are skipped
    (a 2-comparison lower bound), so long terminus lines cost little more than short ones.
    """
    import numba

    from .jitcache import kernel_cache

    def kernel(px, py, segs, out):  # pragma: no cover - compiled
        k = segs.shape[0]
        for i in numba.prange(px.size):
            x, y = px[i], py[i]
            best = np.inf
            for j in range(k):
                ax, ay, bx, by = segs[j, 0], segs[j, 1], segs[j, 2], segs[j, 3]
                gx = max(min(ax, bx) - x, x - max(ax, bx), 0.0)
                gy = max(min(ay, by) - y, y - max(ay, by), 0.0)
                if gx * gx + gy * gy >= best:
                    continue
                vx, vy = bx - ax, by - ay
                wx, wy = x - ax, y - ay
                vv = vx * vx + vy * vy
                t = (wx * vx + wy * vy) / vv if vv > 0 else 0.0
                t = min(max(t, 0.0), 1.0)
                dx, dy = wx - t * vx, wy - t * vy
                d2 = dx * dx + dy * dy
                if d2 < best:
                    best = d2
            out[i] = np.sqrt(best)

    with kernel_cache("profile", Path(__file__)):
        return numba.njit(parallel=True, cache=True, nogil=True)(kernel)


_KERNEL = None


def distance_to_polyline(x: np.ndarray, y: np.ndarray, segs: np.ndarray) -> np.ndarray:
    """Exact Euclidean distance (m) from points (x, y) to a polyline given as (k, 4) segments.

    Compiled (numba) and parallel over points; no temporaries of size points × segments.
    """
    global _KERNEL
    if _KERNEL is None:
        _KERNEL = _min_dist_kernel()
    x = np.ascontiguousarray(x, dtype=float)
    y = np.ascontiguousarray(y, dtype=float)
    segs = np.ascontiguousarray(segs, dtype=float).reshape(-1, 4)
    out = np.empty(x.size)
    if x.size:
        # nearest segments first: the bounding-box test then prunes most of the others
        mid = 0.5 * (segs[:, :2] + segs[:, 2:])
        c = np.array([x.mean(), y.mean()])
        segs = np.ascontiguousarray(segs[np.argsort(((mid - c) ** 2).sum(axis=1))])
        _KERNEL(x, y, segs, out)
    return out


def max_distance(region, segs: np.ndarray) -> float:
    """An upper bound (m) of the distance from any point of ``region`` to the polyline.

    For any line vertex q, dist(p, line) <= |p - q| <= max over region vertices v of |v - q|
    (a convex function of p peaks at a vertex); the bound is the smallest over q.
    """
    import shapely

    v = shapely.get_coordinates(region)
    q = np.vstack([segs[:, :2], segs[-1:, 2:]])
    far = np.sqrt(((v[:, None, :] - q[None, :, :]) ** 2).sum(axis=2)).max(axis=0)
    return float(far.min())


# --------------------------------------------------------------------------- histogram & Z0
@dataclass
class Bins:
    """Bin widths of the distance × elevation histogram (m)."""

    dx: float
    dz: float


@dataclass
class Profile:
    """Result of the profile step."""

    distance_edges: np.ndarray
    elevation_edges: np.ndarray
    density: np.ndarray  # (n_distance, n_elevation) counts
    mode_profile: np.ndarray  # Z(x) (m), NaN where a column has too few points
    counts: np.ndarray  # points per distance bin
    z0_m: float
    z0_spread_m: float
    z0_rule: str
    z0_by_bins: dict = field(default_factory=dict)
    n_points: int = 0
    n_within: int = 0
    z0_within_m: float = 200.0  # the Z0 window: distance from the terminus (m)


def _mode_profile(hist: np.ndarray, z_edges: np.ndarray, min_count: int):
    counts = hist.sum(axis=1)
    centres = 0.5 * (z_edges[:-1] + z_edges[1:])
    z = centres[np.argmax(hist, axis=1)]
    return np.where(counts >= min_count, z, np.nan), counts


def _z0_max(hist, x_edges, z_edges, within_m, min_count) -> float:
    prof, _ = _mode_profile(hist, z_edges, min_count)
    near = x_edges[:-1] < within_m
    vals = prof[near]
    return float(np.nanmax(vals)) if np.isfinite(vals).any() else float("nan")


def _coarsen(hist: np.ndarray, fx: int, fz: int) -> np.ndarray:
    nx, nz = hist.shape
    nx2, nz2 = -(-nx // fx) * fx, -(-nz // fz) * fz
    h = np.zeros((nx2, nz2), hist.dtype)
    h[:nx, :nz] = hist
    return h.reshape(nx2 // fx, fx, nz2 // fz, fz).sum(axis=(1, 3))


class ProfileAccumulator:
    """Distance × elevation counts accumulated chunk by chunk (memory independent of N points).

    Counts are kept at (dx/2, dz/2) so that the nine bin choices of the Z0 spread are sums of
    fine bins (one pass over the data). The mean rule keeps running sums within ``z0_within_m``.

    Parameters
    ----------
    bins : Bins
        Histogram bin widths (m).
    max_distance_m : float
        Upper bound of the distances that will be added (m); larger ones are dropped.
    z0_within_m, iceberg_max_m, z_min_m : float
        Z0 window (m from the terminus), iceberg cut-off and lowest elevation kept (m).
    """

    def __init__(self, bins: Bins, max_distance_m: float, z0_within_m: float = 200.0,
                 iceberg_max_m: float = ICEBERG_MAX_M, z_min_m: float = -10.0):
        if bins.dx <= 0 or bins.dz <= 0 or not np.isfinite([bins.dx, bins.dz]).all():
            raise MelangeError(f"bin widths must be positive, got dx={bins.dx}, dz={bins.dz}")
        if z0_within_m <= 0:
            raise MelangeError(f"--z0-within must be positive, got {z0_within_m}")
        if not max_distance_m > 0:
            raise MelangeError(f"maximum distance must be positive, got {max_distance_m}")
        self.bins, self.z0_within_m = bins, float(z0_within_m)
        self.iceberg_max_m, self.z_min_m = float(iceberg_max_m), float(z_min_m)
        self.max_distance_m = float(max_distance_m)
        self.fine_dx, self.fine_dz = bins.dx / 2, bins.dz / 2
        self.z_lo = np.floor(z_min_m / (4 * self.fine_dz)) * 4 * self.fine_dz  # aligned for 4x
        self.nxf = int(np.ceil((max_distance_m + 1e-9) / (4 * self.fine_dx))) * 4
        self.nzf = int(np.ceil((iceberg_max_m - self.z_lo + 1e-9) / (4 * self.fine_dz))) * 4
        self.fine = np.zeros((self.nxf, self.nzf), np.int64)
        self.n_within = 0
        self.n_above = 0  # pixels above the iceberg cut-off (dropped)
        self.sum_within = 0.0
        self.sumsq_within = 0.0

    def add(self, distance: np.ndarray, elevation: np.ndarray) -> int:
        """Add points (distance m, elevation m); returns how many were kept."""
        d = np.asarray(distance, float)
        z = np.asarray(elevation, float)
        self.n_above += int(np.count_nonzero(z > self.iceberg_max_m))
        keep = ((d >= 0) & (d < self.max_distance_m) & (z <= self.iceberg_max_m)
                & (z >= self.z_min_m))  # NaN compares False: dropped
        d, z = d[keep], z[keep]
        ix = np.minimum((d / self.fine_dx).astype(np.int64), self.nxf - 1)
        iz = np.minimum(((z - self.z_lo) / self.fine_dz).astype(np.int64), self.nzf - 1)
        self.fine += np.bincount(ix * self.nzf + iz, minlength=self.fine.size).reshape(self.fine.shape)
        zw = z[d < self.z0_within_m]
        self.n_within += zw.size
        self.sum_within += float(zw.sum())
        self.sumsq_within += float(np.square(zw).sum())
        return int(d.size)

    def finish(self, z0_rule: str = "max", min_count: int = 5) -> Profile:
        """Mode profile and Z0 (see :func:`compute_profile`)."""
        if z0_rule not in ("max", "mean"):
            raise MelangeError(f"unknown Z0 rule {z0_rule!r} (max or mean)")
        n_points = int(self.fine.sum())
        if self.n_above > n_points:
            raise MelangeError(
                f"{self.n_above} of {self.n_above + n_points} pixels on the chosen side lie above "
                f"{self.iceberg_max_m:g} m: is the seaward point on the glacier side of the terminus?")
        if n_points == 0:
            raise MelangeError("no valid elevations on the seaward side of the terminus")
        if self.n_within == 0:
            raise MelangeError(f"no valid elevations within {self.z0_within_m:g} m of the terminus")
        occupied = np.flatnonzero(self.fine.sum(axis=1))
        nx_used = (occupied[-1] // 4 + 1) * 4  # trim empty far bins, keep 4x alignment
        fine = self.fine[:nx_used]

        def edges(n, w, lo=0.0):
            return lo + np.arange(n + 1) * w

        z0_by = {}
        for fx in (1, 2, 4):
            for fz in (1, 2, 4):
                h = _coarsen(fine, fx, fz) if (fx, fz) != (1, 1) else fine
                xe = edges(h.shape[0], self.fine_dx * fx)
                ze = edges(h.shape[1], self.fine_dz * fz, self.z_lo)
                z0_by[f"dx{self.fine_dx * fx:g}_dz{self.fine_dz * fz:g}"] = _z0_max(
                    h, xe, ze, self.z0_within_m, min_count)
        main = _coarsen(fine, 2, 2)
        x_edges = edges(main.shape[0], self.bins.dx)
        z_edges = edges(main.shape[1], self.bins.dz, self.z_lo)
        prof, counts = _mode_profile(main, z_edges, min_count)
        if z0_rule == "max":
            z0 = z0_by[f"dx{self.bins.dx:g}_dz{self.bins.dz:g}"]
            if not np.isfinite(z0):
                raise MelangeError(
                    f"fewer than {min_count} points in every distance bin within "
                    f"{self.z0_within_m:g} m of the terminus")
            spread = float(np.std([v for v in z0_by.values() if np.isfinite(v)]))
        else:
            n = self.n_within
            z0 = self.sum_within / n
            var = max(self.sumsq_within / n - z0 * z0, 0.0)
            spread = float(np.sqrt(var / n))
        return Profile(x_edges, z_edges, main, prof, counts, float(z0), spread, z0_rule, z0_by,
                       n_points, int(self.n_within), self.z0_within_m)


def compute_profile(
    distance: np.ndarray,
    elevation: np.ndarray,
    bins: Bins,
    z0_rule: str = "max",
    z0_within_m: float = 200.0,
    iceberg_max_m: float = ICEBERG_MAX_M,
    z_min_m: float = -10.0,
    max_distance_m: float | None = None,
    min_count: int = 5,
) -> Profile:
    """Distance × elevation density, mode profile and Z0 with its spread over bin choices.

    Parameters
    ----------
    distance, elevation : ndarray
        Distance from the terminus (m, >= 0) and sea-level-referenced elevation (m) of each
        valid pixel/point on the seaward side.
    bins : Bins
        Histogram bin widths (m). The spread of Z0 is the standard deviation of Z0 over the
        nine choices {dx/2, dx, 2 dx} × {dz/2, dz, 2 dz} (for ``max``); all nine come from one
        histogram at (dx/2, dz/2) summed into coarser bins, so it costs one pass.
    z0_rule : {"max", "mean"}
        ``max``: max of Z(x) over distance bins starting within ``z0_within_m`` (DEM strips);
        ``mean``: mean elevation of all points within ``z0_within_m`` (TLS), spread = its
        standard error.
    """
    d = np.asarray(distance, float)
    if max_distance_m is None:
        finite = d[np.isfinite(d)]
        max_distance_m = float(finite.max()) + 1e-6 if finite.size else 1.0
    acc = ProfileAccumulator(bins, max_distance_m, z0_within_m, iceberg_max_m, z_min_m)
    acc.add(d, elevation)
    return acc.finish(z0_rule, min_count)
