"""Remote files: GDAL paths of URLs, the GDAL options they open with, whether one exists, and
the cheap checksum of a file (local or by two HTTP Range requests)."""

from __future__ import annotations

import os
from pathlib import Path

from ..errors import MelangeError, first_line
from ..urls import is_url

CHECKSUM_SPAN = 1 << 20  # bytes hashed at each end of a file for its checksum
HTTP_TIMEOUT_S = 60

# Remote rasters: URLs as given, and the GDAL virtual file systems they are read through.
_TO_GDAL = (("http://", "/vsicurl/http://"), ("https://", "/vsicurl/https://"),
            ("s3://", "/vsis3/"), ("gs://", "/vsigs/"))
# GDAL options for opening a remote raster; a variable set in the environment wins.
URL_GDAL_OPTIONS = {
    "GDAL_DISABLE_READDIR_ON_OPEN": "EMPTY_DIR",  # no listing of the remote folder, no sidecar probes
    "GDAL_HTTP_MERGE_CONSECUTIVE_RANGES": "YES",  # adjacent tiles in one request
    "GDAL_HTTP_MAX_RETRY": "3",  # retry 429/5xx answers
    "GDAL_HTTP_RETRY_DELAY": "1",
    "GDAL_HTTP_CONNECTTIMEOUT": "30",
    "GDAL_HTTP_TIMEOUT": str(HTTP_TIMEOUT_S),
}
AWS_CONFIGURED = ("AWS_ACCESS_KEY_ID", "AWS_PROFILE", "AWS_NO_SIGN_REQUEST", "AWS_SHARED_CREDENTIALS_FILE",
                  "AWS_CONFIG_FILE", "AWS_WEB_IDENTITY_TOKEN_FILE")


def gdal_path(url: str) -> str:
    """The GDAL path of a URL (``https://h/a.tif`` → ``/vsicurl/https://h/a.tif``, ``s3://b/k``
    → ``/vsis3/b/k``); GDAL paths and local paths are returned unchanged."""
    for prefix, vsi in _TO_GDAL:
        if url.startswith(prefix):
            return vsi + url[len(prefix):]
    return url


def http_url(url: str) -> str | None:
    """The plain http(s) URL behind ``url``, or None for the object stores (/vsis3/ …)."""
    u = url[len("/vsicurl/"):] if url.startswith("/vsicurl/") else url
    return u if u.startswith(("http://", "https://")) else None


def url_env(path: str | Path):
    """A ``rasterio.Env`` with :data:`URL_GDAL_OPTIONS` for opening a remote ``path`` (a null
    context for a local one). For ``s3://`` without AWS credentials in the environment or in
    ``~/.aws``, requests go unsigned (public buckets such as PGC's; ``AWS_NO_SIGN_REQUEST=NO``
    keeps them signed, e.g. with an EC2 instance role)."""
    from contextlib import nullcontext

    if not is_url(path):
        return nullcontext()
    import rasterio

    opts = {k: v for k, v in URL_GDAL_OPTIONS.items() if k not in os.environ}
    if gdal_path(str(path)).startswith("/vsis3/") and not (
            any(os.environ.get(k) for k in AWS_CONFIGURED)
            or any(Path(f).expanduser().exists() for f in ("~/.aws/credentials", "~/.aws/config"))):
        opts["AWS_NO_SIGN_REQUEST"] = "YES"
    return rasterio.Env(**opts)


def url_exists(url: str) -> bool:
    """Whether the remote raster ``url`` is there (one request): False when the server answers
    404 or 403 (what S3 answers for a missing key to a client that may not list the bucket),
    a MelangeError when it cannot be asked."""
    import re

    import rasterio.shutil

    try:
        with url_env(url):
            return bool(rasterio.shutil.exists(gdal_path(url)))
    except Exception as exc:  # rasterio raises its private CPLE_* errors here
        if re.search(r"\b40[34]\b", str(exc)):
            return False
        raise MelangeError(f"cannot reach ({first_line(exc)})", url) from None


def http_range(url: str, start: int, length: int) -> tuple[bytes, int]:
    """Bytes ``start`` .. ``start + length`` of ``url`` by an HTTP Range request, and the size."""
    import urllib.request

    req = urllib.request.Request(url, headers={"Range": f"bytes={start}-{start + length - 1}"})
    with urllib.request.urlopen(req, timeout=HTTP_TIMEOUT_S) as resp:
        if resp.status == 206:
            total = resp.headers.get("Content-Range", "").rpartition("/")[2]
            if not total.isdigit():
                raise ValueError("the server gives no size in Content-Range")
            return resp.read(length), int(total)
        size = int(resp.headers.get("Content-Length") or -1)
        if start == 0 and 0 <= size <= length:  # the whole (small) file
            return resp.read(), size
    raise ValueError("the server ignores HTTP Range requests")


def file_checksum(path: str | Path) -> str | None:
    """A cheap identity of a file: blake2b of its size and its first and last MiB.

    Returned as ``blake2b:<size>:<hex>``; enough to tell one strip from another without
    reading GBs. A remote http(s) file gets the same checksum as its local copy, from two HTTP
    Range requests (2 MiB, never the whole file); an object-store path (/vsis3/, /vsigs/ …) or
    a server that refuses the requests gives None (logged).
    """
    import hashlib

    if is_url(path):
        return _url_checksum(str(path))
    p = Path(path)
    size = p.stat().st_size
    h = hashlib.blake2b(digest_size=16)
    h.update(size.to_bytes(8, "little"))
    with p.open("rb") as f:
        h.update(f.read(CHECKSUM_SPAN))
        if size > CHECKSUM_SPAN:
            f.seek(max(size - CHECKSUM_SPAN, CHECKSUM_SPAN))
            h.update(f.read(CHECKSUM_SPAN))
    return f"blake2b:{size}:{h.hexdigest()}"


def _url_checksum(url: str) -> str | None:
    """:func:`file_checksum` of a remote file by HTTP Range requests; None when not possible."""
    import hashlib
    import logging

    http = http_url(url)
    why = "an object-store path (only http(s) URLs are checksummed)"
    if http is not None:
        try:
            head, size = http_range(http, 0, CHECKSUM_SPAN)
            tail = b""
            if size > CHECKSUM_SPAN:
                tail, _ = http_range(http, max(size - CHECKSUM_SPAN, CHECKSUM_SPAN), CHECKSUM_SPAN)
        except (OSError, ValueError) as exc:  # urllib's errors are OSErrors
            why = first_line(exc)
        else:
            h = hashlib.blake2b(digest_size=16)
            h.update(size.to_bytes(8, "little"))
            h.update(head)
            h.update(tail)
            return f"blake2b:{size}:{h.hexdigest()}"
    logging.getLogger("melange_cli").info("%s: no checksum recorded (%s)", url, why)
    return None
