"""Benchmark of ``melange register`` + ``melange profile`` on the 15 M-pixel benchmark strip.

Every measurement is a subprocess (the CLI, or ``benchmarks/plain.py`` for the naive baseline):
wall time from the parent, CPU time and peak RSS from ``os.wait4`` on the child. One row per
measurement is appended to ``benchmarks/results/pipeline.csv`` (with date, commit, machine and
``variant`` = full or quick); the tables and a short interpretation are printed.

Experiments (see benchmarks/README.md):

* ``baseline``   — RSS of a child that only imports the libraries (what any step costs);
* ``cold``       — first register + profile with an empty numba cache (JIT compilation included);
* ``main``       — register + profile, NUMBA_NUM_THREADS = 1 and 2, ``--reps`` times each;
* ``fused``      — ``melange run`` (register → profile → thickness → force in one pass) against
                   the floor, decoding the strip's fjord window once (benchmarks/decode.py), and
                   the two-step register + profile, in the same repetitions; ``thickness`` and
                   ``force`` against a child that only imports what they need;
* ``plain``      — the naive whole-raster approach (benchmarks/plain.py) on the same inputs, run
                   twice, interleaved with the main repetitions;
* ``breakdown``  — cProfile of both steps in one fresh process (where the time goes);
* ``bins``       — profile with dx × dz ∈ {25, 50, 100} × {0.25, 0.5, 1.0} m;
* ``subsample``  — profile with --subsample 1, 2, 4, 8;
* ``resolution`` — register + profile of the same scene generated at 2, 4 and 8 m strip spacing.

Usage::

    .venv/bin/python benchmarks/bench_pipeline.py            # full run (7-9 min on 2 cores)
    .venv/bin/python benchmarks/bench_pipeline.py --quick    # 2-3 min: 1 thread, 1 rep, 3 bin
                                                             # choices, no breakdown/resolution
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import pickle
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
PY = sys.executable
MELANGE = str(Path(PY).with_name("melange"))
PLAIN_LIMIT_BYTES = 20 * 1024**3  # refuse / cap the naive baseline above this
sys.path.insert(0, str(HERE))
from _results import append_rows  # noqa: E402

COLUMNS = ["experiment", "parameter", "value", "step", "rep", "threads", "wall_s", "cpu_s",
           "peak_rss_mb", "load1", "z0_m", "z0_error_m", "offset_m", "offset_error_m", "n_points",
           "scene", "notes"]


def log(msg: str) -> None:
    print(f"[bench {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


# --------------------------------------------------------------------------- running children
def run_child(cmd: list[str], threads: int, cache_dir: Path, timeout_s: float = 900,
              as_limit: int | None = None) -> dict:
    """Run ``cmd``; return wall/cpu time (s), peak RSS (MB), return code, stdout and stderr."""
    import resource

    env = dict(os.environ)
    for var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env[var] = str(threads)
    env["NUMBA_CACHE_DIR"] = str(cache_dir)
    env["PYTHONHASHSEED"] = "0"

    def limit():  # pragma: no cover - runs in the child
        if as_limit:
            resource.setrlimit(resource.RLIMIT_AS, (as_limit, as_limit))

    load1 = os.getloadavg()[0]
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        t0 = time.perf_counter()
        p = subprocess.Popen(cmd, stdout=out, stderr=err, env=env, cwd=ROOT, preexec_fn=limit)
        timer = threading.Timer(timeout_s, p.kill)
        timer.start()
        try:
            _, status, ru = os.wait4(p.pid, 0)
        finally:
            timer.cancel()
        wall = time.perf_counter() - t0
        p.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        res = {"wall_s": wall, "cpu_s": ru.ru_utime + ru.ru_stime, "peak_rss_mb": ru.ru_maxrss / 1024,
               "rc": p.returncode, "stdout": out.read(), "stderr": err.read(), "load1": load1}
    if res["rc"] != 0:
        tail = res["stderr"].strip().splitlines()[-3:]
        log(f"FAILED (rc {res['rc']}): {' '.join(cmd[:3])} … {' | '.join(tail)}")
    return res


# --------------------------------------------------------------------------- scenes
class Scene:
    def __init__(self, path: Path):
        self.path = path
        self.strip = glob.glob(str(path / "SETSM_*_dem.tif"))[0]
        self.truth = json.loads((path / "truth.json").read_text())
        self.mosaic = str(next(p for p in (path / "mosaic_tile_2m.tif", path / "mosaic_10m.tif")
                               if p.exists()))
        self.seaward = (path / "seaward.txt").read_text().strip()
        self.name = path.name

    def f(self, name: str) -> str:
        return str(self.path / name)

    def register_cmd(self, out: Path) -> list[str]:
        return [MELANGE, "register", self.strip, "--mosaic", self.mosaic,
                "--rock", self.f("rock_segments.geojson"), "--fjord", self.f("fjord.geojson"),
                "--geoid", self.f("geoid_egm_like.tif"), "--tide", self.f("tide.csv"),
                "-o", str(out), "--overwrite"]

    def profile_cmd(self, reg: Path, out: Path, *extra: str) -> list[str]:
        return [MELANGE, "profile", self.strip, "--registration", str(reg),
                "--terminus", self.f("terminus.geojson"), "--fjord", self.f("fjord.geojson"),
                "--seaward", self.seaward, "-o", str(out), "--overwrite", "--json", *extra]

    def config(self, work: Path) -> Path:
        """A terminus config of the scene (the file `melange run` and `catalog` read)."""
        p = work / f"{self.name}.toml"
        x, y = self.seaward.split(",")
        p.write_text("\n".join([
            f'id = "{self.name}"', f'name = "{self.name}"', 'region = "bench"',
            f'fjord = "{self.f("fjord.geojson")}"', f"seaward = [{x}, {y}]",
            f'rock = "{self.f("rock_segments.geojson")}"', f'mosaic = ["{self.mosaic}"]',
            f'terminus = "{self.f("terminus.geojson")}"', f'geoid = "{self.f("geoid_egm_like.tif")}"',
            f'tide = "{self.f("tide.csv")}"', ""]))
        return p

    def run_cmd(self, cfg: Path, out: Path) -> list[str]:
        return [MELANGE, "run", self.strip, "--terminus-config", str(cfg), "-o", str(out),
                "--no-plot", "--overwrite", "--json"]

    def window_bytes(self) -> tuple[int, int, int]:
        """Strip pixels in the fjord polygon's bounding box, × 4 bytes (float32), and its columns."""
        import rasterio
        from rasterio.windows import from_bounds

        fc = json.loads((self.path / "fjord.geojson").read_text())
        xy = np.asarray(fc["features"][0]["geometry"]["coordinates"][0], float)
        with rasterio.open(self.strip) as src:
            w = from_bounds(xy[:, 0].min(), xy[:, 1].min(), xy[:, 0].max(), xy[:, 1].max(),
                            transform=src.transform)
            w = w.intersection(rasterio.windows.Window(0, 0, src.width, src.height))
            n = int(round(w.width)) * int(round(w.height))
        return n, 4 * n, int(round(w.width))


