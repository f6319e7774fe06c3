"""Run time against |Z0 error| of the settings that trade one for the other (issue 30 item 2).

```
.venv/bin/python benchmarks/bench_speed_accuracy.py              # 6 geometries x 14 settings x 3 reps
.venv/bin/python benchmarks/bench_speed_accuracy.py --quick      # 2 geometries, 5 settings, 1 rep
.venv/bin/python benchmarks/bench_speed_accuracy.py --report-only   # the last full run's table and figure
```

Each measurement is ``melange run STRIP --terminus-config CFG -o DIR --no-plot --overwrite --json``
in a fresh process, as a user runs it: wall time from the parent, CPU time (user + sys) and peak
RSS from ``os.wait4`` (``bench_pipeline.run_child``), the 1-minute load average when it started,
and ``z0_error_m = z0_m - truth.z0_m`` from its JSON. The (geometry, setting, repetition) runs go
in one shuffled order so that the machine's drift spreads over all settings evenly.

Geometries: the generated scenes of ``termini_init_check.py`` (``melange synth strips``, the small
size; strips of 0.2-3.3 M pixels at 2, 4 and 8 m), cached in ``data/speed_accuracy/``.
Settings: the default and each of profile ``dx``, ``dz``, ``mode``, ``--subsample`` and
``--terminus auto`` (the ice-cliff pre-pass) varied alone, plus three combinations. Two knobs the
issue names are not settings of the code and are left out: the pre-pass's pixel spacing is the
constant ``pipeline.profile.DETECT_SPACING_M`` (8 m), and the strip path has no float32/float64
switch.

``--large`` adds the pipeline benchmark's 15 M-pixel 2 m strip (``data/scene_large``, made by
``bench_pipeline.py`` if missing), where the pixels rather than the process's start dominate.

The time of a setting is, on each geometry, its median over repetitions divided by the default's
(the same run), then the geometric mean over the geometries; its error is the worst |Z0 error|
over the geometries (the mission's criterion), its median shown too. The clock is CPU time when
the run's median load average exceeds half the cores (the benchmark's own child counts about 1),
else wall time (``--clock`` overrides). Rows go to ``results/speed_accuracy.csv``; the figure
(time against worst error, the Pareto front as a step line, the default circled) to
``results/speed_accuracy.png`` (``data/speed_accuracy_quick.png`` for ``--quick``,
``data/speed_accuracy_custom.png`` for ``--geometries``).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import random
import re
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(HERE))
from _results import append_rows  # noqa: E402
from bench_pipeline import MELANGE, Scene, run_child  # noqa: E402
from bench_pipeline import ensure_scene as pipeline_scene  # noqa: E402
from termini_init_check import EXTRA  # noqa: E402

from melange_cli.settings import default  # noqa: E402
from tests.pipeline.test_termini_init import SCENES  # noqa: E402

RESULTS = HERE / "results"
DATA = HERE / "data" / "speed_accuracy"
CSV_PATH = RESULTS / "speed_accuracy.csv"
GEOMETRIES = {name: opts for name, opts in {**SCENES, **EXTRA}.items() if name != "antarctic_2m"}
QUICK_GEOMETRIES = ("straight_2m", "curved_8m")
LARGE = "scene_large"  # bench_pipeline.py's strip, with --large
# name -> what differs from the default: profile.dx / dz / mode go into the config's [profile],
# subsample and terminus are `melange run` options
SETTINGS: dict[str, dict] = {
    "default": {},
    "dx 25": {"dx": 25.0},
    "dx 100": {"dx": 100.0},
    "dz 0.25": {"dz": 0.25},
    "dz 0.5": {"dz": 0.5},
    "dz 2": {"dz": 2.0},
    "binned": {"mode": "binned"},
    "parabola": {"mode": "parabola"},
    "subsample 2": {"subsample": 2},
    "subsample 4": {"subsample": 4},
    "subsample 8": {"subsample": 8},
    "terminus auto": {"terminus": "auto"},
    "subsample 2, dx 100": {"subsample": 2, "dx": 100.0},
    "subsample 4, dx 100": {"subsample": 4, "dx": 100.0},
    "dz 0.25, dx 100": {"dz": 0.25, "dx": 100.0},
}
QUICK_SETTINGS = ("default", "dx 100", "binned", "subsample 4", "terminus auto")
PROFILE_KEYS = ("dx", "dz", "mode")
COLUMNS = ("variant", "scene", "strip_res_m", "setting", "dx", "dz", "mode", "subsample", "terminus",
           "rep", "order", "threads", "wall_s", "cpu_s", "peak_rss_mb", "load1", "z0_m", "truth_z0_m",
           "z0_error_m", "status")


def log(msg: str) -> None:
    print(f"[speed-accuracy {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def resolved(setting: str) -> dict:
    """The full settings of ``setting``: the code's defaults with its changes."""
    s = {k: default(f"profile.{k}") for k in PROFILE_KEYS}
    return {**s, "subsample": 1, "terminus": "config lines", **SETTINGS[setting]}


