"""Z0 accuracy against run time of the mode rules (issue #16): binned, parabola, kde.

```
.venv/bin/python benchmarks/bench_accuracy.py            # 13 scenes (one large), ~2.5 min on 2 cores
.venv/bin/python benchmarks/bench_accuracy.py --quick    # 4 small scenes, dx = 50 m only
.venv/bin/python benchmarks/bench_accuracy.py --report-only   # the tables of the last run again
.venv/bin/python benchmarks/bench_accuracy.py --random 40      # and 40 geometries drawn at random
```

Appends one row per profile to ``results/accuracy.csv`` (date, commit, machine, ``variant`` =
full or quick) and prints the tables and the default decision.

Each scene is a generated strip (:mod:`melange_cli.synthetic.strips`) with known truth. Its pixels
are rendered in memory and corrected with the true offset, geoid and tide (so the error is the
profile step's alone, not the registration's); the distance is to the true terminus inside the
fjord, as the profile step computes it. Every (dx, dz, mode) is one ProfileAccumulator fed all
the points at once, in this process: ``wall_s`` is add + finish, ``finish_s`` the finish alone
(where the mode rules differ), ``peak_rss_mb`` the process's peak resident memory during it
(VmHWM, reset before each; it includes the points, ``rss_base_mb`` before), ``hist_mb`` the
estimate the memory budget is checked against (:meth:`Bins.memory_bytes`).

The geometries marked ``tuning`` are those the kde bandwidth rule was chosen on; the others were
added afterwards and are held out. The decision rule (paper's dx = 50 m): a sub-bin rule may
become the default only if, on every geometry, its worst |Z0 error| over the dz values is smaller
than the binned rule's.
"""

from __future__ import annotations

import argparse
import csv
import resource
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))
from _results import append_rows  # noqa: E402

MODES = ("binned", "parabola", "kde")
DZS = (1.0, 0.5, 0.25, 0.1)
DXS = (25.0, 50.0, 100.0)
PAPER_DX = 50.0
# name -> (SceneSpec keywords, set): "tuning" were used to choose the kde bandwidth, "held-out" not
GEOMETRIES: dict[str, tuple[dict, str]] = {
    "default": (dict(seed=1), "tuning"),
    "oblique": (dict(seed=2, fjord_angle_deg=37.0, terminus_obliquity_deg=25.0), "tuning"),
    "curved": (dict(seed=3, fjord_angle_deg=-20.0, curvature_per_km=0.08), "tuning"),
    "along-grid": (dict(seed=4, fjord_angle_deg=0.0, terminus_obliquity_deg=0.0), "tuning"),
    "steep-north": (dict(seed=5, fjord_angle_deg=75.0, curvature_per_km=-0.05), "tuning"),
    "rough": (dict(seed=6, roughness_m=0.6, noise_m=0.8), "tuning"),
    "smooth": (dict(seed=7, roughness_m=0.1, noise_m=0.2, terminus_obliquity_deg=-30.0), "tuning"),
    "bergy": (dict(seed=8, berg_fraction=0.3, fjord_angle_deg=120.0), "tuning"),
    "res4m": (dict(seed=9, strip_resolution_m=4.0, fjord_angle_deg=-45.0), "held-out"),
    "res8m": (dict(seed=10, strip_resolution_m=8.0, curvature_per_km=0.03), "held-out"),
    "thin": (dict(seed=11, z0_m=4.0, terminus_obliquity_deg=35.0), "held-out"),
    "thick-noisy": (dict(seed=12, z0_m=28.0, noise_m=1.0, roughness_m=0.5, berg_fraction=0.2),
                    "held-out"),
    "large": (dict(seed=1, size="large"), "held-out"),  # the pipeline benchmark's strip
}
QUICK = ("default", "rough", "res8m", "thin")
RANDOM_SEED0 = 1000  # --random N: N more geometries, each drawn from its own seed from here


def random_geometries(n: int) -> dict[str, tuple[dict, str]]:
    """``n`` held-out geometries with every knob of the named ones drawn at random (set "random"):
    fjord angle, terminus obliquity and curvature, roughness, noise, bergs, Z0, 2/4/8 m pixels."""
    out = {}
    for k in range(n):
        rng = np.random.default_rng(RANDOM_SEED0 + k)
        out[f"random{k:02d}"] = (dict(
            seed=RANDOM_SEED0 + k, fjord_angle_deg=float(rng.uniform(0, 360)),
            terminus_obliquity_deg=float(rng.uniform(-35, 35)),
            curvature_per_km=float(rng.uniform(-0.08, 0.08)), roughness_m=float(rng.uniform(0.1, 0.6)),
            noise_m=float(rng.uniform(0.2, 1.0)), berg_fraction=float(rng.uniform(0.0, 0.3)),
            z0_m=float(rng.uniform(4.0, 28.0)), strip_resolution_m=float(rng.choice([2.0, 4.0, 8.0]))),
            "random")
    return out
