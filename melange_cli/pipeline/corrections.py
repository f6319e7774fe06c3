"""Geoid, tide and the registration record that carries them from register to profile."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import MelangeError
from ..geo import pipeline_crs
from ..geoids import GEOID_GRIDS, resolve_geoid
from ..io.rasters import Grid
from ..warn import ignoring

GEOID_STEP_M = 250.0  # the geoid is smooth: evaluate it on a coarse grid, interpolate to pixels


def require_files(**paths: str | None) -> None:
    """Fail with the first input (by option name) that is given but missing; a URL is not
    checked here (opening it says whether it is there)."""
    from pathlib import Path

    from ..urls import is_url

    for what, path in paths.items():
        if path is not None and not is_url(path) and not Path(path).exists():
            raise MelangeError(f"{what.replace('_', ' ')} file not found", path)


def geoid_label(path: str) -> str:
    """How a record names a geoid grid: ``EGM96 (PROJ grid PATH)`` for a known PROJ grid."""
    from pathlib import Path

    names = {g: n for n, g in GEOID_GRIDS.items()}
    name = names.get(Path(str(path)).name)
    return f"{name} (PROJ grid {path})" if name else str(path)


def geoid_grid(bounds: tuple[float, float, float, float], geoid_path: str | None,
               geoid_height: float | None) -> tuple[Grid, str]:
    """The geoid N (m) on a coarse pipeline-CRS grid over ``bounds`` (nodes every GEOID_STEP_M).

    ``geoid_path`` is a grid file or a geoid name (:data:`GEOID_GRIDS`, found among PROJ's
    grids by :func:`resolve_geoid`). The grid (any CRS, GeoTIFF or netCDF) is sampled
    bilinearly at the nodes; the nodes are later interpolated bilinearly to pixels. Raises
    MelangeError if the file misses any node or holds heights no geoid has.
    """
    from ..geo import to_crs
    from ..io.rasters import open_raster, read_window
    from ..science.register import coarse_axes
    from ..settings import BOUNDS

    crs = pipeline_crs()
    xs, ys = coarse_axes(bounds, GEOID_STEP_M)
    gx, gy = np.meshgrid(xs, ys)
    geoid_path = resolve_geoid(geoid_path)
    if geoid_path is None:
        if geoid_height is None:
            raise MelangeError("give a geoid: --geoid GRID or --geoid-height M")
        vals = np.full(gx.shape, float(geoid_height))
        source = f"constant {geoid_height} m"
    else:
        with open_raster(geoid_path, "geoid grid") as src:
            px, py = to_crs(gx.ravel(), gy.ravel(), crs, src.crs.to_string())
            if src.crs.is_geographic and src.bounds.right > 180:  # 0..360 longitude grids
                px = np.mod(px, 360.0)
            grid = read_window(src, (px.min(), py.min(), px.max(), py.max()), margin_px=2)
            vals = (np.full(px.shape, np.nan) if grid is None else grid.bilinear(px, py))
            vals = vals.reshape(gx.shape)
        if not np.isfinite(vals).all():
            raise MelangeError("geoid grid does not cover the scene", geoid_path)
        lo, hi = float(vals.min()), float(vals.max())
        bound = BOUNDS["geoid_height"]
        if lo < bound.low or hi > bound.high:
            raise MelangeError(f"geoid heights {lo:g}..{hi:g} m over the fjord are outside "
                               f"{bound.interval()} (not metres, or not a geoid?)", geoid_path)
        source = geoid_label(geoid_path)
    vals = np.round(vals, 4)  # as the registration record keeps it, so every run uses the same
    node = Grid(vals, xs[0] - GEOID_STEP_M / 2, ys[0] + GEOID_STEP_M / 2,
                GEOID_STEP_M, GEOID_STEP_M, crs)
    return node, source


def grid_to_record(g: Grid) -> dict:
    return {"crs": g.crs, "x0": g.x0, "y0": g.y0, "dx": g.dx, "dy": g.dy,
            "values": np.round(g.values, 4).tolist()}


def grid_from_record(rec: dict) -> Grid:
    return Grid(np.asarray(rec["values"], float), rec["x0"], rec["y0"], rec["dx"], rec["dy"],
                rec["crs"])


def tide_at_time(tide: str | None, tide_height: float | None, when: float) -> tuple[float, str]:
    """Tide (m) at POSIX time ``when`` from a CSV (interpolated) or a constant, and its source."""
    from ..io.tables import read_tide_csv
    from ..science.register import tide_at
    from ..times import iso

    if tide is None:
        return float(tide_height), "constant"
    secs, vals = read_tide_csv(tide)
    try:
        return tide_at(secs, vals, when), str(tide)
    except MelangeError as exc:
        raise MelangeError(f"{exc.message} ({iso(when)})", tide) from None


TIDE_MODEL_CUTOFF_KM = 10.0  # fjords are narrow: a model's ocean cells may lie this far off


def model_tide(directory: str, model: str, lon: float, lat: float, when: float) -> float:
    """Ocean tide (m) from a tide model with pyTMD (the ``tides`` extra) at lon/lat (degrees)
    and POSIX time ``when`` (UTC).

    ``model`` is a name in pyTMD's database (e.g. ``AOTIM-5-2018``, ``TPXO9-atlas-v5``,
    ``CATS2008``) whose files lie under ``directory`` as pyTMD arranges them, or a pyTMD
    definition file (JSON) in ``directory`` or given by path. A point the model has on land is
    extrapolated from ocean cells within TIDE_MODEL_CUTOFF_KM. Raises MelangeError naming what
    is missing: pyTMD, the directory, the model's files, or a value at the point.
    """
    from pathlib import Path

    from ..extras import require

    folder = Path(directory)
    if not folder.is_dir():
        raise MelangeError("tide model directory not found", directory)
    require("pyTMD", "--tide-model")
    import pyTMD.compute
    definition = Path(model) if Path(model).is_absolute() else folder / model
    by_file = model.lower().endswith(".json")
    if by_file and not definition.is_file():
        raise MelangeError("tide model definition file not found", definition)
    try:
        # pyTMD keeps the model CRS as a PROJ dict; pyproj warns about that, not about us
        with ignoring(UserWarning, "You will likely lose important projection"):
            tide = pyTMD.compute.tide_elevations(
                np.array([lon]), np.array([lat]), np.array([float(when)]), directory=folder,
                model=None if by_file else model, definition_file=definition if by_file else None,
                crs=4326, epoch=(1970, 1, 1, 0, 0, 0), type="time series", standard="UTC",
                extrapolate=True, cutoff=TIDE_MODEL_CUTOFF_KM)
    except FileNotFoundError as exc:
        missing = str(exc.filename or (exc.args[0] if exc.args else ""))
        missing = missing[:-3] + "[.gz]" if missing.endswith(".gz") else missing
        raise MelangeError(f"tide model {model}: file not found: {missing} (the model's "
                           f"files must lie under the directory as pyTMD names them)",
                           directory) from None
    except ValueError as exc:
        hint = (" (not in pyTMD's database; name a definition file NAME.json instead)"
                if str(exc).startswith("Unlisted") else "")
        raise MelangeError(f"tide model {model}: {exc}{hint}", directory) from None
    value = float(np.ma.filled(np.asarray(tide, dtype=float).ravel()[0], np.nan))
    if not np.isfinite(value):
        raise MelangeError(f"tide model {model} has no value at {lat:.4f}N, {lon:.4f}E (land in "
                           f"the model more than {TIDE_MODEL_CUTOFF_KM:g} km from its ocean, or "
                           "outside its domain)", directory)
    return value


@dataclass
class Corrections:
    """What turns a source's heights into heights above sea level at acquisition:
    z + offset_m − N(x, y) − tide_m, or the ATL06 granule's own geoid and tide per point.

    ``geo`` None means the heights already are above sea level (no registration given).
    """

    offset_m: float = 0.0
    tide_m: float = 0.0
    geo: Grid | None = None
    granule_geoid: bool = False
    granule_tide: bool = False
    when: float | None = None
    time_source: str | None = None
    status: str | None = None
    name: str | None = None  # the registration record's path, for messages

    @classmethod
    def from_record(cls, reg: dict, name: str | None) -> Corrections:
        from ..times import parse_time

        return cls(float(reg["offset_m"]), float(reg["tide_m"]), grid_from_record(reg["geoid_grid"]),
                   bool(reg.get("granule_geoid")), bool(reg.get("granule_tide")),
                   parse_time(reg["acquisition_time"], name or "registration record"),
                   f"registration record ({reg.get('time_source', '')})", reg.get("status"), name)

    def apply(self, batch) -> np.ndarray:
        """Heights (m) above sea level of ``batch``'s points."""
        z = batch.z
        if self.geo is not None:
            n = batch.geoid_at(self.geo)
            if not np.isfinite(n).all():
                raise MelangeError("the registration's geoid grid does not cover these points",
                                   self.name)
            z = z + self.offset_m - n - (0.0 if self.granule_tide else self.tide_m)
        if self.granule_geoid:
            z = z - batch.geoid
        if self.granule_tide:
            z = z - batch.tide
        return z


