"""NAIVE BASELINE — the "plain" way to do register + profile, for benchmarks only.

This is deliberately *not* how ``melange`` works. It is what one would write first with the usual
libraries, and it exists only so that ``bench_pipeline.py`` can compare time and memory against
the pipeline on the same inputs:

* the WHOLE strip and the WHOLE mosaic tile are read into memory (``src.read(1)``);
* rock-segment samples: bilinear ``scipy.ndimage.map_coordinates`` on the in-memory arrays;
* geoid: every fjord pixel is transformed to lon/lat with pyproj and interpolated with
  ``scipy.interpolate.RegularGridInterpolator`` on the geoid GeoTIFF;
* fjord and seaward masks: ``shapely.contains_xy`` on every valid pixel centre;
* distances: ``shapely.distance(shapely.points(x, y), terminus_line)`` for every seaward pixel;
* histogram: ``np.histogram2d``; mode profile; Z0 = max Z(x) over distance bins starting
  within 200 m (same rule as ``melange profile --z0-stat max``).

It follows the same science as the pipeline (offset = mean of mosaic − strip over segments with
>= 30 valid pairs and >= 20 % of their samples valid; corrected = strip + offset − N − tide;
icebergs > 30 m and elevations < −10 m dropped; min 5 points per distance bin), so its Z0 must
equal the pipeline's.

Usage::

    python benchmarks/plain.py SCENE_DIR [--dx 50] [--dz 0.5] [--json OUT.json] [--hist OUT.npz]

Prints (and writes with ``--json``) offset, geoid mean, tide, Z0, n_points and per-stage times.
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import re
import sys
import time
from datetime import UTC, datetime

import numpy as np

CRS = "EPSG:3413"
ICEBERG_MAX_M = 30.0
Z_MIN_M = -10.0
Z0_WITHIN_M = 200.0
MIN_COUNT = 5
MIN_SAMPLES = 30
MIN_VALID_FRACTION = 0.2


class Stages:
    """Wall time of each stage (s)."""

    def __init__(self):
        self.t = time.perf_counter()
        self.times: dict[str, float] = {}

    def done(self, name: str) -> None:
        now = time.perf_counter()
        self.times[name] = round(now - self.t, 3)
        self.t = now


def read_whole(path: str):
    """The whole band 1 as float32 with NaN for nodata, plus the dataset's transform and CRS."""
    import rasterio

    with rasterio.open(path) as src:
        a = src.read(1)  # the whole raster, no windows
        if src.nodata is not None:
            a[a == src.nodata] = np.nan
        return a, src.transform, src.crs.to_string()


def features(path: str) -> tuple[list, str]:
    """(list of (shapely geometry, properties), CRS string) of a GeoJSON file."""
    from shapely.geometry import shape

    with open(path) as f:
        fc = json.load(f)
    crs = fc.get("crs", {}).get("properties", {}).get("name", "EPSG:4326")
    return [(shape(ft["geometry"]), ft.get("properties") or {}) for ft in fc["features"]], crs


def to_3413(geom, crs: str):
    import shapely
    from pyproj import CRS as PCRS
    from pyproj import Transformer

    if PCRS.from_user_input(crs) == PCRS.from_user_input(CRS):
        return geom
    tr = Transformer.from_crs(crs, CRS, always_xy=True)
    return shapely.transform(geom, lambda xy: np.column_stack(tr.transform(xy[:, 0], xy[:, 1])))


def acquisition_time(strip: str) -> float:
    """Mean of the image acquisition times in the SETSM *_meta.txt beside the strip (POSIX s)."""
    meta = strip.replace("_dem.tif", "_meta.txt")
    with open(meta) as f:
        stamps = re.findall(r"Acquisition_time=(\S+)", f.read())
    secs = [datetime.fromisoformat(s.replace("Z", "+00:00")).timestamp() for s in stamps]
    return float(np.mean(secs))


