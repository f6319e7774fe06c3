"""Remote inputs: which paths name a file read over the network (no package imports)."""

from __future__ import annotations

from pathlib import Path

URL_PREFIXES = ("http://", "https://", "s3://", "gs://", "/vsicurl/", "/vsis3/", "/vsigs/",
                "/vsiaz/", "/vsiadls/")


def is_url(path: str | Path | None) -> bool:
    """Whether ``path`` names a remote file: ``http(s)://``, ``s3://``, ``gs://`` or a GDAL
    ``/vsicurl/``, ``/vsis3/``, ``/vsigs/``, ``/vsiaz/``, ``/vsiadls/`` path."""
    return path is not None and str(path).startswith(URL_PREFIXES)
