"""Point coordinates into the pipeline CRS: the file's CRS or --src-crs, boxes in the source's
CRS, and the exact or lattice-interpolated transformation of a chunk (``to_pipeline``)."""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import MelangeError


@dataclass
class ReadStats:
    """Counts a reader updates while it runs (for records and error messages)."""

    n_read: int = 0  # points read from the file (after subsampling)
    n_dropped: int = 0  # withheld/noise-class LAS points, NaN coordinates, bad ATL06 segments
    n_in_bbox: int = 0  # points yielded (inside the box)
    crs: str | None = None
    crs_source: str | None = None
    z_factor: float = 1.0
    n_exact: int = 0  # points transformed exactly (the others on the checked lattice)
    lattice_max_error_m: float = 0.0  # largest checked interpolation error of the lattice (m)
    notes: list = field(default_factory=list)


@functools.lru_cache(maxsize=64)
def _transformer_from_wkt(src_wkt: str, dst: str, thread: int):
    from pyproj import CRS, Transformer

    src = CRS.from_wkt(src_wkt)
    if src == CRS.from_user_input(dst):
        return None
    return Transformer.from_crs(src, dst, always_xy=True)


def transformer(crs, dst: str | None = None):
    """A cached always-xy pyproj Transformer from ``crs`` to ``dst`` (default the pipeline CRS;
    None if they are equal),
    one per thread (a Transformer must not be shared between threads)."""
    import threading

    from ..geo import pipeline_crs

    return _transformer_from_wkt(crs.to_wkt(), pipeline_crs() if dst is None else dst,
                                 threading.get_ident())


def parse_crs_option(src_crs: str, what: str = "--src-crs"):
    """A pyproj CRS from user input (``EPSG:32624``, WKT, PROJ string); MelangeError if invalid."""
    from pyproj import CRS
    from pyproj.exceptions import CRSError

    try:
        return CRS.from_user_input(src_crs)
    except CRSError as exc:
        raise MelangeError(f"{what}: not a CRS: {src_crs!r} ({str(exc).splitlines()[0]})") from None


def _split_crs(crs):
    """(horizontal CRS, factor from z units to metres, note)."""
    vertical = None
    horizontal = crs
    if crs.is_compound:
        subs = crs.sub_crs_list
        horizontal = next((c for c in subs if not c.is_vertical), subs[0])
        vertical = next((c for c in subs if c.is_vertical), None)
    if horizontal.is_geocentric:
        raise MelangeError(f"geocentric CRS {horizontal.name!r} is not supported; give --src-crs")
    if vertical is not None and vertical.axis_info:
        ax = vertical.axis_info[0]
        return horizontal, float(ax.unit_conversion_factor or 1.0), f"z unit {ax.unit_name} (vertical CRS)"
    if horizontal.is_projected and horizontal.axis_info:
        ax = horizontal.axis_info[0]
        f = float(ax.unit_conversion_factor or 1.0)
        if abs(f - 1.0) > 1e-12:
            return horizontal, f, f"z unit {ax.unit_name} (taken from the horizontal CRS)"
    return horizontal, 1.0, "z unit metre"


def resolve_crs(path: Path, file_crs, file_what: str, src_crs: str | None, stats: ReadStats):
    """Pick the CRS (option over file), split it, record it in ``stats``."""
    if src_crs is not None:
        crs, source = parse_crs_option(src_crs), "option --src-crs"
        if file_crs is not None and file_crs != crs:
            source += f" (overrides the {file_what} {file_crs.name!r})"
    elif file_crs is not None:
        crs, source = file_crs, file_what
    else:
        raise MelangeError(f"no CRS in the file ({file_what} absent); give --src-crs "
                           "(e.g. EPSG:32624 for UTM 24N)", path)
    try:
        horizontal, z_factor, note = _split_crs(crs)
    except MelangeError as exc:
        raise MelangeError(exc.message, path) from None
    auth = horizontal.to_authority(min_confidence=70)
    stats.crs = f"{auth[0]}:{auth[1]}" if auth else horizontal.name
    stats.crs_source, stats.z_factor = source, z_factor
    stats.notes.append(note)
    return horizontal, z_factor


def bbox_in_src(bbox_3413, crs, margin: float = 1.0):
    """``bbox_3413`` carried into ``crs`` (densified edges, plus a margin in src units)."""
    tr = transformer(crs)
    if tr is None:
        b = bbox_3413
    else:
        from pyproj import Transformer

        from ..geo import pipeline_crs

        inv = Transformer.from_crs(pipeline_crs(), crs, always_xy=True)
        b = inv.transform_bounds(*bbox_3413, densify_pts=51)
    if not np.all(np.isfinite(b)):
        return None
    pad = margin * (1e-5 if crs.is_geographic else 1.0)
    return b[0] - pad, b[1] - pad, b[2] + pad, b[3] + pad


