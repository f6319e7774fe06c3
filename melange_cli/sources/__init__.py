"""Data sources: one module per kind, all seen by the pipeline through :class:`Source`.

``SOURCES`` lists the kinds in the order their ``sniff`` is tried; a file no kind claims is
read as a raster (GDAL decides). A new kind is a module with a :class:`Source` subclass and a
line in ``SOURCES``.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import MelangeError
from .atl06 import HDF5_SIGNATURE, HDF5_SUFFIXES, Atl06Source
from .base import Batch, RasterBatch, Region, Source, SourceOptions
from .las import LasSource
from .profile_table import ProfileTableSource
from .raster import RasterSource
from .text import TextSource

SOURCES: tuple[type[Source], ...] = (LasSource, Atl06Source, RasterSource, ProfileTableSource,
                                     TextSource)
KINDS = {cls.kind: cls for cls in SOURCES}
LAS_SUFFIXES = (".las", ".laz")

__all__ = ["Batch", "KINDS", "RasterBatch", "Region", "SOURCES", "Source", "SourceOptions",
           "detect_kind", "open_source"]


def detect_kind(path: str | Path) -> str:
    """What a SOURCE file is (a key of ``KINDS``: ``las``, ``atl06``, ``raster``, ``csv``), from
    its signature and, for text, its suffix or first data line. A ``.las``/``.laz`` without the
    LASF signature or a ``.h5`` that is not HDF5 is an error rather than a raster; an HDF5 file
    that is not ATL06 is a netCDF-4 grid. A URL (``https://``, ``s3://``, ``/vsicurl/`` …) is a
    raster, read through GDAL."""
    from ..io.points import read_head
    from ..io.rasters import check_input_file
    from ..urls import is_url

    if is_url(path):
        return RasterSource.kind
    p = check_input_file(path, "source")  # before opening: a FIFO would block the read below
    head = read_head(p)
    suffix = p.suffix.lower()
    for cls in SOURCES:
        if cls.sniff(p, head):
            return cls.kind
        if cls is Atl06Source and head[:8] == HDF5_SIGNATURE:
            return RasterSource.kind
        if cls is LasSource and suffix in LAS_SUFFIXES:
            raise MelangeError("not a LAS/LAZ file (no LASF signature)", p)
        if cls is Atl06Source and suffix in HDF5_SUFFIXES:
            raise MelangeError("not an HDF5 file (no HDF5 signature)", p)
    return RasterSource.kind


def open_source(path: str | Path, options: SourceOptions | None = None,
                kind: str | None = None) -> Source:
    """Open ``path`` as the source its bytes say (or as ``kind``); use as a context manager."""
    return KINDS[kind or detect_kind(path)](path, options)
