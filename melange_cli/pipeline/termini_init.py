"""``melange termini init``: a terminus config from a point, the fjord found from a mosaic.

The mosaic is read once around the point, resampled (GDAL's average, in the pipeline CRS) to
cells of ``cell_m``; the geoid is taken off; :func:`melange_cli.science.fjord.find_fjord` finds
the water and mélange connected to the point, the glacier's ice cliff and the seaward end.
The config written names the fjord polygon (GeoJSON, lon/lat), the seaward point, the mosaic,
the geoid and tide given, and ``terminus = "auto"``, ``rock = "auto"``: every strip then finds
its own terminus and stable rock.
"""

from __future__ import annotations

import json
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import MelangeError
from ..geo import crs_for_latitude, to_crs, use_pipeline_crs
from ..io import records
from ..settings import default

log = logging.getLogger("melange_cli")

RADIUS_M = default("radius")  # search radius along the fjord (m)
MIN_CELL_M = 10.0  # the fjord is found on cells at least this large (m)
MAX_CELLS = 4_000_000  # cells read at most; the cell grows to keep within it
SEAWARD_STEP_M = (100.0, 200.0, 400.0, 800.0)  # tried either side of a terminus trace (m)


@dataclass(frozen=True)
class InitOptions:
    """What ``termini init`` is given besides the point (paths, m)."""

    mosaic: str
    geoid: str | None = "EGM2008"
    geoid_height: float | None = None
    tide: str | None = None
    tide_height: float | None = None
    tide_model: str | None = None
    tide_model_name: str | None = None
    radius_m: float = RADIUS_M
    iceberg_max: float = default("profile.iceberg_max")
    cell_m: float | None = None
    crs: str | None = None
    extra: dict = field(default_factory=dict)


@dataclass(frozen=True)
class FoundTerminus:
    """A fjord found around a point: the polygon (pipeline CRS), the seaward point (m), the
    numbers printed, and the grid it was found on (for the figure)."""

    crs: str
    polygon: object
    seaward: tuple[float, float]
    point: tuple[float, float]
    summary: dict
    heights: object  # io.rasters.Grid of heights above sea level (m)
    found: object  # science.fjord.FoundFjord


def _read_heights(mosaic: str, point: tuple[float, float], half_m: float, cell_m: float | None,
                  crs: str):
    """The mosaic around ``point`` (±``half_m``) on cells of ``cell_m`` in ``crs`` (m), nodata
    NaN, as a Grid; the cell defaults to the mosaic's pixel, at least :data:`MIN_CELL_M`."""
    from rasterio.enums import Resampling
    from rasterio.transform import from_origin
    from rasterio.vrt import WarpedVRT

    from ..io.rasters import Grid, open_raster, raster_bounds

    with open_raster(mosaic, "mosaic") as src:
        native = abs(src.transform.a) if not src.crs.is_geographic else 30.0
        cell = float(cell_m or max(native, MIN_CELL_M))
        cell = max(cell, 2 * half_m / math.sqrt(MAX_CELLS))
        b = raster_bounds(src, crs)
        x, y = point
        if not (b[0] <= x <= b[2] and b[1] <= y <= b[3]):
            raise MelangeError(f"the point lies outside the mosaic (x {b[0]:.0f}..{b[2]:.0f}, "
                               f"y {b[1]:.0f}..{b[3]:.0f} in {crs})", mosaic)
        x0 = max(b[0], x - half_m)
        y1 = min(b[3], y + half_m)
        nx = int(math.ceil((min(b[2], x + half_m) - x0) / cell))
        ny = int(math.ceil((y1 - max(b[1], y - half_m)) / cell))
        transform = from_origin(x0, y1, cell, cell)
        with WarpedVRT(src, crs=crs, transform=transform, width=nx, height=ny,
                       resampling=Resampling.average, src_nodata=src.nodata,
                       nodata=np.nan, dtype="float32") as vrt:
            values = vrt.read(1).astype(float)
    values[~np.isfinite(values)] = np.nan
    return Grid(values, x0, y1, cell, cell, crs)