def bilinear(arr: np.ndarray, transform, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear samples of an in-memory array at map coordinates (NaN outside / next to NaN)."""
    from scipy.ndimage import map_coordinates

    col = (x - transform.c) / transform.a - 0.5
    row = (y - transform.f) / transform.e - 0.5
    return map_coordinates(arr, [row, col], order=1, mode="constant", cval=np.nan,
                           output=np.float64)


def run(scene: str, dx: float = 50.0, dz: float = 0.5) -> dict:
    import pandas as pd
    import shapely
    from pyproj import Transformer
    from scipy.interpolate import RegularGridInterpolator
    from shapely.ops import split

    st = Stages()
    strip = glob.glob(os.path.join(scene, "SETSM_*_dem.tif"))[0]
    mosaic = os.path.join(scene, "mosaic_tile_2m.tif")
    if not os.path.exists(mosaic):
        mosaic = os.path.join(scene, "mosaic_10m.tif")

    # ---- read everything -------------------------------------------------------------------
    s_arr, s_tr, s_crs = read_whole(strip)
    st.done("read_strip")
    m_arr, m_tr, m_crs = read_whole(mosaic)
    st.done("read_mosaic")
    assert s_crs == CRS and m_crs == CRS, "plain baseline assumes EPSG:3413 rasters"

    # ---- offset on rock segments ------------------------------------------------------------
    rock, rock_crs = features(os.path.join(scene, "rock_segments.geojson"))
    spacing = abs(s_tr.a)
    diffs, ns = [], []
    for geom, _ in rock:  # a handful of segments; the pixels are vectorised
        line = to_3413(geom, rock_crs)
        n = max(int(np.floor(line.length / spacing)) + 1, 2)
        xy = shapely.get_coordinates(shapely.line_interpolate_point(line, np.linspace(0, line.length, n)))
        d = bilinear(m_arr, m_tr, xy[:, 0], xy[:, 1]) - bilinear(s_arr, s_tr, xy[:, 0], xy[:, 1])
        d = d[np.isfinite(d)]
        if d.size >= MIN_SAMPLES and d.size >= MIN_VALID_FRACTION * n:
            diffs.append(d)
        ns.append(int(d.size))
    offset = float(np.mean(np.concatenate(diffs)))
    st.done("offset")

    # ---- tide -------------------------------------------------------------------------------
    when = acquisition_time(strip)
    tide_df = pd.read_csv(os.path.join(scene, "tide.csv"))
    epoch = pd.Timestamp("1970-01-01", tz="UTC")
    tsec = (pd.to_datetime(tide_df["time"], utc=True) - epoch).dt.total_seconds().to_numpy()
    tide = float(np.interp(when, tsec, tide_df["tide_m"].to_numpy(float)))

    # ---- fjord pixels: every valid pixel centre tested against the polygon --------------------
    fjord_feats, fjord_crs = features(os.path.join(scene, "fjord.geojson"))
    fjord = to_3413(fjord_feats[0][0], fjord_crs)
    rows, cols = np.nonzero(np.isfinite(s_arr))
    x = s_tr.c + (cols + 0.5) * s_tr.a
    y = s_tr.f + (rows + 0.5) * s_tr.e
    inside = shapely.contains_xy(fjord, x, y)
    x, y = x[inside], y[inside]
    z_raw = s_arr[rows[inside], cols[inside]].astype(np.float64)
    del rows, cols, inside
    st.done("fjord_mask")

    # ---- geoid at every fjord pixel -----------------------------------------------------------
    g_arr, g_tr, g_crs = read_whole(os.path.join(scene, "geoid_egm_like.tif"))
    lons = g_tr.c + (np.arange(g_arr.shape[1]) + 0.5) * g_tr.a
    lats = g_tr.f + (np.arange(g_arr.shape[0]) + 0.5) * g_tr.e
    order = np.argsort(lats)
    interp = RegularGridInterpolator((lats[order], lons), g_arr[order].astype(np.float64),
                                     method="linear", bounds_error=False, fill_value=np.nan)
    lon, lat = Transformer.from_crs(CRS, g_crs, always_xy=True).transform(x, y)
    geoid = interp(np.column_stack([lat, lon]))
    del lon, lat
    st.done("geoid")

    corrected = z_raw + offset - geoid - tide
    # sea-level check: peak of the 0.25 m histogram over the fjord
    h, e = np.histogram(corrected[np.isfinite(corrected)], bins=np.arange(-20.0, 60.0 + 0.125, 0.25))
    sea_level_peak = float(e[np.argmax(h)] + 0.125)
    geoid_mean = float(np.mean(geoid))
    n_fjord = int(corrected.size)
    st.done("sea_level")

    # ---- seaward side of the terminus ----------------------------------------------------------
    term, term_crs = features(os.path.join(scene, "terminus.geojson"))
    cands = [(to_3413(g, term_crs), p) for g, p in term]
    cands = [(g, p) for g, p in cands if g.intersects(fjord)]
    gaps = [abs(datetime.fromisoformat(str(p["date"])).replace(tzinfo=UTC).timestamp() - when)
            if p.get("date") else np.inf for _, p in cands]
    line = cands[int(np.argmin(gaps))][0]
    pieces = [g for g in split(fjord, line).geoms if g.area > 0]
    if len(pieces) < 2:  # terminus short of the walls: extend both ends by 1 km
        c = shapely.get_coordinates(line)
        d0, d1 = c[0] - c[1], c[-1] - c[-2]
        c = np.vstack([c[0] + d0 / np.hypot(*d0) * 1000, c, c[-1] + d1 / np.hypot(*d1) * 1000])
        line = shapely.LineString(c)
        pieces = [g for g in split(fjord, line).geoms if g.area > 0]
    seaward_xy = np.loadtxt(os.path.join(scene, "seaward.txt"), delimiter=",")
    pt = shapely.Point(seaward_xy)
    region = next(g for g in pieces if g.buffer(1e-6).contains(pt))
    term_inside = shapely.intersection(line, fjord)
    sea = shapely.contains_xy(region, x, y)
    xs, ys, zs = x[sea], y[sea], corrected[sea]
    del x, y, sea
    st.done("seaward_mask")

    # ---- distance of every seaward pixel to the terminus --------------------------------------
    pts = shapely.points(xs, ys)
    dist = shapely.distance(pts, term_inside)
    del pts
    st.done("distance")

    # ---- histogram, mode profile, Z0 ---------------------------------------------------------
    keep = np.isfinite(zs) & (zs <= ICEBERG_MAX_M) & (zs >= Z_MIN_M)
    dist, zs = dist[keep], zs[keep]
    x_edges = np.arange(0.0, dist.max() + dx, dx)
    z_edges = np.arange(Z_MIN_M, ICEBERG_MAX_M + dz / 2, dz)
    hist, _, _ = np.histogram2d(dist, zs, bins=[x_edges, z_edges])
    counts = hist.sum(axis=1)
    centres = 0.5 * (z_edges[:-1] + z_edges[1:])
    prof = np.where(counts >= MIN_COUNT, centres[np.argmax(hist, axis=1)], np.nan)
    near = x_edges[:-1] < Z0_WITHIN_M
    z0 = float(np.nanmax(prof[near]))
    st.done("histogram_z0")

    return {
        "offset_m": offset, "segment_samples": ns, "tide_m": tide, "geoid_m": geoid_mean,
        "n_fjord_pixels": n_fjord, "sea_level_peak_m": sea_level_peak, "z0_m": z0,
        "n_points": int(dist.size), "dx_m": dx, "dz_m": dz, "stages_s": st.times,
        "_hist": hist, "_x_edges": x_edges, "_z_edges": z_edges, "_profile": prof,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene")
    ap.add_argument("--dx", type=float, default=50.0)
    ap.add_argument("--dz", type=float, default=0.5)
    ap.add_argument("--json", help="write the result record here")
    ap.add_argument("--hist", help="write histogram, edges and mode profile here (.npz)")
    a = ap.parse_args(argv)
    res = run(a.scene, a.dx, a.dz)
    if a.hist:
        np.savez(a.hist, density=res["_hist"], x_edges=res["_x_edges"], z_edges=res["_z_edges"],
                 mode_profile=res["_profile"])
    rec = {k: v for k, v in res.items() if not k.startswith("_")}
    text = json.dumps(rec, indent=1)
    if a.json:
        with open(a.json, "w") as f:
            f.write(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
