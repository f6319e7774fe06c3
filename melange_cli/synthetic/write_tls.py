"""Write synthetic TLS scans (:mod:`melange_cli.synthetic.tls`) and their scene, with the truth.

Files of a scene directory (EPSG:3413 unless stated):

* the scan(s): ``helheim_tls_YYYYMMDD_HHMMSS.laz`` / ``.las`` (LAS 1.4, point format 6, UTM 24N
  WKT VLR, adjusted standard GPS time, mm scale) and/or ``.csv`` (``x,y,z,time`` with POSIX
  seconds and a ``# crs: EPSG:32624`` line), ellipsoidal heights; written chunk by chunk;
* optionally a gridded TLS DEM ``*_dem100m.tif``: 100 m cells, bands min/max/mean (described),
  ellipsoidal heights (paper §3.1);
* ``fjord.geojson``, ``terminus.geojson`` (dated), ``rock_segments.geojson``, ``seaward.txt``;
* ``mosaic_20m.tif`` (ellipsoidal reference around the rock segments), ``geoid_3413.tif``
  (planar N, 500 m), ``tide.csv`` (``time,tide_m`` every 10 minutes);
* optionally a synthetic ATL06 granule ``ATL06_synthetic.h5`` and its ``truth_atl06.json``;
* ``truth.json`` (or, for a series, ``truth_series.json`` and ``calving.csv``).

Command line: ``melange synth tls OUT_DIR --n-points 200000 --formats laz,csv``.
"""

from __future__ import annotations

import json
import os
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from ..errors import MelangeError
from ..extras import require
from ..io.points import ADJUSTED_GPS_OFFSET, posix_to_gps
from ..io.records import atomic_path, write_json
from .staging import check_scene_directory, staged_directory
from .tls import SCAN_CRS, TLSScene, TLSSpec, TruthAccumulator, iso, make_atl06_tracks

_NAMED_CRS_3413 = {"type": "name", "properties": {"name": "urn:ogc:def:crs:EPSG::3413"}}


def scan_name(scene: TLSScene, prefix: str = "helheim_tls") -> str:
    return f"{prefix}_{datetime.fromtimestamp(scene.t_start, UTC):%Y%m%d_%H%M%S}"


# --------------------------------------------------------------------------- point writers
class LasWriter:
    """LAS 1.4 / LAZ writer (point format 6, WKT CRS VLR, adjusted standard GPS time), by chunk.

    Coordinates are written in ``crs`` (transformed from EPSG:3413), heights in m at 1 mm.
    ``origin`` (in ``crs``) sets the header offsets. Written to a temporary file and renamed on
    :meth:`close`; :meth:`abort` removes it.
    """

    def __init__(self, path: str | Path, crs: str, origin: tuple[float, float, float],
                 compress: bool | None = None, overwrite: bool = False):
        laspy = require("laspy", "writing LAS/LAZ scans")
        from pyproj import CRS

        self.path = Path(path)
        self.overwrite = overwrite
        if self.path.exists() and not overwrite:
            raise MelangeError("output exists; pass --overwrite to replace it", self.path)
        compress = self.path.suffix.lower() == ".laz" if compress is None else compress
        hdr = laspy.LasHeader(point_format=6, version="1.4")
        hdr.scales = np.array([0.001, 0.001, 0.001])
        hdr.offsets = np.round(np.asarray(origin, float), -2)
        hdr.add_crs(CRS.from_user_input(crs))
        hdr.global_encoding.gps_time_type = laspy.header.GpsTimeType.STANDARD
        hdr.generating_software = "melange_cli.synthetic.tls"
        self.crs = crs
        self.tmp = self.path.with_name(f".{self.path.name}.partial")
        self.writer = laspy.open(self.tmp, mode="w", header=hdr, do_compress=compress)
        self.header = hdr
        self.n = 0

    def write(self, x, y, z, t) -> None:
        laspy = require("laspy", "writing LAS/LAZ scans")

        pts = laspy.ScaleAwarePointRecord.zeros(len(x), header=self.header)
        pts.x, pts.y, pts.z = x, y, z
        pts.gps_time = posix_to_gps(t) - ADJUSTED_GPS_OFFSET
        pts.classification = np.ones(len(x), np.uint8)  # ASPRS "unclassified"
        pts.return_number = np.ones(len(x), np.uint8)
        pts.number_of_returns = np.ones(len(x), np.uint8)
        self.writer.write_points(pts)
        self.n += len(x)

    def close(self) -> None:
        self.writer.close()
        if self.path.exists() and not self.overwrite:
            self.abort()
            raise MelangeError("output exists; pass --overwrite to replace it", self.path)
        os.replace(self.tmp, self.path)

    def abort(self) -> None:
        try:
            self.writer.close()
        except Exception:  # noqa: BLE001 - already closed or broken: only the cleanup matters
            pass
        self.tmp.unlink(missing_ok=True)


