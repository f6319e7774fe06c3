"""Coordinate helpers shared by the sources and the pipeline: CRS transforms, boxes, geoid lattices.

Everything in the pipeline CRS (metres) unless a CRS is named: :func:`pipeline_crs`, EPSG:3413
(north polar stereographic) unless a step entered :func:`use_pipeline_crs` with another, e.g.
EPSG:3031 (Antarctic polar stereographic) for data south of 60°S.
"""

from __future__ import annotations

import contextlib
import contextvars
import functools
from collections.abc import Iterator

import numpy as np

from .errors import MelangeError

DEFAULT_CRS = "EPSG:3413"
NORTH_CRS = "EPSG:3413"
SOUTH_CRS = "EPSG:3031"
POLAR_LATITUDE = 60.0

_PIPELINE_CRS: contextvars.ContextVar[str] = contextvars.ContextVar("pipeline_crs",
                                                                     default=DEFAULT_CRS)


def crs_for_latitude(lat: float) -> str:
    """The polar stereographic CRS for data at latitude ``lat`` (degrees).

    Returns ``"EPSG:3413"`` for ``lat >= 60``, ``"EPSG:3031"`` for ``lat <= -60``; any other
    latitude (or NaN) raises :class:`MelangeError` asking for ``--crs``.
    """
    lat = float(lat)
    if lat >= POLAR_LATITUDE:
        return NORTH_CRS
    if lat <= -POLAR_LATITUDE:
        return SOUTH_CRS
    raise MelangeError(f"latitude {lat:g}° is not polar (north of 60°N or south of 60°S): "
                       "no pipeline CRS follows from it; give --crs EPSG:xxxx (or crs = "
                       "\"EPSG:xxxx\" in the terminus config)")


def pipeline_crs() -> str:
    """The CRS (an ``EPSG:xxxx`` string) the pipeline works in now: the innermost
    :func:`use_pipeline_crs`, else EPSG:3413."""
    return _PIPELINE_CRS.get()


@contextlib.contextmanager
def use_pipeline_crs(crs: str | None) -> Iterator[str]:
    """Run the body with ``crs`` as :func:`pipeline_crs` (None keeps the one in force).

    Backed by a :class:`contextvars.ContextVar`, so it holds for this thread / task only;
    yields the CRS in force.
    """
    if crs is None:
        yield pipeline_crs()
        return
    token = _PIPELINE_CRS.set(normalise_crs(crs))
    try:
        yield pipeline_crs()
    finally:
        _PIPELINE_CRS.reset(token)


def crs_for_lonlat(lon: float, lat: float) -> str:
    """:func:`crs_for_latitude` of a point given in degrees (``lon`` is not used: both polar
    CRSs cover every longitude)."""
    return crs_for_latitude(lat)


def choose_crs(crs: str | None = None, source=None, what: str = "the source") -> str:
    """The pipeline CRS of a step: ``crs`` when given (``--crs``, a config's ``crs``), else the
    polar CRS of the centre of ``source``'s footprint (:meth:`Source.centre_lonlat`), else the
    CRS in force (EPSG:3413 by default) where the footprint is unknown without reading it.

    Raises :class:`MelangeError` where the footprint lies between 60°S and 60°N.
    """
    if crs is not None:
        return normalise_crs(crs)
    centre = None if source is None else source.centre_lonlat()
    if centre is None or not np.all(np.isfinite(centre)):
        return pipeline_crs()
    try:
        return crs_for_latitude(centre[1])
    except MelangeError as exc:
        raise MelangeError(f"{what} lies at {centre[1]:.2f}°, {centre[0]:.2f}° (lat, lon): "
                           + exc.message, getattr(source, "path", None)) from None


def centre_lonlat(bounds: Box, crs: str) -> tuple[float, float] | None:
    """Longitude and latitude (degrees) of the centre of ``bounds`` given in ``crs``; None when
    it does not transform."""
    cx, cy = (bounds[0] + bounds[2]) / 2, (bounds[1] + bounds[3]) / 2
    lon, lat = (float(v[0]) for v in to_crs(np.array([cx]), np.array([cy]), crs, "EPSG:4326"))
    return (lon, lat) if np.isfinite(lon) and np.isfinite(lat) else None


def normalise_crs(crs: str) -> str:
    """``crs`` as ``EPSG:xxxx`` when it names an EPSG code (``epsg:3031``, ``3031``), else as
    given; an unknown CRS raises :class:`MelangeError`."""
    from .settings import parse_crs

    return parse_crs("the CRS must", crs)

Box = tuple[float, float, float, float]


def transformer(src_crs: str, dst_crs: str):
    """A pyproj Transformer (x, y order), or None when the two CRSs are the same. One per thread:
    a Transformer must not be shared between threads (a Dask worker runs sources in threads)."""
    import threading

    return _transformer(src_crs, dst_crs, threading.get_ident())


