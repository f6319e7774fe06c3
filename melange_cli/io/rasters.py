"""Raster access: checked opening, windowed reads, bilinear sampling, atomic GeoTIFF writes.

Only windows that a scene needs are read (docs/design.md: strips and mosaic tiles are GBs).
Arrays come back as float64 with NaN where the file has nodata.
"""

from __future__ import annotations

import os
import stat
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import MelangeError, first_line
from ..urls import is_url
from ..warn import ignoring
from .records import NETCDF_LOCK, atomic_path
from .remote import (
    failure,
    open_dataset,
    prefetched,
    release,
    remote_size,
    url_env,
    url_exists,
)

READ_AHEAD_BYTES = 16 << 20  # strip blocks decoded ahead of the computation (3 of a 9,000-px strip)
GEOID_VARIABLES = ("geoid", "geoid_h", "N", "undulation", "geoid_height")


def check_input_file(path: str | Path, what: str = "input") -> Path:
    """``path`` as a Path, refused unless it is a non-empty regular file.

    Checked with ``os.stat`` before anything opens it: a FIFO or device would block a reader
    forever, a directory or an empty file would give an obscure library error.
    """
    p = Path(path)
    try:
        st = os.stat(p)
    except FileNotFoundError:
        raise MelangeError(f"{what} file not found", p) from None
    except OSError as exc:
        raise MelangeError(f"cannot read {what}: {exc.strerror}", p) from None
    if stat.S_ISDIR(st.st_mode):
        raise MelangeError(f"{what} is a directory, not a file", p)
    if not stat.S_ISREG(st.st_mode):
        raise MelangeError(f"{what} is not a regular file (a FIFO, socket or device)", p)
    if st.st_size == 0:
        raise MelangeError(f"{what} is empty (0 bytes)", p)
    return p