def find_terminus(lon: float, lat: float, opts: InitOptions) -> FoundTerminus:
    """The fjord around the point ``lon``, ``lat`` (degrees) found from ``opts.mosaic``."""
    from ..science.fjord import find_fjord, mask_polygon
    from .corrections import geoid_grid

    crs = opts.crs or crs_for_latitude(lat)
    with use_pipeline_crs(crs):
        px, py = (float(v) for v in to_crs(lon, lat, "EPSG:4326", crs))
        half = opts.radius_m + 1000.0
        grid = _read_heights(opts.mosaic, (px, py), half, opts.cell_m, crs)
        node, _ = geoid_grid(grid.bounds, opts.geoid, opts.geoid_height)
        xs, ys = grid.centres()
        heights = grid.values - node.bilinear_lattice(xs, ys)
        row = int((grid.y0 - py) // grid.dy)
        col = int((px - grid.x0) // grid.dx)
        found = find_fjord(heights, grid.dx, (row, col), opts.iceberg_max, opts.radius_m)
        polygon = mask_polygon(found.polygon_mask, grid.transform(), simplify_m=grid.dx)
        sr, sc = found.seaward_rc
        seaward = (float(xs[sc]), float(ys[sr]))
    from ..io.rasters import Grid

    summary = {"crs": crs, "point_xy": [round(px, 1), round(py, 1)],
               "seaward_xy": [round(seaward[0], 1), round(seaward[1], 1)],
               "area_km2": round(found.area_m2 / 1e6, 3),
               "mean_width_m": round(found.mean_width_m, 0),
               "length_m": round(found.length_m, 0),
               "distance_to_ice_cliff_m": round(found.cliff_distance_m, 0),
               "ice_cliff_length_m": round(found.cliff_length_m, 0),
               "confidence": round(found.confidence, 2), "cell_m": grid.dx}
    return FoundTerminus(crs, polygon, seaward, (px, py), summary,
                         Grid(heights, grid.x0, grid.y0, grid.dx, grid.dy, crs), found)


def point_from_trace(trace_path: str, glacier_id: str, opts: InitOptions) -> tuple[float, float]:
    """A point (lon, lat) just seaward of glacier ``glacier_id``'s trace in a terminus-trace file
    (e.g. MEaSUREs NSIDC-0642): its newest trace's midpoint, stepped along the normal to the side
    where the mosaic (less the geoid) lies within ``iceberg_max`` of sea level."""
    from ..io.vectors import read_features

    features = read_features(trace_path, "terminus-trace file")
    fields = {k for f in features for k in f.properties}
    id_field = next((k for k in fields if k.lower().replace("_", "") in ("glacierid", "glacid",
                                                                         "id")), None)
    if id_field is None:
        raise MelangeError(f"no glacier id field (GlacierID, glacier_id or id) among "
                           f"{', '.join(sorted(fields)) or 'no fields'}", trace_path)
    mine = [f for f in features if str(f.properties.get(id_field)).strip() == str(glacier_id)]
    if not mine:
        ids = sorted({str(f.properties.get(id_field)) for f in features})
        raise MelangeError(f"no trace with {id_field} = {glacier_id} (ids: "
                           f"{', '.join(ids[:10])}{' ...' if len(ids) > 10 else ''})", trace_path)
    date_field = next((k for k in fields if "date" in k.lower()), None)
    trace = max(mine, key=lambda f: str(f.properties.get(date_field, ""))).geometry
    line = max(getattr(trace, "geoms", [trace]), key=lambda g: g.length)
    mid = line.interpolate(0.5, normalized=True)
    a = line.interpolate(max(0.0, line.project(mid) - 50.0))
    b = line.interpolate(min(line.length, line.project(mid) + 50.0))
    t = np.array([b.x - a.x, b.y - a.y])
    normal = np.array([-t[1], t[0]]) / (np.hypot(*t) or 1.0)
    from ..geo import pipeline_crs

    crs = pipeline_crs()
    candidates = [(mid.x + s * d * normal[0], mid.y + s * d * normal[1])
                  for d in SEAWARD_STEP_M for s in (1, -1)]
    lon, lat = to_crs(np.array([c[0] for c in candidates]), np.array([c[1] for c in candidates]),
                      crs, "EPSG:4326")
    heights = _heights_at(np.asarray(lon), np.asarray(lat), opts)
    for k, h in enumerate(heights):
        if np.isfinite(h) and opts.iceberg_max >= h >= -10.0:
            return float(lon[k]), float(lat[k])
    raise MelangeError(f"no water or mélange within {SEAWARD_STEP_M[-1]:g} m either side of "
                       f"glacier {glacier_id}'s trace in the mosaic", trace_path)


def _heights_at(lon: np.ndarray, lat: np.ndarray, opts: InitOptions) -> np.ndarray:
    """Mosaic less geoid (m) at points given in lon/lat."""
    from ..io.rasters import TiledSampler, open_raster
    from .corrections import geoid_grid

    crs = opts.crs or crs_for_latitude(float(np.mean(lat)))
    with use_pipeline_crs(crs):
        x, y = to_crs(lon, lat, "EPSG:4326", crs)
        with open_raster(opts.mosaic, "mosaic") as src:
            z = TiledSampler(src, crs=crs).sample(x, y)
        pad = 500.0
        node, _ = geoid_grid((x.min() - pad, y.min() - pad, x.max() + pad, y.max() + pad),
                             opts.geoid, opts.geoid_height)
        return z - node.bilinear(x, y)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(float(v)) if isinstance(v, float) else str(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return json.dumps(str(v), ensure_ascii=False)


def config_text(terminus_id: str, name: str, found: FoundTerminus, opts: InitOptions,
                fjord_file: str) -> str:
    """The terminus config (TOML) written for a found fjord."""
    from ..urls import is_url

    def path(p: str) -> str:
        return p if is_url(p) or not Path(p).exists() else str(Path(p).resolve())

    s = found.summary
    keys: dict = {"id": terminus_id, "name": name, "fjord": fjord_file,
                  "seaward": [round(found.seaward[0], 1), round(found.seaward[1], 1)],
                  "rock": "auto", "terminus": "auto", "mosaic": [path(opts.mosaic)]}
    if opts.geoid is not None:
        keys["geoid"] = path(opts.geoid)
    else:
        keys["geoid_height"] = float(opts.geoid_height)
    if opts.tide_model:
        keys["tide_model"], keys["tide_model_name"] = path(opts.tide_model), opts.tide_model_name
    elif opts.tide:
        keys["tide"] = path(opts.tide)
    else:
        keys["tide_height"] = float(opts.tide_height or 0.0)
    keys.update(opts.extra)
    head = [f"# Terminus config written by `melange termini init` from a point; the fjord found "
            f"from the mosaic ({s['crs']}, {s['cell_m']:g} m cells):",
            f"# area {s['area_km2']:g} km2, mean width {s['mean_width_m']:g} m, ice cliff "
            f"{s['distance_to_ice_cliff_m']:g} m from the point along the fjord, confidence "
            f"{s['confidence']:g}. Check the fjord polygon before a campaign."]
    if found.crs != "EPSG:3413":
        keys["crs"] = found.crs
    body = [f"{k} = {_toml_value(v)}" for k, v in keys.items() if not isinstance(v, dict)]
    for table, entries in ((k, v) for k, v in keys.items() if isinstance(v, dict)):
        body += ["", f"[{table}]", *(f"{k} = {_toml_value(v)}" for k, v in entries.items())]
    return "\n".join(head + body) + "\n"


def fjord_geojson(polygon, crs: str, properties: dict) -> dict:
    """The polygon as an RFC 7946 GeoJSON FeatureCollection (lon/lat)."""
    import shapely

    from ..geo import geometry_to_crs

    lonlat = shapely.set_precision(geometry_to_crs(polygon, "EPSG:4326", crs), 1e-7)
    return {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": properties,
         "geometry": json.loads(shapely.to_geojson(lonlat))}]}


def write_terminus(terminus_id: str, name: str, found: FoundTerminus, opts: InitOptions,
                   out_dir: str | Path, overwrite: bool = False, plot: str | None = None) -> dict:
    """Write ``DIR/ID.toml`` and ``DIR/ID_fjord.geojson`` (and ``plot``), all or none; return
    the summary with the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = {"toml": str(out / f"{terminus_id}.toml"),
             "fjord": str(out / f"{terminus_id}_fjord.geojson")}
    if plot:
        from ..io.figures import figure_format

        fmt = figure_format(plot, "--plot")
        files["--plot"] = plot
    outputs = records.OutputSet(files, [opts.mosaic], overwrite)
    with outputs as tmp:
        Path(tmp["toml"]).write_text(config_text(terminus_id, name, found, opts,
                                                 Path(files["fjord"]).name))
        props = {"id": terminus_id, "name": name, **found.summary}
        records.write_json(tmp["fjord"], fjord_geojson(found.polygon, found.crs, props),
                           atomic=False)
        if plot:
            from ..io.figures import plot_found_fjord

            plot_found_fjord(tmp["--plot"], found, f"{name} ({terminus_id})", fmt)
    return {"id": terminus_id, "name": name, **found.summary, "config": files["toml"],
            "fjord": files["fjord"]}