def ensure_scene(data: Path, name: str, resolution: float, rows: list) -> Scene:
    path = data / name
    if not (path / "truth.json").exists():
        log(f"generating {path} (strip {resolution:g} m) …")
        cmd = [MELANGE, "synth", "strips", str(path), "--seed", "1", "--size", "large",
               "--strip-resolution", f"{resolution:g}", "--overwrite"]
        r = run_child(cmd, 2, data / "pipeline_numba_cache", timeout_s=1200)
        if r["rc"] != 0:
            raise SystemExit(f"scene generation failed: {r['stderr'][-2000:]}")
        rows.append(row("scene", "strip_resolution_m", resolution, r, step="generate", threads=2,
                        scene=name, notes="melange synth strips --size large"))
    return Scene(path)


# --------------------------------------------------------------------------- records
def row(experiment, parameter, value, r: dict | None, **kw) -> dict:
    d = {c: "" for c in COLUMNS}
    d.update(experiment=experiment, parameter=parameter, value=value)
    if r is not None:
        d.update(wall_s=round(r["wall_s"], 3), cpu_s=round(r["cpu_s"], 3),
                 peak_rss_mb=round(r["peak_rss_mb"], 1), load1=round(r["load1"], 2))
        if r.get("rc"):
            kw["notes"] = (kw.get("notes", "") + f" FAILED rc={r['rc']}").strip()
    d.update({k: v for k, v in kw.items() if k in d})
    return d


def reg_result(path: Path, truth: dict) -> dict:
    rec = json.loads(path.read_text())
    return {"offset_m": round(rec["offset_m"], 5),
            "offset_error_m": round(rec["offset_m"] - truth["offset_m"], 5)}


def prof_result(stdout: str, nc: Path, truth: dict) -> dict:
    rec = json.loads(stdout)
    out = {"z0_m": rec["z0_m"], "z0_error_m": round(rec["z0_m"] - truth["z0_m"], 4),
           "n_points": rec["n_points"]}
    try:
        import netCDF4

        with netCDF4.Dataset(nc) as ds:
            out["z0_by_bins"] = json.loads(ds.getncattr("z0_by_bins"))
    except (OSError, AttributeError, KeyError, ValueError):
        pass
    return out


def register_and_profile(scene: Scene, work: Path, threads: int, cache: Path, tag: str,
                         experiment: str, parameter: str, value, rep: int | str = "",
                         notes: str = "") -> tuple[list[dict], dict]:
    reg, nc = work / f"reg_{tag}.json", work / f"prof_{tag}.nc"
    out = []
    r = run_child(scene.register_cmd(reg), threads, cache)
    rr = reg_result(reg, scene.truth) if r["rc"] == 0 else {}
    out.append(row(experiment, parameter, value, r, step="register", rep=rep, threads=threads,
                   scene=scene.name, notes=notes, **rr))
    p = run_child(scene.profile_cmd(reg, nc), threads, cache)
    pr = prof_result(p["stdout"], nc, scene.truth) if p["rc"] == 0 else {}
    out.append(row(experiment, parameter, value, p, step="profile", rep=rep, threads=threads,
                   scene=scene.name, notes=notes, **rr, **pr))
    return out, {"reg": reg, "nc": nc, **rr, **pr}


def fused_and_floor(scene: Scene, work: Path, threads: int, cache: Path, rep: int,
                    cfg: Path) -> list[dict]:
    """``melange run``, the decode floor and the thickness/force steps (one rep, ``threads``)."""
    out = []
    d = run_child([PY, str(HERE / "decode.py"), scene.strip, scene.f("fjord.geojson")], threads, cache)
    inner = json.loads(d["stdout"])["inner_s"] if d["rc"] == 0 else ""
    out.append(row("fused", "step", "decode", d, step="decode", rep=rep, threads=threads,
                   scene=scene.name, notes=f"read the fjord window once; in-process {inner:.3f} s"
                   if inner != "" else "FAILED"))
    rdir = work / f"fused{threads}_{rep}"
    r = run_child(scene.run_cmd(cfg, rdir), threads, cache)
    res = {}
    if r["rc"] == 0:
        rec = json.loads(r["stdout"])
        res = {"z0_m": rec["z0_m"], "z0_error_m": rec["z0_m"] - scene.truth["z0_m"],
               "offset_m": rec["offset_m"],
               "offset_error_m": rec["offset_m"] - scene.truth["offset_m"]}
    out.append(row("fused", "step", "run", r, step="run", rep=rep, threads=threads,
                   scene=scene.name, **res))
    out += catalog_marginal(scene, work, threads, cache, rep, cfg)
    if r["rc"] == 0:
        for step, cmd in (("thickness", [MELANGE, "thickness", str(rdir / "profile.nc"), "--json"]),
                          ("force", [MELANGE, "force", str(rdir / "thickness.json"), "--json"]),
                          ("imports", [PY, "-c", "import click, numpy, netCDF4"])):
            c = run_child(cmd, threads, cache)
            out.append(row("fused", "step", step, c, step=step, rep=rep, threads=threads,
                           scene=scene.name, notes="the floor of thickness/force: python, click, "
                           "numpy, netCDF4 imported" if step == "imports" else ""))
    return out