def ensure_scene(name: str) -> Scene:
    """The generated scene ``name`` (``melange synth strips`` with its options), made if missing."""
    if name == LARGE:
        return pipeline_scene(HERE / "data", LARGE, 2.0, [])
    path = DATA / "scenes" / name
    if not (path / "truth.json").exists():
        log(f"generating {path}")
        out = subprocess.run([MELANGE, "synth", "strips", str(path), *GEOMETRIES[name], "--overwrite"],
                             capture_output=True, text=True)  # fmt: skip
        if out.returncode:
            raise SystemExit(f"melange synth strips {path}: {out.stderr.strip()}")
    return Scene(path)


def config(scene: Scene, setting: str) -> Path:
    """The scene's terminus config with the setting's [profile] values."""
    work = DATA / "configs" / slug(setting)
    work.mkdir(parents=True, exist_ok=True)
    cfg = scene.config(work)
    prof = {k: v for k, v in SETTINGS[setting].items() if k in PROFILE_KEYS}
    if prof:
        lines = [f'{k} = "{v}"' if isinstance(v, str) else f"{k} = {v}" for k, v in prof.items()]
        cfg.write_text(cfg.read_text() + "\n[profile]\n" + "\n".join(lines) + "\n")
    return cfg


def slug(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "_", text.lower()).strip("_")


def command(scene: Scene, setting: str) -> list[str]:
    s = SETTINGS[setting]
    cmd = scene.run_cmd(config(scene, setting), DATA / "runs" / scene.name / slug(setting))
    if "subsample" in s:
        cmd += ["--subsample", str(s["subsample"])]
    if "terminus" in s:
        cmd += ["--terminus", s["terminus"]]
    return cmd


def measure(scene: Scene, setting: str, threads: int) -> dict:
    """One ``melange run``: times, memory, load and the Z0 error."""
    r = run_child(command(scene, setting), threads, DATA / "numba_cache", timeout_s=600)
    truth = float(scene.truth["z0_m"])
    z0 = float("nan")
    if r["rc"] == 0:
        try:
            z0 = float(json.loads(r["stdout"])["z0_m"])
        except (ValueError, KeyError, TypeError):
            pass
    full = resolved(setting)
    return {"scene": scene.name, "strip_res_m": scene.truth["strip_resolution_m"], "setting": setting,
            **{k: full[k] for k in ("dx", "dz", "mode", "subsample", "terminus")},
            "threads": threads, "wall_s": round(r["wall_s"], 3), "cpu_s": round(r["cpu_s"], 3),
            "peak_rss_mb": round(r["peak_rss_mb"], 1), "load1": round(r["load1"], 2),
            "z0_m": round(z0, 4), "truth_z0_m": round(truth, 4), "z0_error_m": round(z0 - truth, 4),
            "status": "ok" if r["rc"] == 0 and z0 == z0 else f"failed rc={r['rc']}"}