def read_registration(path: str | None) -> dict | None:
    from ..io import records

    if path is None:
        return None
    return records.read_json(path, ("offset_m", "tide_m", "geoid_grid", "acquisition_time"),
                             "registration record")


def check_registration_source(reg: dict, registration: str, source: str) -> None:
    """Refuse a registration record made for another file than ``source``: its
    ``strip_checksum`` must equal the source's (:func:`io.rasters.file_checksum`). A record
    without one (an older version) must name a strip of the source's file name, and is then
    accepted with a warning, as it cannot be checked further."""
    import logging
    from pathlib import Path

    from ..io.remote import file_checksum

    recorded = reg.get("strip_checksum")
    named = reg.get("strip") or reg.get("source")
    if recorded is None and isinstance(named, str) and Path(named).name != Path(source).name:
        raise MelangeError(f"registration record is of strip {Path(named).name}, not of SOURCE "
                           f"{source} (and holds no strip_checksum to tell them apart)",
                           registration)
    if recorded is None:
        logging.getLogger("melange_cli").warning(
            "%s: registration record has no strip_checksum (written by an older version?); "
            "cannot check that it belongs to %s", registration, source)
        return
    actual = file_checksum(source)
    if actual is None:  # a remote source without a checksum (see file_checksum)
        logging.getLogger("melange_cli").warning(
            "%s: no checksum of %s to compare with the record's; cannot check that the record "
            "belongs to it", registration, source)
        return
    kind, kind_now = str(recorded).split(":", 1)[0], str(actual).split(":", 1)[0]
    if kind != kind_now:  # e.g. a server's ETag against the content hash of a local copy
        if str(actual).split(":")[1:2] != str(recorded).split(":")[1:2]:
            raise MelangeError(
                f"registration record is of strip {reg.get('strip', '?')} ({recorded}), not of "
                f"SOURCE {source} ({actual}): the sizes differ", registration)
        logging.getLogger("melange_cli").warning(
            "%s: the record identifies its strip by %s, %s is identified by %s (same size); "
            "cannot check further that the record belongs to it", registration, kind, source,
            kind_now)
        return
    if actual != recorded:
        raise MelangeError(
            f"registration record is of strip {reg.get('strip', '?')} ({recorded}), not of "
            f"SOURCE {source} ({actual})", registration)
