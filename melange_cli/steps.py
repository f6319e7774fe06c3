"""The pipeline steps as functions: read inputs through ``io``, call the science, return records.

``cli.py`` (one command per step) and batch code call these. Every function checks its outputs
before any work, writes atomically, and raises MelangeError for bad input.
"""

from __future__ import annotations

import logging
import sys
from dataclasses import asdict
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from . import physics
from .config import ICEBERG_MAX_M, PHI0, RHO_I, RHO_W, Z0_ERROR_M, Ranged
from .errors import MelangeError
from .io import records
from .io.rasters import Grid, open_raster, open_strip, raster_bounds, read_window
from .io.strips import parse_strip_name

log = logging.getLogger(__name__)

PIPELINE_CRS = "EPSG:3413"
GEOID_STEP_M = 250.0  # the geoid is smooth: evaluate it on a coarse grid, interpolate to pixels


# --------------------------------------------------------------------------- shared helpers
def _iso(ts: float) -> str:
    return datetime.fromtimestamp(ts, UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def parse_time(text: str, what: str = "--time") -> float:
    """POSIX seconds from an ISO 8601 string (UTC when no zone is given)."""
    import pandas as pd

    try:
        ts = pd.Timestamp(text)
    except ValueError:
        raise MelangeError(f"{what}: not an ISO 8601 time: {text!r}") from None
    if ts.tzinfo is None:
        ts = ts.tz_localize("UTC")
    return ts.timestamp()


def acquisition_time(strip: str | Path, time: str | None) -> tuple[float, str]:
    """Acquisition time (POSIX s) and its source: ``--time``, the SETSM meta.txt, or the name's date."""
    from .io.strips import meta_acquisition_time, meta_path

    if time:
        return parse_time(time), "option --time"
    meta = meta_path(strip)
    if meta is not None:
        t = meta_acquisition_time(meta)
        if t is not None:
            return t.timestamp(), f"{meta.name} (mean of image acquisition times)"
    tag = _time_tag(strip)
    if tag:
        return parse_time(tag, strip), "raster tag ACQUISITION_TIME"
    name = parse_strip_name(strip)
    if name is None:
        raise MelangeError("no acquisition time: not a SETSM name; give --time", strip)
    return parse_time(f"{name.date}T12:00:00Z"), "strip name (date only, 12:00 UTC assumed)"


def _time_tag(path: str | Path) -> str | None:
    """The ACQUISITION_TIME tag of a GeoTIFF (set on DEMs this tool writes), if any."""
    import rasterio

    try:
        with rasterio.open(path) as src:
            return src.tags().get("ACQUISITION_TIME")
    except (rasterio.errors.RasterioIOError, OSError):
        return None


def require_files(**paths: str | None) -> None:
    """Fail with the first input (by option name) that is given but missing."""
    for what, path in paths.items():
        if path is not None and not Path(path).exists():
            raise MelangeError(f"{what.replace('_', ' ')} file not found", path)


def _transformer(src_crs: str, dst_crs: str):
    from pyproj import CRS, Transformer

    if CRS.from_user_input(src_crs) == CRS.from_user_input(dst_crs):
        return None
    return Transformer.from_crs(src_crs, dst_crs, always_xy=True)


def _to_crs(x, y, src_crs: str, dst_crs: str):
    tr = _transformer(src_crs, dst_crs)
    if tr is None:
        return np.asarray(x, float), np.asarray(y, float)
    return tr.transform(x, y)


def _geom_to_crs(geom, dst_crs: str):
    import shapely

    tr = _transformer(PIPELINE_CRS, dst_crs)
    if tr is None:
        return geom
    return shapely.transform(geom, lambda xy: np.column_stack(tr.transform(xy[:, 0], xy[:, 1])))


def _overlaps(a, b) -> bool:
    return not (a[2] < b[0] or a[0] > b[2] or a[3] < b[1] or a[1] > b[3])


def sample_raster(src, x: np.ndarray, y: np.ndarray, crs: str = PIPELINE_CRS,
                  band: int = 1) -> np.ndarray:
    """Bilinear samples of ``src``'s ``band`` at points (x, y) in ``crs``; NaN where not covered."""
    sx, sy = _to_crs(x, y, crs, src.crs.to_string())
    grid = read_window(src, (sx.min(), sy.min(), sx.max(), sy.max()), band=band, margin_px=2)
    if grid is None:
        return np.full(np.shape(x), np.nan)
    return grid.bilinear(sx, sy)


def iter_region_pixels(src, region, subsample: int = 1, band: int = 1):
    """Valid pixels of ``src`` inside ``region`` (EPSG:3413 polygon), one row block at a time.

    Yields
    ------
    block : Grid
        The block as read (raster CRS).
    rows, cols : ndarray
        Indices of the valid pixels inside the region within the block.
    z : ndarray
        Their values.
    x, y : ndarray
        Their EPSG:3413 coordinates (m).
    """
    from rasterio.features import geometry_mask

    from .io.rasters import iter_blocks

    crs = src.crs.to_string()
    region_src = _geom_to_crs(region, crs)
    for block in iter_blocks(src, region.bounds, PIPELINE_CRS, subsample=subsample, band=band):
        inside = geometry_mask([region_src], out_shape=block.shape, transform=block.transform(),
                               invert=True)
        rows, cols = np.nonzero(inside & np.isfinite(block.values))
        xc, yc = block.centres()
        x, y = _to_crs(xc[cols], yc[rows], crs, PIPELINE_CRS)
        yield block, rows, cols, block.values[rows, cols], np.asarray(x), np.asarray(y)


def geoid_on_block(geo: Grid, block: Grid) -> np.ndarray:
    """N (m) at every pixel of ``block``: separable on the lattice when both are EPSG:3413."""
    xc, yc = block.centres()
    if _transformer(block.crs, geo.crs) is None:
        return geo.bilinear_lattice(xc, yc)
    gx, gy = np.meshgrid(xc, yc)
    x, y = _to_crs(gx.ravel(), gy.ravel(), block.crs, geo.crs)
    return geo.bilinear(np.asarray(x), np.asarray(y)).reshape(block.shape)


class _BlockWriter:
    """Writes a corrected DEM over the region's window, block by block, as a Cloud-Optimized GeoTIFF.

    Blocks go to ``scratch``, a tiled GeoTIFF; :meth:`close` copies it to ``path`` with GDAL's
    COG driver (512 px tiles, DEFLATE with the floating-point predictor, overviews averaged
    over valid pixels down to one tile). Both paths are temporaries of the command's
    OutputSet, which renames ``path`` into place and removes the rest.
    """

    def __init__(self, path: str, scratch: str, src, region):
        import rasterio

        from .io.rasters import _bounds_in_src, _window

        b, margin = _bounds_in_src(src, region.bounds, PIPELINE_CRS)
        row0, row1, col0, col1 = _window(src, b, margin)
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


# --------------------------------------------------------------------------- geoid
def geoid_grid(
    bounds: tuple[float, float, float, float], geoid_path: str | None, geoid_height: float | None
) -> tuple[Grid, str]:
    """The geoid N (m) on a coarse EPSG:3413 grid over ``bounds`` (nodes every GEOID_STEP_M).

    The grid file (any CRS, GeoTIFF or netCDF) is sampled bilinearly at the nodes; the nodes are
    later interpolated bilinearly to pixels. Raises MelangeError if the file misses any node.
    """
    from .register import coarse_axes

    xs, ys = coarse_axes(bounds, GEOID_STEP_M)
    gx, gy = np.meshgrid(xs, ys)
    if geoid_path is None:
        if geoid_height is None:
            raise MelangeError("give a geoid: --geoid GRID or --geoid-height M")
        vals = np.full(gx.shape, float(geoid_height))
        source = f"constant {geoid_height} m"
    else:
        with open_raster(geoid_path, "geoid grid") as src:
            crs = src.crs.to_string()
            px, py = _to_crs(gx.ravel(), gy.ravel(), PIPELINE_CRS, crs)
            if src.crs.is_geographic and src.bounds.right > 180:  # 0..360 longitude grids
                px = np.mod(px, 360.0)
            grid = read_window(src, (px.min(), py.min(), px.max(), py.max()), margin_px=2)
            vals = (np.full(px.shape, np.nan) if grid is None else grid.bilinear(px, py))
            vals = vals.reshape(gx.shape)
        if not np.isfinite(vals).all():
            raise MelangeError("geoid grid does not cover the scene", geoid_path)
        source = str(geoid_path)
    node = Grid(vals, xs[0] - GEOID_STEP_M / 2, ys[0] + GEOID_STEP_M / 2,
                GEOID_STEP_M, GEOID_STEP_M, PIPELINE_CRS)
    return node, source


def grid_to_record(g: Grid) -> dict:
    return {"crs": g.crs, "x0": g.x0, "y0": g.y0, "dx": g.dx, "dy": g.dy,
            "values": np.round(g.values, 4).tolist()}


def grid_from_record(rec: dict) -> Grid:
    return Grid(np.asarray(rec["values"], float), rec["x0"], rec["y0"], rec["dx"], rec["dy"],
                rec["crs"])


# --------------------------------------------------------------------------- register
def run_register(
    strip: str,
    mosaic: str,
    rock: str,
    fjord: str,
    output: str | None,
    geoid: str | None = None,
    geoid_height: float | None = None,
    tide: str | None = None,
    tide_height: float | None = None,
    time: str | None = None,
    stat: str = "mean",
    write_dem: str | None = None,
    overwrite: bool = False,
    min_samples: int = 30,
    band: int | str | None = None,
) -> dict:
    """Register a strip to a mosaic on rock segments, add geoid and tide, check sea level.

    ``band`` picks the band of a multi-band strip (a number, or a description such as "mean"
    for a gridded TLS DEM with min/max/mean bands) for every read of it; a single-band strip
    needs none. The record carries ``strip_checksum`` (:func:`io.rasters.file_checksum`), which
    :func:`run_profile` compares with its SOURCE.
    """
    from .io.rasters import band_index, check_input_file, file_checksum
    from .io.tables import read_tide_csv
    from .io.vectors import read_lines, read_polygon
    from .register import SeaLevelHistogram, estimate_offset, sample_points, tide_at

    require_files(strip=strip, mosaic=mosaic, rock_segments=rock, fjord=fjord, geoid=geoid,
                  tide=tide)
    check_input_file(strip, "strip")
    outputs = records.OutputSet({"-o": output, "--write-dem": write_dem},
                                (strip, mosaic, rock, fjord, geoid, tide), overwrite)
    if (geoid is None) == (geoid_height is None):
        raise MelangeError("give exactly one of --geoid GRID or --geoid-height M")
    if (tide is None) == (tide_height is None):
        raise MelangeError("give exactly one of --tide CSV or --tide-height M")
    fjord_poly = read_polygon(fjord)
    segs = read_lines(rock, "rock segments file")
    seg_ids = [str(f.properties.get("id") or f.properties.get("name") or f"segment{i + 1}")
               for i, f in enumerate(segs)]
    with open_strip(strip, "strip") as s_src, open_raster(mosaic, "mosaic") as m_src:
        b = band_index(s_src, band, strip)
        when, time_source = acquisition_time(strip, time)
        # Tide before any pixel: a series that misses the time fails fast.
        if tide is not None:
            secs, vals = read_tide_csv(tide)
            try:
                tide_m = tide_at(secs, vals, when)
            except MelangeError as exc:
                raise MelangeError(f"{exc.message} ({_iso(when)})", tide) from None
            tide_source = str(tide)
        else:
            tide_m, tide_source = float(tide_height), "constant"
        sb = raster_bounds(s_src)
        if not _overlaps(sb, fjord_poly.bounds):
            raise MelangeError("strip does not overlap the fjord polygon", strip)
        lines = [f.geometry for f in segs]
        if not any(_overlaps(sb, ln.bounds) for ln in lines):
            raise MelangeError("strip does not overlap any rock segment", strip)
        if not any(_overlaps(raster_bounds(m_src), ln.bounds) for ln in lines):
            raise MelangeError("mosaic does not overlap any rock segment", mosaic)
        spacing = abs(s_src.transform.a)
        x, y, idx = sample_points(lines, spacing)
        zs = np.full(x.size, np.nan)
        zm = np.full(x.size, np.nan)
        for i in range(len(lines)):  # one small window per segment, never the whole file
            on = idx == i
            zs[on] = sample_raster(s_src, x[on], y[on], band=b)
            zm[on] = sample_raster(m_src, x[on], y[on])
        try:
            off = estimate_offset(zs, zm, idx, seg_ids, stat=stat, min_samples=min_samples)
        except MelangeError as exc:
            raise MelangeError(exc.message, strip) from None
        log.info("register: offset mosaic - strip = %.3f m (%s of %d samples on %d rock segments, "
                 "std %.2f m)", off.offset_m, stat, off.n_samples, len(off.segments), off.offset_std_m)
        log.info("register: tide %.3f m at %s (%s)", tide_m, _iso(when), tide_source)

        geo, geoid_source = geoid_grid(fjord_poly.bounds, geoid, geoid_height)
        if geoid is not None:
            from .config import BOUNDS

            lo, hi = float(np.min(geo.values)), float(np.max(geo.values))
            if lo < BOUNDS["geoid"].low or hi > BOUNDS["geoid"].high:
                raise MelangeError(f"geoid heights {lo:g}..{hi:g} m over the fjord are outside "
                                   f"{BOUNDS['geoid'].interval()} (not metres, or not a geoid?)",
                                   geoid)
        hist = SeaLevelHistogram()
        n_sum, n_min, n_max, n_pix = 0.0, np.inf, -np.inf, 0
        with outputs as tmp:
            dem_out = (_BlockWriter(tmp["--write-dem"], outputs.scratch("--write-dem", ".tif"),
                                    s_src, fjord_poly) if write_dem else None)
            try:
                for block, rows, cols, z, _, _ in iter_region_pixels(s_src, fjord_poly, band=b):
                    n_block = geoid_on_block(geo, block)
                    corrected = block.values + off.offset_m - n_block - tide_m
                    if dem_out:
                        dem_out.write(block, corrected)
                    n = n_block[rows, cols]
                    hist.add(corrected[rows, cols])
                    if z.size:
                        n_sum += float(n.sum())
                        n_min, n_max = min(n_min, float(n.min())), max(n_max, float(n.max()))
                        n_pix += z.size
                if n_pix == 0:
                    raise MelangeError("strip has no valid pixels inside the fjord (all nodata)",
                                       strip)
                check = hist.check()
                log.info("register: %d fjord pixels corrected (geoid %.2f..%.2f m); sea-level peak "
                         "%.2f m (%s)", n_pix, n_min, n_max, check.peak_m, "ok" if check.ok else "flagged")
                if dem_out:
                    dem_out.close(tags={
                        "ACQUISITION_TIME": _iso(when), "UNITS": "m",
                        "VERTICAL_DATUM": "sea level at acquisition (strip + offset - geoid - tide)",
                        "SOURCE": f"melange register {Path(strip).name}"})
            finally:
                if dem_out:
                    dem_out.abort()

            name = parse_strip_name(strip)
            status = "ok" if check.ok else "flagged"
            rec = {
                "strip": str(strip),
                "strip_id": name.strip_id if name else Path(strip).stem,
                "strip_checksum": file_checksum(strip),
                "band": b,
                "bitmask": s_src.bitmask,
                "sensor": name.sensor if name else None,
                "registered": True,
                **{k: v for k, v in off.as_dict().items() if k != "segments"},
                "segments": [asdict(s) for s in off.segments],
                "geoid_m": n_sum / n_pix,
                "geoid_min_m": n_min,
                "geoid_max_m": n_max,
                "geoid_source": geoid_source,
                "tide_m": tide_m,
                "tide_source": tide_source,
                "acquisition_time": _iso(when),
                "time_source": time_source,
                "sea_level_peak_m": check.peak_m,
                "sea_level_bin_m": check.bin_m,
                "sea_level_ok": check.ok,
                "status": status,
                "reason": None if check.ok else (
                    f"most common corrected fjord elevation {check.peak_m:.2f} m is below sea level"),
                "n_fjord_pixels": n_pix,
                "geoid_grid": grid_to_record(geo),
                "corrected_dem": str(write_dem) if write_dem else None,
                "provenance": records.provenance(
                    {"strip": strip, "mosaic": mosaic, "rock": rock, "fjord": fjord,
                     "geoid": geoid, "tide": tide},
                    {"stat": stat, "geoid_height": geoid_height, "tide_height": tide_height,
                     "min_samples": min_samples, "band": band}),
            }
            if output:
                records.write_json(tmp["-o"], rec, atomic=False)
    return rec


# --------------------------------------------------------------------------- profile
def run_profile(
    source: str,
    terminus: str,
    fjord: str,
    seaward: tuple[float, float],
    output: str | None,
    registration: str | None = None,
    terminus_where: str | None = None,
    time: str | None = None,
    dx: float = 50.0,
    dz: float = 0.5,
    iceberg_max: float = ICEBERG_MAX_M,
    z0_within: float = 200.0,
    z0_stat: str = "max",
    plot: str | None = None,
    overwrite: bool = False,
    min_count: int = 5,
    subsample: int = 1,
    band: int | str | None = None,
) -> dict:
    """Distance × elevation density, mode profile and Z0 of a raster; writes netCDF.

    ``band`` picks the band of a multi-band raster (a number, or a description such as "mean"
    for a gridded TLS DEM with min/max/mean bands).
    """
    from .config import BOUNDS
    from .io.rasters import check_input_file
    from .io.vectors import read_lines, read_polygon
    from .profile import (
        Bins,
        ProfileAccumulator,
        distance_to_polyline,
        max_distance,
        seaward_region,
        segments_of,
        select_terminus,
    )

    require_files(source=source, terminus=terminus, fjord=fjord, registration=registration)
    check_input_file(source, "source raster")  # before any open: a FIFO would block the reader
    profile_outputs(output, plot, (source, registration, terminus, fjord), overwrite)
    for key, v in (("dx", dx), ("dz", dz), ("z0_within", z0_within),
                   ("iceberg_max", iceberg_max)):
        BOUNDS[key].check(f"--{key.replace('_', '-')}", v)

    reg = None
    if registration:
        reg = records.read_json(registration, ("offset_m", "tide_m", "geoid_grid",
                                               "acquisition_time"), "registration record")
        check_registration_strip(reg, registration, source)
        when = parse_time(reg["acquisition_time"], registration)
        time_source = f"registration record ({reg.get('time_source', '')})"
    else:
        try:
            when, time_source = acquisition_time(source, time)
        except MelangeError:
            when, time_source = None, "unknown (give --time to choose a terminus line by date)"

    fjord_poly = read_polygon(fjord)
    lines = read_lines(terminus, "terminus file")
    try:
        chosen, rule = select_terminus(lines, fjord_poly,
                                       None if when is None else datetime.fromtimestamp(when, UTC),
                                       terminus_where)
    except MelangeError as exc:
        raise MelangeError(exc.message, exc.path or terminus) from None
    try:
        region, inside = seaward_region(fjord_poly, chosen.geometry, seaward)
    except MelangeError as exc:
        raise MelangeError(exc.message, terminus) from None
    log.info("profile: terminus line by %s %s; seaward region %.2f km2", rule, chosen.properties,
             region.area / 1e6)

    segs = segments_of(inside)
    geo = grid_from_record(reg["geoid_grid"]) if reg is not None else None
    try:
        acc = ProfileAccumulator(Bins(dx, dz), max_distance(region, segs), z0_within, iceberg_max)
        with open_strip(source, "source raster") as src:
            if not _overlaps(raster_bounds(src), region.bounds):
                raise MelangeError("raster does not overlap the seaward part of the fjord", source)
            from .io.rasters import band_index

            b = band_index(src, band, source)
            n_valid = 0
            for block, rows, cols, z, px, py in iter_region_pixels(src, region, subsample, b):
                if z.size == 0:
                    continue
                n_valid += z.size
                if geo is not None:
                    n = geoid_on_block(geo, block)[rows, cols]
                    if not np.isfinite(n).all():
                        raise MelangeError("the registration's geoid grid does not cover this "
                                           "raster", registration)
                    z = z + reg["offset_m"] - n - reg["tide_m"]
                acc.add(distance_to_polyline(px, py, segs), z)
        if n_valid == 0:
            raise MelangeError("no valid pixels on the seaward side of the terminus", source)
        prof = acc.finish(z0_stat, min_count)
    except MelangeError as exc:
        raise MelangeError(exc.message, exc.path or source) from None
    log.info("profile: %d valid pixels seaward, %d binned (%g m x %g m), %d in the Z0 window; "
             "Z0 = %.2f +- %.2f m (%s within %g m)", n_valid, prof.n_points, dx, dz, prof.n_within,
             prof.z0_m, prof.z0_spread_m, z0_stat, z0_within)

    rec = {
        "z0_m": prof.z0_m,
        "z0_spread_m": prof.z0_spread_m,
        "n_points": prof.n_points,
        "n_within": prof.n_within,
        "z0_rule": z0_stat,
        "z0_within_m": z0_within,
        "dx_m": dx,
        "dz_m": dz,
        "iceberg_max_m": iceberg_max,
        "z0_by_bins": prof.z0_by_bins,
        "terminus_rule": rule,
        "terminus_properties": chosen.properties,
        "acquisition_time": None if when is None else _iso(when),
        "time_source": time_source,
        "registration": registration,
        "registration_status": None if reg is None else reg.get("status"),
        "provenance": records.provenance(
            {"source": source, "registration": registration, "terminus": terminus,
             "fjord": fjord},
            {"seaward": list(seaward), "dx": dx, "dz": dz, "iceberg_max": iceberg_max,
             "z0_within": z0_within, "z0_stat": z0_stat, "min_count": min_count,
             "subsample": subsample, "band": band}),
    }
    write_profile_outputs(prof, rec, output, plot, source, overwrite)
    return rec


def check_registration_strip(reg: dict, registration: str, source: str) -> None:
    """Refuse a registration record made for another strip than ``source``.

    The record's ``strip_checksum`` (written by :func:`run_register`) must equal SOURCE's
    :func:`io.rasters.file_checksum`. A record without one (older, or not from a raster) is
    accepted with a warning, as it cannot be checked.
    """
    import logging

    from .io.rasters import file_checksum

    recorded = reg.get("strip_checksum")
    if recorded is None:
        logging.getLogger(__name__).warning(
            "%s: registration record has no strip_checksum (written by an older version?); "
            "cannot check that it belongs to %s", registration, source)
        return
    actual = file_checksum(source)
    if actual != recorded:
        raise MelangeError(
            f"registration record is of strip {reg.get('strip', '?')} ({recorded}), not of "
            f"SOURCE {source} ({actual})", registration)


def profile_outputs(output: str | None, plot: str | None, inputs, overwrite: bool = False):
    """The profile step's outputs (netCDF ``-o``, figure ``--plot``) checked before any work: an
    OutputSet for :func:`write_profile_outputs`; a figure format matplotlib lacks is refused."""
    if plot:
        from .io.figures import figure_format

        figure_format(plot, "--plot")
    return records.OutputSet({"-o": output, "--plot": plot}, inputs, overwrite)


# CF standard names (CF table v80+). The elevations are heights above the sea surface at the
# acquisition time (strip + offset - geoid N - tide). CF has no name for a height above the
# instantaneous sea surface; height_above_mean_sea_level is the nearest one and differs from
# it by the tide at acquisition (the registration's tide_m, recorded in `comment`).
# surface_altitude (above the geoid, no tide) would differ more; sea_ice_freeboard excludes
# icebergs, which melange holds. Distances from the terminus have no standard name.
ELEVATION_STANDARD_NAME = "height_above_mean_sea_level"
_ELEVATION_COMMENT = ("height above the sea surface at acquisition: strip + offset - geoid - tide "
                      "(the registration's tide_m); it differs from height above mean sea level "
                      "by that tide")


def _bounds(edges: np.ndarray) -> np.ndarray:
    """(n, 2) cell bounds from n + 1 edges."""
    return np.column_stack([edges[:-1], edges[1:]])


def write_profile_outputs(prof, rec: dict, output: str | None, plot: str | None, source: str,
                          overwrite: bool = False) -> None:
    """The profile record as netCDF (CF-1.8) and, if asked, its density-map figure, both or none.

    The netCDF holds ``density``, ``mode_profile`` and ``count`` on the bin centres
    ``distance`` and ``elevation`` (with ``distance_bounds``, ``elevation_bounds``), Z0 as
    the scalar ``z0`` (m) with its ``z0_spread`` (m), the record's scalar keys as global
    attributes, and ``history`` (UTC time: command line). Elevations carry the CF standard name
    ``height_above_mean_sea_level`` (see ELEVATION_STANDARD_NAME for why, and the tide caveat).
    """
    import json

    prov = rec["provenance"]
    outputs = profile_outputs(output, plot, [v for v in prov.get("inputs", {}).values() if v],
                              overwrite)
    with outputs as tmp:
        if output:
            xe, ze = prof.distance_edges, prof.elevation_edges
            flat = {k: (int(v) if isinstance(v, bool) else v) for k, v in rec.items()
                    if isinstance(v, int | float | str) and v is not None}
            flat.update(z0_by_bins=json.dumps(prof.z0_by_bins),
                        terminus_properties=json.dumps(rec["terminus_properties"], default=str),
                        provenance=json.dumps(prov), Conventions="CF-1.8",
                        title="melange elevation profile",
                        history=f"{prov['created']}: {prov['command']}")
            height = {"standard_name": ELEVATION_STANDARD_NAME, "units": "m",
                      "comment": _ELEVATION_COMMENT}
            records.write_netcdf_arrays(
                tmp["-o"],
                coords={
                    "distance": (0.5 * (xe[:-1] + xe[1:]),
                                 {"long_name": "distance from the terminus (bin centre)",
                                  "units": "m", "bounds": "distance_bounds"}),
                    "elevation": (0.5 * (ze[:-1] + ze[1:]),
                                  {"long_name": "elevation above sea level (bin centre)",
                                   "units": "m", "positive": "up", "bounds": "elevation_bounds",
                                   "standard_name": ELEVATION_STANDARD_NAME,
                                   "comment": _ELEVATION_COMMENT}),
                },
                variables={
                    "distance_bounds": (("distance", "bnds"), _bounds(xe), {}),
                    "elevation_bounds": (("elevation", "bnds"), _bounds(ze), {}),
                    "density": (("distance", "elevation"), prof.density.astype(np.int32),
                                {"long_name": "number of pixels per distance and elevation bin",
                                 "units": "1"}),
                    "mode_profile": (("distance",), prof.mode_profile,
                                     {**height, "long_name": "most common elevation in each "
                                                             "distance bin, Z(x)"}),
                    "count": (("distance",), prof.counts.astype(np.int64),
                              {"long_name": "number of pixels per distance bin", "units": "1"}),
                    "z0": ((), np.float64(prof.z0_m),
                           {**height, "long_name": "melange freeboard at the terminus, Z0",
                            "ancillary_variables": "z0_spread", "z0_rule": rec["z0_rule"],
                            "z0_within_m": rec["z0_within_m"]}),
                    "z0_spread": ((), np.float64(prof.z0_spread_m),
                                  {"long_name": "spread of Z0: standard deviation over nine bin "
                                                "choices (rule max) or standard error of the "
                                                "mean (rule mean)", "units": "m"}),
                },
                attrs=flat, atomic=False)
        if plot:
            from .io.figures import figure_format, plot_profile

            plot_profile(prof, tmp["--plot"], title=Path(source).name, atomic=False,
                         fmt=figure_format(plot))


# --------------------------------------------------------------------------- thickness & force
def run_thickness(
    profile: str | None,
    z0: float | None,
    output: str | None,
    z0_error: float = Z0_ERROR_M,
    rho_i: Ranged = RHO_I,
    rho_w: Ranged = RHO_W,
    overwrite: bool = False,
) -> dict:
    """H0 = Z0 / (1 − ρi/ρw) with worst-case bounds (docs/design.md)."""
    outputs = records.OutputSet({"-o": output}, (profile,), overwrite)
    if (profile is None) == (z0 is None):
        raise MelangeError("give exactly one of PROFILE.nc or --z0 M")
    source = "option --z0"
    if profile is not None:
        attrs = records.read_netcdf_attrs(profile, ("z0_m",))
        z0 = float(attrs["z0_m"])
        source = str(profile)
    inputs = physics.make_inputs(z0, z0_error, rho_i, rho_w)
    b = physics.thickness_bounds(inputs)
    rec = {
        "z0_m": inputs.z0_m, "h0_m": b.value, "h0_low_m": b.low, "h0_high_m": b.high,
        "z0_error_m": inputs.z0_error_m,
        "rho_i": inputs.rho_i.as_dict(), "rho_w": inputs.rho_w.as_dict(),
        "source": source,
        "provenance": records.provenance({"profile": profile},
                                         {"z0": z0, "z0_error": z0_error}),
    }
    with outputs as tmp:
        if output:
            records.write_json(tmp["-o"], rec, atomic=False)
    return rec


def run_force(
    thickness: str | None,
    h0: float | None,
    z0: float | None,
    output: str | None,
    phi0: Ranged = PHI0,
    method: str = "interval",
    z0_error: float | None = None,
    rho_i: Ranged | None = None,
    rho_w: Ranged | None = None,
    seed: int = 0,
    overwrite: bool = False,
) -> dict:
    """F/W = ½ ρi (1 − ρi/ρw) g φ0 H0² with bounds correlated with the thickness step's."""
    outputs = records.OutputSet({"-o": output}, (thickness,), overwrite)
    if sum(v is not None for v in (thickness, h0, z0)) != 1:
        raise MelangeError("give exactly one of THICK.json, --h0 M or --z0 M")
    source = "option --h0" if h0 is not None else "option --z0"
    if thickness is not None:
        rec = records.read_json(thickness, ("z0_m", "h0_m", "rho_i", "rho_w"), "thickness record")
        try:
            rho_i = rho_i or Ranged(**rec["rho_i"])
            rho_w = rho_w or Ranged(**rec["rho_w"])
        except TypeError:
            raise MelangeError("thickness record has malformed densities", thickness) from None
        z0_error = rec.get("z0_error_m", Z0_ERROR_M) if z0_error is None else z0_error
        z0 = float(rec["z0_m"])
        source = str(thickness)
    kw = dict(z0_error_m=Z0_ERROR_M if z0_error is None else z0_error,
              rho_i=rho_i or RHO_I, rho_w=rho_w or RHO_W, phi0=phi0)
    inputs = physics.inputs_from_h0(h0, **kw) if h0 is not None else physics.make_inputs(z0, **kw)
    f = physics.force_bounds(inputs, method=method, seed=seed)
    h = physics.thickness_bounds(inputs)
    out = {
        "h0_m": h.value, "z0_m": inputs.z0_m,
        "fw_n_per_m": f.value, "fw_low_n_per_m": f.low, "fw_high_n_per_m": f.high,
        "method": method,
        "phi0": inputs.phi0.as_dict(), "rho_i": inputs.rho_i.as_dict(),
        "rho_w": inputs.rho_w.as_dict(), "z0_error_m": inputs.z0_error_m,
        "source": source,
        "provenance": records.provenance({"thickness": thickness},
                                         {"h0": h0, "z0": z0, "method": method, "seed": seed}),
    }
    if method == "montecarlo":
        out["percentiles"] = [2.5, 97.5]
        out["seed"] = seed
    with outputs as tmp:
        if output:
            records.write_json(tmp["-o"], out, atomic=False)
    return out


def run_summarize(catalogs, output: str, plot: str | None = None, overwrite: bool = False):
    """Concatenate catalog CSVs, write the by-state summary (and Fig. 7b).

    Each strip counts once: a catalog given twice (the same file by any path) is read once, and
    a strip's row repeated for the same terminus across catalogs is kept from the first; both
    are logged as warnings.
    """
    import logging

    import pandas as pd

    from .catalog import read_catalog
    from .summary import drop_repeated_strips, summarize

    log = logging.getLogger("melange_cli")
    to_stdout = output == "-"
    if plot:
        from .io.figures import figure_format, plot_summary

        fmt = figure_format(plot, "--plot")
    outs = records.OutputSet({"-o": None if to_stdout else output, "--plot": plot}, catalogs, overwrite)
    frames, seen = [], {}
    for c in catalogs:
        p = Path(c)
        if not p.exists():
            raise MelangeError("catalog file not found", c)
        st = p.stat()
        same = (st.st_dev, st.st_ino)
        if same in seen:
            log.warning("%s: the same catalog as %s; counted once", c, seen[same])
            continue
        seen[same] = c
        frames.append(pd.DataFrame(read_catalog(c)))
    df = pd.concat(frames, ignore_index=True)
    missing = {"terminus_id", "state", "z0_m", "h0_m", "fw_n_per_m"} - set(df.columns)
    if missing:
        raise MelangeError(f"catalogs lack column(s) {', '.join(sorted(missing))}")
    df, repeated = drop_repeated_strips(df)
    if repeated:
        log.warning("%d row(s) repeat a strip of the same terminus from an earlier catalog; "
                    "each strip counted once", repeated)
    out = summarize(df)
    with outs as tmp:  # the CSV and the figure appear together or not at all
        if not to_stdout:
            out.to_csv(tmp["-o"], index=False)
        if plot:
            plot_summary(df, tmp["--plot"], atomic=False, fmt=fmt)
    if to_stdout:
        sys.stdout.write(out.to_csv(index=False))
    return out