def run(names, settings, reps: int, threads: int, seed: int, variant: str) -> list[dict]:
    """Warm-up (unrecorded), then every (geometry, setting, rep) in one shuffled order."""
    scenes = {n: ensure_scene(n) for n in names}
    first = max(scenes.values(), key=lambda s: s.truth["strip_resolution_m"])  # the fewest pixels
    warm = [(s, "default") for s in scenes.values()]
    warm += [(first, st) for st in settings if st != "default" and set(SETTINGS[st]) & {"mode", "terminus"}]
    log(f"warm-up: {len(warm)} runs (numba cache, page cache, each code path once)")
    for sc, st in warm:
        if measure(sc, st, threads)["status"] != "ok":
            log(f"warm-up run failed: {sc.name}, {st} (its rows will say so)")
    plan = [(n, st, rep) for n in names for st in settings for rep in range(reps)]
    random.Random(seed).shuffle(plan)
    rows, t0 = [], time.perf_counter()
    for i, (n, st, rep) in enumerate(plan):
        rows.append({"variant": variant, **measure(scenes[n], st, threads), "rep": rep, "order": i})
        if i % 10 == 9 or i == len(plan) - 1:
            left = (time.perf_counter() - t0) / (i + 1) * (len(plan) - i - 1)
            log(f"{i + 1}/{len(plan)} runs, about {left / 60:.1f} min left, load {os.getloadavg()[0]:.2f}")
    return [{c: r[c] for c in COLUMNS} for r in rows]


# --------------------------------------------------------------------------- analysis
def summarize(rows: list[dict], clock: str) -> tuple[list[dict], str]:
    """Per setting: relative time (wall, cpu, and the chosen clock), worst and median |Z0 error|,
    the per-geometry errors and the repetitions' spread; and the clock used."""
    load = statistics.median(float(r["load1"]) for r in rows)
    if clock == "auto":
        clock = "cpu" if load > (os.cpu_count() or 2) / 2 else "wall"
    scenes = list(dict.fromkeys(r["scene"] for r in rows))
    settings = list(dict.fromkeys(st for st in SETTINGS if any(r["setting"] == st for r in rows)))
    med: dict = {}
    for key in ("wall_s", "cpu_s", "z0_error_m"):
        for sc in scenes:
            for st in settings:
                v = [float(r[key]) for r in rows if r["scene"] == sc and r["setting"] == st]
                med[key, sc, st] = statistics.median(v) if v else float("nan")
    out = []
    for st in settings:
        logs = {k: [math.log(med[k, sc, st] / med[k, sc, "default"]) for sc in scenes]
                for k in ("wall_s", "cpu_s")}
        rel = {k: math.exp(statistics.fmean(v)) for k, v in logs.items()}
        v = logs[f"{clock}_s"]
        se = statistics.stdev(v) / math.sqrt(len(v)) if len(v) > 1 else 0.0
        log_t = {sc: math.log(med[f"{clock}_s", sc, st]) for sc in scenes}
        errs = {sc: med["z0_error_m", sc, st] for sc in scenes}
        ok = all(r["status"] == "ok" for r in rows if r["setting"] == st)
        absd = [abs(e) for e in errs.values()]
        out.append({"setting": st, "rel_wall": rel["wall_s"], "rel_cpu": rel["cpu_s"],
                    "x": rel[f"{clock}_s"], "log_se": se, "log_t": log_t,
                    "worst": max(absd) if ok else float("inf"),
                    "median": statistics.median(absd), "errors": errs, "ok": ok,
                    "spread": spread(rows, st, f"{clock}_s")})
    front = pareto(out)
    for p in out:
        p["front"] = p["setting"] in front
    return out, f"{clock} (median load {load:.2f} on {os.cpu_count()} cores)"


def spread(rows: list[dict], setting: str, key: str) -> float:
    """Median over geometries of (max - min) / median of the repetitions' times."""
    by: dict[str, list[float]] = {}
    for r in rows:
        if r["setting"] == setting:
            by.setdefault(r["scene"], []).append(float(r[key]))
    s = [(max(v) - min(v)) / statistics.median(v) for v in by.values() if len(v) > 1]
    return statistics.median(s) if s else float("nan")


ERROR_TIE_M = 1e-4  # worst errors equal at the CSV's precision are a tie