CATALOG_STRIPS = (1, 4)  # a catalog of 1 and of 4 copies of the strip: the marginal cost per strip


def catalog_marginal(scene: Scene, work: Path, threads: int, cache: Path, rep: int,
                     cfg: Path) -> list[dict]:
    """``melange catalog -j 1`` over 1 and over 4 copies of the strip (hard links under other
    dates): its cost per further strip is (t4 - t1) / 3, the "catalog" rows (value catalog1,
    catalog4); in the report against the decode floor."""
    out = []
    for n in CATALOG_STRIPS:
        d = work / f"catalog{threads}_{rep}_{n}"
        (d / "strips").mkdir(parents=True)
        name = Path(scene.strip).name
        for k in range(n):
            os.link(scene.strip, d / "strips" / name.replace("20190615", f"201906{15 + k:02d}"))
        r = run_child([MELANGE, "catalog", "--terminus", str(cfg), str(d / "strips"), "-o",
                       str(d / "cat.csv"), "-j", "1", "-q"], threads, cache)
        out.append(row("fused", "step", f"catalog{n}", r, step=f"catalog{n}", rep=rep,
                       threads=threads, scene=scene.name,
                       notes=f"melange catalog -j 1 over {n} cop{'y' if n == 1 else 'ies'} of the strip"))
    return out


# --------------------------------------------------------------------------- machine
def machine() -> dict:
    model = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
        mem = next(ln for ln in Path("/proc/meminfo").read_text().splitlines()
                   if ln.startswith("MemTotal"))
        mem_gb = int(mem.split()[1]) / 1024**2
    except (OSError, StopIteration):
        mem_gb = float("nan")
    nproc = subprocess.run(["nproc"], capture_output=True, text=True).stdout.strip()
    return {"nproc": nproc, "cpu": model, "mem_gb": round(mem_gb, 1),
            "python": platform.python_version(), "load": os.getloadavg()}


