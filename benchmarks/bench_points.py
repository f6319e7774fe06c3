"""Point-cloud profile benchmark (issue #3): throughput, peak memory, Z0 error.

```
.venv/bin/python benchmarks/bench_points.py            # full: 1e6, 1e7 files (LAS, LAZ), 1e8 on the fly
.venv/bin/python benchmarks/bench_points.py --quick    # 1e6 only, short sweeps
.venv/bin/python benchmarks/bench_points.py --file-1e8 # also write and read a real 1e8-point LAZ
.venv/bin/python benchmarks/bench_points.py --report-only   # the tables of the last run again
```

Appends one row per measurement to ``results/points.csv`` (date, commit, machine, ``variant`` =
full or quick) and prints the tables.
Scans are synthetic (:mod:`melange_cli.synthetic.tls`, UTM 24N, ellipsoidal heights) and kept in
``data/points/`` (git-ignored). Every measurement runs in a fresh subprocess; wall time from the
parent, CPU time and peak RSS (VmHWM) from the child itself; ``points/s`` is measured after a
warm-up on a small scan in the same child (imports, numba cache loads). Z0 errors are against the
generator's truth (mean of the noiseless sea-level heights of the returned points within 1 km
of the terminus).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "benchmarks" / "data" / "points"
RESULTS = ROOT / "benchmarks" / "results"
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))
from _results import append_rows  # noqa: E402

WARM = 50_000  # rays of the warm-up scan
COLUMNS = ("experiment", "size", "format", "mode", "chunk_size", "subsample", "wall_s", "cpu_s",
           "peak_rss_mb", "points_per_s", "n_read", "n_within", "z0_m", "z0_error_m", "notes")


def _tag(n: int) -> str:
    return f"1e{len(str(int(n))) - 1}"


# --------------------------------------------------------------------------- data
def ensure_scans(sizes, formats, log) -> dict:
    """Write the scene vectors/geoid/tide once and one scan per size and format; return truths."""
    from melange_cli.io.records import write_json
    from melange_cli.synthetic.tls import TLSScene, TLSSpec
    from melange_cli.synthetic.write_tls import write_geoid, write_scan, write_tide, write_vectors

    DATA.mkdir(parents=True, exist_ok=True)
    base = TLSScene(TLSSpec(seed=0))
    if not (DATA / "fjord.geojson").exists():
        write_vectors(base, DATA, overwrite=True)
        write_geoid(base, DATA / "geoid_3413.tif", overwrite=True)
        write_tide(base, DATA / "tide.csv", base.t_start, base.t_start + 600, overwrite=True)
    truths = {}
    for n in sizes:
        tag = _tag(n)
        tfile = DATA / f"truth_{tag}.json"
        want = [f for f in formats if not (DATA / f"bench_{tag}.{f}").exists()]
        if tfile.exists() and not want:
            truths[n] = json.loads(tfile.read_text())
            continue
        log(f"writing {n:.0e}-ray scan(s) {want or formats} ...")
        t0 = time.perf_counter()
        truth = write_scan(TLSScene(TLSSpec(seed=0, n_points=int(n))), DATA, tuple(want or formats),
                           name=f"bench_{tag}", overwrite=True)
        log(f"  {time.perf_counter() - t0:.0f} s")
        if tfile.exists():
            truth = {**json.loads(tfile.read_text()), "files": {
                **json.loads(tfile.read_text()).get("files", {}), **truth["files"]}}
        write_json(tfile, truth, overwrite=True)
        truths[n] = truth
    return truths


# --------------------------------------------------------------------------- child side
def child(spec: dict) -> dict:
    """One measurement in this (fresh) process; returns the numbers for the CSV row."""
    import numpy as np

    from melange_cli.io.vectors import parse_point

    seaward = parse_point((DATA / "seaward.txt").read_text().strip())
    op = spec["op"]
    if op == "baseline":
        import laspy  # noqa: F401
        import numba  # noqa: F401
        import pyproj  # noqa: F401
        import shapely  # noqa: F401

        import melange_cli.pipeline.run  # noqa: F401

        return {}
    if op == "register":
        from melange_cli.io.records import write_json
        from melange_cli.pipeline.register import RegisterOptions
        from melange_cli.pipeline.run import run_register
        from melange_cli.sources import SourceOptions

        t0 = time.perf_counter()
        reg = run_register(spec["file"], RegisterOptions(fjord=str(DATA / "fjord.geojson"),
                                                         geoid=str(DATA / "geoid_3413.tif"),
                                                         tide=str(DATA / "tide.csv")),
                           None, SourceOptions(chunk_size=spec["chunk_size"]))
        t = time.perf_counter() - t0
        write_json(spec["reg_out"], reg, overwrite=True)
        return {"inner_s": t, "n_read": reg["n_read"]}
    if op == "read":
        from melange_cli.io.points import ReadStats, iter_points

        stats = ReadStats()
        t0 = time.perf_counter()
        n = sum(c.x.size for c in iter_points(spec["file"], chunk_size=spec["chunk_size"],
                                               bbox_3413=tuple(spec["bbox"]), stats=stats))
        return {"inner_s": time.perf_counter() - t0, "n_read": stats.n_read, "n_in_bbox": n,
                "lattice_max_error_m": stats.lattice_max_error_m, "n_exact": stats.n_exact}
    if op == "profile":
        from melange_cli.pipeline.run import run_profile
        from melange_cli.sources import SourceOptions

        reg = json.loads(Path(spec["reg"]).read_text())
        t0 = time.perf_counter()
        rec = run_profile(spec["file"], str(DATA / "terminus.geojson"), str(DATA / "fjord.geojson"),
                          seaward, None, registration_record=reg,
                          source_opts=SourceOptions(chunk_size=spec["chunk_size"],
                                                    subsample=spec.get("subsample", 1)))
        return {"inner_s": time.perf_counter() - t0, "n_read": rec["n_read"],
                "n_within": rec["n_within"], "z0_m": rec["z0_m"]}
    if op == "onthefly":
        return _onthefly(spec, seaward, np)
    raise ValueError(op)


def _onthefly(spec, seaward, np) -> dict:
    """Rays generated chunk by chunk, written to nothing: UTM 24N -> EPSG:3413 -> ProfilePass."""
    from pyproj import Transformer

    from melange_cli.io.point_crs import parse_crs_option, to_pipeline
    from melange_cli.io.vectors import read_polygon
    from melange_cli.pipeline.corrections import Corrections, geoid_grid
    from melange_cli.pipeline.profile import ProfileOptions, ProfilePass
    from melange_cli.sources import Batch, Source
    from melange_cli.synthetic.tls import TLSScene, TLSSpec, TruthAccumulator

    class GeneratedRays(Source):
        kind, sensor, noun = "generated", "synthetic TLS rays (not written)", "generated scan"

    scene = TLSScene(TLSSpec(seed=0, n_points=int(spec["n"])))
    fjord = str(DATA / "fjord.geojson")
    geo, _ = geoid_grid(read_polygon(fjord).bounds, str(DATA / "geoid_3413.tif"), None)
    corr = Corrections(tide_m=float(scene.tide(scene.t_mean)), geo=geo, when=float(scene.t_mean))
    opts = ProfileOptions(dx=50.0, dz=0.5, z0_stat="mean", z0_within=1000.0, min_count=5)
    prof = ProfilePass(GeneratedRays(f"generated {spec['n']:.0e} rays"), str(DATA / "terminus.geojson"),
                       fjord, seaward, corr, opts)
    truth = TruthAccumulator(1000.0)
    to_utm = Transformer.from_crs("EPSG:3413", "EPSG:32624", always_xy=True)
    utm = parse_crs_option("EPSG:32624")
    t_gen = t_pipe = 0.0
    n = 0
    box = prof.box
    for c in scene.iter_chunks(int(spec["chunk_size"])):
        t0 = time.perf_counter()
        ux, uy = to_utm.transform(c["x"], c["y"])  # what a scanner file would hold
        truth.add(c)
        t1 = time.perf_counter()
        x, y = to_pipeline(ux, uy, utm)
        keep = (x >= box[0]) & (x <= box[2]) & (y >= box[1]) & (y <= box[3])
        prof.add(Batch(x[keep], y[keep], c["z_ell"][keep], c["t"][keep]))
        t2 = time.perf_counter()
        t_gen += t1 - t0
        t_pipe += t2 - t1
        n += c["x"].size
    rec, _ = prof.finish()
    return {"inner_s": t_pipe, "gen_s": t_gen, "n_read": n, "n_within": rec["n_within"],
            "z0_m": rec["z0_m"], "truth_z0_m": truth.result()["z0_m"]}


# --------------------------------------------------------------------------- parent side
def run_child(spec: dict, warm: dict | None = None) -> dict:
    if warm is not None and spec["op"] != "baseline":
        fmt = Path(spec.get("file", "x.las")).suffix.lstrip(".") or "las"
        spec = {**spec, "warm": warm["files"].get(fmt, warm["files"]["las"])}
    env = dict(os.environ)
    env.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    env.setdefault("NUMBA_CACHE_DIR", str(DATA / "numba_cache"))
    t0 = time.perf_counter()
    p = subprocess.Popen([sys.executable, __file__, "--child", json.dumps(spec)], env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    out, err = p.communicate()
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        raise RuntimeError(f"child {spec} failed:\n{err[-3000:]}")
    res = json.loads(out.strip().splitlines()[-1])
    res["wall_s"] = wall
    res.update(res.pop("_rusage", {}))
    return res


def _peak_rss_mb() -> float:
    """VmHWM of this process (MB): the peak RSS since exec. ``ru_maxrss`` would also count the
    forked copy of the parent (Linux carries the high-water mark across exec)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _child_main(spec_json: str) -> None:
    import resource

    spec = json.loads(spec_json)
    if spec.get("warm"):  # imports, numba cache loads and first calls, outside the timing
        child({**spec, "file": spec["warm"], "chunk_size": 2_000_000, "subsample": 1, "n": 100_000,
               "reg_out": str(DATA / "reg_warm.json")})
    res = child(spec)
    ru = resource.getrusage(resource.RUSAGE_SELF)
    res["_rusage"] = {"cpu_s": ru.ru_utime + ru.ru_stime, "peak_rss_mb": _peak_rss_mb()}
    print(json.dumps(res))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--file-1e8", action="store_true", help="write and read a real 1e8-ray LAZ")
    ap.add_argument("--report-only", action="store_true", help="print the last run's tables from points.csv")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child:
        _child_main(a.child)
        return 0
    variant = "quick" if a.quick else "full"
    csv_path = RESULTS / "points.csv"
    if a.report_only:
        print(report(csv_path, variant))
        return 0

    def log(msg):
        print(msg, file=sys.stderr, flush=True)

    sizes = [1_000_000] if a.quick else [1_000_000, 10_000_000]
    file_sizes = sizes + ([100_000_000] if a.file_1e8 else [])
    t_start = time.time()
    truths = ensure_scans([WARM], ("las", "laz"), log)
    for n in file_sizes:
        fmts = ("laz",) if n >= 100_000_000 else ("las", "laz")
        truths.update(ensure_scans([n], fmts, log))
    rows = []
    load0 = os.getloadavg()

    def add(experiment, n, fmt, mode, chunk, sub, res, notes="", truth=None):
        z0 = res.get("z0_m")
        t = truth if truth is not None else (truths[n]["z0_m"] if n in truths else None)
        rows.append({
            "experiment": experiment, "size": n, "format": fmt, "mode": mode, "chunk_size": chunk,
            "subsample": sub, "wall_s": res.get("wall_s"), "cpu_s": res.get("cpu_s"),
            "peak_rss_mb": res.get("peak_rss_mb"),
            "points_per_s": (res["n_read"] * (sub or 1) / res["inner_s"]) if res.get("inner_s") else None,
            "n_read": res.get("n_read"), "n_within": res.get("n_within"), "z0_m": z0,
            "z0_error_m": (z0 - t) if (z0 is not None and t is not None) else None, "notes": notes})
        log(f"{experiment:10s} {n:>11,d} {fmt:4s} {mode:8s} chunk {chunk!s:>10} sub {sub!s:>5}: "
            f"{res.get('wall_s', 0):6.1f} s wall, {res.get('peak_rss_mb', 0):6.0f} MB, "
            + (f"{rows[-1]['points_per_s'] / 1e6:5.2f} Mpt/s" if rows[-1]["points_per_s"] else "")
            + (f", Z0 err {rows[-1]['z0_error_m']:+.4f} m" if rows[-1]["z0_error_m"] is not None else ""))

    add("baseline", 0, "-", "imports", None, None, run_child({"op": "baseline"}),
        "RSS floor: python + numpy/pyproj/shapely/laspy imports")
    from melange_cli.io.vectors import read_polygon

    bbox = read_polygon(DATA / "fjord.geojson").bounds
    def measure(spec):
        return run_child(spec, truths[WARM])

    run_child({"op": "read", "file": truths[sizes[0]]["files"]["las"], "chunk_size": 2_000_000,
               "bbox": bbox})  # warm-up: numba cache, page cache
    for n in file_sizes:
        for fmt in ("las", "laz"):
            f = truths[n]["files"].get(fmt)
            if f is None:
                continue
            reg = DATA / f"reg_{_tag(n)}_{fmt}.json"
            res = measure({"op": "register", "file": f, "chunk_size": 2_000_000,
                             "reg_out": str(reg)})
            add("register", n, fmt, "chunked", 2_000_000, 1, res, "geoid grid + tide CSV, no mosaic")
            res = measure({"op": "read", "file": f, "chunk_size": 2_000_000, "bbox": bbox})
            add("read", n, fmt, "chunked", 2_000_000, 1, res,
                f"decode + box + UTM->3413 (lattice error <= {res['lattice_max_error_m'] * 1000:.3f} mm)")
            res = measure({"op": "profile", "file": f, "reg": str(reg), "chunk_size": 2_000_000})
            add("profile", n, fmt, "chunked", 2_000_000, 1, res)
            if n <= 10_000_000:
                res = measure({"op": "profile", "file": f, "reg": str(reg), "chunk_size": n + 1})
                add("profile", n, fmt, "whole", n + 1, 1, res, "the whole file as one chunk")
    # Z0 error against chunk size and subsampling (LAS: decoding does not blur the comparison)
    n_sweep = sizes[-1]
    f = truths[n_sweep]["files"]["las"]
    reg = DATA / f"reg_{_tag(n_sweep)}_las.json"
    for chunk in ((10_000, 100_000, 1_000_000) if not a.quick else (10_000, 200_000)):
        res = measure({"op": "profile", "file": f, "reg": str(reg), "chunk_size": chunk})
        add("chunk", n_sweep, "las", "chunked", chunk, 1, res)
    for sub in ((2, 5, 10, 100, 1000, 10000) if not a.quick else (10, 100, 1000)):
        res = measure({"op": "profile", "file": f, "reg": str(reg), "chunk_size": 2_000_000,
                         "subsample": sub})
        add("subsample", n_sweep, "las", "chunked", 2_000_000, sub, res)
    if not a.quick:
        res = measure({"op": "onthefly", "n": 100_000_000, "chunk_size": 2_000_000})
        add("onthefly", 100_000_000, "-", "chunked", 2_000_000, 1, res,
            f"generated in chunks, not written; generation {res['gen_s']:.0f} s not counted; "
            f"truth of these rays {res['truth_z0_m']:.4f} m", truth=res["truth_z0_m"])
    append_rows(csv_path, [{"variant": variant, **{c: r[c] for c in COLUMNS}} for r in rows])
    log(f"{len(rows)} rows appended to {csv_path} in {(time.time() - t_start) / 60:.1f} min (load average "
        f"{load0[0]:.1f} at the start, {os.getloadavg()[0]:.1f} at the end)")
    print(report(csv_path, variant))
    return 0


