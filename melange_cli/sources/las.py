"""LAS/LAZ point clouds (terrestrial laser scans), through laspy."""

from __future__ import annotations

from pathlib import Path

from .cloud import CloudSource


class LasSource(CloudSource):
    kind = "las"
    sensor = "point cloud (LAS/LAZ)"

    @classmethod
    def sniff(cls, path: Path, head: bytes) -> bool:
        return head[:4] == b"LASF"

    def bounds(self):
        from ..io.points import las_bounds_3413

        return las_bounds_3413(self.path, self.options.src_crs)

    def centre_lonlat(self):
        from ..geo import centre_lonlat
        from ..io.points import las_bounds_3413

        return centre_lonlat(las_bounds_3413(self.path, self.options.src_crs, "EPSG:4326"),
                             "EPSG:4326")
