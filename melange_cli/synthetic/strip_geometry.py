"""The geometry of a strip scene, built in fjord coordinates: the frame, the dated terminus lines, the
fjord polygon, the strip footprint, the rock segments, the mélange region where bergs go, the
seaward point and the raster and geoid grids.
"""

from __future__ import annotations

import math
from datetime import timedelta
from functools import partial

import numpy as np
from shapely.geometry import LineString, Polygon

from ..errors import MelangeError
from .frames import FjordFrame, LonLatGrid, RasterGrid, latitude_polynomial
from .strip_scene import Scene, front_u, terminus_u_at
from .strip_spec import HEMISPHERES, SceneSpec, SizeParams, component_rng, parse_time
from .surface_params import melange_length, shore_half_width, widest_half_width


def fjord_frame(spec: SceneSpec) -> FjordFrame:
    """The fjord coordinates: origin at the hemisphere's terminus centre, axis at ``fjord_angle_deg``,
    centreline curvature ``curvature_per_km`` (converted to 1/m)."""
    x0, y0 = HEMISPHERES[spec.hemisphere][1]
    return FjordFrame(x0, y0, math.radians(spec.fjord_angle_deg), spec.curvature_per_km / 1000.0)


def terminus_lines(
    spec: SceneSpec, frame: FjordFrame, pars: dict
) -> tuple[np.ndarray, np.ndarray, list[tuple[str, LineString]]]:
    """The true terminus and the lines 61 days before and after, 7 vertices spanning beyond the shores.

    Returns
    -------
    terminus_xy : ndarray
        (7, 2) vertices (m, the scene's CRS, rounded to 0.01 m) of the true terminus.
    terminus_uv : ndarray
        (7, 2) fjord coordinates (m) of those vertices.
    termini : list of (str, LineString)
        (date, line) of the three dates, the true terminus first.
    """
    t = pars["terminus"]
    bow = t["bow_m"]
    tan_obl = math.tan(math.radians(spec.terminus_obliquity_deg))
    w_max = widest_half_width(pars["shore"])
    v_t = np.linspace(-(w_max + 40.0), w_max + 40.0, 7)

    def terminus_u(shift: float, bow_m: float) -> np.ndarray:
        return shift + tan_obl * v_t + bow_m * (1.0 - (v_t / v_t[-1]) ** 2)

    def to_line(uu: np.ndarray) -> np.ndarray:
        x, y = frame.to_xy(uu, v_t)
        return np.round(np.column_stack([x, y]), 2)

    terminus_xy = to_line(terminus_u(0.0, bow))
    terminus_uv = np.column_stack(frame.to_uv(terminus_xy[:, 0], terminus_xy[:, 1]))
    acq = parse_time(spec.acquisition)
    termini = [
        (acq.strftime("%Y-%m-%d"), LineString(terminus_xy)),
        (
            (acq - timedelta(days=61)).strftime("%Y-%m-%d"),
            LineString(to_line(terminus_u(t["displacement_before_m"], 0.7 * bow))),
        ),
        (
            (acq + timedelta(days=61)).strftime("%Y-%m-%d"),
            LineString(to_line(terminus_u(t["displacement_after_m"], 1.3 * bow))),
        ),
    ]
    return terminus_xy, terminus_uv, termini


def fjord_u_range(sp: SizeParams, pars: dict) -> tuple[float, float]:
    """Along-fjord extent (m) of the fjord polygon: over the glacier to past the open water."""
    return -sp.glacier_reach_m, pars["front"]["u_m"] + sp.open_water_m


def fjord_polygon(sp: SizeParams, frame: FjordFrame, pars: dict) -> Polygon:
    """The fjord polygon: 25 m inside the shores, vertices every ~50 m along the fjord (rounded to
    0.01 m)."""
    u_lo, u_hi = fjord_u_range(sp, pars)
    inset = 25.0
    uu = np.linspace(u_lo, u_hi, int((u_hi - u_lo) / 50.0) + 1)
    wv = shore_half_width(pars["shore"], uu) - inset
    ring_u = np.concatenate([uu, uu[::-1]])
    ring_v = np.concatenate([wv, -wv[::-1]])
    fx, fy = frame.to_xy(ring_u, ring_v)
    return Polygon(np.round(np.column_stack([fx, fy]), 2))


