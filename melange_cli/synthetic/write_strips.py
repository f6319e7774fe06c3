"""Write a synthetic strip scene (:mod:`melange_cli.synthetic.strips`) to a directory, with its truth.

Files written (EPSG:3413 unless stated; a southern scene, ``hemisphere="south"``, is in EPSG:3031
throughout and its BedMachine-like geoid is ``geoid_3031.nc``):

* ``SETSM_..._2m_lsf_seg1_dem.tif`` -- the strip: float32 ellipsoidal heights (m), nodata -9999,
  256 x 256 tiles, DEFLATE + floating-point predictor, written window by window;
* ``mosaic_10m.tif`` (small) or ``mosaic_tile_2m.tif`` (large, 50 km tile) -- the reference;
* ``geoid_egm_like.tif`` (EPSG:4326, 0.02 deg) and ``geoid_3413.nc`` (500 m, BedMachine-like);
* ``tide.csv`` -- hourly ``time,tide_m``;
* ``rock_segments.geojson`` (RFC 7946, lon/lat), ``fjord.geojson``, ``terminus.geojson``
  (EPSG:3413 with a named ``crs`` member);
* ``seaward.txt`` -- ``X,Y`` of a point in the mélange;
* ``truth.json`` -- every value the pipeline should recover.

Command line: ``melange synth strips OUT_DIR --seed 1 --size small``.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable
from datetime import datetime
from pathlib import Path

import numpy as np

from ..io.records import NETCDF_LOCK
from ..versions import package_version
from .staging import check_scene_directory, staged_directory
from .strip_spec import CRS, NODATA
from .strip_truth import StripStats, geoid_nc_name
from .strips import Scene, SceneSpec, make_scene

__all__ = ["write_scene"]

log = logging.getLogger(__name__)

Progress = Callable[[str, float], None]

_NAMED_CRS_3413 = {"type": "name", "properties": {"name": "urn:ogc:def:crs:EPSG::3413"}}
GEOID_TIF = "geoid_egm_like.tif"
GEOID_NC = "geoid_3413.nc"
# the polar stereographic projections as their netCDF grid mappings and PROJ strings
_POLAR = {
    "EPSG:3413": {"latitude_of_projection_origin": 90.0, "standard_parallel": 70.0,
                  "straight_vertical_longitude_from_pole": -45.0,
                  "proj4": "+proj=stere +lat_0=90 +lat_ts=70 +lon_0=-45"},
    "EPSG:3031": {"latitude_of_projection_origin": -90.0, "standard_parallel": -71.0,
                  "straight_vertical_longitude_from_pole": 0.0,
                  "proj4": "+proj=stere +lat_0=-90 +lat_ts=-71 +lon_0=0"},
}


def _named_crs(crs: str) -> dict:
    """A GeoJSON ``crs`` member naming ``crs`` (``EPSG:xxxx``)."""
    if crs == CRS:
        return _NAMED_CRS_3413
    return {"type": "name", "properties": {"name": f"urn:ogc:def:crs:EPSG::{crs.split(':')[-1]}"}}


def _gtiff_profile(grid, block: int, crs: str = CRS) -> dict:
    from rasterio.transform import Affine

    return {
        "driver": "GTiff",
        "dtype": "float32",
        "count": 1,
        "width": grid.width,
        "height": grid.height,
        "crs": crs,
        "transform": Affine(*grid.transform),
        "nodata": NODATA,
        "tiled": True,
        "blockxsize": block,
        "blockysize": block,
        "compress": "deflate",
        "predictor": 3,
        "zlevel": 6,
        "num_threads": "ALL_CPUS",
        "bigtiff": "IF_SAFER",
    }


def _write_strip(scene: Scene, path: Path, progress: Progress | None) -> dict:
    """Write the strip window by window; return the truth that depends on its valid pixels."""
    import rasterio
    from rasterio.features import geometry_mask
    from rasterio.windows import Window
    from rasterio.windows import transform as window_transform

    grid = scene.strip_grid
    block = scene.spec.params.strip_block
    profile = _gtiff_profile(grid, block, scene.crs)
    stats = StripStats(scene)
    windows = grid.windows(block)
    with rasterio.open(path, "w", **profile) as dst:
        dst.update_tags(
            ACQUISITION_TIME=scene.truth["acquisition_time"],
            UNITS="m",
            VERTICAL_DATUM="WGS84 ellipsoid",
            SOURCE="melange_cli.synthetic.strips synthetic scene",
        )
        for i, (r0, r1, c0, c1) in enumerate(windows):
            xs, ys = grid.xs(c0, c1), grid.ys(r0, r1)
            vals, aux = scene.render_strip(xs, ys, (r0, c0))
            win = Window(c0, r0, c1 - c0, r1 - r0)
            if aux["cls"] is not None:
                in_fjord = geometry_mask(
                    [scene.fjord],
                    out_shape=vals.shape,
                    transform=window_transform(win, dst.transform),
                    invert=True,
                )
            else:
                in_fjord = np.zeros(vals.shape, bool)
            stats.add(vals, aux, in_fjord)
            dst.write(vals, 1, window=win)
            if progress:
                progress("strip", (i + 1) / len(windows))
    return stats.result()


def _write_mosaic(scene: Scene, path: Path, progress: Progress | None) -> None:
    """Write the reference mosaic window by window (bounded memory)."""
    import rasterio
    from rasterio.windows import Window

    grid = scene.mosaic_grid
    block = scene.spec.params.mosaic_block
    windows = grid.windows(block)
    with rasterio.open(path, "w", **_gtiff_profile(grid, block, scene.crs)) as dst:
        dst.update_tags(
            UNITS="m",
            VERTICAL_DATUM="WGS84 ellipsoid",
            SOURCE="melange_cli.synthetic.strips synthetic scene (reference mosaic)",
        )
        for i, (r0, r1, c0, c1) in enumerate(windows):
            vals = scene.render_mosaic(grid.xs(c0, c1), grid.ys(r0, r1), (r0, c0))
            dst.write(vals, 1, window=Window(c0, r0, c1 - c0, r1 - r0))
            if progress:
                progress("mosaic", (i + 1) / len(windows))


def _write_geoid_tif(scene: Scene, path: Path) -> None:
    """EGM2008-like geoid grid: EPSG:4326, float32, values at cell centres."""
    import rasterio
    from rasterio.transform import Affine

    g = scene.geoid_lonlat_grid
    vals = scene.geoid_lonlat_values()
    profile = {
        "driver": "GTiff",
        "dtype": "float32",
        "count": 1,
        "width": g.width,
        "height": g.height,
        "crs": "EPSG:4326",
        "transform": Affine(*g.transform),
        "compress": "deflate",
    }
    with rasterio.open(path, "w", **profile) as dst:
        dst.update_tags(UNITS="m", DESCRIPTION="EGM-like geoid undulation above WGS84 (synthetic)")
        dst.write(vals, 1)


def _write_geoid_nc(scene: Scene, path: Path) -> None:
    """BedMachine-like geoid grid: the scene's CRS (EPSG:3413 or EPSG:3031), 500 m, ``x``/``y``
    centres, ``mapping`` WKT."""
    import netCDF4
    from pyproj import CRS as ProjCRS

    g = scene.geoid_xy_grid
    wkt = ProjCRS.from_user_input(scene.crs).to_wkt()
    polar = _POLAR[scene.crs]
    vals = scene.geoid_xy_values()
    with NETCDF_LOCK, netCDF4.Dataset(path, "w", format="NETCDF4") as ds:
        ds.setncatts(
            {
                "Conventions": "CF-1.7",
                "title": "Synthetic BedMachine-like geoid (melange_cli.synthetic.strips)",
                "proj4": polar["proj4"] + " +x_0=0 +y_0=0 +datum=WGS84 +units=m +no_defs",
            }
        )
        ds.createDimension("x", g.width)
        ds.createDimension("y", g.height)
        x = ds.createVariable("x", "f8", ("x",))
        x.setncatts(
            {"units": "m", "standard_name": "projection_x_coordinate", "long_name": "Cartesian x-coordinate"}
        )
        x[:] = g.xs()
        y = ds.createVariable("y", "f8", ("y",))
        y.setncatts(
            {"units": "m", "standard_name": "projection_y_coordinate", "long_name": "Cartesian y-coordinate"}
        )
        y[:] = g.ys()
        mapping = ds.createVariable("mapping", "i4")
        mapping.setncatts(
            {
                "grid_mapping_name": "polar_stereographic",
                "latitude_of_projection_origin": polar["latitude_of_projection_origin"],
                "standard_parallel": polar["standard_parallel"],
                "straight_vertical_longitude_from_pole":
                    polar["straight_vertical_longitude_from_pole"],
                "false_easting": 0.0,
                "false_northing": 0.0,
                "semi_major_axis": 6378137.0,
                "inverse_flattening": 298.257223563,
                "crs_wkt": wkt,
                "spatial_ref": wkt,
                "epsg_code": scene.crs,
            }
        )
        var = ds.createVariable("geoid", "f4", ("y", "x"), zlib=True, complevel=4)
        var.setncatts(
            {
                "units": "m",
                "long_name": "geoid undulation above the WGS84 ellipsoid",
                "grid_mapping": "mapping",
            }
        )
        var[:] = vals


def _write_text(path: Path, text: str) -> None:
    with open(path, "w", encoding="utf-8", newline="\n") as f:
        f.write(text)


def _feature_collection(name: str, features: list[dict], crs: dict | None) -> str:
    fc: dict = {"type": "FeatureCollection", "name": name}
    if crs is not None:
        fc["crs"] = crs
    fc["features"] = features
    return json.dumps(fc, indent=1) + "\n"


def _line(coords: np.ndarray, ndigits: int) -> dict:
    return {
        "type": "LineString",
        "coordinates": [[round(float(a), ndigits), round(float(b), ndigits)] for a, b in coords],
    }


def _write_vectors(scene: Scene, out: Path) -> None:
    from pyproj import Transformer

    to_ll = Transformer.from_crs(scene.crs, "EPSG:4326", always_xy=True)
    named = _named_crs(scene.crs)
    rock = []
    for sid, seg in scene.rock_segments:
        xy = np.asarray(seg.coords)
        lon, lat = to_ll.transform(xy[:, 0], xy[:, 1])
        rock.append(
            {"type": "Feature", "properties": {"id": sid}, "geometry": _line(np.column_stack([lon, lat]), 8)}
        )
    _write_text(out / "rock_segments.geojson", _feature_collection("rock_segments", rock, None))

    ring = [[round(float(a), 2), round(float(b), 2)] for a, b in scene.fjord.exterior.coords]
    fjord = [
        {
            "type": "Feature",
            "properties": {"name": "fjord"},
            "geometry": {"type": "Polygon", "coordinates": [ring]},
        }
    ]
    _write_text(out / "fjord.geojson", _feature_collection("fjord", fjord, named))

    term = [
        {"type": "Feature", "properties": {"date": date}, "geometry": _line(np.asarray(line.coords), 2)}
        for date, line in scene.termini
    ]
    _write_text(out / "terminus.geojson", _feature_collection("terminus", term, named))

    x, y = scene.seaward_xy
    _write_text(out / "seaward.txt", f"{x:.1f},{y:.1f}\n")


def _write_meta(scene: Scene, out: Path) -> str:
    """A SETSM-style ``*_meta.txt`` sidecar: the two images' acquisition times, 60 s apart."""
    from datetime import timedelta

    t = datetime.fromisoformat(scene.truth["acquisition_time"].replace("Z", "+00:00"))
    name = scene.strip_file.replace("_dem.tif", "_meta.txt")
    fmt = "%Y-%m-%dT%H:%M:%S.%fZ"
    lines = [
        "Strip Metadata",
        f"Strip projection (proj4): '{_POLAR[scene.crs]['proj4']} +k=1 +x_0=0 "
        "+y_0=0 +datum=WGS84 +units=m +no_defs'",
        "",
        "Scene Metadata",
        "",
        "scene 1 name=synthetic_P001",
        "Image_1_satID=WV01",
        f"Image_1_Acquisition_time={(t - timedelta(seconds=30)).strftime(fmt)}",
        "Image_2_satID=WV01",
        f"Image_2_Acquisition_time={(t + timedelta(seconds=30)).strftime(fmt)}",
    ]
    _write_text(out / name, "\n".join(lines) + "\n")
    return name


