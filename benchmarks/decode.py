"""The physical floor of a strip's profile: decode the fjord polygon's bounding-box window once.

Usage: python benchmarks/decode.py STRIP FJORD.geojson  → prints {"inner_s", "pixels"} as JSON.
Reads the window as one float32 array with rasterio (no nodata handling, no coordinates).
"""

import json
import sys
import time

import numpy as np
import rasterio
from rasterio.windows import from_bounds


def main(strip: str, fjord: str) -> None:
    xy = np.asarray(json.load(open(fjord))["features"][0]["geometry"]["coordinates"][0], float)
    t0 = time.perf_counter()
    with rasterio.open(strip) as src:
        w = from_bounds(xy[:, 0].min(), xy[:, 1].min(), xy[:, 0].max(), xy[:, 1].max(),
                        transform=src.transform).round_offsets().round_lengths()
        a = src.read(1, window=w)
    print(json.dumps({"inner_s": time.perf_counter() - t0, "pixels": int(a.size)}))


if __name__ == "__main__":
    main(*sys.argv[1:3])
