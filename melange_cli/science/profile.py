"""Distance from the terminus, distance × elevation density, mode profile Z(x) and Z0.

Pure science on arrays (paper §1.1, §3.3; docs/design.md step 2). For every valid pixel (or point)
inside the fjord on the seaward side of the terminus: its Euclidean distance to the terminus
line; a 2-D histogram of (distance, elevation); in each distance bin the fullest elevation bin
(or a sub-bin estimate of the mode) is the profile Z(x); Z0 = max Z(x) within 200 m (DEM
strips) or the mean of all points within 1 km (TLS). Icebergs above 30 m are dropped first.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from ..config import ICEBERG_MAX_M
from ..errors import MelangeError
from .dates import feature_when


# --------------------------------------------------------------------------- terminus & geometry
def select_terminus(features: list, fjord, when: datetime | None = None, where: str | None = None):
    """Pick the terminus line for a scene from a file of many lines.

    Only lines that cross the fjord polygon are candidates. ``where`` (``FIELD=VALUE``) selects by
    attribute; otherwise the line whose date (field ``date``, ``SourceDate``, …) is nearest ``when``;
    a single candidate is taken as is.

    A date-only line (see :func:`feature_when`) is compared by calendar day: its distance is
    the number of whole days between its day and the UTC day of ``when``, whatever the time
    of day ``when`` holds (a strip dated by its name at 12:00, a profile-table column at
    00:00); a line with a time is compared to the second. Lines at equal distance resolve to
    the one on the acquisition's own UTC day, else to the earliest; only lines that share the
    winning date itself (two lines of the same day) are refused as a tie.

    Returns
    -------
    (feature, note) : the chosen Feature and a short description of the rule used.
    """
    cands = [f for f in features if f.geometry.intersects(fjord)]
    if not cands:
        from .refusals import no_line_message

        raise MelangeError(no_line_message(features, fjord))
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
    if len(cands) == 1:
        return cands[0], "only line crossing the fjord"
    found = [feature_when(f.properties) for f in cands]
    if when is None or any(d is None for d in found):
        why = "the acquisition time is unknown (--time)" if when is None else "not all are dated"
        raise MelangeError(
            f"{len(cands)} terminus lines cross the fjord and {why}; "
            "choose one with --time or --terminus-where FIELD=VALUE"
        )
    if when.tzinfo is None:
        when = when.replace(tzinfo=UTC)
    day = when.astimezone(UTC).date()
    dates = [d for d, _ in found]
    gaps = np.array([abs((d.date() - day).days) * 86400.0 if only else abs((d - when).total_seconds())
                     for d, only in found])
    best = [int(i) for i in np.flatnonzero(gaps == gaps.min())]
    note = ""
    if len(best) > 1:
        pool = [i for i in best if dates[i].date() == day] or best
        first = min(dates[i] for i in pool)
        pool = [i for i in pool if dates[i] == first]
        if len(pool) > 1:
            raise MelangeError(
                f"{len(pool)} terminus lines share the nearest date {first:%Y-%m-%d}; "
                "choose one with --terminus-where FIELD=VALUE"
            )
        others = sorted({f"{dates[i]:%Y-%m-%d}" for i in best if i != pool[0]})
        note = (f"; as near as {', '.join(others)}: "
                + ("the acquisition's own day" if dates[pool[0]].date() == day else "the earlier"))
        best = pool
    chosen = cands[best[0]]
    return chosen, f"nearest date {dates[best[0]]:%Y-%m-%d} ({gaps.min() / 86400:.1f} days{note})"


def _extend(line, length: float):
    """The line with both end segments extended by ``length`` metres."""
    from shapely.geometry import LineString

    c = np.asarray(line.coords, float)[:, :2]
    keep = np.r_[True, np.any(np.diff(c, axis=0) != 0, axis=1)]  # repeated vertices: no direction
    c = c[keep]
    if len(c) < 2:
        raise MelangeError("the terminus line has fewer than two distinct vertices")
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

    from .refusals import check_seaward, line_outside_message

    pt = Point(seaward_xy)
    check_seaward(fjord, seaward_xy)
    line = terminus
    if line.geom_type == "MultiLineString":
        merged = linemerge(line)
        line = merged if merged.geom_type == "LineString" else max(line.geoms, key=lambda g: g.length)
    if not line.intersects(fjord):
        raise MelangeError(line_outside_message(line, fjord))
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
    """Compiled kernel: distance from each point to the nearest segment.

    The points go in chunks of ``_CHUNK``; a segment is kept for a chunk only if its bounding
    box comes nearer the chunk's than the smallest distance from the chunk's farthest corner
    to any segment (the distance to a segment is convex, so it peaks at a corner), which no
    point of the chunk can beat. The kept segments then loop over the chunk's points without
    branches, which the compiler vectorises. Serial and without the GIL:
    :func:`distance_to_polyline` runs it on slices of the points in threads (a
    ``parallel=True`` kernel takes 0.4 s to load from the cache, longer than most strips take
    to use it).
    """
    import numba

    from ..jitcache import kernel_cache

    chunk = _CHUNK

    def kernel(px, py, segs, out):  # pragma: no cover - compiled
        k = segs.shape[0]
        best = np.empty(chunk)
        keep = np.empty(k, np.int64)
        for s in range(0, px.size, chunk):
            m = min(chunk, px.size - s)
            x0 = x1 = px[s]
            y0 = y1 = py[s]
            for i in range(s + 1, s + m):
                x0, x1 = min(x0, px[i]), max(x1, px[i])
                y0, y1 = min(y0, py[i]), max(y1, py[i])
            bound = np.inf
            for j in range(k):
                ax, ay, bx, by = segs[j, 0], segs[j, 1], segs[j, 2], segs[j, 3]
                vx, vy = bx - ax, by - ay
                vv = vx * vx + vy * vy
                far = 0.0
                for cx in (x0, x1):
                    for cy in (y0, y1):
                        wx, wy = cx - ax, cy - ay
                        t = min(max((wx * vx + wy * vy) / vv, 0.0), 1.0) if vv > 0 else 0.0
                        dx, dy = wx - t * vx, wy - t * vy
                        far = max(far, dx * dx + dy * dy)
                bound = min(bound, far)
            n_keep = 0
            for j in range(k):
                ax, ay, bx, by = segs[j, 0], segs[j, 1], segs[j, 2], segs[j, 3]
                gx = max(min(ax, bx) - x1, x0 - max(ax, bx), 0.0)
                gy = max(min(ay, by) - y1, y0 - max(ay, by), 0.0)
                if gx * gx + gy * gy <= bound * (1 + 1e-9):
                    keep[n_keep] = j
                    n_keep += 1
            for i in range(m):
                best[i] = np.inf
            for q in range(n_keep):
                j = keep[q]
                ax, ay = segs[j, 0], segs[j, 1]
                vx, vy = segs[j, 2] - ax, segs[j, 3] - ay
                vv = vx * vx + vy * vy
                if vv > 0:
                    for i in range(m):
                        wx, wy = px[s + i] - ax, py[s + i] - ay
                        t = min(max((wx * vx + wy * vy) / vv, 0.0), 1.0)
                        dx, dy = wx - t * vx, wy - t * vy
                        best[i] = min(best[i], dx * dx + dy * dy)
                else:
                    for i in range(m):
                        wx, wy = px[s + i] - ax, py[s + i] - ay
                        best[i] = min(best[i], wx * wx + wy * wy)
            for i in range(m):
                out[s + i] = np.sqrt(best[i])

    with kernel_cache("profile", Path(__file__)):
        return numba.njit(cache=True, nogil=True, error_model="numpy")(kernel)


def _bin_kernel():
    """Compiled kernel: count points into the fine distance x elevation histogram in one sweep
    (no temporaries), with the counts and sums the accumulator keeps."""
    import numba

    from ..jitcache import kernel_cache

    def kernel(d, z, fine, fine_dx, fine_dz, z_lo, max_d, z_top, z_min, within):  # pragma: no cover
        nxf, nzf = fine.shape
        n_above = n_kept = n_within = n_above_within = 0
        s = ss = 0.0
        for i in range(d.size):
            di, zi = d[i], z[i]
            if zi > z_top:
                n_above += 1
                if di >= 0 and di < within:
                    n_above_within += 1
            if not (di >= 0 and di < max_d and zi <= z_top and zi >= z_min):
                continue
            fine[min(int(di / fine_dx), nxf - 1), min(int((zi - z_lo) / fine_dz), nzf - 1)] += 1
            n_kept += 1
            if di < within:
                n_within += 1
                s += zi
                ss += zi * zi
        return n_above, n_kept, n_within, s, ss, n_above_within

    with kernel_cache("profile", Path(__file__)):
        return numba.njit(cache=True, nogil=True)(kernel)


_CHUNK = 512  # points per chunk of the distance kernel: its pruning and its vector loops
_KERNEL = None
_BIN = None
_WARMING = None


def warm_kernels() -> None:
    """Load the compiled kernels in a thread: numba's import and its cache take about half a
    second, which then overlaps with the reads the caller does first."""
    import threading

    global _WARMING
    if _WARMING is None and _KERNEL is None:
        _WARMING = threading.Thread(target=_load_kernels, name="melange-kernels", daemon=True)
        _WARMING.start()


def _load_kernels() -> None:
    global _KERNEL, _BIN
    if _KERNEL is None:
        _KERNEL = _min_dist_kernel()
    if _BIN is None:
        _BIN = _bin_kernel()


def _kernels_loaded() -> None:
    """Wait for :func:`warm_kernels`'s thread (if any), then load what is still missing."""
    import threading

    if _WARMING is not None and _WARMING is not threading.current_thread():
        _WARMING.join()
    _load_kernels()