def _write_tide(scene: Scene, path: Path) -> None:
    rows = [f"{t},{v:.3f}" for t, v in zip(scene.tide_times_iso(), scene.tide_m, strict=True)]
    _write_text(path, "time,tide_m\n" + "\n".join(rows) + "\n")


def write_scene(
    spec: SceneSpec, out_dir: str | Path, overwrite: bool = False, *, progress: Progress | None = None
) -> Path:
    """Generate a scene and write it to ``out_dir`` atomically.

    Everything is written to a temporary sibling directory, which is renamed to ``out_dir``
    once complete; a failure leaves nothing behind.

    Parameters
    ----------
    spec : SceneSpec
        The scene definition (seed, size, resolutions, geometry, noise...).
    out_dir : str or Path
        Directory to create. An existing non-empty directory is refused unless ``overwrite``.
    overwrite : bool
        Replace an existing ``out_dir`` (only once the new scene is complete).
    progress : callable, optional
        ``progress(stage, fraction)`` called as the rasters are written (stage "strip",
        "mosaic"), e.g. to drive a progress bar.

    Returns
    -------
    Path
        ``out_dir``.

    Raises
    ------
    MelangeError
        If ``out_dir`` exists (non-empty, without ``overwrite``) or is a file.
    """
    out = Path(out_dir)
    check_scene_directory(out, overwrite)
    t_start = time.perf_counter()
    scene = make_scene(spec)
    with staged_directory(out, overwrite) as tmp:
        timings = {}
        t0 = time.perf_counter()
        stats = _write_strip(scene, tmp / scene.strip_file, progress)
        timings["strip_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        _write_mosaic(scene, tmp / scene.mosaic_file, progress)
        timings["mosaic_s"] = time.perf_counter() - t0
        _write_geoid_tif(scene, tmp / GEOID_TIF)
        geoid_nc = geoid_nc_name(scene.crs)
        _write_geoid_nc(scene, tmp / geoid_nc)
        _write_tide(scene, tmp / "tide.csv")
        meta_name = _write_meta(scene, tmp)
        _write_vectors(scene, tmp)
        truth = dict(scene.truth)
        truth.update(stats)
        truth["files"] = {
            "strip": scene.strip_file,
            "mosaic": scene.mosaic_file,
            "geoid_tif": GEOID_TIF,
            "geoid_nc": geoid_nc,
            "tide": "tide.csv",
            "rock_segments": "rock_segments.geojson",
            "fjord": "fjord.geojson",
            "terminus": "terminus.geojson",
            "seaward": "seaward.txt",
            "meta": meta_name,
        }
        truth["generator"] = {"module": "melange_cli.synthetic.strips", "version": package_version()}
        _write_text(tmp / "truth.json", json.dumps(truth, indent=2) + "\n")
    log.info(
        "scene written to %s in %.1f s (strip %.1f s, mosaic %.1f s)",
        out,
        time.perf_counter() - t_start,
        timings["strip_s"],
        timings["mosaic_s"],
    )
    return out