@functools.lru_cache(maxsize=64)
def _transformer(src_crs: str, dst_crs: str, thread: int):
    from pyproj import CRS, Transformer

    if CRS.from_user_input(src_crs) == CRS.from_user_input(dst_crs):
        return None
    return Transformer.from_crs(src_crs, dst_crs, always_xy=True)


def to_crs(x, y, src_crs: str, dst_crs: str) -> tuple[np.ndarray, np.ndarray]:
    tr = transformer(src_crs, dst_crs)
    if tr is None:
        return np.asarray(x, float), np.asarray(y, float)
    px, py = tr.transform(x, y)
    return np.asarray(px), np.asarray(py)


def geometry_to_crs(geom, dst_crs: str, src_crs: str | None = None):
    """``geom`` (shapely, one or an array) from ``src_crs`` (default the pipeline CRS) to
    ``dst_crs``."""
    import shapely

    tr = transformer(pipeline_crs() if src_crs is None else src_crs, dst_crs)
    if tr is None:
        return geom
    return shapely.transform(geom, lambda xy: np.column_stack(tr.transform(xy[:, 0], xy[:, 1])))


def boxes_overlap(a: Box, b: Box) -> bool:
    return not (a[2] < b[0] or a[0] > b[2] or a[3] < b[1] or a[1] > b[3])


def union_bounds(*boxes: Box | None) -> Box | None:
    """The box holding every given box (None entries ignored; None if none given)."""
    given = [b for b in boxes if b is not None]
    if not given:
        return None
    a = np.array(given, float)
    return float(a[:, 0].min()), float(a[:, 1].min()), float(a[:, 2].max()), float(a[:, 3].max())


def geoid_on_block(geo, block) -> np.ndarray:
    """N (m) at every pixel of ``block`` from the coarse grid ``geo`` (both ``Grid``): separable
    on the lattice when both are in the same CRS, else point by point."""
    xc, yc = block.centres()
    if transformer(block.crs, geo.crs) is None:
        return geo.bilinear_lattice(xc, yc)
    gx, gy = np.meshgrid(xc, yc)
    x, y = to_crs(gx.ravel(), gy.ravel(), block.crs, geo.crs)
    return geo.bilinear(x, y).reshape(block.shape)


class LatticeGeoid:
    """N (m) at chosen pixels of a raster block from the coarse grid ``geo``: the numbers of
    :func:`geoid_on_block` at those pixels, without evaluating the whole block."""

    def __init__(self, geo, block):
        self.geo, self.block = geo, block
        self.same_crs = transformer(block.crs, geo.crs) is None
        if self.same_crs:
            xc, yc = block.centres()
            self.wy, self.rows, self.okx = geo.lattice_rows(xc, yc)

    def at(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        if not self.same_crs:
            return geoid_on_block(self.geo, self.block)[rows, cols]
        i0, i1, ty, oky = self.wy
        width = self.rows.shape[1]
        if rows.size > self.block.values.size // 4:  # dense: the whole lattice, then pick
            lattice = self.rows[i0] * (1 - ty)[:, None] + self.rows[i1] * ty[:, None]
            out = np.take(lattice.ravel(), rows * width + cols)
        else:
            t = ty[rows]
            flat = self.rows.ravel()
            k0 = i0[rows] * width + cols
            out = np.take(flat, k0) * (1 - t) + np.take(flat, k0 + (i1 - i0)[rows] * width) * t
        out[~(oky[rows] & self.okx[cols])] = np.nan
        return out


def overlap_fractions(footprints, polygon) -> np.ndarray:
    """Area of each footprint inside ``polygon`` as a fraction of the polygon's area (0..1).

    ``footprints`` is an array of shapely geometries and ``polygon`` one, all in one projected
    CRS (the pipeline CRS, m). An invalid footprint is repaired (``make_valid``) before intersecting;
    an empty or missing one gives 0.
    """
    import shapely

    geoms = np.asarray(footprints, dtype=object)
    area = float(polygon.area)
    if area <= 0 or geoms.size == 0:
        return np.zeros(geoms.shape)
    missing = shapely.is_missing(geoms)
    geoms = np.where(missing, shapely.Polygon(), geoms)
    bad = ~shapely.is_valid(geoms)
    if bad.any():
        geoms[bad] = shapely.make_valid(geoms[bad])
    shapely.prepare(polygon)
    out = np.zeros(geoms.shape)
    hits = shapely.intersects(geoms, polygon)
    out[hits] = shapely.area(shapely.intersection(geoms[hits], polygon)) / area
    return np.clip(out, 0.0, 1.0)
