"""Raster sources: DEM strips (SETSM GeoTIFF, with a bitmask beside them) and gridded scans."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import MelangeError
from ..geo import PIPELINE_CRS, to_crs
from .base import RasterBatch, Region, Source

BLOCK_ROWS = 128  # rows per batch: per-batch temporaries ~40 MB for a 10,000-column strip
RASTER_SIGNATURES = (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+", b"CDF\x01", b"CDF\x02")


class RasterSource(Source):
    """A GeoTIFF or netCDF grid read through rasterio, one 512-row block at a time."""

    kind = "raster"
    sensor = "DEM raster"
    noun = "strip"
    dem_like = True
    samples_rock = True

    def __init__(self, path, options=None, what: str = "source raster"):
        from ..io.rasters import band_index, check_input_file, open_strip

        super().__init__(path, options)
        check_input_file(path, what)  # before any open: a FIFO would block the reader
        self._opened = open_strip(path, what)
        self.src = self._opened.__enter__()
        try:
            self.band = band_index(self.src, self.options.band, path)
        except MelangeError:
            self.close()
            raise
        self.crs = self.src.crs.to_string()
        self._sampler = None
        self.pixel_m = abs(self.src.transform.a)

    @classmethod
    def sniff(cls, path: Path, head: bytes) -> bool:
        return any(head.startswith(s) for s in RASTER_SIGNATURES)

    def close(self) -> None:
        if self._opened is not None:
            self._opened.__exit__(None, None, None)
            self._opened = None

    def bounds(self):
        from ..io.rasters import raster_bounds

        return raster_bounds(self.src)

    def acquisition_time(self):
        from ..io.strips import meta_acquisition_time, meta_path, parse_strip_name
        from ..times import parse_time

        meta = meta_path(self.path)
        if meta is not None:
            t = meta_acquisition_time(meta)
            if t is not None:
                return t.timestamp(), f"{meta.name} (mean of image acquisition times)"
        tag = self.src.tags().get("ACQUISITION_TIME")
        if tag:
            return parse_time(tag, self.path), "raster tag ACQUISITION_TIME"
        name = parse_strip_name(self.path)
        if name is None:
            return None
        return parse_time(f"{name.date}T12:00:00Z"), "strip name (date only, 12:00 UTC assumed)"

    def batches(self, box, clip: Region | None = None):
        from ..io.rasters import iter_blocks

        if box is None:
            box = self.bounds()
        for block in iter_blocks(self.src, box, PIPELINE_CRS, block_rows=BLOCK_ROWS,
                                 subsample=self.options.subsample, band=self.band):
            valid = np.isfinite(block.values)
            if clip is not None:
                valid &= clip.pixel_mask(block)
            rows, cols = np.nonzero(valid)
            xc, yc = block.centres()
            x, y = to_crs(xc[cols], yc[rows], block.crs, PIPELINE_CRS)
            yield RasterBatch(x, y, block.values[rows, cols].astype(np.float64), clip=clip,
                              block=block, rows=rows, cols=cols)

    def sample(self, x, y):
        from ..io.rasters import TiledSampler

        if self._sampler is None:
            self._sampler = TiledSampler(self.src, self.band)
        return self._sampler.sample(np.asarray(x, float), np.asarray(y, float))

    def identity(self) -> dict:
        from ..io.strips import parse_strip_name

        name = parse_strip_name(self.path)
        return {**super().identity(), "strip_id": name.strip_id if name else Path(self.path).stem,
                "sensor": name.sensor if name else self.sensor, "band": self.band,
                "bitmask": self.src.bitmask}
