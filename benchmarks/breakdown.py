"""Where the time goes: cProfile of ``pipeline.run.run_register``, ``run_profile`` and the fused
``run_source`` in-process.

Run by ``bench_pipeline.py`` as a subprocess (so its memory and threads are its own). Prints one
JSON object, one key per step (``register``, ``profile``, ``fused``): total in-process wall time
of the step, the time of its main parts (cProfile), and in a second, unprofiled pass the peak of
the Python/numpy heap (tracemalloc). The profiled pass is a fresh process's first call, as in
the CLI: lazy imports and loading the cached numba kernels are included (and reported on their
own rows). ``register`` then ``profile`` run in this process (the profile step finds the
libraries the register step imported); ``fused`` (``melange run`` without its figure: register,
profile, thickness and force in one pass over the strip) runs in a fresh child process of its
own, so that its first-call costs are counted as ``melange run`` pays them.
Functions that do not exist in the current code are simply absent (the package is being edited).

Usage::

    python benchmarks/breakdown.py SCENE_DIR REG_OUT.json PROFILE_OUT.nc [FUSED_OUT_DIR]

FUSED_OUT_DIR (default: PROFILE_OUT without its suffix, plus ``_fused``) receives the fused
run's four records.
"""

from __future__ import annotations

import cProfile
import glob
import importlib
import json
import os
import pstats
import subprocess
import sys
import time
import tracemalloc
from dataclasses import dataclass

STEPS = ("register", "profile", "fused")
REST = "rest (the step's own arithmetic on blocks, vector and record I/O)"
IMPORTS = "  modules imported inside the step (spread over the rows above)"

# Functions are named "package.module:Qualified.name" (matched exactly, by code object) or
# "name@file-fragment" (by name and file, for the numba kernels and library code).
BATCHES = "melange_cli.sources.raster:RasterSource.batches"
PIXEL_MASK = "melange_cli.sources.base:Region.pixel_mask"
ITER_BLOCKS = "melange_cli.io.rasters:iter_blocks"
DISTANCE = "melange_cli.science.profile:distance_to_polyline"
ACC_ADD = "melange_cli.science.profile:ProfileAccumulator.add"
NUMBA_LOAD = "_compile_for_args@numba/core/dispatcher.py"
KERNEL = "kernel@melange_cli/profile.py"


@dataclass(frozen=True)
class Part:
    """One row: the cumulative (``ct``) or own (``tt``) time of ``funcs`` (summed), only their
    calls from ``caller`` if given, less the time of the (function, caller) pairs in ``minus``;
    ``nested`` rows are contained in an earlier row and not subtracted again from the rest."""

    label: str
    funcs: tuple[str, ...]
    caller: str | None = None
    kind: str = "ct"
    nested: bool = False
    minus: tuple[tuple[str, str], ...] = ()


READS = Part("read strip blocks (decompress, nodata->NaN)", ("melange_cli.io.rasters:_read_rows",),
             caller=ITER_BLOCKS)
ROCK = Part("rock-segment samples (strip + mosaic tiles, bilinear)",
            ("melange_cli.io.rasters:TiledSampler.sample",))
GEOID_GRID = Part("geoid node grid from file", ("melange_cli.pipeline.corrections:geoid_grid",))
CHECKSUM = Part("strip checksum (first and last MiB)", ("melange_cli.io.rasters:file_checksum",))
SEAWARD = Part("seaward region (split fjord)", ("melange_cli.science.profile:seaward_region",))
MASKS = Part("region masks (rasterize polygon per block)", (PIXEL_MASK,))
PIXELS = Part("pixel indices and coordinates", (BATCHES,),
              minus=((ITER_BLOCKS, BATCHES), (PIXEL_MASK, BATCHES)))
GEOID = Part("geoid at pixels (separable bilinear)",
             ("melange_cli.geo:LatticeGeoid.__init__", "melange_cli.geo:LatticeGeoid.at"))
SEA_LEVEL = Part("sea-level histogram", ("melange_cli.science.points:ShiftableHistogram.add",))
DIST = (
    Part("distance to terminus", (DISTANCE,)),
    Part("  of which loading the cached numba kernel (once per process)", (NUMBA_LOAD,),
         caller=DISTANCE, nested=True),
    Part("  of which the numba kernel itself", (KERNEL,), caller=DISTANCE, nested=True),
)
HIST = (
    Part("histogram accumulate", (ACC_ADD,)),
    Part("  of which the binning kernel's load from the numba cache (once per process)",
         (NUMBA_LOAD,), caller=ACC_ADD, nested=True),
    Part("  of which the binning kernel", (KERNEL,), caller=ACC_ADD, nested=True),
)
FINISH = Part("mode profile, Z0 and 9-bin spread", ("melange_cli.science.profile:ProfileAccumulator.finish",))
PHYSICS = Part("thickness and force records",
               ("melange_cli.pipeline.force:thickness_record", "melange_cli.pipeline.force:force_record"))
JSON = Part("write JSON records", ("melange_cli.io.records:write_json",))
NETCDF = Part("write netCDF", ("melange_cli.io.profile_nc:write_profile_files",))

PARTS = {
    "register": [READS, ROCK, GEOID_GRID, CHECKSUM, MASKS, PIXELS, GEOID, SEA_LEVEL, JSON],
    "profile": [READS, CHECKSUM, SEAWARD, MASKS, PIXELS, GEOID, *DIST, *HIST, FINISH, NETCDF],
    "fused": [READS, ROCK, GEOID_GRID, CHECKSUM, SEAWARD, MASKS, PIXELS, GEOID, SEA_LEVEL, *DIST,
              *HIST, FINISH, PHYSICS, JSON, NETCDF],
}