# --------------------------------------------------------------------------- main
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="register + profile benchmark (see module doc)")
    ap.add_argument("--quick", action="store_true",
                    help="reduced run: 1 thread, 1 repetition, 3 bin choices, --subsample 1/4/8, "
                    "no breakdown, no resolution study")
    ap.add_argument("--reps", type=int, default=None, help="repetitions of the main runs "
                    "(default 3, quick 1)")
    ap.add_argument("--data", default=str(HERE / "data"), help="scene / scratch directory")
    ap.add_argument("--results", default=str(HERE / "results"), help="output directory")
    ap.add_argument("--skip-plain", action="store_true", help="do not run the naive baseline")
    ap.add_argument("--report-only", action="store_true",
                    help="print the tables again from the last run's saved measurements (no runs)")
    a = ap.parse_args(argv)
    if a.report_only:
        return rewrite_report(Path(a.data) / ("pipeline_run_quick" if a.quick else "pipeline_run")
                              / "summary.pkl")
    quick = a.quick
    reps = a.reps or (1 if quick else 3)
    thread_list = [1] if quick else [1, 2]
    data, results = Path(a.data), Path(a.results)
    work = data / ("pipeline_run_quick" if quick else "pipeline_run")
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    results.mkdir(parents=True, exist_ok=True)
    cache = data / "pipeline_numba_cache"
    command = " ".join([os.path.relpath(PY, ROOT), os.path.relpath(__file__, ROOT), *sys.argv[1:]])
    t_start = time.perf_counter()
    info = machine()
    info["date"] = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    rows: list[dict] = []
    log(f"{'quick' if quick else 'full'} run on {info['nproc']} × {info['cpu']}")

    scene = ensure_scene(data, "scene_large", 2.0, rows)
    win_px, win_bytes, win_cols = scene.window_bytes()
    # the pipeline reads 512-row blocks (melange_cli.io.rasters.iter_blocks) as float64
    summary: dict = {"window_px": win_px, "window_mb": win_bytes / 1024**2,
                     "truth_z0_m": scene.truth["z0_m"],
                     "block_mb": 512 * win_cols * 8 / 1024**2}

    # -- baseline: the libraries alone
    imports = ("import numpy, rasterio, rasterio.features, shapely, pyproj, numba, xarray, "
               "netCDF4, pandas, melange_cli.pipeline.run, melange_cli.science.profile, "
               "melange_cli.science.register")
    r = run_child([PY, "-c", imports], 1, cache)
    rows.append(row("baseline", "imports", "", r, step="import", threads=1,
                    notes="child that only imports the libraries the steps use"))
    summary["import_rss_mb"] = r["peak_rss_mb"]
    summary["import_wall_s"] = r["wall_s"]

    # -- cold: empty numba cache (this is also the warm-up for everything after)
    log("cold run (empty numba cache) …")
    shutil.rmtree(cache, ignore_errors=True)
    cache.mkdir(parents=True)
    out, cold = register_and_profile(scene, work, 1, cache, "cold", "cold", "numba_cache",
                                     "empty", notes="first run, numba JIT compiles the kernel")
    rows += out
    summary["cold"] = {o["step"]: o for o in out}
    if not cold.get("z0_m"):
        raise SystemExit("cold run failed; see the messages above")

    # -- main: threads × reps, with the naive baseline interleaved (same load conditions)
    main_rows: dict[tuple[int, str], list[dict]] = {}
    fused_rows: dict[tuple[int, str], list[dict]] = {}
    cfg = scene.config(work)
    main_res: dict[int, dict] = {}
    plain_reps = 0 if a.skip_plain else (1 if quick else 2)
    plain_runs: list[tuple[list[dict], dict]] = []
    for rep in range(reps):
        for th in thread_list:
            log(f"main run rep {rep + 1}/{reps}, {th} thread(s) …")
            out, res = register_and_profile(scene, work, th, cache, f"main{th}_{rep}", "main",
                                            "NUMBA_NUM_THREADS", th, rep=rep + 1)
            rows += out
            main_res.setdefault(th, res)
            for o in out:
                main_rows.setdefault((th, o["step"]), []).append(o)
            fused = fused_and_floor(scene, work, th, cache, rep + 1, cfg)
            rows += fused
            for o in fused:
                fused_rows.setdefault((th, o["value"]), []).append(o)
        if rep < plain_reps:
            plain_runs.append(run_plain(scene, work, cache, main_res[1], rep + 1))
            rows += plain_runs[-1][0]
            if plain_runs[-1][1].get("skipped") or plain_runs[-1][1].get("failed"):
                plain_reps = 0
    summary["main"] = main_rows
    summary["fused"] = fused_rows
    ref = main_res[1]
    if plain_runs:
        summary["plain"] = merge_plain(plain_runs)

    # -- breakdown: where the time goes (cProfile, in-process, 1 thread); full run only
    r = {"rc": -1}
    if not quick:
        log("breakdown (cProfile) …")
        r = run_child([PY, str(HERE / "breakdown.py"), str(scene.path), str(work / "reg_bd.json"),
                       str(work / "prof_bd.nc")], 1, cache)
    if r["rc"] == 0:
        bd = json.loads(r["stdout"].strip().splitlines()[-1])
        summary["breakdown"] = bd
        for step, v in bd.items():
            rows.append(row("breakdown", step, "total in-process", None, step=step, threads=1,
                            wall_s=v["total_s"], scene=scene.name,
                            notes="cProfile, fresh process, lazy imports included"))
            for part, sec in v["parts_s"].items():
                rows.append(row("breakdown", step, part.strip(), None, step=step, threads=1,
                                wall_s=sec, scene=scene.name, notes="cProfile"))
            if "heap_peak_mb" in v:
                rows.append(row("breakdown", step, "python/numpy heap peak", None, step=step,
                                threads=1, peak_rss_mb=v["heap_peak_mb"], scene=scene.name,
                                notes="tracemalloc peak (MB), not RSS; unprofiled pass"))

    # -- bins
    if quick:
        bins = [(25.0, 0.25), (50.0, 0.5), (100.0, 1.0)]
    else:
        bins = [(dx, dz) for dx in (25.0, 50.0, 100.0) for dz in (0.25, 0.5, 1.0)]
    summary["bins"] = {}
    for dx, dz in bins:
        log(f"bins dx={dx:g} dz={dz:g} …")
        nc = work / f"prof_bins_{dx:g}_{dz:g}.nc"
        p = run_child(scene.profile_cmd(ref["reg"], nc, "--dx", str(dx), "--dz", str(dz)), 1, cache)
        pr = prof_result(p["stdout"], nc, scene.truth) if p["rc"] == 0 else {}
        one_pass = ref.get("z0_by_bins", {}).get(f"dx{dx:g}_dz{dz:g}")
        note = "" if one_pass is None else f"z0 from the default run's 9-bin spread: {one_pass:g}"
        rows.append(row("bins", "dx_m,dz_m", f"{dx:g},{dz:g}", p, step="profile", threads=1,
                        scene=scene.name, offset_m=ref["offset_m"],
                        offset_error_m=ref["offset_error_m"], notes=note, **pr))
        summary["bins"][(dx, dz)] = rows[-1]

    # -- subsample
    subs = [1, 4, 8] if quick else [1, 2, 4, 8]
    summary["subsample"] = {}
    for k in subs:
        log(f"subsample {k} …")
        nc = work / f"prof_sub{k}.nc"
        p = run_child(scene.profile_cmd(ref["reg"], nc, "--subsample", str(k)), 1, cache)
        pr = prof_result(p["stdout"], nc, scene.truth) if p["rc"] == 0 else {}
        rows.append(row("subsample", "subsample", k, p, step="profile", threads=1,
                        scene=scene.name, offset_m=ref["offset_m"],
                        offset_error_m=ref["offset_error_m"], **pr))
        summary["subsample"][k] = rows[-1]

    # -- resolution
    summary["resolution"] = {}
    if not quick:
        for res_m in (2.0, 4.0, 8.0):
            name = "scene_large" if res_m == 2.0 else f"scene_large_{res_m:g}m"
            sc = ensure_scene(data, name, res_m, rows)
            log(f"resolution {res_m:g} m …")
            out, _ = register_and_profile(sc, work, 1, cache, f"res{res_m:g}", "resolution",
                                          "strip_resolution_m", res_m)
            rows += out
            summary["resolution"][res_m] = out

    total = time.perf_counter() - t_start
    info["load_end"] = os.getloadavg()
    append_rows(results / "pipeline.csv", [{"variant": "quick" if quick else "full", **r} for r in rows])
    with open(work / "summary.pkl", "wb") as f:
        pickle.dump({"info": info, "command": command, "total": total, "scene": str(scene.path),
                     "summary": summary, "quick": quick, "reps": reps, "threads": thread_list}, f)
    log(f"done in {total:.0f} s: {len(rows)} rows appended to {results / 'pipeline.csv'}")
    print(report(info, command, total, scene, summary, quick, reps, thread_list))
    return 0


def rewrite_report(pkl: Path) -> int:
    """Print the tables again from the measurements saved by the last run (for editing the report)."""
    with open(pkl, "rb") as f:
        d = pickle.load(f)
    print(report(d["info"], d["command"], d["total"], Scene(Path(d["scene"])), d["summary"], d["quick"],
                 d["reps"], d["threads"]))
    return 0


def merge_plain(runs: list[tuple[list[dict], dict]]) -> dict:
    """The first run's record, with wall/CPU/RSS as the median over the runs that worked."""
    ok = [res for _, res in runs if "run" in res]
    if not ok:
        return runs[0][1]
    res = dict(ok[0])
    res["run"] = {k: statistics.median(r["run"][k] for r in ok) for k in ("wall_s", "cpu_s", "peak_rss_mb")}
    res["run"]["walls"] = [r["run"]["wall_s"] for r in ok]
    return res


