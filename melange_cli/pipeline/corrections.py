"""Geoid, tide and the registration record that carries them from register to profile."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import MelangeError
from ..geo import PIPELINE_CRS
from ..io.rasters import Grid

GEOID_STEP_M = 250.0  # the geoid is smooth: evaluate it on a coarse grid, interpolate to pixels


def require_files(**paths: str | None) -> None:
    """Fail with the first input (by option name) that is given but missing."""
    from pathlib import Path

    for what, path in paths.items():
        if path is not None and not Path(path).exists():
            raise MelangeError(f"{what.replace('_', ' ')} file not found", path)


def geoid_grid(bounds: tuple[float, float, float, float], geoid_path: str | None,
               geoid_height: float | None) -> tuple[Grid, str]:
    """The geoid N (m) on a coarse EPSG:3413 grid over ``bounds`` (nodes every GEOID_STEP_M).

    The grid file (any CRS, GeoTIFF or netCDF) is sampled bilinearly at the nodes; the nodes are
    later interpolated bilinearly to pixels. Raises MelangeError if the file misses any node or
    holds heights no geoid has.
    """
    from ..config import BOUNDS
    from ..geo import to_crs
    from ..io.rasters import open_raster, read_window
    from ..science.register import coarse_axes

    xs, ys = coarse_axes(bounds, GEOID_STEP_M)
    gx, gy = np.meshgrid(xs, ys)
    if geoid_path is None:
        if geoid_height is None:
            raise MelangeError("give a geoid: --geoid GRID or --geoid-height M")
        vals = np.full(gx.shape, float(geoid_height))
        source = f"constant {geoid_height} m"
    else:
        with open_raster(geoid_path, "geoid grid") as src:
            px, py = to_crs(gx.ravel(), gy.ravel(), PIPELINE_CRS, src.crs.to_string())
            if src.crs.is_geographic and src.bounds.right > 180:  # 0..360 longitude grids
                px = np.mod(px, 360.0)
            grid = read_window(src, (px.min(), py.min(), px.max(), py.max()), margin_px=2)
            vals = (np.full(px.shape, np.nan) if grid is None else grid.bilinear(px, py))
            vals = vals.reshape(gx.shape)
        if not np.isfinite(vals).all():
            raise MelangeError("geoid grid does not cover the scene", geoid_path)
        lo, hi = float(vals.min()), float(vals.max())
        if lo < BOUNDS["geoid"].low or hi > BOUNDS["geoid"].high:
            raise MelangeError(f"geoid heights {lo:g}..{hi:g} m over the fjord are outside "
                               f"{BOUNDS['geoid'].interval()} (not metres, or not a geoid?)", geoid_path)
        source = str(geoid_path)
    vals = np.round(vals, 4)  # as the registration record keeps it, so every run uses the same
    node = Grid(vals, xs[0] - GEOID_STEP_M / 2, ys[0] + GEOID_STEP_M / 2,
                GEOID_STEP_M, GEOID_STEP_M, PIPELINE_CRS)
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
    without one (an older version) is accepted with a warning, as it cannot be checked."""
    import logging

    from ..io.rasters import file_checksum

    recorded = reg.get("strip_checksum")
    if recorded is None:
        logging.getLogger("melange_cli").warning(
            "%s: registration record has no strip_checksum (written by an older version?); "
            "cannot check that it belongs to %s", registration, source)
        return
    actual = file_checksum(source)
    if actual != recorded:
        raise MelangeError(
            f"registration record is of strip {reg.get('strip', '?')} ({recorded}), not of "
            f"SOURCE {source} ({actual})", registration)