COLUMNS = ("set", "scene", "seed", "strip_res_m", "dx", "dz", "mode", "z0_m", "truth_z0_m",
           "z0_error_m", "z0_spread_m", "n_points", "wall_s", "finish_s", "peak_rss_mb", "rss_base_mb",
           "hist_mb")


def _generator():
    from melange_cli.synthetic.strips import SceneSpec, make_scene

    return SceneSpec, make_scene


def scene_points(spec):
    """Distance to the terminus (m), corrected elevation (m), truth Z0 and distance bound."""
    import shapely

    from melange_cli.science.profile import distance_to_polyline, max_distance, seaward_region, segments_of

    _, make_scene = _generator()
    scene = make_scene(spec)
    region, inside = seaward_region(scene.fjord, scene.termini[0][1], scene.seaward_xy)
    segs = segments_of(inside)
    grid, truth = scene.strip_grid, scene.truth
    dist, elev = [], []
    for r0, r1, c0, c1 in grid.windows(spec.params.strip_block):
        xs, ys = grid.xs(c0, c1), grid.ys(r0, r1)
        vals, aux = scene.render_strip(xs, ys, (r0, c0))
        if aux["cls"] is None:
            continue
        x, y = np.meshgrid(xs, ys)
        ok = aux["valid"] & shapely.contains_xy(region, x, y)
        if ok.any():
            elev.append(vals[ok] + truth["offset_m"] - aux["geoid"][ok] - truth["tide_m"])
            dist.append(distance_to_polyline(x[ok], y[ok], segs))
    return np.concatenate(dist), np.concatenate(elev), float(truth["z0_m"]), max_distance(region, segs)


def _rss_mb(field: str) -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1]) / 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _reset_peak() -> None:
    try:
        Path("/proc/self/clear_refs").write_text("5")  # resets VmHWM (Linux >= 4.0)
    except OSError:
        pass


def measure(names, dxs, log, geometries=GEOMETRIES, dzs=DZS) -> list[dict]:
    from melange_cli.science.profile import Bins, ProfileAccumulator, compute_profile

    SceneSpec, _ = _generator()
    for mode in MODES:  # warm-up: imports (scipy.fft for kde)
        compute_profile(np.linspace(0, 300, 1000), np.ones(1000), Bins(50, 0.5), mode=mode)
    rows = []
    for name in names:
        kw, which = geometries[name]
        spec = SceneSpec(**kw)
        t0 = time.perf_counter()
        d, z, truth_z0, dmax = scene_points(spec)
        log(f"{name}: {d.size} points in {time.perf_counter() - t0:.1f} s, truth Z0 {truth_z0:.3f} m")
        for dx in dxs:
            for dz in dzs:
                for mode in MODES:
                    base = _rss_mb("VmRSS")
                    _reset_peak()
                    t = time.perf_counter()
                    acc = ProfileAccumulator(Bins(dx, dz), dmax)
                    acc.add(d, z)
                    t_add = time.perf_counter()
                    p = acc.finish("max", 5, mode)
                    t_end = time.perf_counter()
                    del acc
                    rows.append(dict(
                        set=which, scene=name, seed=spec.seed, strip_res_m=spec.strip_resolution_m,
                        dx=dx, dz=dz, mode=mode, z0_m=round(p.z0_m, 4), truth_z0_m=round(truth_z0, 4),
                        z0_error_m=round(p.z0_m - truth_z0, 4), z0_spread_m=round(p.z0_spread_m, 4),
                        n_points=p.n_points, wall_s=round(t_end - t, 4), finish_s=round(t_end - t_add, 4),
                        peak_rss_mb=round(_rss_mb("VmHWM"), 1), rss_base_mb=round(base, 1),
                        hist_mb=round(Bins(dx, dz).memory_bytes(dmax) / 1e6, 1)))
        del d, z
    return rows