@dataclass(frozen=True)
class Grid:
    """A 2-D array on a north-up regular grid.

    ``values[i, j]`` is the cell centred at x = x0 + (j + 0.5) dx, y = y0 - (i + 0.5) dy,
    where (x0, y0) is the top-left corner; dx, dy > 0 in CRS units.
    """

    values: np.ndarray
    x0: float
    y0: float
    dx: float
    dy: float
    crs: str

    @property
    def shape(self) -> tuple[int, int]:
        return self.values.shape

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        ny, nx = self.shape
        return (self.x0, self.y0 - ny * self.dy, self.x0 + nx * self.dx, self.y0)

    def centres(self) -> tuple[np.ndarray, np.ndarray]:
        """1-D x (columns) and y (rows) cell-centre coordinates."""
        ny, nx = self.shape
        return (self.x0 + (np.arange(nx) + 0.5) * self.dx, self.y0 - (np.arange(ny) + 0.5) * self.dy)

    def transform(self):
        from rasterio.transform import from_origin

        return from_origin(self.x0, self.y0, self.dx, self.dy)

    def bilinear(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Bilinear interpolation at points (x, y) in the grid's CRS → float64 of their
        broadcast shape.

        Between cell centres: the 2 × 2 cells around the point, weighted. Within half a cell
        of the outer edge a point takes the edge cells' value along that axis (no
        extrapolation); further out, or exactly on the outer edge, NaN. NaN wherever one of
        the 2 × 2 cells around the point is NaN (or ±inf), even one of weight 0: on a cell
        centre, the cells after it (before it on the last row or column) count too.
        """
        x, y = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        fx = (x - self.x0) / self.dx - 0.5
        fy = (self.y0 - y) / self.dy - 0.5
        ny, nx = self.shape
        # Points within half a cell of the outer edge clamp to the edge cell (no extrapolation).
        fx = np.where((fx > -0.5) & (fx < 0), 0.0, fx)
        fy = np.where((fy > -0.5) & (fy < 0), 0.0, fy)
        fx = np.where((fx > nx - 1) & (fx < nx - 0.5), nx - 1.0, fx)
        fy = np.where((fy > ny - 1) & (fy < ny - 0.5), ny - 1.0, fy)
        inside = (fx >= 0) & (fx <= nx - 1) & (fy >= 0) & (fy <= ny - 1)
        fx, fy = np.where(inside, fx, 0.0), np.where(inside, fy, 0.0)
        # on the last row/column the weight-0 neighbour is the one before it (as the 2 x 2
        # stencil of the first ones), so a NaN there still gives NaN
        i0 = np.clip(np.floor(fy).astype(np.intp), 0, max(ny - 2, 0))
        j0 = np.clip(np.floor(fx).astype(np.intp), 0, max(nx - 2, 0))
        i1, j1 = np.minimum(i0 + 1, ny - 1), np.minimum(j0 + 1, nx - 1)
        ty, tx = fy - i0, fx - j0
        v = self.values
        with np.errstate(invalid="ignore"):  # inf × 0 is NaN, as wanted
            out = ((v[i0, j0] * (1 - tx) + v[i0, j1] * tx) * (1 - ty)
                   + (v[i1, j0] * (1 - tx) + v[i1, j1] * tx) * ty).astype(np.float64)
        return np.where(inside & np.isfinite(out), out, np.nan)


    def lattice_rows(self, xs: np.ndarray, ys: np.ndarray):
        """The first pass of :meth:`bilinear_lattice`: the grid interpolated along x at ``xs``
        (an array of the grid's rows × len(xs)), the y weights (i0, i1, t, inside) at ``ys``,
        and which ``xs`` lie inside."""
        ny, nx = self.shape
        j0, j1, tx, okx = _lattice_axis((np.asarray(xs, float) - self.x0) / self.dx - 0.5, nx)
        wy = _lattice_axis((self.y0 - np.asarray(ys, float)) / self.dy - 0.5, ny)
        return wy, self.values[:, j0] * (1 - tx) + self.values[:, j1] * tx, okx

    def bilinear_lattice(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        """Bilinear interpolation on the lattice xs × ys (1-D, this grid's CRS) → (len(ys), len(xs)).

        Separable: two 1-D interpolations, so a smooth coarse field (the geoid) is evaluated at
        millions of pixels in a few array operations. NaN outside the grid.
        """
        # Not map_coordinates: on a lattice it would need a (2, ny, nx) float64 array of
        # coordinates (16 bytes a pixel) and 4 reads per pixel; the two separable passes need
        # neither, give the same values and NaNs, and lattice_rows' first pass is reused alone.
        (i0, i1, ty, oky), rows, okx = self.lattice_rows(xs, ys)
        out = rows[i0] * (1 - ty)[:, None] + rows[i1] * ty[:, None]
        out[~oky] = np.nan
        out[:, ~okx] = np.nan
        return out


def _lattice_axis(f: np.ndarray, n: int):
    """Interpolation indices (i0, i1), weights and inside-mask at fractional cell positions f."""
    f = np.where((f > -0.5) & (f < 0), 0.0, f)
    f = np.where((f > n - 1) & (f < n - 0.5), n - 1.0, f)
    inside = (f >= 0) & (f <= n - 1)
    f = np.where(inside, f, 0.0)
    i0 = np.minimum(np.floor(f).astype(np.intp), max(n - 2, 0))
    i1 = np.minimum(i0 + 1, n - 1)
    return i0, i1, f - i0, inside


def _check_georeferencing(src, path: str) -> None:
    from pyproj import CRS, Transformer

    if src.crs is None:
        raise MelangeError("raster has no CRS", path)
    t = src.transform
    if t.is_identity or t.a == 0 or t.e == 0:
        raise MelangeError("raster has no valid geotransform", path)
    if t.b != 0 or t.d != 0:
        raise MelangeError("rotated rasters are not supported (geotransform has rotation terms)", path)
    crs = CRS.from_user_input(src.crs.to_wkt())
    epsg = crs.to_epsg()
    if epsg is not None:  # WKT read back from a file may lack the area of use
        crs = CRS.from_epsg(epsg)
    aou = crs.area_of_use
    if aou is None:
        return
    if crs.is_geographic:
        west, south, east, north = aou.west, aou.south, aou.east, aou.north
        west, east = -360.0, 360.0  # longitude conventions vary (0..360 grids)
    else:
        to_crs = Transformer.from_crs("EPSG:4326", crs, always_xy=True)
        west, south, east, north = to_crs.transform_bounds(
            aou.west, aou.south, aou.east, aou.north, densify_pts=21
        )
    b = src.bounds
    left, right = min(b.left, b.right), max(b.left, b.right)
    bottom, top = min(b.bottom, b.top), max(b.bottom, b.top)
    if not np.all(np.isfinite([west, south, east, north])):
        return
    if right < west or left > east or top < south or bottom > north:
        raise MelangeError(
            f"geotransform places the raster at x {left:.0f}..{right:.0f}, y {bottom:.0f}..{top:.0f}, "
            f"outside the valid area of {crs.to_string()} (broken georeferencing?)",
            path,
        )


@contextmanager
def open_raster(path: str | Path, what: str = "raster") -> Iterator:
    """Open a raster for reading, checking that it exists and is georeferenced.

    netCDF files holding several variables open the geoid-like one (see GEOID_VARIABLES).
    A URL (see :func:`is_url`) is opened by :func:`melange_cli.io.remote.open_dataset`: an
    http(s) GeoTIFF by checked, retried HTTP range requests, anything else through GDAL's
    /vsicurl/ (/vsis3/ …); a URL that cannot be read is a one-line error with the HTTP status
    or what happened.
    """
    import rasterio
    from rasterio.errors import NotGeoreferencedWarning, RasterioIOError

    path = str(path)
    remote = is_url(path)
    if not remote:
        check_input_file(path, what)
    try:
        with ignoring(NotGeoreferencedWarning), url_env(path):
            src = open_dataset(path) if remote else rasterio.open(path)
            if src.subdatasets:
                names = {s.rsplit(":", 1)[-1]: s for s in src.subdatasets}
                pick = next((names[v] for v in GEOID_VARIABLES if v in names), None)
                if pick is None:
                    src.close()
                    raise MelangeError(
                        f"{what} has several variables ({', '.join(names)}); none is one of "
                        f"{', '.join(GEOID_VARIABLES)}",
                        path,
                    )
                src.close()
                src = rasterio.open(pick)
    except MelangeError as exc:
        if exc.path != path:
            raise
        raise MelangeError(f"cannot read {what}: {exc.message}", path) from None
    except (RasterioIOError, rasterio.errors.RasterioError) as exc:
        if remote:  # the server's answer (404, no connection …) or a file GDAL cannot read
            raise MelangeError(f"cannot read {what} from the URL ({first_line(exc)})", path) from None
        raise MelangeError(f"cannot read {what}: not a readable GeoTIFF or netCDF raster "
                           f"({first_line(exc)})", path) from None
    if src.crs is None and src.driver == "netCDF" and not remote and _has_lonlat_axes(path):
        src = _WithCRS(src, "EPSG:4326")  # CF lat/lon axes without a grid mapping
    try:
        _check_georeferencing(src, path)
        size = remote_size(src) if remote else os.stat(path).st_size
        if size is not None:  # (a remote file read by GDAL: a short one fails on read)
            _check_complete(src, path, what, size)
        yield src
    finally:
        stop_reads(src)
        release(src)


def _check_complete(src, path: str, what: str, size: int) -> None:
    """Refuse a GeoTIFF whose last data block ends beyond the end of the file (cut short).

    A truncated file opens (its header is at the start) and fails only when its missing blocks
    are read; the last block's offset and size (TIFF tags, header only) tell it up front.
    """
    if src.driver != "GTiff":
        return
    bh, bw = src.block_shapes[0]
    last = f"{-(-src.width // bw) - 1}_{-(-src.height // bh) - 1}"
    for band in sorted({1, src.count}):
        offset = src.get_tag_item(f"BLOCK_OFFSET_{last}", "TIFF", bidx=band)
        nbytes = src.get_tag_item(f"BLOCK_SIZE_{last}", "TIFF", bidx=band)
        if offset and nbytes and int(offset) + int(nbytes) > size:
            raise MelangeError(f"truncated or corrupt: the {what} file has {size} bytes but its "
                               f"last block ends at byte {int(offset) + int(nbytes)}", path)


class _WithCRS:
    """A dataset whose missing CRS is supplied (CF lat/lon netCDF grids carry none)."""

    def __init__(self, src, crs: str):
        from rasterio.crs import CRS

        self._src = src
        self.crs = CRS.from_user_input(crs)

    def __getattr__(self, name):
        return getattr(self._src, name)


class _Masked:
    """A strip whose SETSM ``*_bitmask.tif`` is applied on every read: pixels with any of
    ``bits`` set are nodata."""

    def __init__(self, src, mask, mask_path: str, bits: tuple[int, ...]):
        self._src, self._mask, self.bitmask = src, mask, mask_path
        self._value = sum(1 << b for b in bits)
        self.parts = ((src, None), (mask, 1))  # what a read reads: (dataset, band; None: asked)

    def read(self, band=1, window=None, masked=False):
        values = self._src.read(band, window=window, masked=False)
        bad = (self._mask.read(1, window=window, masked=False).astype(np.int64)
               & self._value) != 0
        nodata = self._src.nodata if self._src.nodata is not None else np.nan
        return np.where(bad, np.asarray(nodata, values.dtype), values)

    def close(self):
        self._mask.close()
        self._src.close()

    def __getattr__(self, name):
        return getattr(self._src, name)


def bitmask_path(strip: str | Path) -> Path | str | None:
    """The ``*_bitmask.tif`` beside a ``*_dem.tif`` strip, if present (for a URL strip, the
    URL beside it, when GDAL can open it)."""
    if is_url(strip):
        strip = str(strip)
        if not strip.endswith("_dem.tif"):
            return None
        cand = strip[: -len("_dem.tif")] + "_bitmask.tif"
        return cand if url_exists(cand) else None
    p = Path(strip)
    if not p.name.endswith("_dem.tif"):
        return None
    cand = p.with_name(p.name[: -len("_dem.tif")] + "_bitmask.tif")
    return cand if cand.exists() else None


@contextmanager
def open_strip(path: str | Path, what: str = "strip",
               bits: tuple[int, ...] = (0, 2)) -> Iterator:
    """Open a strip DEM, applying its SETSM bitmask when one lies beside it: pixels with any of
    ``bits`` set are dropped (PGC: bit 0 edge, 1 water, 2 cloud; ``()``: the mask unused).

    The yielded dataset has ``bitmask`` (the mask path or None).
    """
    with open_raster(path, what) as src:
        mask_path = bitmask_path(path) if bits else None  # after the strip: a URL's host answers
        if mask_path is None:
            src.bitmask = None
            yield src
            return
        import rasterio

        if not is_url(mask_path):
            check_input_file(mask_path, "bitmask")
        try:
            mask = open_dataset(str(mask_path)) if is_url(mask_path) else rasterio.open(mask_path)
        except MelangeError as exc:
            raise MelangeError(f"cannot read bitmask: {exc.message}", mask_path) from None
        except rasterio.errors.RasterioError as exc:
            raise MelangeError(f"cannot read bitmask: not a readable GeoTIFF ({first_line(exc)})",
                               mask_path) from None
        try:
            if (mask.width, mask.height) != (src.width, src.height) or mask.transform != src.transform:
                raise MelangeError("bitmask grid differs from its strip's grid", mask_path)
            yield _Masked(src, mask, str(mask_path), bits)
        finally:
            stop_reads(src)
            release(mask)


def _has_lonlat_axes(path: str) -> bool:
    try:
        import netCDF4

        with NETCDF_LOCK, netCDF4.Dataset(path) as ds:
            dims = set(ds.dimensions)
    except OSError:
        return False
    return bool(dims & {"lat", "latitude"}) and bool(dims & {"lon", "longitude"})


def _nodata_to_nan(arr: np.ndarray, nodata) -> np.ndarray:
    """Values as floats with nodata as NaN: float32 stays float32 (a strip's blocks are read at
    half the memory; every use converts to float64, exactly), anything else becomes float64."""
    out = arr.astype(np.float32 if arr.dtype == np.float32 else np.float64, copy=False)
    if nodata is not None and np.isfinite(nodata):
        out[arr == nodata] = np.nan
    out[~np.isfinite(out)] = np.nan
    return out


def pixel_window(src, bounds: tuple[float, float, float, float], margin_px: int = 1):
    """Pixel window (row0, row1, col0, col1) of ``src`` covering ``bounds``; None if disjoint."""
    from rasterio.windows import from_bounds

    left, bottom, right, top = bounds
    win = from_bounds(left, bottom, right, top, transform=src.transform)
    col0 = max(int(np.floor(win.col_off)) - margin_px, 0)
    row0 = max(int(np.floor(win.row_off)) - margin_px, 0)
    col1 = min(int(np.ceil(win.col_off + win.width)) + margin_px, src.width)
    row1 = min(int(np.ceil(win.row_off + win.height)) + margin_px, src.height)
    if col1 <= col0 or row1 <= row0:
        return None
    return row0, row1, col0, col1


def _read_rows(src, row0: int, row1: int, col0: int, col1: int, band: int = 1) -> Grid:
    from rasterio.errors import RasterioError
    from rasterio.windows import Window

    window = Window(col0, row0, col1 - col0, row1 - row0)
    try:
        with prefetched(src, window, band):
            raw = src.read(band, window=window, masked=False)
    except RasterioError as exc:  # a truncated or damaged file fails only when its blocks are read
        cause = failure(src)  # a remote file's network error, not the file's fault
        if cause is not None:
            raise cause from None
        raise MelangeError(f"truncated or corrupt: rows {row0}..{row1} of band {band} cannot be "
                           f"read ({first_line(exc)})", getattr(src, "name", None)) from None
    values = _nodata_to_nan(raw, src.nodata)
    t = src.window_transform(window)
    dx, dy, y0 = t.a, -t.e, t.f
    if dy < 0:  # south-up raster: flip to north-up
        values = values[::-1]
        dy = -dy
        y0 = t.f + t.e * values.shape[0]
    return Grid(values, t.c, y0, dx, dy, src.crs.to_string())


def read_window(
    src, bounds: tuple[float, float, float, float], band: int = 1, margin_px: int = 1
) -> Grid | None:
    """Read the part of ``src`` covering ``bounds`` (left, bottom, right, top, in src CRS).

    Returns None when the bounds miss the raster. A margin of whole pixels is added so that
    bilinear sampling at the edge of ``bounds`` has its neighbours.
    """
    win = pixel_window(src, bounds, margin_px)
    return None if win is None else _read_rows(src, *win, band=band)


def bounds_in_src(src, bounds: tuple[float, float, float, float], crs: str):
    from pyproj import CRS
    from rasterio.warp import transform_bounds

    if CRS.from_user_input(src.crs) == CRS.from_user_input(crs):
        return bounds, 1
    return transform_bounds(crs, src.crs, *bounds, densify_pts=21), 2


def read_window_in_crs(
    src, bounds_3413: tuple[float, float, float, float], dst_crs: str | None = None
) -> Grid | None:
    """Read the window of ``src`` that covers ``bounds_3413`` given in ``dst_crs`` (default the
    pipeline CRS)."""
    from ..geo import pipeline_crs

    b, margin = bounds_in_src(src, bounds_3413, pipeline_crs() if dst_crs is None else dst_crs)
    return read_window(src, b, margin_px=margin)


def band_index(src, band: int | str | None, path: str | Path | None = None) -> int:
    """The 1-based band index of ``src`` selected by ``band``.

    ``band`` is an index (1..count, as int or digit string) or a band description such as
    ``mean``, ``min``, ``max`` (case-insensitive; gridded TLS DEMs carry min/max/mean bands,
    paper §3.1). ``None`` is band 1 for a single-band raster and an error for several bands.
    """
    count = int(src.count)
    descs = [(d or "").strip().lower() for d in (src.descriptions or ())]
    listing = ", ".join(f"{i + 1}={d or '?'}" for i, d in enumerate(descs)) or f"{count} bands"
    if band is None:
        if count == 1:
            return 1
        raise MelangeError(f"raster has {count} bands ({listing}); choose one with --band", path)
    text = str(band).strip().lower()
    if text.isdigit():
        k = int(text)
        if 1 <= k <= count:
            return k
        raise MelangeError(f"--band {k}: no such band; the raster has {count} "
                           f"band{'s' if count != 1 else ''} (bands 1..{count}: {listing})", path)
    matches = [i + 1 for i, d in enumerate(descs) if d == text]
    if len(matches) == 1:
        return matches[0]
    raise MelangeError(f"--band {band!r}: no band (or several) described so ({listing})", path)


def iter_blocks(src, bounds: tuple[float, float, float, float], crs: str | None = None,
                block_rows: int = 512, subsample: int = 1, band: int = 1, within=None,
                read_ahead_bytes: int = READ_AHEAD_BYTES) -> Iterator[Grid]:
    """Blocks of the window of ``src`` over ``bounds`` (given in ``crs``, default the pipeline
    CRS), top to bottom: ``block_rows``-row stripes, each split into runs of the file's tiles.

    ``within``: a polygon in the raster's CRS; only the parts of stripes whose tiles meet it are
    read (pixels outside it may come with them). Blocks are decoded ``read_ahead_bytes`` ahead
    in one worker thread (GDAL decodes with the GIL released), so memory stays at that much
    whatever the window size; 0 reads in the caller's thread. ``subsample`` > 1 keeps every
    n-th row and column (the same lattice across blocks).
    """
    from ..geo import pipeline_crs

    b, margin = bounds_in_src(src, bounds, pipeline_crs() if crs is None else crs)
    win = pixel_window(src, b, margin)
    if win is None:
        return
    k = max(int(subsample), 1)
    windows = block_windows(src, win, max(block_rows // k, 1) * k, k, within)

    def read(w: tuple[int, int, int, int]) -> Grid:
        g = _read_rows(src, *w, band=band)
        if k > 1:
            g = Grid(g.values[::k, ::k], g.x0, g.y0, g.dx * k, g.dy * k, g.crs)
        return g

    row_bytes = max(win[3] - win[2], 1) * np.dtype(src.dtypes[band - 1]).itemsize
    depth = int(read_ahead_bytes // max(block_rows * row_bytes, 1))
    ahead = read_ahead(read, windows, depth, owner=getattr(src, "name", None))
    try:
        yield from ahead
    finally:  # also when a signal stops this frame between two blocks: no read outlives it
        ahead.close()


def block_windows(src, win: tuple[int, int, int, int], step: int, subsample: int = 1,
                  within=None) -> list[tuple[int, int, int, int]]:
    """(row0, row1, col0, col1) of each block of ``win``: stripes of ``step`` rows, and within a
    stripe the runs of consecutive tile columns whose part of the stripe meets ``within`` (a
    polygon in ``src``'s CRS; None: whole stripes). Runs start on the ``subsample`` lattice."""
    import shapely

    row0, row1, col0, col1 = win
    starts = np.arange(row0, row1, step)
    if within is None:
        return [(int(r), int(min(r + step, row1)), col0, col1) for r in starts]
    tile_w = int(src.block_shapes[0][1]) if src.block_shapes else col1 - col0
    edges = np.unique(np.clip(np.r_[col0, np.arange((col0 // tile_w + 1) * tile_w, col1, tile_w),
                                    col1], col0, col1))
    t = src.transform
    xs = t.c + t.a * edges
    ys = t.f + t.e * np.r_[starts, row1]
    x0, x1 = np.minimum(xs[:-1], xs[1:]), np.maximum(xs[:-1], xs[1:])
    y0, y1 = np.minimum(ys[:-1], ys[1:]), np.maximum(ys[:-1], ys[1:])
    boxes = shapely.box(x0[None, :], y0[:, None], x1[None, :], y1[:, None])
    shapely.prepare(within)
    meets = shapely.intersects(within, boxes)
    out = []
    for i, r in enumerate(starts):
        # runs of True: where the padded row changes value
        change = np.flatnonzero(np.diff(np.r_[False, meets[i], False].astype(np.int8)))
        for a, z in zip(change[::2], change[1::2], strict=True):
            c0 = col0 + -(-(int(edges[a]) - col0) // subsample) * subsample
            if c0 < edges[z]:
                out.append((int(r), int(min(r + step, row1)), c0, int(edges[z])))
    return out


def read_ahead(read, items: list, depth: int, owner: str | None = None) -> Iterator:
    """``read(item)`` for each item in order, up to ``depth`` items ahead in one worker thread
    (``depth`` < 1: in the caller's thread). Closing the iterator early waits for the read in
    progress, and so does :func:`stop_reads` of ``owner`` (the dataset's name), which the
    dataset's opener calls before closing it: however the iteration ends (a signal between two
    frames of the generators above this one leaves it suspended), no read outlives the file."""
    if depth < 1 or len(items) < 2:
        yield from map(read, items)
        return
    from collections import deque
    from concurrent.futures import ThreadPoolExecutor

    pool = ThreadPoolExecutor(1, thread_name_prefix="melange-read")
    pending: deque = deque()

    def stop() -> None:
        pool.shutdown(wait=True, cancel_futures=True)

    try:
        with _signals_held():  # the worker starts and is known to the pool, or neither
            pending.extend(pool.submit(read, it) for it in items[:depth])
            _ACTIVE_READS.setdefault(owner, set()).add(stop)
        nxt = len(pending)
        while pending:
            value = pending.popleft().result()
            if nxt < len(items):
                pending.append(pool.submit(read, items[nxt]))
                nxt += 1
            yield value
    finally:
        _ACTIVE_READS.get(owner, set()).discard(stop)
        stop()


@contextmanager
def _signals_held() -> Iterator[None]:
    """SIGINT, SIGTERM and SIGHUP wait until the block is done (main thread, POSIX)."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread() or not hasattr(
            signal, "pthread_sigmask"):
        yield
        return
    held = {getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n)}
    before = signal.pthread_sigmask(signal.SIG_BLOCK, held)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, before)


_ACTIVE_READS: dict[str | None, set] = {}  # dataset name -> stops of its reads ahead


def stop_reads(src) -> None:
    """Stop (and wait for) every :func:`read_ahead` of the dataset ``src`` (by its name)."""
    for stop in list(_ACTIVE_READS.pop(getattr(src, "name", None), ())):
        stop()


def raster_bounds(src, dst_crs: str | None = None) -> tuple[float, float, float, float]:
    """Bounds of ``src`` in ``dst_crs`` (default the pipeline CRS), from the header only (no
    pixels read)."""
    from rasterio.warp import transform_bounds

    from ..geo import pipeline_crs

    dst = pipeline_crs() if dst_crs is None else dst_crs
    return tuple(transform_bounds(src.crs, dst, *src.bounds, densify_pts=21))


def write_geotiff(path: str | Path, grid: Grid, overwrite: bool, nodata: float = -9999.0,
                  tags: dict | None = None) -> None:
    """Write ``grid`` as a tiled, compressed float32 GeoTIFF, atomically."""
    import rasterio

    data = np.where(np.isfinite(grid.values), grid.values, nodata).astype(np.float32)
    profile = dict(
        driver="GTiff", width=data.shape[1], height=data.shape[0], count=1, dtype="float32",
        crs=grid.crs, transform=grid.transform(), nodata=nodata, compress="deflate",
        tiled=data.shape[0] >= 256 and data.shape[1] >= 256,
    )
    with atomic_path(path, overwrite) as tmp:
        with rasterio.open(tmp, "w", **profile) as dst:
            dst.write(data, 1)
            if tags:
                dst.update_tags(**tags)


class TiledSampler:
    """Bilinear samples of one band of ``src`` at scattered points in ``crs`` (default the
    pipeline CRS when the sampler is made), reading only the file's blocks (tiles; squares of
    ``tile_px`` pixels for a striped file) that hold the pixels the points need, each once, so a
    long diagonal line never reads its whole bounding box. NaN where not covered.

    A point whose 2 × 2 cells lie in one tile is sampled from that tile; one whose cells straddle
    tiles from a window over just those tiles (GDAL's block cache decodes each tile once)."""

    def __init__(self, src, band: int = 1, crs: str | None = None, tile_px: int = 256):
        from ..geo import pipeline_crs

        self.src, self.band = src, band
        shape = src.block_shapes[0] if getattr(src, "block_shapes", None) else (1, src.width)
        tiled = shape[1] < src.width
        self.tile = (int(shape[0]), int(shape[1])) if tiled else (int(tile_px), int(tile_px))
        self.crs = pipeline_crs() if crs is None else crs
        self.tiles: dict[tuple[int, int, int, int], Grid | None] = {}

    def _window(self, key: tuple[int, int, int, int]) -> Grid | None:
        """The grid of tiles (column, row) ``key[0:2]`` to ``key[2:4]`` (clipped to the raster;
        the points sampled from it have their 2 × 2 cells inside, so no margin is needed)."""
        if key not in self.tiles:
            c0, r0, c1, r1 = key
            th, tw = self.tile
            row0, col0 = r0 * th, c0 * tw
            row1 = min((r1 + 1) * th, self.src.height)
            col1 = min((c1 + 1) * tw, self.src.width)
            self.tiles[key] = (None if row1 <= row0 or col1 <= col0
                               else _read_rows(self.src, row0, row1, col0, col1, band=self.band))
        return self.tiles[key]

    def sample(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        from ..geo import to_crs

        sx, sy = to_crs(x, y, self.crs, self.src.crs.to_string())
        sx, sy = np.asarray(sx, float), np.asarray(sy, float)
        col, row = ~self.src.transform * (sx, sy)
        th, tw = self.tile
        # the 2 x 2 cells of each point, clamped to the raster (its edge rules are the tile's)
        j0 = np.clip(np.floor(np.asarray(col) - 0.5), 0, max(self.src.width - 2, 0))
        i0 = np.clip(np.floor(np.asarray(row) - 0.5), 0, max(self.src.height - 2, 0))
        first = np.column_stack([j0 // tw, i0 // th])
        last = np.column_stack([np.minimum(j0 + 1, self.src.width - 1) // tw,
                                np.minimum(i0 + 1, self.src.height - 1) // th])
        outside = ~(np.isfinite(col) & np.isfinite(row))
        first[outside] = last[outside] = -1
        out = np.full(np.shape(sx), np.nan)
        keys, inverse = np.unique(np.hstack([first, last]).astype(np.int64), axis=0,
                                  return_inverse=True)
        inverse = inverse.ravel()
        for k, key in enumerate(keys):
            if key[0] < 0:
                continue
            g = self._window(tuple(int(v) for v in key))
            if g is not None:
                on = inverse == k
                out.ravel()[on] = g.bilinear(sx.ravel()[on], sy.ravel()[on])
        return out