def _matcher(spec: str):
    """A test of cProfile keys (file, first line, name) for one function spec, or None when the
    function does not exist in the current code."""
    if "@" in spec:
        name, frag = spec.split("@", 1)
        frag = frag.replace("/", os.sep)
        return lambda key: key[2] == name and frag in key[0]
    module, qual = spec.split(":")
    try:
        obj = importlib.import_module(module)
        for attr in qual.split("."):
            obj = getattr(obj, attr)
        code = obj.__code__
    except (ImportError, AttributeError):
        return None
    want = (code.co_filename, code.co_firstlineno, code.co_name)
    return lambda key: key == want


def _time(stats: pstats.Stats, func: str, caller: str | None, kind: str) -> float | None:
    """Time (s) of ``func`` (its calls from ``caller`` only, if given); None if never called."""
    hit, by = _matcher(func), _matcher(caller) if caller else None
    if hit is None or (caller and by is None):
        return None
    vals = []
    for key, (_, _, tt, ct, callers) in stats.stats.items():
        if not hit(key):
            continue
        if by is None:
            vals.append(tt if kind == "tt" else ct)
        else:
            vals += [(c[2] if kind == "tt" else c[3]) for k, c in callers.items() if by(k)]
    return sum(vals) if vals else None


def _parts(stats: pstats.Stats, step: str, total: float) -> dict:
    out, counted = {}, 0.0
    for p in PARTS[step]:
        vals = [v for f in p.funcs if (v := _time(stats, f, p.caller, p.kind)) is not None]
        if not vals:
            continue
        sec = sum(vals) - sum(_time(stats, f, c, "ct") or 0.0 for f, c in p.minus)
        out[p.label] = round(sec, 3)
        if not p.nested:
            counted += sec
    out[REST] = round(total - counted, 3)
    imp = [v[3] for (fname, _, name), v in stats.stats.items()
           if name == "_find_and_load" and "importlib" in fname]
    if imp:  # informational: module imports done lazily inside the step, spread over the rows above
        out[IMPORTS] = round(max(imp), 3)
    return out


def _runner(scene: str, reg_out: str, prof_out: str, fused_dir: str):
    """The function that runs one step on the scene (outputs overwritten)."""
    from melange_cli.pipeline import run as pipeline_run
    from melange_cli.pipeline.force import PhysicsOptions
    from melange_cli.pipeline.profile import ProfileOptions
    from melange_cli.pipeline.register import RegisterOptions

    def path(name: str) -> str:
        return os.path.join(scene, name)

    strip = glob.glob(path("SETSM_*_dem.tif"))[0]
    mosaic = next(p for p in (path("mosaic_tile_2m.tif"), path("mosaic_10m.tif")) if os.path.exists(p))
    with open(path("seaward.txt")) as f:
        seaward = tuple(float(v) for v in f.read().strip().split(","))
    reg_opts = RegisterOptions(mosaic=mosaic, rock=path("rock_segments.geojson"),
                               fjord=path("fjord.geojson"), geoid=path("geoid_egm_like.tif"),
                               tide=path("tide.csv"))
    prof_opts = ProfileOptions()
    run_opts = pipeline_run.RunOptions(reg_opts, prof_opts, PhysicsOptions(), path("terminus.geojson"),
                                       path("fjord.geojson"), seaward)

    def run(step: str) -> None:
        if step == "register":
            pipeline_run.run_register(strip, reg_opts, reg_out, overwrite=True)
        elif step == "profile":
            pipeline_run.run_profile(strip, path("terminus.geojson"), path("fjord.geojson"), seaward,
                                     prof_out, prof_opts, registration=reg_out, overwrite=True)
        else:
            pipeline_run.run_source(strip, run_opts, fused_dir, plot=False, overwrite=True)

    return run


def measure(steps: tuple[str, ...], args: list[str]) -> dict:
    """cProfile pass, then tracemalloc pass, of ``steps`` in this process."""
    run = _runner(*args)
    res = {}
    for step in steps:
        pr = cProfile.Profile()
        t0 = time.perf_counter()
        pr.enable()
        run(step)
        pr.disable()
        total = time.perf_counter() - t0
        res[step] = {"total_s": round(total, 3), "parts_s": _parts(pstats.Stats(pr), step, total)}
    # Second pass without the profiler: peak of the Python/numpy heap (tracemalloc) per step.
    for step in steps:
        tracemalloc.start()
        run(step)
        res[step]["heap_peak_mb"] = round(tracemalloc.get_traced_memory()[1] / 2**20, 1)
        tracemalloc.stop()
    return res


def main(argv: list[str]) -> int:
    only = None
    if argv and argv[0] == "--only":
        only, argv = argv[1], argv[2:]
    scene, reg_out, prof_out = argv[:3]
    fused_dir = argv[3] if len(argv) > 3 else os.path.splitext(prof_out)[0] + "_fused"
    args = [scene, reg_out, prof_out, fused_dir]
    # Only what `melange` itself imports before it calls a step: the libraries a step imports
    # lazily are part of that step's time, as in the CLI (shown as a separate row).
    from melange_cli import cli  # noqa: F401

    if only:
        print(json.dumps(measure((only,), args)))
        return 0
    res = measure(("register", "profile"), args)
    child = subprocess.run([sys.executable, __file__, "--only", "fused", *args], capture_output=True,
                           text=True)
    if child.returncode != 0:
        sys.stderr.write(child.stderr)
        return child.returncode
    res.update(json.loads(child.stdout.strip().splitlines()[-1]))
    print(json.dumps(res))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
