"""A corrected DEM written block by block as a Cloud-Optimized GeoTIFF."""

from __future__ import annotations

import numpy as np

from .rasters import Grid


class CogBlockWriter:
    """Writes a corrected DEM over the region's window, block by block, as a Cloud-Optimized GeoTIFF.

    Blocks go to ``scratch``, a tiled GeoTIFF; :meth:`close` copies it to ``path`` with GDAL's
    COG driver (512 px tiles, DEFLATE with the floating-point predictor, overviews averaged
    over valid pixels down to one tile). Both paths are temporaries of the command's
    OutputSet, which renames ``path`` into place and removes the rest.
    """

    def __init__(self, path: str, scratch: str, src, region):
        import rasterio

        from ..geo import pipeline_crs
        from .rasters import bounds_in_src, pixel_window

        b, margin = bounds_in_src(src, region.bounds, pipeline_crs())
        row0, row1, col0, col1 = pixel_window(src, b, margin)
        t = src.transform
        self.path, self.scratch = path, scratch
        self.x0, self.y0, self.res = t.c + col0 * t.a, t.f + row0 * t.e, abs(t.a)
        self.dst = rasterio.open(
            scratch, "w", driver="GTiff", width=col1 - col0, height=row1 - row0, count=1,
            dtype="float32", crs=src.crs, nodata=-9999.0, compress="deflate", zlevel=1,
            tiled=True, blockxsize=512, blockysize=512, bigtiff="if_safer",
            transform=rasterio.transform.from_origin(self.x0, self.y0, self.res, self.res))

    def write(self, block: Grid, values: np.ndarray) -> None:
        from rasterio.windows import Window

        row = int(round((self.y0 - block.y0) / self.res))
        col = int(round((block.x0 - self.x0) / self.res))
        data = np.where(np.isfinite(values), values, -9999.0).astype(np.float32)
        self.dst.write(data, 1, window=Window(col, row, data.shape[1], data.shape[0]))

    def close(self, tags: dict) -> None:
        from rasterio.shutil import copy

        self.dst.update_tags(**tags)
        self.dst.close()
        copy(self.scratch, self.path, driver="COG", compress="DEFLATE", predictor="YES",
             blocksize=512, overview_resampling="AVERAGE", bigtiff="IF_SAFER")

    def abort(self) -> None:
        if not self.dst.closed:
            self.dst.close()