def run_plain(scene: Scene, work: Path, cache: Path, ref: dict,
              rep: int = 1) -> tuple[list[dict], dict]:
    """The naive baseline as a child; checks it against the pipeline's result ``ref``."""
    import rasterio

    with rasterio.open(scene.mosaic) as m, rasterio.open(scene.strip) as s:
        whole = 4 * (m.width * m.height + s.width * s.height)
    n_fjord = scene.truth.get("fjord_valid_pixels", 0)
    # whole rasters + nodata masks + per-pixel float64 arrays + ~200 B per shapely point
    estimate = 1.25 * whole + n_fjord * (10 * 8 + 200)
    res: dict = {"estimate_gb": estimate / 1024**3}
    if estimate > PLAIN_LIMIT_BYTES:
        log(f"plain baseline skipped: estimated {estimate / 1024**3:.1f} GB > 20 GB")
        res["skipped"] = True
        return [row("plain", "approach", "naive", None, notes="skipped: estimated > 20 GB")], res
    log(f"plain baseline run {rep} (whole rasters in memory, estimated {estimate / 1024**3:.1f} GB) …")
    pj, hist = work / "plain.json", work / "plain.npz"
    r = run_child([PY, str(HERE / "plain.py"), str(scene.path), "--json", str(pj), "--hist", str(hist)],
                  1, cache, timeout_s=1500, as_limit=PLAIN_LIMIT_BYTES)
    if r["rc"] != 0:
        res["failed"] = r["stderr"][-500:]
        return [row("plain", "approach", "naive", r, threads=1, scene=scene.name,
                    notes="failed (MemoryError means > 20 GB)")], res
    pr = json.loads(pj.read_text())
    res.update(pr)
    res["run"] = r
    # compare with the pipeline
    cmp = {"z0_equal": pr["z0_m"] == ref["z0_m"], "z0_plain": pr["z0_m"], "z0_ours": ref["z0_m"],
           "offset_diff_m": pr["offset_m"] - ref["offset_m"],
           "n_points_diff": pr["n_points"] - ref["n_points"]}
    try:
        import netCDF4

        h = np.load(hist)
        with netCDF4.Dataset(ref["nc"]) as ds:
            ours = np.asarray(ds["density"][:], float)
            ours_prof = np.asarray(ds["mode_profile"][:], float)
        pl = h["density"]
        nx, nz = min(ours.shape[0], pl.shape[0]), min(ours.shape[1], pl.shape[1])
        cmp["hist_cells_differing"] = int((ours[:nx, :nz] != pl[:nx, :nz]).sum())
        cmp["hist_abs_diff_counts"] = int(np.abs(ours[:nx, :nz] - pl[:nx, :nz]).sum())
        a, b = ours_prof[:nx], h["mode_profile"][:nx]
        both = np.isfinite(a) & np.isfinite(b)
        cmp["profile_max_abs_diff_m"] = float(np.max(np.abs(a[both] - b[both]))) if both.any() else 0.0
        cmp["profile_bins_differing"] = int((a[both] != b[both]).sum())
    except (OSError, KeyError, ValueError) as exc:
        cmp["hist_compare_error"] = str(exc)
    res["compare"] = cmp
    stages = ", ".join(f"{k} {v:.1f}" for k, v in pr["stages_s"].items())
    out = [row("plain", "approach", "naive", r, step="register+profile", threads=1, rep=rep,
               scene=scene.name, z0_m=pr["z0_m"], z0_error_m=round(pr["z0_m"] - scene.truth["z0_m"], 4),
               offset_m=round(pr["offset_m"], 5),
               offset_error_m=round(pr["offset_m"] - scene.truth["offset_m"], 5),
               n_points=pr["n_points"],
               notes=f"z0 equal to ours: {cmp['z0_equal']}; stages s: {stages}")]
    for k, v in pr["stages_s"].items():
        out.append(row("plain", "stage", k, None, step="register+profile", threads=1, rep=rep, wall_s=v,
                       scene=scene.name, notes="in-process stage time"))
    return out, res


# --------------------------------------------------------------------------- markdown
def _med(rows: list[dict], key: str) -> float:
    vals = [float(r[key]) for r in rows if r[key] != ""]
    return statistics.median(vals) if vals else float("nan")


def _rng(rows: list[dict], key: str) -> str:
    vals = [float(r[key]) for r in rows if r[key] != ""]
    if len(vals) < 2:
        return ""
    return f" ({min(vals):.2f}–{max(vals):.2f})"


