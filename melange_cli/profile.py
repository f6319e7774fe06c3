"""Distance from the terminus, distance × elevation density, mode profile Z(x) and Z0.

Pure science on arrays (paper §1.1, §3.3; DESIGN.md step 2). For every valid pixel (or point)
inside the fjord on the seaward side of the terminus: its Euclidean distance to the terminus
line; a 2-D histogram of (distance, elevation); in each distance bin the fullest elevation bin is
the profile Z(x); Z0 = max Z(x) within 200 m (DEM strips) or the mean of all points within 1 km
(TLS). Icebergs above 30 m are dropped first.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import datetime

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


def _seg_distance2(px, py, segs) -> np.ndarray:
    """Squared distance (m²) from points to each segment, shape (n_points, n_segs)."""
    ax, ay, bx, by = (segs[:, k][None, :] for k in range(4))
    vx, vy = bx - ax, by - ay
    wx, wy = px[:, None] - ax, py[:, None] - ay
    vv = vx * vx + vy * vy
    t = np.clip((wx * vx + wy * vy) / np.where(vv > 0, vv, 1.0), 0.0, 1.0)
    dx, dy = wx - t * vx, wy - t * vy
    return dx * dx + dy * dy


def distance_to_polyline(x: np.ndarray, y: np.ndarray, segs: np.ndarray,
                         chunk: int = 1 << 16) -> np.ndarray:
    """Exact Euclidean distance (m) from points to a polyline given as segments.

    Vectorised over points in chunks; per chunk only segments that can be nearest to some point
    of the chunk's bounding box are evaluated (lower bound: box-to-segment-box distance; upper
    bound: the largest corner distance, since distance to a segment is convex).
    """
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    out = np.empty(x.size)
    if x.size == 0:
        return out
    # Spatially coherent chunks so the pruning bites: sort along the longer axis.
    order = np.argsort(x if np.ptp(x) >= np.ptp(y) else y, kind="stable")
    sx0 = np.minimum(segs[:, 0], segs[:, 2])
    sx1 = np.maximum(segs[:, 0], segs[:, 2])
    sy0 = np.minimum(segs[:, 1], segs[:, 3])
    sy1 = np.maximum(segs[:, 1], segs[:, 3])
    for start in range(0, x.size, chunk):
        idx = order[start:start + chunk]
        px, py = x[idx], y[idx]
        bx0, bx1, by0, by1 = px.min(), px.max(), py.min(), py.max()
        gx = np.maximum(0, np.maximum(sx0 - bx1, bx0 - sx1))
        gy = np.maximum(0, np.maximum(sy0 - by1, by0 - sy1))
        lower = gx * gx + gy * gy
        corners = np.array([[bx0, bx0, bx1, bx1], [by0, by1, by0, by1]])
        upper = _seg_distance2(corners[0], corners[1], segs).max(axis=0)
        keep = lower <= upper.min()
        out[idx] = np.sqrt(_seg_distance2(px, py, segs[keep]).min(axis=1))
    return out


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
    if bins.dx <= 0 or bins.dz <= 0 or not np.isfinite([bins.dx, bins.dz]).all():
        raise MelangeError(f"bin widths must be positive, got dx={bins.dx}, dz={bins.dz}")
    if z0_within_m <= 0:
        raise MelangeError(f"--z0-within must be positive, got {z0_within_m}")
    if z0_rule not in ("max", "mean"):
        raise MelangeError(f"unknown Z0 rule {z0_rule!r} (max or mean)")
    d = np.asarray(distance, float)
    z = np.asarray(elevation, float)
    keep = np.isfinite(d) & np.isfinite(z) & (d >= 0) & (z <= iceberg_max_m) & (z >= z_min_m)
    if max_distance_m is not None:
        keep &= d < max_distance_m
    d, z = d[keep], z[keep]
    if d.size == 0:
        raise MelangeError("no valid elevations on the seaward side of the terminus")
    within = d < z0_within_m
    n_within = int(within.sum())
    if n_within == 0:
        raise MelangeError(f"no valid elevations within {z0_within_m:g} m of the terminus")

    fine_dx, fine_dz = bins.dx / 2, bins.dz / 2
    z_lo = np.floor(z_min_m / (4 * fine_dz)) * 4 * fine_dz  # aligned for 2x and 4x coarsening
    d_top = d.max()
    nxf = int(np.ceil((d_top + 1e-9) / (4 * fine_dx))) * 4
    nzf = int(np.ceil((iceberg_max_m - z_lo + 1e-9) / (4 * fine_dz))) * 4
    ix = np.minimum((d / fine_dx).astype(np.int64), nxf - 1)
    iz = np.minimum(((z - z_lo) / fine_dz).astype(np.int64), nzf - 1)
    fine = np.bincount(ix * nzf + iz, minlength=nxf * nzf).reshape(nxf, nzf)

    def edges(n, w, lo=0.0):
        return lo + np.arange(n + 1) * w

    z0_by = {}
    for fx in (1, 2, 4):
        for fz in (1, 2, 4):
            h = _coarsen(fine, fx, fz) if (fx, fz) != (1, 1) else fine
            xe = edges(h.shape[0], fine_dx * fx)
            ze = edges(h.shape[1], fine_dz * fz, z_lo)
            z0_by[f"dx{fine_dx * fx:g}_dz{fine_dz * fz:g}"] = _z0_max(
                h, xe, ze, z0_within_m, min_count)

    main = _coarsen(fine, 2, 2)
    x_edges = edges(main.shape[0], bins.dx)
    z_edges = edges(main.shape[1], bins.dz, z_lo)
    prof, counts = _mode_profile(main, z_edges, min_count)
    if z0_rule == "max":
        z0 = z0_by[f"dx{bins.dx:g}_dz{bins.dz:g}"]
        if not np.isfinite(z0):
            raise MelangeError(
                f"fewer than {min_count} points in every distance bin within {z0_within_m:g} m "
                "of the terminus")
        choices = np.array([v for v in z0_by.values() if np.isfinite(v)])
        spread = float(np.std(choices))
    else:
        zw = z[within]
        z0 = float(np.mean(zw))
        spread = float(np.std(zw) / np.sqrt(zw.size))
    return Profile(x_edges, z_edges, main, prof, counts, float(z0), spread, z0_rule, z0_by,
                   int(d.size), n_within)