class CsvWriter:
    """``x,y,z,time`` text (POSIX s), coordinates in ``crs`` with a ``# crs:`` line, by chunk."""

    def __init__(self, path: str | Path, crs: str, overwrite: bool = False, crs_line: bool = True,
                 sep: str = ","):
        self.path = Path(path)
        self.overwrite = overwrite
        if self.path.exists() and not overwrite:
            raise MelangeError("output exists; pass --overwrite to replace it", self.path)
        self.tmp = self.path.with_name(f".{self.path.name}.partial")
        self.f = open(self.tmp, "w", encoding="ascii", newline="\n")  # noqa: SIM115 - closed in close()
        if crs_line:
            self.f.write(f"# crs: {crs}\n")
        self.sep = sep
        if sep == ",":
            self.f.write("x,y,z,time\n")
        self.n = 0

    def write(self, x, y, z, t) -> None:
        arr = np.column_stack([x, y, z, t])
        np.savetxt(self.f, arr, fmt=["%.3f", "%.3f", "%.3f", "%.3f"], delimiter=self.sep)
        self.n += len(x)

    def close(self) -> None:
        self.f.close()
        os.replace(self.tmp, self.path)

    def abort(self) -> None:
        if not self.f.closed:
            self.f.close()
        self.tmp.unlink(missing_ok=True)


class GridAccumulator:
    """Min / max / mean of point heights in square cells (the PDAL-style gridded TLS DEM)."""

    def __init__(self, bounds: tuple[float, float, float, float], cell_m: float = 100.0):
        self.x0 = np.floor(bounds[0] / cell_m) * cell_m
        self.y1 = np.ceil(bounds[3] / cell_m) * cell_m
        self.nx = int(np.ceil((bounds[2] - self.x0) / cell_m))
        self.ny = int(np.ceil((self.y1 - bounds[1]) / cell_m))
        self.cell = cell_m
        n = self.nx * self.ny
        self.lo = np.full(n, np.inf)
        self.hi = np.full(n, -np.inf)
        self.sum = np.zeros(n)
        self.cnt = np.zeros(n, np.int64)

    def add(self, x, y, z) -> None:
        j = np.floor((x - self.x0) / self.cell).astype(np.int64)
        i = np.floor((self.y1 - y) / self.cell).astype(np.int64)
        ok = (i >= 0) & (i < self.ny) & (j >= 0) & (j < self.nx)
        k = i[ok] * self.nx + j[ok]
        zz = z[ok]
        np.minimum.at(self.lo, k, zz)
        np.maximum.at(self.hi, k, zz)
        self.sum += np.bincount(k, weights=zz, minlength=self.sum.size)
        self.cnt += np.bincount(k, minlength=self.cnt.size)

    def write(self, path: str | Path, crs: str, tags: dict, overwrite: bool = False) -> None:
        import rasterio
        from rasterio.transform import from_origin

        nod = -9999.0
        empty = self.cnt == 0
        with np.errstate(invalid="ignore", divide="ignore"):
            bands = [np.where(empty, nod, self.lo), np.where(empty, nod, self.hi),
                     np.where(empty, nod, self.sum / np.maximum(self.cnt, 1))]
        profile = dict(driver="GTiff", width=self.nx, height=self.ny, count=3, dtype="float32",
                       crs=crs, transform=from_origin(self.x0, self.y1, self.cell, self.cell),
                       nodata=nod, compress="deflate")
        with atomic_path(path, overwrite) as tmp:
            with rasterio.open(tmp, "w", **profile) as dst:
                for k, (name, b) in enumerate(zip(("min", "max", "mean"), bands, strict=True)):
                    dst.write(b.reshape(self.ny, self.nx).astype(np.float32), k + 1)
                    dst.set_band_description(k + 1, name)
                dst.update_tags(**tags)


# --------------------------------------------------------------------------- scene files
def _write_text(path: Path, text: str, overwrite: bool) -> None:
    with atomic_path(path, overwrite) as tmp:
        Path(tmp).write_text(text, encoding="utf-8")