# --------------------------------------------------------------------------- report
def _fmt(v, spec):
    import math

    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "–"
    return format(v, spec)


def report(csv_path: Path, variant: str) -> str:
    """The tables of the last ``variant`` run in ``csv_path`` (the rows of its latest date)."""
    import pandas as pd

    df = pd.read_csv(csv_path)
    df = df[df.variant == variant]
    df = df[df.date == df.date.max()]
    df = df.astype(object).where(df.notna(), None)
    file_1e8 = bool(((df["size"] >= 100_000_000) & (df.experiment != "onthefly")).any())
    L = [f"# Point-cloud profile benchmark ({variant})", "",
         f"{df.date.iloc[0]}, commit {df.commit.iloc[0]}, {df.machine.iloc[0]}. Every number is one fresh "
         "subprocess; `points/s` = points read / in-process time of the step (imports and "
         "start-up excluded, measured after a warm-up on a 50 k-ray scan in the same child), wall "
         "and peak RSS (VmHWM) are the whole subprocess. Synthetic scans of the Helheim TLS scene "
         "(`melange_cli.synthetic.tls`: UTM 24N, ellipsoidal heights, ~40 % of the returns on the "
         "seaward side of the terminus). Children run with `OMP_WAIT_POLICY=PASSIVE`: with the "
         "default (active) OpenMP wait policy numba's parallel kernels were up to 50x slower on "
         "this oversubscribed machine.", ""]
    base = df[df.experiment == "baseline"]
    floor = float(base.peak_rss_mb.iloc[0]) if len(base) else None
    L += ["## Throughput and memory", "",
          "| step | points | format | reading | chunk | wall (s) | CPU (s) | peak RSS (MB) | points/s "
          "| Z0 error (m) |",
          "|---|---:|---|---|---:|---:|---:|---:|---:|---:|"]
    for _, r in df[df.experiment.isin(["register", "read", "profile", "onthefly"])].iterrows():
        L.append(f"| {r.experiment} | {int(r['size']):,} | {r.format} | {r['mode']} | "
                 f"{_fmt(r.chunk_size, ',.0f')} | {_fmt(r.wall_s, '.1f')} | {_fmt(r.cpu_s, '.1f')} | "
                 f"{_fmt(r.peak_rss_mb, '.0f')} | {_fmt(r.points_per_s and r.points_per_s / 1e6, '.2f')} M | "
                 f"{_fmt(r.z0_error_m, '+.4f')} |")
    if floor:
        L += ["", f"Peak RSS floor (a child that only imports the libraries): {floor:.0f} MB."]
    L += ["", "## Z0 error against chunk size", "",
          "| chunk size | wall (s) | peak RSS (MB) | Z0 (m) | Z0 error (m) |", "|---:|---:|---:|---:|---:|"]
    sweep = df[df.experiment.isin(["chunk"]) | ((df.experiment == "profile") & (df.format == "las"))]
    n_sweep = int(df[df.experiment == "chunk"]["size"].iloc[0]) if (df.experiment == "chunk").any() else None
    for _, r in sweep[sweep["size"] == n_sweep].sort_values("chunk_size").iterrows():
        L.append(f"| {int(r.chunk_size):,} | {_fmt(r.wall_s, '.1f')} | {_fmt(r.peak_rss_mb, '.0f')} | "
                 f"{_fmt(r.z0_m, '.6f')} | {_fmt(r.z0_error_m, '+.6f')} |")
    L += ["", f"## Z0 error against subsampling ({n_sweep:,}-ray LAS, every n-th point)", "",
          "| every n-th | points read | points within 1 km | Z0 (m) | Z0 error (m) | wall (s) |",
          "|---:|---:|---:|---:|---:|---:|"]
    full = df[(df.experiment == "profile") & (df.format == "las") & (df["size"] == n_sweep)
              & (df["mode"] == "chunked")]
    for _, r in pd.concat([full, df[df.experiment == "subsample"]]).iterrows():
        L.append(f"| {int(r.subsample)} | {int(r.n_read):,} | {int(r.n_within):,} | {_fmt(r.z0_m, '.4f')} | "
                 f"{_fmt(r.z0_error_m, '+.4f')} | {_fmt(r.wall_s, '.1f')} |")
    seen = set()
    notes = []
    for _, r in df.iterrows():
        if r.notes and r.experiment != "baseline":
            key = (r.experiment, r["mode"], str(r.notes).split("(")[0])
            if key in seen and r.experiment != "onthefly":
                continue
            seen.add(key)
            notes.append(f"- {r.experiment} ({r['mode']}): {r.notes}")
    L += ["", "## Notes", "", *notes,
          "- `whole` reads the file as one chunk (what reading the whole file at once costs); "
          "`chunked` keeps memory at one chunk (2 M points) whatever the file size.",
          "- `read` = LAS/LAZ decoding, the bounding-box cut on the stored integers and the "
          "UTM 24N → EPSG:3413 transformation (bilinear on 100 m nodes of the exact pyproj "
          "transformation, checked against pyproj on every chunk; the largest checked error is in "
          "the `read` note).",
          "- Z0 error is against the generator's truth for the same rays; chunking changes the "
          "result only by floating-point summation order.",
          "- 10^8 points: " + ("a real 1.2 GB LAZ file (written once in ~6.5 min, kept in "
                               "`data/points/`) and also " if file_1e8 else "")
          + "rays generated on the fly in 2 M-ray chunks (UTM coordinates produced, transformed "
          "back to EPSG:3413 and profiled exactly as a file's chunk; only the decoding is "
          "missing; the generation time is not counted).", ""]
    return "\n".join(L)


if __name__ == "__main__":
    sys.exit(main())