def footprint_params(sp: SizeParams, pars: dict) -> dict:
    """The strip footprint in fjord coordinates (m): ``u_min_m``, ``u_max_m``, ``v_max_m`` (beyond the
    widest shore by the rock band) and ``cut_m`` (the legs of its cut corner)."""
    u_lo, u_hi = fjord_u_range(sp, pars)
    fp = {
        "u_min_m": u_lo - 100.0,
        "u_max_m": u_hi + 60.0,
        "v_max_m": widest_half_width(pars["shore"]) + sp.rock_band_m,
        "cut_m": list(sp.cut_m),
    }
    if sp.cut_m[1] > sp.rock_band_m - 60.0:
        raise MelangeError("footprint cut reaches the fjord")  # pragma: no cover
    return fp


def footprint_polygon(frame: FjordFrame, fp: dict) -> Polygon:
    """The footprint's boundary (counter-clockwise in u, v), densified for curved fjords."""
    lc, hc = fp["cut_m"]
    n_side = 200
    side_u = np.linspace(fp["u_min_m"], fp["u_max_m"] - lc, n_side)
    top_u = np.linspace(fp["u_max_m"], fp["u_min_m"], n_side)
    bu = np.concatenate([side_u, [fp["u_max_m"]], top_u, [fp["u_min_m"]]])
    bv = np.concatenate(
        [
            np.full(n_side, -fp["v_max_m"]),
            [-fp["v_max_m"] + hc],
            np.full(n_side, fp["v_max_m"]),
            [-fp["v_max_m"]],
        ]
    )
    bx, by = frame.to_xy(bu, bv)
    return Polygon(np.column_stack([bx, by]))


def rock_segments(spec: SceneSpec, frame: FjordFrame, shore: dict, fp: dict) -> list[tuple[str, LineString]]:
    """Rock segments on both walls (the ``"rock-segments"`` stream), one per slot along the footprint.

    Returns ``(id, line)`` pairs, ids ``seg1``, ``seg2``, ...; lines in the scene's CRS (m).
    """
    sp = spec.params
    r_seg = component_rng(spec.seed, "rock-segments")
    lc = fp["cut_m"][0]
    n_pos = (sp.segment_count + 1) // 2
    segs: list[tuple[str, LineString]] = []
    seg_ranges = {
        +1: (fp["u_min_m"] + 150.0, fp["u_max_m"] - 150.0),
        -1: (fp["u_min_m"] + 150.0, fp["u_max_m"] - lc - 150.0),
    }
    k = 0
    for side, count in ((+1, n_pos), (-1, sp.segment_count - n_pos)):
        lo, hi = seg_ranges[side]
        slot = (hi - lo) / count
        for j in range(count):
            length = min(float(r_seg.uniform(*sp.segment_length_m)), slot - 60.0)
            start = lo + j * slot + float(r_seg.uniform(0.0, slot - length))
            su = np.linspace(start, start + length, 3)
            dist = float(r_seg.uniform(*sp.segment_shore_distance_m))
            sv = side * (shore_half_width(shore, su) + dist + r_seg.uniform(-10.0, 10.0, 3))
            sx, sy = frame.to_xy(su, sv)
            k += 1
            segs.append((f"seg{k}", LineString(np.column_stack([sx, sy]))))
    return segs


def melange_region(pars: dict, terminus_uv: np.ndarray) -> dict:
    """The mélange as :func:`~melange_cli.synthetic.features.sample_in_melange` samples it: a (u, v)
    box (m) and the terminus, front and shore curves bounding it."""
    front = pars["front"]
    return {
        "u_lo": float(terminus_uv[:, 0].min()),
        "u_hi": front["u_m"] + front["amp_m"],
        "half": widest_half_width(pars["shore"]),
        "ut": partial(terminus_u_at, terminus_uv),
        "front": partial(front_u, front),
        "w": partial(shore_half_width, pars["shore"]),
    }


def seaward_point(frame: FjordFrame, pars: dict, terminus_uv: np.ndarray) -> tuple[float, float]:
    """The mélange midpoint on the centreline (m, the scene's CRS, rounded to 0.1 m)."""
    sx, sy = frame.to_xy(float(terminus_u_at(terminus_uv, 0.0)) + 0.5 * melange_length(pars), 0.0)
    return (round(float(sx), 1), round(float(sy), 1))


def fjord_u_limits(frame: FjordFrame) -> list[float]:
    """u range (m) of the fjord and glacier in the plane (beyond it: rock), short of the ring of arcs
    of a curved fjord."""
    u_lim = [-30000.0, 60000.0]
    if frame.curvature != 0.0:
        ring = 0.9 * math.pi / abs(frame.curvature)
        u_lim = [max(u_lim[0], -ring), min(u_lim[1], ring)]
    return u_lim