def report(info, command, total, scene, s, quick, reps, thread_list) -> str:
    L = []
    win = s["window_mb"]
    t = scene.truth
    L.append(f"# Pipeline benchmark{' (quick)' if quick else ''}\n")
    L.append(f"- Machine: {info['nproc']} × {info['cpu']} (nproc {info['nproc']}), "
             f"{info['mem_gb']} GB RAM, Python {info['python']}; load average at start "
             f"{info['load'][0]:.2f}, at end {info['load_end'][0]:.2f} (shared machine: compare "
             "ratios from this run, not absolute times)")
    L.append(f"- Date: {info['date']}; total benchmark time {total / 60:.1f} min")
    L.append(f"- Command: `{command}` (or `make bench`)")
    L.append(f"- Scene: `{scene.path.relative_to(ROOT) if scene.path.is_relative_to(ROOT) else scene.path}`"
             f" (seed 1, large): strip {Path(scene.strip).name}, truth Z0 = {t['z0_m']:.3f} m, "
             f"offset = {t['offset_m']:.3f} m; fjord bounding-box window = {s['window_px'] / 1e6:.1f} M "
             f"pixels = {win:.0f} MB as float32")
    loads = [float(r["load1"]) for v in s["main"].values() for r in v if r["load1"] != ""]
    L.append(f"- Each number is one subprocess; wall time measured by the parent, CPU time and peak RSS "
             f"from `os.wait4`. Main runs: median of {reps} (min–max), 1-min load average during them "
             f"{min(loads):.1f}–{max(loads):.1f} (column `load1` in the CSV). A child that only "
             f"imports the libraries peaks at {s['import_rss_mb']:.0f} MB.\n")

    L += fused_report(s, thread_list)
    L.append("## 1. Large strip: register + profile\n")
    L.append("| run | threads | step | wall s | CPU s | peak RSS MB | RSS / window | Z0 m | Z0 error m | "
             "offset error m | n points |")
    L.append("|---|---|---|---|---|---|---|---|---|---|---|")
    for step, o in s["cold"].items():
        L.append(f"| cold (empty numba cache) | 1 | {step} | {float(o['wall_s']):.1f} | "
                 f"{float(o['cpu_s']):.1f} | {float(o['peak_rss_mb']):.0f} | "
                 f"{float(o['peak_rss_mb']) / win:.1f} | {o['z0_m']} | "
                 f"{o['z0_error_m']} | {o['offset_error_m']} | {o['n_points']} |")
    ours_tot, ours_cpu, ours_mem = {}, {}, {}
    for th in thread_list:
        tot = cpu = mem = 0.0
        for step in ("register", "profile"):
            rs = s["main"][(th, step)]
            w, c, m = _med(rs, "wall_s"), _med(rs, "cpu_s"), _med(rs, "peak_rss_mb")
            tot += w
            cpu += c
            mem = max(mem, m)
            o = rs[0]
            L.append(f"| warm | {th} | {step} | {w:.1f}{_rng(rs, 'wall_s')} | {c:.1f} | {m:.0f} | "
                     f"{m / win:.1f} | {o['z0_m']} | {o['z0_error_m']} | {o['offset_error_m']} | "
                     f"{o['n_points']} |")
        ours_tot[th], ours_cpu[th], ours_mem[th] = tot, cpu, mem
        L.append(f"| **warm total** | {th} | register + profile | **{tot:.1f}** | {cpu:.1f} | "
                 f"{mem:.0f} (max) | {mem / win:.1f} | | | | |")
    L.append("")

    p = s.get("plain", {})
    L.append("## 2. Naive baseline (benchmarks/plain.py) vs melange, same inputs\n")
    if p.get("skipped") or p.get("failed") or "run" not in p:
        L.append(f"Not run: {p.get('failed') or 'skipped'} (estimated {p.get('estimate_gb', 0):.1f} GB).\n")
        ratios = None
    else:
        pr = p["run"]
        c = p["compare"]
        L.append("| approach | threads | wall s | CPU s | peak RSS MB | RSS / window | Z0 m | offset m | "
                 "n points |")
        L.append("|---|---|---|---|---|---|---|---|---|")
        walls = pr.get("walls", [])
        rng = f" ({min(walls):.1f}–{max(walls):.1f})" if len(walls) > 1 else ""
        L.append(f"| plain: whole rasters in memory | 1 | {pr['wall_s']:.1f}{rng} | {pr['cpu_s']:.1f} | "
                 f"{pr['peak_rss_mb']:.0f} | "
                 f"{pr['peak_rss_mb'] / win:.1f} | {p['z0_m']} | {p['offset_m']:.4f} | {p['n_points']} |")
        for th in thread_list:
            o = s["main"][(th, "profile")][0]
            L.append(f"| melange register + profile | {th} | {ours_tot[th]:.1f} | {ours_cpu[th]:.1f} | "
                     f"{ours_mem[th]:.0f} | "
                     f"{ours_mem[th] / win:.1f} | {o['z0_m']} | {o['offset_m']} | {o['n_points']} |")
        ratios = {th: (pr["wall_s"] / ours_tot[th], pr["peak_rss_mb"] / ours_mem[th],
                       pr["cpu_s"] / ours_cpu[th]) for th in thread_list}
        L.append("")
        L.append("Ratios plain / melange: " + "; ".join(
            f"{th} thread{'s' if th > 1 else ''}: wall time × {rt:.1f} (CPU time × {rc:.1f}), "
            f"peak memory × {rm:.1f}" for th, (rt, rm, rc) in ratios.items()) + ".")
        L.append(f"Agreement: Z0 plain {c['z0_plain']} m vs melange {c['z0_ours']} m "
                 f"({'identical' if c['z0_equal'] else 'DIFFERENT'}); offset differs by "
                 f"{c['offset_diff_m']:.2e} m; n_points differs by {c['n_points_diff']}; "
                 f"{c.get('hist_cells_differing', '?')} of the density cells differ "
                 f"(|Δcount| total {c.get('hist_abs_diff_counts', '?')}, points on bin edges), "
                 f"mode profile max |Δ| {c.get('profile_max_abs_diff_m', float('nan')):.2g} m.")
        stages = sorted(p["stages_s"].items(), key=lambda kv: -kv[1])
        L.append("Plain stage times (s): " + ", ".join(f"{k} {v:.1f}" for k, v in stages) + ".\n")

    bd = s.get("breakdown")
    if bd:
        L.append("## 3. Where melange's time goes (cProfile of both steps in one fresh process, 1 thread)\n")
        L.append("Lazy imports and loading the cached numba kernel are included, as the CLI pays them; "
                 "the CLI's start-up (interpreter, click) is not. Rows marked ↳ are contained in the "
                 "rows above them.\n")
        L.append("| step | part | s | share |")
        L.append("|---|---|---|---|")
        for step, v in bd.items():
            for part, sec in v["parts_s"].items():
                name = f"↳ {part.strip()}" if part.startswith(" ") else part
                L.append(f"| {step} | {name} | {sec:.2f} | {sec / v['total_s']:.0%} |")
            L.append(f"| {step} | **total in-process** | {v['total_s']:.2f} | 100% |")
        L.append("")
        heap = ", ".join(f"{step} {v['heap_peak_mb']:.0f} MB" for step, v in bd.items()
                         if "heap_peak_mb" in v)
        if heap:
            L.append(f"Peak of the Python/numpy heap (tracemalloc, second unprofiled pass): {heap}; "
                     f"one 512-row float64 block of the fjord window is {s['block_mb']:.0f} MB.\n")

    L.append("## 4. Run time against error (profile step, 1 thread)\n")
    L.append("CPU time (user + sys of the child) is shown next to wall time: on this shared machine it "
             "is the steadier measure of the work done.\n")
    L.append("Bin widths (Z0 error m / wall s / CPU s):\n")
    dzs = sorted({k[1] for k in s["bins"]})
    dxs = sorted({k[0] for k in s["bins"]})
    L.append("| dx \\ dz | " + " | ".join(f"{dz:g} m" for dz in dzs) + " |")
    L.append("|---|" + "---|" * len(dzs))
    for dx in dxs:
        cells = []
        for dz in dzs:
            o = s["bins"].get((dx, dz))
            cells.append("" if o is None else
                         f"{o['z0_error_m']} / {float(o['wall_s']):.1f} / {float(o['cpu_s']):.1f}")
        L.append(f"| {dx:g} m | " + " | ".join(cells) + " |")
    L.append("")
    L.append("| --subsample | wall s | CPU s | peak RSS MB | Z0 m | Z0 error m | n points |")
    L.append("|---|---|---|---|---|---|---|")
    for k, o in s["subsample"].items():
        L.append(f"| {k} | {float(o['wall_s']):.1f} | {float(o['cpu_s']):.1f} | "
                 f"{float(o['peak_rss_mb']):.0f} | {o['z0_m']} | "
                 f"{o['z0_error_m']} | {o['n_points']} |")
    L.append("")
    if s["resolution"]:
        L.append("| strip resolution | register wall / CPU s | profile wall / CPU s | profile RSS MB | "
                 "Z0 m | Z0 error m | offset error m | n points |")
        L.append("|---|---|---|---|---|---|---|---|")
        for res_m, out in s["resolution"].items():
            rg, pf = out
            L.append(f"| {res_m:g} m | {float(rg['wall_s']):.1f} / {float(rg['cpu_s']):.1f} | "
                     f"{float(pf['wall_s']):.1f} / {float(pf['cpu_s']):.1f} | "
                     f"{float(pf['peak_rss_mb']):.0f} | {pf['z0_m']} | {pf['z0_error_m']} | "
                     f"{pf['offset_error_m']} | {pf['n_points']} |")
        L.append("")

    L.append("## Interpretation\n")
    L += interpretation(s, ours_tot, ours_mem, win, ratios, thread_list)
    return "\n".join(L) + "\n"