def _fc(name: str, features: list[dict]) -> str:
    return json.dumps({"type": "FeatureCollection", "name": name, "crs": _NAMED_CRS_3413,
                       "features": features}, indent=1) + "\n"


def _coords(xy: np.ndarray) -> list:
    return [[round(float(a), 3), round(float(b), 3)] for a, b in xy]


def write_vectors(scene: TLSScene, out: Path, overwrite: bool = False, date: str | None = None) -> None:
    """fjord.geojson, terminus.geojson, rock_segments.geojson, seaward.txt (EPSG:3413)."""
    date = date or datetime.fromtimestamp(scene.t_start, UTC).strftime("%Y-%m-%d")
    _write_text(out / "fjord.geojson", _fc("fjord", [{
        "type": "Feature", "properties": {"name": "fjord"},
        "geometry": {"type": "Polygon", "coordinates": [_coords(scene.fjord_polygon())]}}]), overwrite)
    _write_text(out / "terminus.geojson", _fc("terminus", [{
        "type": "Feature", "properties": {"date": date},
        "geometry": {"type": "LineString", "coordinates": _coords(scene.terminus_line())}}]), overwrite)
    _write_text(out / "rock_segments.geojson", _fc("rock_segments", [
        {"type": "Feature", "properties": {"id": name},
         "geometry": {"type": "LineString", "coordinates": _coords(xy)}}
        for name, xy in scene.rock_segments()]), overwrite)
    x, y = scene.seaward_point()
    _write_text(out / "seaward.txt", f"{x:.1f},{y:.1f}\n", overwrite)


def write_mosaic(scene: TLSScene, path: Path, res: float = 20.0, overwrite: bool = False) -> None:
    """Reference mosaic (ellipsoidal heights) around the rock segments, EPSG:3413 GeoTIFF."""
    from ..io.rasters import Grid, write_geotiff

    b = scene.mosaic_extent()
    x0, y1 = np.floor(b[0] / res) * res, np.ceil(b[3] / res) * res
    nx, ny = int(np.ceil((b[2] - x0) / res)), int(np.ceil((y1 - b[1]) / res))
    xc = x0 + (np.arange(nx) + 0.5) * res
    yc = y1 - (np.arange(ny) + 0.5) * res
    gx, gy = np.meshgrid(xc, yc)
    vals = scene.mosaic_heights(gx.ravel(), gy.ravel()).reshape(ny, nx)
    write_geotiff(path, Grid(vals, x0, y1, res, res, "EPSG:3413"), overwrite,
                  tags={"UNITS": "m", "VERTICAL_DATUM": "WGS84 ellipsoid",
                        "SOURCE": "melange_cli.synthetic.tls reference mosaic"})


def write_geoid(scene: TLSScene, path: Path, res: float = 500.0, overwrite: bool = False) -> None:
    """Planar geoid N (m) over the fjord's box plus 3 km, EPSG:3413 GeoTIFF."""
    from ..io.rasters import Grid, write_geotiff

    fj = scene.fjord_polygon()
    b = (fj[:, 0].min() - 3000, fj[:, 1].min() - 3000, fj[:, 0].max() + 3000, fj[:, 1].max() + 3000)
    x0, y1 = np.floor(b[0] / res) * res, np.ceil(b[3] / res) * res
    nx, ny = int(np.ceil((b[2] - x0) / res)), int(np.ceil((y1 - b[1]) / res))
    gx, gy = np.meshgrid(x0 + (np.arange(nx) + 0.5) * res, y1 - (np.arange(ny) + 0.5) * res)
    write_geotiff(path, Grid(scene.geoid(gx, gy), x0, y1, res, res, "EPSG:3413"), overwrite,
                  tags={"UNITS": "m", "DESCRIPTION": "synthetic planar geoid undulation"})


def write_tide(scene: TLSScene, path: Path, t0: float, t1: float, step_s: float = 600.0,
               overwrite: bool = False) -> None:
    """``time,tide_m`` every ``step_s`` from ``t0 - 1 day`` to ``t1 + 1 day``."""
    ts = np.arange(np.floor(t0 / step_s) * step_s - 86400, t1 + 86400 + step_s, step_s)
    tide = scene.tide(ts)
    lines = ["time,tide_m"] + [f"{datetime.fromtimestamp(t, UTC):%Y-%m-%dT%H:%M:%SZ},{v:.5f}"
                               for t, v in zip(ts, tide, strict=True)]
    _write_text(path, "\n".join(lines) + "\n", overwrite)


