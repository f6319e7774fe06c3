"""Where the time goes: cProfile of ``steps.run_register`` and ``steps.run_profile`` in-process.

Run by ``bench_pipeline.py`` as a subprocess (so its memory and threads are its own). Prints one
JSON object: total in-process wall time of each step, the time of its main parts (cProfile), and
in a second, unprofiled pass the peak of the Python/numpy heap (tracemalloc) of each step. The
profiled pass is a fresh process's first call, as in the CLI: lazy imports and loading the cached
numba kernel are included (and reported on their own rows).
Names that do not exist in the current code are simply absent (the package is being edited).

Usage::

    python benchmarks/breakdown.py SCENE_DIR REG_OUT.json PROFILE_OUT.nc
"""

from __future__ import annotations

import cProfile
import glob
import json
import os
import pstats
import sys
import time
import tracemalloc

# (label, function name, file-name fragment, caller name or None, "ct" cumulative | "tt" own time |
#  "ct-" cumulative less the rows before it (the generator's reads and masks), nested: part of an
#  earlier row, not counted again in "rest").
PARTS = {
    "register": [
        ("read strip blocks (decompress, nodata->NaN)", "_read_rows", "rasters.py", "iter_blocks",
         "ct", False),
        ("rock-segment samples (mosaic + strip windows, bilinear)", "sample_raster", "steps.py", None,
         "ct", False),
        ("geoid node grid from file", "geoid_grid", "steps.py", None, "ct", False),
        ("fjord mask (rasterize polygon)", "geometry_mask", "features.py", None, "ct", False),
        ("pixel indices and coordinates", "iter_region_pixels", "steps.py", None, "ct-", False),
        ("geoid at pixels (separable bilinear)", "geoid_on_block", "steps.py", None, "ct", False),
        ("sea-level histogram", "add", "register.py", None, "ct", False),
        ("write record", "write_json", "records.py", None, "ct", False),
    ],
    "profile": [
        ("read strip blocks (decompress, nodata->NaN)", "_read_rows", "rasters.py", "iter_blocks",
         "ct", False),
        ("seaward region (split fjord)", "seaward_region", "profile.py", None, "ct", False),
        ("seaward mask (rasterize polygon)", "geometry_mask", "features.py", None, "ct", False),
        ("pixel indices and coordinates", "iter_region_pixels", "steps.py", None, "ct-", False),
        ("geoid at pixels (separable bilinear)", "geoid_on_block", "steps.py", None, "ct", False),
        ("distance to terminus", "distance_to_polyline", "profile.py", None, "ct", False),
        ("  of which loading the cached numba kernel (once per process)", "_compile_for_args",
         "dispatcher.py", None, "ct", True),
        ("  of which the numba kernel itself", "kernel", "profile.py", None, "ct", True),
        ("histogram accumulate", "add", "profile.py", None, "ct", False),
        ("mode profile, Z0 and 9-bin spread", "finish", "profile.py", None, "ct", False),
        ("build xarray Dataset", "_profile_dataset", "steps.py", None, "ct", False),
        ("write netCDF", "write_netcdf", "records.py", None, "ct", False),
    ],
}


def _parts(stats: pstats.Stats, step: str, total: float) -> dict:
    out, counted = {}, 0.0
    for label, func, frag, caller, kind, nested in PARTS[step]:
        vals = []
        for (fname, _, name), (_, _, tt, ct, callers) in stats.stats.items():
            if name != func or frag not in fname:
                continue
            if caller is None:
                vals.append(tt if kind == "tt" else ct)
                if kind == "ct-":  # iter_region_pixels drives the block reads and the masks
                    vals[-1] -= sum(v for k, v in out.items() if "read strip" in k or "mask" in k)
            else:
                vals += [(c[2] if kind == "tt" else c[3]) for k, c in callers.items() if k[2] == caller]
        if vals:
            out[label] = round(sum(vals), 3)
            if not nested:
                counted += out[label]
    out["rest (the step's own arithmetic on blocks, vector and record I/O)"] = round(total - counted, 3)
    imp = [v[3] for (fname, _, name), v in stats.stats.items()
           if name == "_find_and_load" and "importlib" in fname]
    if imp:  # informational: module imports done lazily inside the step, spread over the rows above
        out["  modules imported inside the step (spread over the rows above)"] = round(max(imp), 3)
    return out


def main(argv: list[str]) -> int:
    scene, reg_out, prof_out = argv
    # Only what `melange` itself imports before it calls a step: the libraries a step imports
    # lazily are part of that step's time, as in the CLI (shown as a separate row).
    from melange_cli import cli, steps  # noqa: F401

    strip = glob.glob(os.path.join(scene, "SETSM_*_dem.tif"))[0]
    mosaic = next(p for p in (os.path.join(scene, "mosaic_tile_2m.tif"),
                              os.path.join(scene, "mosaic_10m.tif")) if os.path.exists(p))
    with open(os.path.join(scene, "seaward.txt")) as f:
        seaward = tuple(float(v) for v in f.read().strip().split(","))

    def run(step: str) -> None:
        if step == "register":
            steps.run_register(strip, mosaic, os.path.join(scene, "rock_segments.geojson"),
                               os.path.join(scene, "fjord.geojson"), reg_out,
                               geoid=os.path.join(scene, "geoid_egm_like.tif"),
                               tide=os.path.join(scene, "tide.csv"), overwrite=True)
        else:
            steps.run_profile(strip, os.path.join(scene, "terminus.geojson"),
                              os.path.join(scene, "fjord.geojson"), seaward, prof_out,
                              registration=reg_out, overwrite=True)

    res = {}
    for step in ("register", "profile"):
        pr = cProfile.Profile()
        t0 = time.perf_counter()
        pr.enable()
        run(step)
        pr.disable()
        total = time.perf_counter() - t0
        res[step] = {"total_s": round(total, 3), "parts_s": _parts(pstats.Stats(pr), step, total)}
    # Second pass without the profiler: peak of the Python/numpy heap (tracemalloc) per step.
    for step in ("register", "profile"):
        tracemalloc.start()
        run(step)
        res[step]["heap_peak_mb"] = round(tracemalloc.get_traced_memory()[1] / 2**20, 1)
        tracemalloc.stop()
    print(json.dumps(res))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