def distance_to_polyline(x: np.ndarray, y: np.ndarray, segs: np.ndarray) -> np.ndarray:
    """Exact Euclidean distance (m) from points (x, y) to a polyline given as (k, 4) segments.

    Compiled (numba), on slices of the points in :func:`kernel_threads` threads; no temporaries
    of size points × segments.
    """
    if _KERNEL is None:
        _kernels_loaded()
    x = np.ascontiguousarray(x, dtype=float)
    y = np.ascontiguousarray(y, dtype=float)
    segs = np.ascontiguousarray(segs, dtype=float).reshape(-1, 4)
    out = np.empty(x.size)
    if x.size:
        parts = np.array_split(np.arange(x.size), min(kernel_threads(), max(x.size // 65536, 1)))
        bounds = [(int(p[0]), int(p[-1]) + 1) for p in parts if p.size]
        if len(bounds) == 1:
            _KERNEL(x, y, segs, out)
        else:
            list(_pool().map(lambda b: _KERNEL(x[b[0]:b[1]], y[b[0]:b[1]], segs, out[b[0]:b[1]]),
                             bounds))
    return out


def kernel_threads() -> int:
    """Threads for the compiled kernels: ``NUMBA_NUM_THREADS`` if set, else the CPUs this
    process may use."""
    import os

    n = os.environ.get("NUMBA_NUM_THREADS", "")
    if n.isdigit() and int(n) > 0:
        return int(n)
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


_POOL = None


def _pool():
    global _POOL
    if _POOL is None:
        from concurrent.futures import ThreadPoolExecutor

        _POOL = ThreadPoolExecutor(kernel_threads(), thread_name_prefix="melange-kernel")
    return _POOL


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
MODE_RULES = ("binned", "parabola", "kde")
# kde had the smallest worst-case Z0 error on every generated geometry (benchmarks/bench_accuracy.py)
DEFAULT_MODE = "kde"
HISTOGRAM_BUDGET_BYTES = 1 << 30  # 1 GiB: the most the histograms of one profile may take
_SMOOTH_BLOCK = 1 << 20  # histogram cells smoothed at once by the kde mode
_SMOOTH_BLOCK_BYTES = 64 * _SMOOTH_BLOCK  # its float and complex temporaries, bounded


def _fine_grid(bins: Bins, max_distance_m: float, z_min_m: float, z_max_m: float):
    """Lowest edge (m) and float sizes of the (dx/2, dz/2) histogram, padded to multiples of 4."""
    fine_dx, fine_dz = bins.dx / 2, bins.dz / 2
    z_lo = np.floor(z_min_m / (4 * fine_dz)) * 4 * fine_dz  # aligned for 4x
    nxf = np.ceil((max_distance_m + 1e-9) / (4 * fine_dx)) * 4
    nzf = np.ceil((z_max_m - z_lo + 1e-9) / (4 * fine_dz)) * 4
    return float(z_lo), float(nxf), float(nzf)


def _size(n_bytes: float) -> str:
    return f"{n_bytes / 2**30:.3g} GiB" if n_bytes >= 2**30 else f"{n_bytes / 2**20:.3g} MiB"


@dataclass
class Bins:
    """Bin widths of the distance × elevation histogram (m)."""

    dx: float
    dz: float

    def memory_bytes(self, max_distance_m: float, z_min_m: float = -10.0,
                     z_max_m: float = ICEBERG_MAX_M) -> float:
        """Approximate peak bytes of the histograms over [0, max_distance_m) × [z_min_m, z_max_m] m.

        The (dx/2, dz/2) int64 counts, plus the larger of what adding points allocates (one
        temporary of the counts' size at most) and what finishing does (the (dx, dz) histogram,
        a quarter of the counts, its masks, and the ``kde`` smoothing's float and complex
        copies of it, 1.25 times the counts, done in blocks of bounded size). A float: absurd
        bins give sizes beyond any integer type.
        """
        _, nxf, nzf = _fine_grid(self, max_distance_m, z_min_m, z_max_m)
        counts = 8.0 * nxf * nzf
        return counts + max(counts, 0.3 * counts + min(1.25 * counts, _SMOOTH_BLOCK_BYTES))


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
    mode_rule: str = DEFAULT_MODE  # how Z(x) is read from a column: see MODE_RULES


def _peak_offset(y: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Sub-bin position of each row's peak: the vertex of the parabola through y[k-1], y[k], y[k+1].

    ``y`` (rows × bins, >= 0) with ``k`` the first fullest bin of each row. The parabola goes
    through the log counts (exact for a Gaussian peak), or the counts where a neighbour is
    empty. A flat top of equal bins gives its middle; a peak in the first or last bin, its
    centre. Returns the offset from the centre of bin ``k`` (bins, in [-0.5, 0.5] except on a
    flat top).
    """
    n = y.shape[1]
    rows = np.arange(y.shape[0])
    c = y[rows, k].astype(float)
    a = y[rows, np.maximum(k - 1, 0)].astype(float)
    b = y[rows, np.minimum(k + 1, n - 1)].astype(float)
    inner = (k > 0) & (k < n - 1)
    logs = inner & (a > 0) & (b > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        ya, yc, yb = (np.where(logs, np.log(np.where(logs, v, 1.0)), v) for v in (a, c, b))
        den = ya - 2 * yc + yb
        offset = np.where(inner & (den < 0), 0.5 * (ya - yb) / den, 0.0)
    offset = np.clip(offset, -0.5, 0.5)
    # a flat top: the run of bins equal to the peak that starts at k
    top = y == y[rows, k][:, None]
    run = n - 1 - np.argmax(top[:, ::-1], axis=1) - k
    flat = (run >= 1) & (top.sum(axis=1) == run + 1)
    return np.where(flat, 0.5 * run, offset)


def _kde_bandwidth(hist: np.ndarray, dz: float) -> np.ndarray:
    """Kernel width (m) per row for the ``kde`` mode: sigma * n**(-1/7), sigma = IQR / 1.349.

    The n**(-1/7) rate is the one of kernel estimates of a mode (Parzen 1962); the quartiles
    are read from the histogram with linear interpolation inside a bin, so that bergs (a long
    upper tail) barely widen the kernel.
    """
    cum = np.cumsum(hist, axis=1, dtype=float)
    n = cum[:, -1]
    rows = np.arange(hist.shape[0])

    def quantile(q):
        target = q * n
        j = np.argmax(cum >= target[:, None], axis=1)
        below = cum[rows, j] - hist[rows, j]
        with np.errstate(divide="ignore", invalid="ignore"):
            frac = np.where(hist[rows, j] > 0, (target - below) / hist[rows, j], 0.0)
        return j + frac

    iqr = (quantile(0.75) - quantile(0.25)) * dz
    return np.where(n > 0, iqr / 1.349 * np.maximum(n, 1.0) ** (-1 / 7), 0.0)


def _smooth_rows(hist: np.ndarray, sigma_bins: np.ndarray) -> np.ndarray:
    """Each row convolved with a Gaussian of its own width (bins), zero beyond the ends.

    The spectrum times the Gaussian's transfer function exp(−2π²σ²f²) (what
    ``scipy.ndimage.fourier_gaussian`` multiplies by, here one σ per row), on rows zero-padded
    by at least 3σ on each side.
    Not ``gaussian_filter1d``: its Gaussian sampled at whole bins is the textbook binned KDE
    and equals this one from σ ≈ 1 bin up, but below that this kernel (the transfer function
    cut at the Nyquist frequency) is wider, with small negative side lobes clipped after. The
    bandwidth rule was chosen with this kernel; the sampled one moves Z0 by up to 1.1 cm at
    dz = 0.25–0.5 m, no closer to the truth (benchmarks/results/kde_kernel.csv).
    """
    n = hist.shape[1]
    size = 1 << int(n + int(np.ceil(6 * sigma_bins.max(initial=0.0))) + 1 - 1).bit_length()
    spec = np.fft.rfft(hist.astype(float), size, axis=1)
    f = np.arange(spec.shape[1]) / size
    spec *= np.exp(-2.0 * np.pi**2 * (np.asarray(sigma_bins, float)[:, None] * f[None, :]) ** 2)
    return np.maximum(np.fft.irfft(spec, size, axis=1)[:, :n], 0.0)


def _column_modes(hist: np.ndarray, z_edges: np.ndarray, mode: str) -> np.ndarray:
    """The mode (m) of each row's elevation histogram; arrays in and out, vectorised over rows.

    ``binned``: the centre of the first fullest bin (paper §3.3). ``parabola``: the vertex of the
    parabola through the fullest bin and its neighbours (:func:`_peak_offset`). ``kde``: the same
    vertex on the histogram smoothed by a Gaussian kernel of :func:`_kde_bandwidth` (rows whose
    kernel is narrower than a quarter bin are not smoothed), in blocks of rows of bounded size.
    """
    centres = 0.5 * (z_edges[:-1] + z_edges[1:])
    dz = float(z_edges[1] - z_edges[0])
    if mode == "binned" or hist.shape[0] == 0:
        return centres[np.argmax(hist, axis=1)]
    if mode == "parabola":
        k = np.argmax(hist, axis=1)
        return centres[k] + _peak_offset(hist, k) * dz
    z = np.empty(hist.shape[0])
    step = max(1, _SMOOTH_BLOCK // (2 * hist.shape[1]))
    for r0 in range(0, hist.shape[0], step):
        block = hist[r0:r0 + step]
        sigma = _kde_bandwidth(block, dz) / dz
        wide = sigma >= 0.25
        y = block.astype(float)
        if wide.any():
            y[wide] = _smooth_rows(block[wide], sigma[wide])
        k = np.argmax(y, axis=1)
        z[r0:r0 + step] = centres[k] + _peak_offset(y, k) * dz
    return z


def _mode_profile(hist: np.ndarray, z_edges: np.ndarray, min_count: int, mode: str = DEFAULT_MODE):
    counts = hist.sum(axis=1)
    z = _column_modes(hist, z_edges, mode)
    return np.where(counts >= min_count, z, np.nan), counts


def _z0_max(hist, x_edges, z_edges, within_m, min_count, mode: str = DEFAULT_MODE) -> float:
    near = x_edges[:-1] < within_m
    vals, _ = _mode_profile(hist[near], z_edges, min_count, mode)
    return float(np.nanmax(vals)) if np.isfinite(vals).any() else float("nan")


def _coarsen(hist: np.ndarray, fx: int, fz: int) -> np.ndarray:
    nx, nz = hist.shape
    if nx % fx == 0 and nz % fz == 0:  # no padded copy
        return hist.reshape(nx // fx, fx, nz // fz, fz).sum(axis=(1, 3))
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
    memory_budget_bytes : float
        Bins whose histograms would take more (:meth:`Bins.memory_bytes`) are refused before
        anything is allocated (default :data:`HISTOGRAM_BUDGET_BYTES`, 1 GiB).
    """

    def __init__(self, bins: Bins, max_distance_m: float, z0_within_m: float = 200.0,
                 iceberg_max_m: float = ICEBERG_MAX_M, z_min_m: float = -10.0,
                 memory_budget_bytes: float = HISTOGRAM_BUDGET_BYTES):
        if bins.dx <= 0 or bins.dz <= 0 or not np.isfinite([bins.dx, bins.dz]).all():
            raise MelangeError(f"bin widths must be positive, got dx={bins.dx}, dz={bins.dz}")
        if z0_within_m <= 0:
            raise MelangeError(f"--z0-within must be positive, got {z0_within_m}")
        if not max_distance_m > 0:
            raise MelangeError(f"maximum distance must be positive, got {max_distance_m}")
        need = bins.memory_bytes(max_distance_m, z_min_m, iceberg_max_m)
        if not need <= memory_budget_bytes:
            raise MelangeError(
                f"bins of {bins.dx:g} m × {bins.dz:g} m over {max_distance_m / 1000:.3g} km and "
                f"{z_min_m:g}..{iceberg_max_m:g} m need {_size(need)} of histogram "
                f"(budget {_size(memory_budget_bytes)}); use a wider --dx or --dz")
        self.bins, self.z0_within_m = bins, float(z0_within_m)
        self.iceberg_max_m, self.z_min_m = float(iceberg_max_m), float(z_min_m)
        self.max_distance_m = float(max_distance_m)
        self.fine_dx, self.fine_dz = bins.dx / 2, bins.dz / 2
        self.z_lo, nxf, nzf = _fine_grid(bins, max_distance_m, z_min_m, iceberg_max_m)
        self.nxf, self.nzf = int(nxf), int(nzf)
        self.fine = np.zeros((self.nxf, self.nzf), np.int64)
        self.n_within = 0
        self.n_above = 0  # pixels above the iceberg cut-off (dropped)
        self.n_above_within = 0  # of those, in the Z0 window
        self.sum_within = 0.0
        self.sumsq_within = 0.0

    def add(self, distance: np.ndarray, elevation: np.ndarray) -> int:
        """Add points (distance m, elevation m); returns how many were kept."""
        if _BIN is None:
            _kernels_loaded()
        d = np.ascontiguousarray(distance, dtype=float)
        z = np.ascontiguousarray(elevation, dtype=float)
        # NaN compares False: dropped
        above, kept, within, s, ss, above_within = _BIN(
            d, z, self.fine, self.fine_dx, self.fine_dz, self.z_lo, self.max_distance_m,
            self.iceberg_max_m, self.z_min_m, self.z0_within_m)
        self.n_above += int(above)
        self.n_above_within += int(above_within)
        self.n_within += int(within)
        self.sum_within += float(s)
        self.sumsq_within += float(ss)
        return int(kept)

    def finish(self, z0_rule: str = "max", min_count: int = 5, mode: str = DEFAULT_MODE) -> Profile:
        """Mode profile and Z0 (see :func:`compute_profile`)."""
        if z0_rule not in ("max", "mean"):
            raise MelangeError(f"unknown Z0 rule {z0_rule!r} (max or mean)")
        if mode not in MODE_RULES:
            raise MelangeError(f"unknown mode rule {mode!r} ({', '.join(MODE_RULES)})")
        n_points = int(self.fine.sum())
        if self.n_above > n_points:
            raise MelangeError(
                f"{self.n_above} of {self.n_above + n_points} pixels on the chosen side lie above "
                f"{self.iceberg_max_m:g} m: is the seaward point on the glacier side of the terminus?")
        if n_points == 0:
            raise MelangeError("no valid elevations on the seaward side of the terminus")
        if self.n_within == 0:
            if self.n_above_within:
                raise MelangeError(
                    f"no valid elevations within {self.z0_within_m:g} m of the terminus: all "
                    f"{self.n_above_within} points there lie above --iceberg-max "
                    f"{self.iceberg_max_m:g} m "
                    "and were dropped as icebergs; is that the glacier? The terminus line may lie "
                    "up-glacier of the front (try --terminus auto)")
            raise MelangeError(f"no valid elevations within {self.z0_within_m:g} m of the terminus")
        occupied = np.flatnonzero(self.fine.sum(axis=1))
        nx_used = (occupied[-1] // 4 + 1) * 4  # trim empty far bins, keep 4x alignment
        fine = self.fine[:nx_used]
        # the Z0 window of every bin choice lies within these fine rows (4x aligned)
        near = fine[:min(nx_used, int(np.ceil(self.z0_within_m / (4 * self.fine_dx))) * 4)]

        def edges(n, w, lo=0.0):
            return lo + np.arange(n + 1) * w

        z0_by = {}
        for fx in (1, 2, 4):
            for fz in (1, 2, 4):
                h = _coarsen(near, fx, fz) if (fx, fz) != (1, 1) else near
                xe = edges(h.shape[0], self.fine_dx * fx)
                ze = edges(h.shape[1], self.fine_dz * fz, self.z_lo)
                z0_by[f"dx{self.fine_dx * fx:g}_dz{self.fine_dz * fz:g}"] = _z0_max(
                    h, xe, ze, self.z0_within_m, min_count, mode)
        main = _coarsen(fine, 2, 2)
        x_edges = edges(main.shape[0], self.bins.dx)
        z_edges = edges(main.shape[1], self.bins.dz, self.z_lo)
        prof, counts = _mode_profile(main, z_edges, min_count, mode)
        if z0_rule == "max":
            z0 = z0_by[f"dx{self.bins.dx:g}_dz{self.bins.dz:g}"]
            if not np.isfinite(z0):
                raise MelangeError(
                    f"fewer than {min_count} points in every distance bin within "
                    f"{self.z0_within_m:g} m of the terminus ({self.n_within} kept there, "
                    f"{self.n_above_within} dropped above --iceberg-max {self.iceberg_max_m:g} m)")
            spread = float(np.std([v for v in z0_by.values() if np.isfinite(v)]))
        else:
            n = self.n_within
            z0 = self.sum_within / n
            var = max(self.sumsq_within / n - z0 * z0, 0.0)
            spread = float(np.sqrt(var / n))
        return Profile(x_edges, z_edges, main, prof, counts, float(z0), spread, z0_rule, z0_by,
                       n_points, int(self.n_within), self.z0_within_m, mode)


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
    mode: str = DEFAULT_MODE,
    memory_budget_bytes: float = HISTOGRAM_BUDGET_BYTES,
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
    mode : {"binned", "parabola", "kde"}
        How Z(x) is read from a distance bin's elevation histogram: the centre of the fullest
        bin (the paper's rule), or a sub-bin estimate (see :func:`_column_modes`; default
        :data:`DEFAULT_MODE`, ``kde``). The nine Z0 of the spread use the same rule.
    memory_budget_bytes : float
        Most bytes the histograms may take; wider bins are asked for beyond it (MelangeError).
    """
    d = np.asarray(distance, float)
    if max_distance_m is None:
        finite = d[np.isfinite(d)]
        max_distance_m = float(finite.max()) + 1e-6 if finite.size else 1.0
    acc = ProfileAccumulator(bins, max_distance_m, z0_within_m, iceberg_max_m, z_min_m,
                             memory_budget_bytes)
    acc.add(d, elevation)
    return acc.finish(z0_rule, min_count, mode)