def fused_report(s: dict, thread_list) -> list[str]:
    """The fused run's table: medians, and its ratios to the decode floor and to the two steps."""
    fr = s.get("fused") or {}
    if not fr:
        return []
    L = ["## 0. Fused run (`melange run`) against the floor\n",
         "| threads | step | wall s (median, min–max) | CPU s | peak RSS MB |", "|---|---|---|---|---|"]
    for th in thread_list:
        for step in ("decode", "run", "thickness", "force", "imports",
                     *(f"catalog{n}" for n in CATALOG_STRIPS)):
            v = [r for r in fr.get((th, step), []) if r["wall_s"] != ""]
            if v:
                L.append(f"| {th} | {step} | {_med(v, 'wall_s'):.2f}{_rng(v, 'wall_s')} | "
                         f"{_med(v, 'cpu_s'):.2f} | {max(float(r['peak_rss_mb']) for r in v):.0f} |")
    L.append("")
    # decode.py is one single-threaded command whatever the thread setting, and its time is
    # bimodal (page faults of its 200 MB array): every setting's runs together give the floor
    dec = [r for th in thread_list for r in fr.get((th, "decode"), []) if r["wall_s"] != ""]
    if dec:
        L.append(f"- decode floor: median of all {len(dec)} decode runs {_med(dec, 'wall_s'):.2f} s"
                 f"{_rng(dec, 'wall_s')} (the same command at every thread setting)")
    for th in thread_list:
        run = fr.get((th, "run"), [])
        reg, prof = s["main"].get((th, "register"), []), s["main"].get((th, "profile"), [])
        two = [float(a["wall_s"]) + float(b["wall_s"]) for a, b in zip(reg, prof, strict=True)]
        if run and dec and two:
            t = _med(run, "wall_s")
            L.append(f"- {th} thread(s): fused run / decode floor = **{t / _med(dec, 'wall_s'):.2f}×**; "
                     f"fused run / (register + profile) = {t / statistics.median(two):.2f}; "
                     f"peak RSS {max(float(r['peak_rss_mb']) for r in run):.0f} MB")
        one, many = (fr.get((th, f"catalog{n}"), []) for n in CATALOG_STRIPS)
        if one and many and dec:
            k = CATALOG_STRIPS[1] - CATALOG_STRIPS[0]
            per = (_med(many, "wall_s") - _med(one, "wall_s")) / k
            L.append(f"- {th} thread(s): a catalog's cost per further strip {per:.2f} s = "
                     f"**{per / _med(dec, 'wall_s'):.2f}× the decode floor** (catalog of "
                     f"{CATALOG_STRIPS[0]} and of {CATALOG_STRIPS[1]} copies, medians); "
                     f"thickness / force {_med(fr.get((th, 'thickness'), one), 'wall_s'):.2f} / "
                     f"{_med(fr.get((th, 'force'), one), 'wall_s'):.2f} s")
    L.append("")
    return L