def faster(p: dict, q: dict) -> bool:
    """Whether ``p`` is faster than ``q`` beyond the noise: the mean over the geometries of the
    difference of their log times is below minus twice its standard error (a paired test)."""
    d = [p["log_t"][sc] - q["log_t"][sc] for sc in p["log_t"]]
    se = statistics.stdev(d) / math.sqrt(len(d)) if len(d) > 1 else 0.0
    return statistics.fmean(d) < -2.0 * se


def dominates(p: dict, q: dict) -> bool:
    """``p`` is no slower than ``q`` (beyond the noise) and no less accurate, and better in one."""
    return (not faster(q, p) and p["worst"] <= q["worst"] + ERROR_TIE_M
            and (faster(p, q) or p["worst"] < q["worst"] - ERROR_TIE_M))


def pareto(points: list[dict]) -> list[str]:
    """Settings that no other setting dominates (:func:`dominates`)."""
    return [p["setting"] for p in points if not any(dominates(q, p) for q in points if q is not p)]


def dominators(points: list[dict]) -> list[dict]:
    d = next(p for p in points if p["setting"] == "default")
    return [p for p in points if p is not d and dominates(p, d)]


def report(points: list[dict], clock: str, rows: list[dict]) -> str:
    scenes = list(dict.fromkeys(r["scene"] for r in rows))
    dflt = {r["scene"]: [] for r in rows}
    for r in rows:
        if r["setting"] == "default":
            dflt[r["scene"]].append(float(r["wall_s"]))
    L = [f"time: median over repetitions relative to the default's, geometric mean over {len(scenes)} "
         f"geometries; Pareto front on {clock}",
         "default's median wall time per geometry: "
         + ", ".join(f"{sc} {statistics.median(v):.2f} s" for sc, v in dflt.items() if v), "",
         "| setting | time | wall | cpu | rep spread | worst abs(e) m | median abs(e) m | front | "
         + " | ".join(scenes) + " |", "|---" * (8 + len(scenes)) + "|"]
    for p in sorted(points, key=lambda p: p["x"]):
        L.append(f"| {p['setting']} | {p['x']:.3f} | {p['rel_wall']:.3f} | {p['rel_cpu']:.3f} | "
                 f"{p['spread']:.2f} | {p['worst']:.4f} | {p['median']:.4f} | "
                 f"{'yes' if p['front'] else ''} | "
                 + " | ".join(f"{p['errors'][sc]:+.4f}" for sc in scenes) + " |")
    d = next(p for p in points if p["setting"] == "default")
    dom = dominators(points)
    L.append("")
    if not dom:
        L.append(f"The default sits on the Pareto front (time 1, worst |Z0 error| {d['worst']:.4f} m).")
    else:
        L.append("The default is NOT on the Pareto front; dominated by:")
        for p in sorted(dom, key=lambda p: p["x"]):
            L.append(f"- {p['setting']}: time {p['x']:.3f}x the default's ({100 * (p['x'] - 1):+.1f} %, "
                     f"standard error {100 * p['log_se']:.1f} %), worst |Z0 error| "
                     f"{p['worst']:.4f} m against {d['worst']:.4f} m ({p['worst'] - d['worst']:+.4f} m)")
    return "\n".join(L)