def write_scan(scene: TLSScene, out: Path, formats=("laz",), crs: str = SCAN_CRS,
               chunk_size: int = 1_000_000, grid_dem: bool = False, name: str | None = None,
               overwrite: bool = False) -> dict:
    """Write one scan in each of ``formats`` (``las``, ``laz``, ``csv``, ``csv3413``) plus the
    gridded DEM if asked; returns its truth (see :class:`melange_cli.synthetic.tls.TruthAccumulator`).

    ``csv3413`` is a CSV in EPSG:3413 (no transformation needed) named ``*_3413.csv``.
    """
    from pyproj import Transformer

    name = name or scan_name(scene)
    to_scan = Transformer.from_crs("EPSG:3413", crs, always_xy=True)
    ox, oy = to_scan.transform(*scene.o)
    writers, paths = [], {}
    try:
        for fmt in formats:
            if fmt in ("las", "laz"):
                p = out / f"{name}.{fmt}"
                writers.append((LasWriter(p, crs, (ox, oy, 0.0), overwrite=overwrite), True))
            elif fmt == "csv":
                p = out / f"{name}.csv"
                writers.append((CsvWriter(p, crs, overwrite=overwrite), True))
            elif fmt == "csv3413":
                p = out / f"{name}_3413.csv"
                writers.append((CsvWriter(p, "EPSG:3413", overwrite=overwrite), False))
            else:
                raise MelangeError(f"unknown scan format {fmt!r} (las, laz, csv, csv3413)")
            paths[fmt] = str(p)
        truth = TruthAccumulator(scene.spec.z0_within_m)
        grid = None
        if grid_dem:
            fj = scene.fjord_polygon()
            grid = GridAccumulator((fj[:, 0].min(), fj[:, 1].min(), fj[:, 0].max(), fj[:, 1].max()))
        for c in scene.iter_chunks(chunk_size):
            truth.add(c)
            sx, sy = to_scan.transform(c["x"], c["y"])
            for w, in_scan_crs in writers:
                if in_scan_crs:
                    w.write(sx, sy, c["z_ell"], c["t"])
                else:
                    w.write(c["x"], c["y"], c["z_ell"], c["t"])
            if grid is not None:
                grid.add(c["x"], c["y"], c["z_ell"])
        for w, _ in writers:
            w.close()
    except BaseException:
        for w, _ in writers:
            w.abort()
        raise
    if grid is not None:
        p = out / f"{name}_dem100m.tif"
        grid.write(p, "EPSG:3413", {"ACQUISITION_TIME": iso(scene.t_mean), "UNITS": "m",
                                    "VERTICAL_DATUM": "WGS84 ellipsoid",
                                    "SOURCE": "melange_cli.synthetic.tls gridded TLS DEM (min/max/mean)"},
                   overwrite)
        paths["dem100m"] = str(p)
    rec = {**scene.truth_base(), **truth.result(), "files": paths, "scan": name}
    return rec


def write_tls_scene(out_dir: str | Path, spec: TLSSpec | None = None, formats=("laz",),
                    grid_dem: bool = False, overwrite: bool = False, chunk_size: int = 1_000_000,
                    atl06: bool = False) -> dict:
    """A scene directory with one scan and everything needed to process it; returns the truth.

    Parameters
    ----------
    out_dir : str or Path
        Directory to create, written whole or not at all; an existing non-empty one is refused
        unless ``overwrite`` (then replaced once the new scene is complete).
    spec : TLSSpec, optional
        The scan (default ``TLSSpec()``).
    formats : sequence of str
        Scan files to write: ``las``, ``laz``, ``csv`` (UTM 24N), ``csv3413`` (EPSG:3413).
    grid_dem : bool
        Also the 100 m min/max/mean gridded DEM.
    chunk_size : int
        Points generated and written at a time.
    atl06 : bool
        Also a synthetic ATL06 granule ``ATL06_synthetic.h5`` with ``truth_atl06.json``.

    Returns
    -------
    dict
        The scan's truth (also in ``truth.json``); ``files`` holds paths under ``out_dir``.
    """
    out = Path(out_dir)
    check_scene_directory(out, overwrite)
    scene = TLSScene(spec or TLSSpec())
    with staged_directory(out, overwrite) as tmp:
        write_vectors(scene, tmp)
        write_mosaic(scene, tmp / "mosaic_20m.tif")
        write_geoid(scene, tmp / "geoid_3413.tif")
        write_tide(scene, tmp / "tide.csv", scene.t_start, scene.t_start + scene.spec.duration_s)
        truth = _relocated(write_scan(scene, tmp, formats, chunk_size=chunk_size, grid_dem=grid_dem),
                           tmp, out)
        write_json(tmp / "truth.json", truth)
        if atl06:
            tracks = make_atl06_tracks(scene)
            write_atl06(tmp / "ATL06_synthetic.h5", tracks)
            write_json(tmp / "truth_atl06.json", tracks["truth"])
    return truth