def interpretation(s, ours_tot, ours_mem, win, ratios, thread_list) -> list[str]:
    """3-6 lines of interpretation, every number taken from this run."""
    out = []
    bd = s.get("breakdown", {})
    if ratios:
        rt, rm, rc = ratios[1]
        p = s["plain"]
        same = "the same" if p["compare"]["z0_equal"] else "a DIFFERENT"
        top = sorted(p["stages_s"].items(), key=lambda kv: -kv[1])[:3]
        out.append(f"- The naive whole-raster baseline takes {rt:.1f}× the wall time ({rc:.1f}× the CPU "
                   f"time) and {rm:.1f}× the peak "
                   f"memory of melange register + profile (1 thread) and gives {same} Z0; its time goes "
                   "to " + ", ".join(f"{k} ({v:.0f} s)" for k, v in top) + ", its memory to the "
                   "whole 2 m mosaic tile and per-pixel arrays/shapely points.")
    heap = bd.get("profile", {}).get("heap_peak_mb")
    line = (f"- melange's peak RSS ({ours_mem[1]:.0f} MB) is {ours_mem[1] / win:.1f}× the fjord window "
            f"({win:.0f} MB float32), of which {s['import_rss_mb']:.0f} MB is the imported libraries")
    if heap:
        line += (f"; the array heap peaks at {heap:.0f} MB in profile ≈ {heap / s['block_mb']:.0f} "
                 f"block-sized ({s['block_mb']:.0f} MB) temporaries, so memory is set by the block "
                 "height × window width, not by the window or the mosaic tile")
    out.append(line + ".")
    cold = s.get("cold", {}).get("profile")
    if cold and cold.get("wall_s") != "":
        warm = _med(s["main"][(1, "profile")], "wall_s")
        out.append(f"- The first profile with an empty numba cache took {float(cold['wall_s']):.1f} s vs "
                   f"{warm:.1f} s warm (median), CPU {float(cold['cpu_s']):.1f} vs "
                   f"{_med(s['main'][(1, 'profile')], 'cpu_s'):.1f} s: the JIT costs about "
                   f"{float(cold['cpu_s']) - _med(s['main'][(1, 'profile')], 'cpu_s'):.1f} CPU s once; "
                   "later runs load the cached kernel.")
    if "profile" in bd:
        parts = bd["profile"]["parts_s"]
        tot = bd["profile"]["total_s"]
        def part(word):
            return next((v for k, v in parts.items() if word in k), None)

        dist, load, kern, imp = (part("distance"), part("loading the cached"), part("kernel itself"),
                                 part("modules imported"))
        top = [(k, v) for k, v in sorted(parts.items(), key=lambda kv: -kv[1])
               if not k.startswith((" ", "rest"))]
        line = f"- Where profile's {tot:.1f} s in-process go: " + ", ".join(
            f"{k.split(' (')[0]} {v / tot:.0%}" for k, v in top[:4])
        if dist and load is not None and kern is not None:
            line += (f"; of the distance step's {dist:.1f} s, {load:.1f} s is loading the cached numba "
                     f"kernel (once per process) and {kern:.1f} s the kernel itself, the rest numpy tiling")
        if imp:
            line += f"; {imp:.1f} s of the step is lazy module imports"
        if 2 in ours_tot:
            p1 = _med(s["main"][(1, "profile")], "wall_s")
            p2 = _med(s["main"][(2, "profile")], "wall_s")
            loads = [float(r["load1"]) for v in s["main"].values() for r in v if r["load1"] != ""]
            line += (f". Two numba threads: profile {p1:.1f} s (1 thread) vs {p2:.1f} s (2 threads) — "
                     "only the kernel is parallel, so little can be gained"
                     + (f", and with a load average of {min(loads):.1f}–{max(loads):.1f} on 2 cores "
                        "the second thread often has no core to run on" if loads else ""))
        out.append(line + ".")
    bins = [o for o in s["bins"].values() if o.get("z0_error_m") != ""]
    sub = s["subsample"]
    if bins:
        best = min(bins, key=lambda o: abs(float(o["z0_error_m"])))
        worst = max(bins, key=lambda o: abs(float(o["z0_error_m"])))
        cpus = [float(o["cpu_s"]) for o in bins]
        by_dz: dict = {}
        for (_dx, dz), o in s["bins"].items():
            by_dz.setdefault(dz, set()).add(o["z0_m"])
        dx_free = all(len(v) == 1 for v in by_dz.values()) and len(s["bins"]) > len(by_dz)
        line = (f"- Z0 is a bin centre, so it moves in steps of dz: |Z0 error| over the bin choices "
                f"ranges from {abs(float(best['z0_error_m'])):.2f} m (dx,dz = {best['value']}) to "
                f"{abs(float(worst['z0_error_m'])):.2f} m ({worst['value']}), inside the ±1.06 m strip "
                "error" + ("; here Z0 depends on dz only, not on dx" if dx_free else "")
                + f"; profile CPU time {min(cpus):.1f}–{max(cpus):.1f} s whatever the bins")
        z0t = s.get("truth_z0_m")
        if z0t is not None:
            edge = round(z0t / 0.5) * 0.5
            line += (f". The true Z0 {z0t:.3f} m lies {abs(z0t - edge):.3f} m from the {edge:g} m edge of "
                     "the default 0.5 m bins, so Z0 sits between two nearly equal bins")
        ks = sorted(k for k in sub if sub[k].get("z0_m") != "")
        if ks:
            z1 = sub[ks[0]]["z0_m"]
            moved = [k for k in ks if sub[k]["z0_m"] != z1]
            line += (f". --subsample {ks[-1]} cuts profile CPU time {float(sub[ks[0]]['cpu_s']):.1f} → "
                     f"{float(sub[ks[-1]]['cpu_s']):.1f} s (fixed costs remain); ")
            line += ("Z0 does not change" if not moved else
                     f"Z0 is unchanged up to --subsample {max(k for k in ks if k < moved[0])} and "
                     f"becomes {sub[moved[0]]['z0_m']} m (error {sub[moved[0]]['z0_error_m']} m) from "
                     f"--subsample {moved[0]} ({sub[moved[0]]['n_points']} points)")
        out.append(line + ".")
    res = s.get("resolution")
    if res:
        ok = {r: o for r, o in res.items() if o[1].get("z0_m") != ""}
        if ok:
            zs = {o[1]["z0_m"] for o in ok.values()}
            tt = ", ".join(f"{r:g} m {float(o[0]['cpu_s']) + float(o[1]['cpu_s']):.1f} s"
                           for r, o in ok.items())
            pts = ", ".join(f"{int(o[1]['n_points']) / 1e6:.2g} M" for o in ok.values())
            out.append("- Strip resolution 2/4/8 m: register + profile CPU " + tt + f" ({pts} points); Z0 "
                       + ("is the same at every resolution" if len(zs) == 1 else
                          "changes: " + ", ".join(f"{r:g} m {o[1]['z0_m']}" for r, o in ok.items()))
                       + "; offset errors " + ", ".join(f"{o[1]['offset_error_m']}" for o in ok.values())
                       + " m.")
    return out[:6]


if __name__ == "__main__":
    sys.exit(main())
