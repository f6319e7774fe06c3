"""Records: atomic writes of JSON / netCDF / CSV outputs and checked reading of JSON records."""

from __future__ import annotations

import json
import math
import os
import sys
import tempfile
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path

from ..errors import MelangeError

# The netCDF-C library (bundled in the netCDF4 wheels) is not thread-safe and netCDF4-python releases
# the GIL, so two threads in netCDF calls at once crash the process (measured: a segmentation fault
# in 5 of 5 runs writing 400 records from two threads; tests/test_io.py).  Dask workers run tasks on
# threads, so every netCDF call in io/, direct or through xarray, holds this lock.
NETCDF_LOCK = threading.RLock()


def check_output(path: str | Path | None, overwrite: bool) -> None:
    """Fail early (before any work) if ``path`` exists and ``overwrite`` is not set."""
    if path is None:
        return
    p = Path(path)
    if p.exists() and not overwrite:
        raise MelangeError("output exists; pass --overwrite to replace it", p)
    if p.parent and not p.parent.exists():
        raise MelangeError("output directory does not exist", p.parent)


@contextmanager
def atomic_path(path: str | Path, overwrite: bool = False) -> Iterator[str]:
    """Yield a temporary path beside ``path``; rename it into place only if the block succeeds."""
    p = Path(path)
    check_output(p, overwrite)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=p.suffix or ".tmp", dir=p.parent)
    os.close(fd)
    try:
        yield tmp
        os.replace(tmp, p)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise


def _clean(obj):
    """JSON-safe copy: NaN/Inf become null, numpy scalars become Python numbers."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    if hasattr(obj, "item") and not isinstance(obj, str | bytes):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def dumps(record: dict) -> str:
    """Serialise a record as indented JSON (NaN-free)."""
    return json.dumps(_clean(record), indent=2)


def write_json(path: str | Path, record: dict, overwrite: bool = False) -> None:
    """Write a JSON record atomically."""
    with atomic_path(path, overwrite) as tmp:
        Path(tmp).write_text(dumps(record) + "\n")


def read_json(path: str | Path, required: tuple[str, ...] = (), what: str = "record") -> dict:
    """Read a JSON record, checking that it exists, parses, and has the ``required`` keys."""
    p = Path(path)
    if not p.exists():
        raise MelangeError(f"{what} file not found", p)
    try:
        rec = json.loads(p.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise MelangeError(f"not a readable JSON {what}: {exc}", p) from None
    if not isinstance(rec, dict):
        raise MelangeError(f"not a JSON {what} (expected an object)", p)
    missing = [k for k in required if rec.get(k) is None]
    if missing:
        raise MelangeError(f"{what} lacks {', '.join(missing)}", p)
    return rec


def write_netcdf(path: str | Path, dataset, overwrite: bool = False) -> None:
    """Write an xarray Dataset to netCDF4 atomically (zlib-compressed data variables)."""
    encoding = {v: {"zlib": True, "complevel": 4} for v in dataset.data_vars}
    with atomic_path(path, overwrite) as tmp, NETCDF_LOCK:
        dataset.to_netcdf(tmp, engine="netcdf4", encoding=encoding)


def write_netcdf_arrays(path: str | Path, coords: dict, variables: dict, attrs: dict,
                        overwrite: bool = False) -> None:
    """Write a small gridded record with netCDF4 directly (no xarray/dask import), atomically.

    Parameters
    ----------
    coords : dict
        ``name -> (values, attrs)``: 1-D coordinate variables, one dimension each.
    variables : dict
        ``name -> (dims, values, attrs)``; integer and float arrays, zlib-compressed.
    attrs : dict
        Global attributes (str, int or float).
    """
    import netCDF4
    import numpy as np

    with atomic_path(path, overwrite) as tmp, NETCDF_LOCK:
        with netCDF4.Dataset(tmp, "w", format="NETCDF4") as ds:
            for name, (values, a) in coords.items():
                ds.createDimension(name, len(values))
                v = ds.createVariable(name, "f8", (name,))
                v[:] = np.asarray(values, float)
                v.setncatts(a)
            for name, (dims, values, a) in variables.items():
                values = np.asarray(values)
                fill = np.nan if values.dtype.kind == "f" else None
                v = ds.createVariable(name, values.dtype, dims, zlib=True, complevel=4,
                                      fill_value=fill)
                v[:] = values
                v.setncatts(a)
            ds.setncatts(attrs)


def read_netcdf_attrs(path: str | Path, required: tuple[str, ...] = (), what: str = "profile"):
    """Global attributes of a netCDF record, checking the ``required`` ones are present."""
    p = Path(path)
    if not p.exists():
        raise MelangeError(f"{what} file not found", p)
    try:
        import netCDF4

        with NETCDF_LOCK, netCDF4.Dataset(p) as ds:
            attrs = {k: ds.getncattr(k) for k in ds.ncattrs()}
    except OSError as exc:
        raise MelangeError(f"not a readable netCDF {what}: {exc}", p) from None
    missing = [k for k in required if k not in attrs]
    if missing:
        raise MelangeError(f"{what} lacks attribute(s) {', '.join(missing)}", p)
    return attrs


def provenance(inputs: dict | None = None, parameters: dict | None = None) -> dict:
    """What every record carries: tool and library versions, time, command line, inputs and parameters."""
    from ..versions import library_versions, package_version

    return {
        "tool": "melange_cli",
        "version": package_version(),
        "library_versions": library_versions(),
        "created": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "command": " ".join([Path(sys.argv[0]).name, *sys.argv[1:]]),
        "inputs": {k: (str(v) if v is not None else None) for k, v in (inputs or {}).items()},
        "parameters": parameters or {},
    }