def figure(points: list[dict], clock: str, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 6), dpi=120)
    pts = [p for p in points if p["ok"]]
    for p in pts:
        ax.plot([p["x"]] * 2, [p["median"], p["worst"]], color="0.8", lw=0.8, zorder=1)
    ax.scatter([p["x"] for p in pts], [p["median"] for p in pts], marker="_", color="0.5", s=60,
               zorder=2, label="median over geometries")
    for p in pts:  # the time's 95 % interval (2 standard errors of the log ratio)
        lo, hi = p["x"] * math.exp(-2 * p["log_se"]), p["x"] * math.exp(2 * p["log_se"])
        ax.plot([lo, hi], [p["worst"]] * 2, color="tab:blue", lw=0.8, alpha=0.5, zorder=1)
    on = [p for p in pts if p["front"]]
    off = [p for p in pts if not p["front"]]
    ax.scatter([p["x"] for p in off], [p["worst"] for p in off], color="tab:blue", s=30, zorder=3,
               label="worst over geometries")
    ax.scatter([p["x"] for p in on], [p["worst"] for p in on], color="tab:red", s=45, zorder=4,
               label="on the Pareto front (no setting faster beyond 2 s.e. and as accurate)")
    on.sort(key=lambda p: p["x"])
    xmax = max(p["x"] for p in pts) * 1.05
    ax.step([p["x"] for p in on] + [xmax], [p["worst"] for p in on] + [on[-1]["worst"]], where="post",
            color="tab:red", lw=1.2, zorder=2)
    d = next(p for p in pts if p["setting"] == "default")
    if d["spread"] == d["spread"]:
        ax.axvspan(1 - d["spread"] / 2, 1 + d["spread"] / 2, color="0.93", zorder=0,
                   label="the default's repetition spread (max - min)")
    ax.scatter([d["x"]], [d["worst"]], s=260, facecolors="none", edgecolors="k", lw=1.5, zorder=5,
               label="default")
    for p in pts:
        ax.annotate(p["setting"], (p["x"], p["worst"]), xytext=(5, 3), textcoords="offset points",
                    fontsize=7.5)
    ax.set_yscale("log")
    ax.set_xlabel(f"{clock.split(' ')[0]} time of `melange run` (fresh process) relative to the default's, "
                  "geometric mean over the geometries")
    ax.set_ylabel("|Z0 error| (m), worst over the geometries")
    ax.set_title(title, fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help=f"geometries {', '.join(QUICK_GEOMETRIES)}, "
                    f"settings {', '.join(QUICK_SETTINGS)}, 1 rep")
    ap.add_argument("--large", action="store_true",
                    help="add the pipeline benchmark's 15 M-pixel 2 m strip (data/scene_large) as a geometry")
    ap.add_argument("--geometries", default=None,
                    help=f"comma-separated, instead of the default six (names: {', '.join(GEOMETRIES)}, "
                    f"{LARGE}); the rows' variant is 'custom'")
    ap.add_argument("--reps", type=int, default=None, help="repetitions (default 3, --quick 1)")
    ap.add_argument("--threads", type=int, default=1, help="NUMBA_NUM_THREADS etc. of the child")
    ap.add_argument("--clock", choices=("auto", "cpu", "wall"), default="auto",
                    help="time of the Pareto front (auto: cpu when the load is high)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the shuffled order")
    ap.add_argument("--report-only", action="store_true", help="the last full run's table and figure again")
    args = ap.parse_args()
    if args.report_only:
        with CSV_PATH.open(newline="") as f:
            rows = [r for r in csv.DictReader(f) if r["variant"] == "full"]
        rows = [r for r in rows if r["date"] == rows[-1]["date"]]
        variant = "full"
    else:
        variant = "quick" if args.quick else "custom" if args.geometries else "full"
        names = (QUICK_GEOMETRIES if args.quick else tuple(GEOMETRIES)) + ((LARGE,) if args.large else ())
        if args.geometries:
            names = tuple(args.geometries.split(","))
            unknown = [n for n in names if n not in GEOMETRIES and n != LARGE]
            if unknown:
                ap.error(f"unknown geometries: {', '.join(unknown)}")
        settings = QUICK_SETTINGS if args.quick else tuple(SETTINGS)
        reps = args.reps or (1 if args.quick else 3)
        t0 = time.perf_counter()
        rows = run(names, settings, reps, args.threads, args.seed, variant)
        log(f"{len(rows)} runs in {(time.perf_counter() - t0) / 60:.1f} min")
        append_rows(CSV_PATH, rows)
    points, clock = summarize(rows, args.clock)
    print(report(points, clock, rows))
    png = (RESULTS / "speed_accuracy.png" if variant == "full"
           else DATA.parent / f"speed_accuracy_{variant}.png")
    n = len({r["scene"] for r in rows})
    reps_n = max(int(r["rep"]) for r in rows) + 1
    figure(points, clock, png, f"melange run: {len(points)} settings on {n} generated geometries, "
           f"median of {reps_n} repetitions\nPareto front on {clock}")
    print(f"figure: {png.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
