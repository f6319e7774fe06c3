"""How well a fjord polygon matches a generated scene's truth (for `termini init`'s checks)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .strips import GLACIER, MELANGE, ROCK, WATER, SceneSpec, make_scene


def fjord_overlap(scene_dir: str | Path, polygon, point_xy: tuple[float, float],
                  radius_m: float, mosaic: str = "mosaic_10m.tif") -> dict[str, float]:
    """Coverage and contamination of ``polygon`` (EPSG:3413) on the scene's mosaic pixels.

    ``coverage``: the fraction of the true water and mélange (pixels with mosaic data, within
    ``radius_m`` of ``point_xy``) inside the polygon; ``on_land``: the fraction of the polygon's
    pixels on rock or glacier (``on_glacier``: on glacier alone).
    """
    import rasterio
    import shapely

    scene_dir = Path(scene_dir)
    truth = json.loads((scene_dir / "truth.json").read_text())
    scene = make_scene(SceneSpec(**truth["spec"]))
    with rasterio.open(scene_dir / mosaic) as src:
        valid = src.read_masks(1).ravel() > 0
        rows, cols = np.indices(src.shape)
        gx, gy = (np.asarray(v) for v in rasterio.transform.xy(src.transform, rows.ravel(),
                                                               cols.ravel()))
    cls = scene.classify(gx, gy, "mosaic")
    near = np.hypot(gx - point_xy[0], gy - point_xy[1]) <= radius_m
    inside = shapely.contains_xy(polygon, gx, gy)
    fjord = np.isin(cls, (WATER, MELANGE)) & valid & near
    return {"coverage": float((inside & fjord).sum() / max(fjord.sum(), 1)),
            "on_land": float((inside & np.isin(cls, (ROCK, GLACIER))).sum() / max(inside.sum(), 1)),
            "on_glacier": float((inside & (cls == GLACIER)).sum() / max(inside.sum(), 1))}
