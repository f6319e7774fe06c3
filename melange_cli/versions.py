"""Versions that identify a run: this package's (from git) and the libraries' that computed it."""

from __future__ import annotations

import platform
import threading
from functools import cache
from importlib.metadata import PackageNotFoundError
from importlib.metadata import version as _installed
from pathlib import Path

SOURCE_TREE = Path(__file__).resolve().parents[1]
LIBRARIES = ("numpy", "scipy", "pandas", "xarray", "netCDF4", "rasterio", "pyproj", "shapely", "numba")


_WARMING: threading.Thread | None = None


def warm_package_version() -> None:
    """Start working out :func:`package_version` in a thread: asking git takes about 0.3 s,
    and a command needs the answer only when it writes its records."""
    global _WARMING
    if _WARMING is None:
        _WARMING = threading.Thread(target=_package_version, name="melange-version", daemon=True)
        _WARMING.start()


def package_version() -> str:
    """melange_cli's version, e.g. ``0.1.dev112+g6fcbf18`` (setuptools-scm's scheme).

    A git checkout is asked directly, so an editable install reports the commit it runs rather
    than the one it was installed at; otherwise the installed distribution's version.
    """
    if _WARMING is not None and _WARMING is not threading.current_thread():
        _WARMING.join()
    return _package_version()


@cache
def _package_version() -> str:
    if (SOURCE_TREE / ".git").exists() and (SOURCE_TREE / "pyproject.toml").is_file():
        key = _checkout_state()
        known = _read_cache()
        if key in known:
            return known[key]
        try:
            from setuptools_scm import get_version

            found = get_version(root=str(SOURCE_TREE))
        except (ImportError, LookupError, OSError):
            pass  # no setuptools-scm or no git: the installed version
        else:
            if key is not None:
                _write_cache({key: found})
            return found
    try:
        return _installed("melange_cli")
    except PackageNotFoundError:
        return "0.0.0+unknown"


def _checkout_state() -> str | None:
    """All that setuptools-scm's version of this checkout depends on, from one ``git describe``
    (a few ms, where setuptools-scm's import and its git calls take 0.2 s): the nearest tag, the
    distance from it, the commit, whether tracked files differ from it and then today's date,
    and when pyproject.toml (its settings) last changed. None without git."""
    import subprocess
    from datetime import date

    try:
        described = subprocess.run(
            ["git", "-C", str(SOURCE_TREE), "describe", "--dirty", "--tags", "--long", "--always"],
            capture_output=True, text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    dated = date.today().isoformat() if described.endswith("-dirty") else ""
    settings = (SOURCE_TREE / "pyproject.toml").stat().st_mtime_ns
    return f"{SOURCE_TREE}|{described}|{dated}|{settings}"


def _cache_file() -> Path:
    from .jitcache import cache_root

    return cache_root() / "package_versions.json"


def _read_cache() -> dict[str, str]:
    import json

    try:
        known = json.loads(_cache_file().read_text())
    except (OSError, ValueError):
        return {}
    return known if isinstance(known, dict) else {}


def _write_cache(entry: dict[str, str]) -> None:
    """Keep the newest versions found (an atomic replace: catalog workers may race)."""
    import json
    import os
    import tempfile

    path = _cache_file()
    known = {**dict(list(_read_cache().items())[-31:]), **entry}
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".versions-")
    except OSError:
        return  # a read-only cache: ask setuptools-scm every time
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(known, f)
        os.replace(tmp, path)
    except OSError:
        os.remove(tmp)


def library_versions() -> dict[str, str | None]:
    """Python, the scientific libraries, and the GDAL and PROJ that rasterio and pyproj link
    (None when the run never loaded rasterio or pyproj: it did not use them)."""
    import sys

    out: dict[str, str | None] = {"python": platform.python_version()}
    for name in LIBRARIES:
        try:
            out[name] = _installed(name)
        except PackageNotFoundError:
            out[name] = None
    rasterio, pyproj = sys.modules.get("rasterio"), sys.modules.get("pyproj")
    out["gdal"] = getattr(rasterio, "__gdal_version__", None)
    out["proj"] = getattr(pyproj, "proj_version_str", None)
    return out