def _relocated(truth: dict, staging: Path, out: Path) -> dict:
    """``truth`` with its file paths moved from the staging directory to ``out``."""
    return {**truth, "files": {k: str(out / Path(p).relative_to(staging)) for k, p in truth["files"].items()}}


def write_atl06(path: str | Path, tracks: dict, overwrite: bool = False) -> None:
    """An ATL06-layout HDF5 granule from :func:`melange_cli.synthetic.tls.make_atl06_tracks`."""
    h5py = require("h5py", "writing ATL06 granules")

    fill = np.float32(3.4028235e38)
    with atomic_path(path, overwrite) as tmp:
        with h5py.File(tmp, "w") as f:
            f.attrs["short_name"] = np.bytes_("ATL06")
            f.attrs["description"] = np.bytes_("synthetic ATL06-like granule (melange_cli.synthetic.tls)")
            f["ancillary_data/atlas_sdp_gps_epoch"] = np.array([tracks["truth"]["epoch_gps_s"]])
            f["orbit_info/sc_orient"] = np.array([1], np.int8)
            for name, b in tracks["beams"].items():
                g = f.create_group(f"{name}/land_ice_segments")
                f[name].attrs["atlas_beam_type"] = np.bytes_(b["strength"])
                for key, val, dtype in (("h_li", b["h_li"], "f4"), ("latitude", b["lat"], "f8"),
                                        ("longitude", b["lon"], "f8"),
                                        ("delta_time", b["delta_time"], "f8"),
                                        ("atl06_quality_summary", b["quality"], "i1"),
                                        ("ground_track/x_atc", b["x_atc"], "f8"),
                                        ("dem/geoid_h", b["geoid_h"], "f4"),
                                        ("geophysical/tide_ocean", b["tide_ocean"], "f4")):
                    ds = g.create_dataset(key, data=np.asarray(val).astype(dtype))
                    if dtype == "f4":
                        ds.attrs["_FillValue"] = fill
                    ds.attrs["units"] = np.bytes_("meters")


def write_tls_series(out_dir: str | Path, times: list[str], z0s: list[float], n_points: int = 50_000,
                     fmt: str = "laz", seed: int = 0, calving: list[tuple[str, str, str]] | None = None,
                     overwrite: bool = False, **spec_kw) -> list[dict]:
    """A directory of scans at ``times`` with freeboards ``z0s`` (m) sharing one fjord and terminus,
    plus vectors, geoid, tide covering all times, ``calving.csv`` and ``truth_series.json``.

    Scan ``i`` has seed ``seed + i``; ``spec_kw`` are further :class:`TLSSpec` fields. The
    directory is written whole or not at all, like :func:`write_tls_scene`. Returns each scan's truth.
    """
    out = Path(out_dir)
    check_scene_directory(out, overwrite)
    scenes = [TLSScene(TLSSpec(seed=seed + i, n_points=n_points, time=t, z0_m=z, **spec_kw))
              for i, (t, z) in enumerate(zip(times, z0s, strict=True))]
    with staged_directory(out, overwrite) as tmp:
        first_day = datetime.fromtimestamp(scenes[0].t_start, UTC).strftime("%Y-%m-%d")
        write_vectors(scenes[0], tmp, date=first_day)
        write_mosaic(scenes[0], tmp / "mosaic_20m.tif")
        write_geoid(scenes[0], tmp / "geoid_3413.tif")
        write_tide(scenes[0], tmp / "tide.csv", min(s.t_start for s in scenes),
                   max(s.t_start for s in scenes) + 3600)
        truths = [_relocated(write_scan(s, tmp, (fmt,)), tmp, out) for s in scenes]
        write_json(tmp / "truth_series.json", {"scans": [
            {k: t[k] for k in ("scan", "acquisition_time", "z0_m", "z0_surface_m", "n_within_true")}
            for t in truths]})
        if calving:
            _write_text(tmp / "calving.csv", "start,end,type\n" + "".join(
                f"{a},{b},{k}\n" for a, b, k in calving), False)
    return truths