def report(rows: list[dict]) -> str:
    """Markdown tables: error per geometry × dz × mode at dx = 50 m, worst per geometry, times."""
    err = {(r["scene"], float(r["dx"]), float(r["dz"]), r["mode"]): float(r["z0_error_m"]) for r in rows}
    scenes = list(dict.fromkeys(r["scene"] for r in rows))
    sets = {r["scene"]: r["set"] for r in rows}
    dxs = sorted({float(r["dx"]) for r in rows})
    dzs = sorted({float(r["dz"]) for r in rows}, reverse=True)
    dx0 = PAPER_DX if PAPER_DX in dxs else dxs[0]
    L = [f"## Z0 error (m) at dx = {dx0:g} m: binned / parabola / kde\n",
         "| scene | set | " + " | ".join(f"dz {dz:g}" for dz in dzs) + " | worst |e| |",
         "|---|---|" + "---|" * (len(dzs) + 1)]
    worst = {}
    for s in scenes:
        cells = []
        for dz in dzs:
            cells.append(" / ".join(f"{err[s, dx0, dz, m]:+.3f}" for m in MODES))
        worst[s] = {m: max(abs(err[s, dx0, dz, m]) for dz in dzs) for m in MODES}
        L.append(f"| {s} | {sets[s]} | " + " | ".join(cells) + " | "
                 + " / ".join(f"{worst[s][m]:.3f}" for m in MODES) + " |")
    L += ["", "## Over all scenes and dx ∈ {" + ", ".join(f"{x:g}" for x in dxs) + "} m\n",
          "| mode | max |e| m | RMS e m | mean e m | cells better than binned | median wall s | "
          "max wall s | median finish s | max finish s |", "|---|---|---|---|---|---|---|---|---|"]
    for m in MODES:
        e = np.array([v for (s, dx, dz, mm), v in err.items() if mm == m])
        better = sum(abs(v) < abs(err[s, dx, dz, "binned"]) for (s, dx, dz, mm), v in err.items() if mm == m)
        w = np.array([float(r["wall_s"]) for r in rows if r["mode"] == m])
        fin = np.array([float(r["finish_s"]) for r in rows if r["mode"] == m])
        L.append(f"| {m} | {np.abs(e).max():.3f} | {np.sqrt((e ** 2).mean()):.3f} | {e.mean():+.3f} | "
                 f"{better}/{e.size} | {np.median(w):.3f} | {w.max():.2f} | {np.median(fin):.4f} | "
                 f"{fin.max():.3f} |")
    wall = {(r["scene"], float(r["dx"]), float(r["dz"]), r["mode"]): float(r["wall_s"]) for r in rows}
    for s in [s for s in ("large",) if s in scenes]:
        L += ["", f"## Run time against error on `{s}` (Z0 error m, wall s): binned / parabola / kde\n",
              "| dx \\ dz | " + " | ".join(f"{dz:g} m" for dz in dzs) + " |", "|---|" + "---|" * len(dzs)]
        for dx in dxs:
            L.append(f"| {dx:g} m | " + " | ".join(
                " / ".join(f"{err[s, dx, dz, m]:+.3f}" for m in MODES) + " (" +
                " / ".join(f"{wall[s, dx, dz, m]:.2f}" for m in MODES) + " s)" for dz in dzs) + " |")
    L += ["", f"## The kde rule's dz at dx = {dx0:g} m, over all {len(scenes)} geometries\n",
          "| dz m | worst abs(e) m | median abs(e) m | RMS e m | geometries where it is the best dz |",
          "|---|---|---|---|---|"]
    best = {s: min(dzs, key=lambda dz: abs(err[s, dx0, dz, "kde"])) for s in scenes}
    for dz in dzs:
        e = np.array([err[s, dx0, dz, "kde"] for s in scenes])
        L.append(f"| {dz:g} | {np.abs(e).max():.4f} | {np.median(np.abs(e)):.4f} | "
                 f"{np.sqrt((e ** 2).mean()):.4f} | {sum(b == dz for b in best.values())} |")
    L += ["", "## Decision (a rule wins a geometry when its worst |e| over dz is smaller than binned's)\n"]
    for dx in dxs:
        for m in MODES[1:]:
            worst_dx = {s: {mm: max(abs(err[s, dx, dz, mm]) for dz in dzs) for mm in ("binned", m)}
                        for s in scenes}
            lost = [s for s in scenes if not worst_dx[s][m] < worst_dx[s]["binned"]]
            L.append(f"- dx {dx:g} m, {m}: better than binned on {len(scenes) - len(lost)}/{len(scenes)} "
                     "geometries" + (f"; not on {', '.join(lost)}" if lost else ""))
    return "\n".join(L)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help=f"scenes {', '.join(QUICK)} at dx = 50 m only")
    ap.add_argument("--report-only", action="store_true", help="the last run's tables from accuracy.csv")
    ap.add_argument("--random", type=int, default=0, metavar="N",
                    help="N more geometries with every knob drawn at random (held out)")
    ap.add_argument("--only-random", action="store_true", help="the random geometries alone")
    ap.add_argument("--dz", help=f"comma-separated bin heights (m), default {','.join(map(str, DZS))}")
    args = ap.parse_args()
    csv_path = RESULTS / "accuracy.csv"
    if args.report_only:
        with csv_path.open(newline="") as f:
            rows = list(csv.DictReader(f))
        last = rows[-1]["date"]
        print(report([r for r in rows if r["date"] == last]))
        return 0
    extra = random_geometries(args.random)
    names = () if args.only_random else QUICK if args.quick else tuple(GEOMETRIES)
    names = (*names, *extra)
    dxs = (PAPER_DX,) if args.quick else DXS
    t0 = time.perf_counter()
    dzs = tuple(float(v) for v in args.dz.split(",")) if args.dz else DZS
    rows = measure(names, dxs, lambda msg: print(msg, file=sys.stderr, flush=True),
                   {**GEOMETRIES, **extra}, dzs)
    print(f"{len(rows)} profiles in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    append_rows(csv_path, [{"variant": "quick" if args.quick else "full", **{c: r[c] for c in COLUMNS}}
                           for r in rows])
    print(report(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
