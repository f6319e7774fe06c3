"""Text point clouds: x, y, z[, time] columns (CSV, XYZ, whitespace or semicolon separated)."""

from __future__ import annotations

from pathlib import Path

from .cloud import CloudSource

TEXT_SUFFIXES = (".csv", ".xyz", ".txt", ".pts")


class TextSource(CloudSource):
    kind = "csv"
    sensor = "point cloud (text)"

    @classmethod
    def sniff(cls, path: Path, head: bytes) -> bool:
        from ..io.points import looks_like_point_text

        return path.suffix.lower() in TEXT_SUFFIXES or looks_like_point_text(head)