def strip_grid_over(spec: SceneSpec, footprint: Polygon) -> RasterGrid:
    """The strip's grid: the footprint's bounding box at ``strip_resolution_m``."""
    return RasterGrid.around(footprint.bounds, spec.strip_resolution_m)


def mosaic_grid_around(spec: SceneSpec, strip_grid: RasterGrid) -> RasterGrid:
    """The mosaic's grid: a tile (km-aligned, ``mosaic_tile_m`` wide) centred on the strip, or the
    strip's box with ``mosaic_margin_m``; it must cover the strip with a 1 km margin."""
    sp = spec.params
    mres = spec.mosaic_res
    sb = strip_grid.bounds
    if sp.mosaic_tile_m:
        cx, cy = 0.5 * (sb[0] + sb[2]), 0.5 * (sb[1] + sb[3])
        half_t = 0.5 * sp.mosaic_tile_m
        left = round((cx - half_t) / 1000.0) * 1000.0
        bottom = round((cy - half_t) / 1000.0) * 1000.0
        n_px = int(round(sp.mosaic_tile_m / mres))
        mosaic_grid = RasterGrid(left, bottom + sp.mosaic_tile_m, mres, n_px, n_px)
    else:
        mm = sp.mosaic_margin_m
        mosaic_grid = RasterGrid.around((sb[0] - mm, sb[1] - mm, sb[2] + mm, sb[3] + mm), mres)
    mb = mosaic_grid.bounds
    if not (
        mb[0] <= sb[0] - 1000 and mb[1] <= sb[1] - 1000 and mb[2] >= sb[2] + 1000 and mb[3] >= sb[3] + 1000
    ):
        raise MelangeError("the mosaic does not cover the strip with a 1 km margin")
    return mosaic_grid


def latitude_fit_over(grid: RasterGrid, crs: str) -> np.ndarray:
    """The lat(rho) polynomial (:func:`~melange_cli.synthetic.frames.latitude_polynomial`) over
    ``grid`` with a 10 km margin."""
    mb = grid.bounds
    corners = np.array([[mb[0], mb[1]], [mb[0], mb[3]], [mb[2], mb[1]], [mb[2], mb[3]]])
    rho_c = np.hypot(corners[:, 0], corners[:, 1])
    return latitude_polynomial(rho_c.min() - 10000.0, rho_c.max() + 10000.0, crs)


def geoid_xy_grid_over(grid: RasterGrid) -> RasterGrid:
    """The projected geoid grid: 500 m cells over ``grid`` with a 1 km margin."""
    mb = grid.bounds
    return RasterGrid.around((mb[0] - 1000, mb[1] - 1000, mb[2] + 1000, mb[3] + 1000), 500.0)


def attach_geoid_lonlat(scene: Scene) -> None:
    """Fix the geoid model's reference (the terminus centre's lon/lat rounded to 0.01 degrees) and
    its EPSG:4326 grid (0.02 degree cells over the mosaic, 4 cells of margin) on ``scene``, in place.

    Raises MelangeError if the projected geoid grid leaves 30-50 m.
    """
    geoid = scene.pars["geoid"]
    frame = scene.frame
    lon_t, lat_t = scene.lonlat(np.array(frame.x0), np.array(frame.y0))
    geoid["lon_ref"] = round(float(lon_t), 2)
    geoid["lat_ref"] = round(float(lat_t), 2)
    mb = scene.mosaic_grid.bounds
    ex = np.linspace(mb[0], mb[2], 65)
    ey = np.linspace(mb[1], mb[3], 65)
    edge_x = np.concatenate([ex, ex, np.full(65, mb[0]), np.full(65, mb[2])])
    edge_y = np.concatenate([np.full(65, mb[1]), np.full(65, mb[3]), ey, ey])
    elon, elat = scene.lonlat(edge_x, edge_y)
    cell, margin = 0.02, 4
    lon_min = math.floor(elon.min() / cell) * cell - margin * cell
    lat_max = math.ceil(elat.max() / cell) * cell + margin * cell
    nlon = int(round((math.ceil(elon.max() / cell) * cell + margin * cell - lon_min) / cell))
    nlat = int(round((lat_max - (math.floor(elat.min() / cell) * cell - margin * cell)) / cell))
    scene.geoid_lonlat_grid = LonLatGrid(round(lon_min, 6), round(lat_max, 6), cell, nlon, nlat)
    gvals = scene.geoid_xy_values()
    if gvals.min() < 30.0 or gvals.max() > 50.0:
        raise MelangeError("geoid outside 30-50 m")  # pragma: no cover