def inside_box(x, y, b) -> np.ndarray:
    return (x >= b[0]) & (x <= b[2]) & (y >= b[1]) & (y <= b[3])


LATTICE_M = 100.0  # node spacing (m) of the interpolated transformation
LATTICE_TOL_M = 0.001  # largest allowed interpolation error (m), checked on every chunk
LATTICE_MIN_POINTS = 20_000  # below this the exact transformation is as cheap
LATTICE_MAX_NODES = 400_000
LATTICE_CHECKS = 512


def _lattice_step(crs) -> float:
    """LATTICE_M in the units of ``crs`` (degrees: ~LATTICE_M at the equator, less towards the pole)."""
    if crs.is_geographic:
        return LATTICE_M / 111_320.0
    ax = crs.axis_info[0] if crs.axis_info else None
    return LATTICE_M / float(ax.unit_conversion_factor or 1.0) if ax else LATTICE_M


def _bilinear_kernel():
    """Compiled bilinear interpolation of two node grids at scattered points (one pass)."""
    import numba

    @numba.njit(cache=True, nogil=True)
    def kernel(x, y, x0, y0, step, gx, gy, outx, outy):  # pragma: no cover - compiled
        ny, nx = gx.shape
        for m in range(x.size):
            fx = (x[m] - x0) / step
            fy = (y[m] - y0) / step
            j = min(int(fx), nx - 2)
            i = min(int(fy), ny - 2)
            tx = fx - j
            ty = fy - i
            w00 = (1 - tx) * (1 - ty)
            w01 = tx * (1 - ty)
            w10 = (1 - tx) * ty
            w11 = tx * ty
            outx[m] = w00 * gx[i, j] + w01 * gx[i, j + 1] + w10 * gx[i + 1, j] + w11 * gx[i + 1, j + 1]
            outy[m] = w00 * gy[i, j] + w01 * gy[i, j + 1] + w10 * gy[i + 1, j] + w11 * gy[i + 1, j + 1]

    return kernel


_BILINEAR = None


def _to_3413_lattice(x, y, crs, tr, stats: ReadStats | None):
    """Bilinear interpolation of the exact transformation at lattice nodes, or None.

    The nodes every LATTICE_M cover the chunk; the result is compared with the exact one at
    LATTICE_CHECKS points spread over the chunk, and rejected (None) above LATTICE_TOL_M. A map
    projection is smooth: at 100 m nodes UTM 24N -> EPSG:3413 interpolates to ~0.05 mm.
    """
    step = _lattice_step(crs)
    x0, x1, y0, y1 = x.min(), x.max(), y.min(), y.max()
    nx, ny = int((x1 - x0) // step) + 2, int((y1 - y0) // step) + 2
    if nx * ny > LATTICE_MAX_NODES:
        return None
    gx, gy = np.meshgrid(x0 + step * np.arange(nx), y0 + step * np.arange(ny))
    nx3, ny3 = tr.transform(gx, gy)
    if not (np.isfinite(nx3).all() and np.isfinite(ny3).all()):
        return None
    global _BILINEAR
    if _BILINEAR is None:
        _BILINEAR = _bilinear_kernel()
    out = (np.empty(x.size), np.empty(x.size))
    _BILINEAR(x, y, x0, y0, step, np.ascontiguousarray(nx3), np.ascontiguousarray(ny3), *out)
    pick = np.linspace(0, x.size - 1, min(LATTICE_CHECKS, x.size)).astype(np.int64)
    ex, ey = tr.transform(x[pick], y[pick])
    err = float(np.max(np.hypot(out[0][pick] - ex, out[1][pick] - ey)))
    if not err <= LATTICE_TOL_M:
        return None
    if stats is not None:
        stats.lattice_max_error_m = max(stats.lattice_max_error_m, err)
    return out[0], out[1]


def to_pipeline(x, y, crs, stats: ReadStats | None = None):
    """EPSG:3413 coordinates of points in ``crs``: interpolated on a checked lattice for large
    chunks (see :func:`_to_3413_lattice`), otherwise exactly with pyproj."""
    tr = transformer(crs)
    if tr is None:
        return np.asarray(x, float), np.asarray(y, float)
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    if x.size >= LATTICE_MIN_POINTS and np.isfinite(x).all() and np.isfinite(y).all():
        fast = _to_3413_lattice(x, y, crs, tr, stats)
        if fast is not None:
            return fast
    x, y = np.array(x), np.array(y)
    tr.transform(x, y, inplace=True)
    if stats is not None:
        stats.n_exact += x.size
    return x, y
