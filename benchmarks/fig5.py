"""The paper's Fig. 5 in the paper's own regime (Table 1's soft contacts; issue #18).

Runs, each a ``melange simulate`` subprocess on ``config/simulate/paper_table1_{straight,rugged}.toml``
with overrides (one thread each, so that ``--jobs`` runs share the cores):

* ``fig5``: the four piles of Fig. 5a, H_ini = 378, 281, 178 and 84 m, straight and rugged walls, at
  the study's speed-up ``S_STUDY``.  The iceberg count scales with H_ini from the paper's 10,900
  icebergs at 378 m (35.4-141.4 m, its size ratios);
* ``speedup``: the thin pile (84 m) on both wall types at S = 40, 20 and 10 (straight also 5 and
  2, and 1, the paper's own speed), and the thick pile (378 m) at S = 20 (straight also 10):
  F/W against S;
* ``factors``: the thin pile on both wall types with one difference from our set-up at a time
  (``FACTORS``): deposited without iceberg friction (Table 1's restored for the push: a denser
  initial pile), the exact immersed-cube buoyancy every step, true cubes;
* ``half``: the paper's smaller icebergs (half size) in the thin straight pile, in a fjord of half
  the width and length;
* ``velocity``: the paper's velocity test (§3.4), the 281 m pile on both wall types at S = 2 and 1
  (86.4 and 43.2 m/day; S = 40 is in ``fig5``), 5-6 h (S = 2) and 10-12 h (S = 1) a run on one
  core: ``--set all`` leaves it out, ``--set velocity`` runs it.

Usage::

    .venv/bin/python benchmarks/fig5.py run [--set GROUP|all] [--names A,B] [--jobs 2] [--work DIR]
    .venv/bin/python benchmarks/fig5.py report [--work DIR]
    .venv/bin/python benchmarks/fig5.py status [--work DIR]   # a line per run file: status, days, hours

``run`` skips runs whose run file is complete and continues (``--resume``) one that was stopped from
outside while running, so a run of several hours can span sessions.  ``report`` appends one row
per run file to ``benchmarks/results/simulate_fig5.csv`` (date, commit, machine), prints the Fig. 5b table in
Markdown with H0 and phi0 in both conventions (as simulated, and the paper's for cubes), the F/W trend
test and the velocity test, and draws ``docs/figures/fig5_paper_regime.png`` (5a: F/W(t); 5b and 5c:
steady F/W against H0 in each convention with Eq. 5 at phi0 = 0.5 and 1.0, markers coloured by
phi0, a collapsed pile's peak and minimum joined), ``docs/figures/fig5_speedup.png`` and, once a
velocity run is complete, ``docs/figures/fig5_velocity.png`` (the 281 m pile's F/W(t) at each S).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from _results import append_rows  # noqa: E402

from melange_cli.simulate.diagnostics import eq5_force  # noqa: E402

CFG = ROOT / "config" / "simulate"
WORK = ROOT / "benchmarks" / "data" / "simulate_fig5"
RESULTS = ROOT / "benchmarks" / "results" / "simulate_fig5.csv"
FIGURES = ROOT / "docs" / "figures"
S_STUDY = 40.0  # the speed-up of the Fig. 5 series (the `speedup` group shows what it costs)
PAPER_COUNT, PAPER_H_INI = 10_900, 378.0  # the paper's thick pile (§3.4)
THICKNESSES = (378.0, 281.0, 178.0, 84.0)  # H_ini of Fig. 5a's piles (m)
VELOCITY_S = (2.0, 1.0)  # the velocity test's speed-ups on the 281 m pile (86.4 and 43.2 m/day)
LONG = ("velocity",)  # groups that `--set all` leaves out: about 32 core-hours, started by name
PAPER_VELOCITY_SPREAD = {"straight": 0.04, "rugged": 0.08}  # §3.4: largest F/W difference over V


def count_for(h_ini: float) -> int:
    """Icebergs of a pile of initial thickness ``h_ini`` (m): the paper's 10,900 at 378 m, scaled."""
    return int(round(PAPER_COUNT * h_ini / PAPER_H_INI))


FACTORS = {  # run-name suffix -> the one change (the speed-up is the `speedup` group)
    "mu0deposit": {"protocol.deposit_friction": 0.0},  # a denser initial pile (phi_ini)
    "exact": {"water.buoyancy": "exact", "water.buoyancy_interval": 0.1},  # cube buoyancy, every step
    "box": {"particles.shape": "box"},  # true cubes instead of volume-equivalent spheres
    # a tenth of our drag law's C_w; the surrogate held 5 s then drives the heave unstable (a 52 m/s
    # blow-up at the push), so this one runs with the exact buoyancy and is compared with "exact"
    "exact_drag0.05": {"water.buoyancy": "exact", "water.buoyancy_interval": 0.1,
                       "water.drag_coefficient": 0.05},
}
FACTOR_BASE = {"exact_drag0.05": "exact"}  # the run a factor is compared with, if not the base


HALF = {"particles.distribution": "half", "geometry.width": 500.0, "geometry.length": 1500.0,
        "numerics.dt": 0.05,  # the stiffness limit halves with the size
        "water.buoyancy_interval": 1.0}  # a 17.7 m iceberg's heave (7.9 s) keeps swinging at 5 s


def _spec(walls: str, h: float, s: float, **extra) -> tuple[str, str, dict]:
    over = {"particles.count": count_for(h), "protocol.speedup": s, "numerics.threads": 1} | extra
    return walls, f"paper_table1_{walls}.toml", over


def _runs() -> dict[str, tuple[str, str, dict, float]]:
    """name -> (group, base config, overrides, H_ini target)."""
    runs = {}
    for h in THICKNESSES:
        for walls in ("straight", "rugged"):
            _, base, over = _spec(walls, h, S_STUDY)
            runs[f"t1_{walls}_H{h:.0f}_S{S_STUDY:.0f}"] = ("fig5", base, over, h)
    for s in (20.0, 10.0, 5.0, 2.0, 1.0):
        for walls in ("straight", "rugged") if s > 5 else ("straight",):
            _, base, over = _spec(walls, 84.0, s)
            runs[f"t1_{walls}_H84_S{s:.0f}"] = ("speedup", base, over, 84.0)
    # does the thick pile depend on S as the thin one does? (rugged: -3 % from S = 40 to 20)
    for walls, s in (("straight", 20.0), ("rugged", 20.0), ("straight", 10.0)):
        _, base, over = _spec(walls, 378.0, s)
        runs[f"t1_{walls}_H378_S{s:.0f}"] = ("speedup", base, over, 378.0)
    # the paper's velocity test (§3.4 and its SI: the 280 m pile at 21.6, 43.2 and 86.4 m/day, F/W
    # within 4 % straight and 8 % rugged): the 281 m pile at 86.4 and 43.2 m/day (S = 2 and 1)
    for s in VELOCITY_S:
        for walls in ("straight", "rugged"):
            _, base, over = _spec(walls, 281.0, s)
            runs[f"t1_{walls}_H281_S{s:.0f}"] = ("velocity", base, over, 281.0)
    # one factor at a time on the thin pile: each a single difference from the paper's set-up
    for walls in ("straight", "rugged"):
        for suffix, extra in FACTORS.items():
            _, base, over = _spec(walls, 84.0, S_STUDY, **extra)
            runs[f"t1_{walls}_H84_S{S_STUDY:.0f}_{suffix}"] = ("factors", base, over, 84.0)
    # the paper's smaller icebergs (17.7-70.7 m): the thin straight pile in a fjord of half the width
    # and length (L / W = 3 kept; the same pile at full size in the full fjord is 8 x the icebergs)
    _, base, over = _spec("straight", 84.0, S_STUDY, **HALF)
    over["particles.count"] = 2 * count_for(84.0)  # 8 x per volume, a quarter of the area
    runs[f"t1_straight_H84_S{S_STUDY:.0f}_half"] = ("half", base, over, 84.0)
    return runs


RUNS = _runs()


def run_one(name: str, work: Path) -> str:
    from melange_cli.io.simrun import read_run

    nc = work / f"{name}.nc"
    melange = str(ROOT / ".venv" / "bin" / "melange")
    status = read_run(nc)["status"] if nc.exists() else None
    if status == "complete":
        return f"{name}: complete already"
    if status == "running":  # stopped from outside (a session's end): go on from its last snapshot
        cmd = [melange, "simulate", "--resume", str(nc)]
    else:
        _, base, over, _ = RUNS[name]
        sets = [a for k, v in over.items() for a in ("--set", f"{k}={v}")]
        cmd = [melange, "simulate", str(CFG / base), "-o", str(nc), "--overwrite", *sets]
    t0 = time.perf_counter()
    with open(work / f"{name}.log", "a") as log:  # progress lines land as they come
        res = subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT)
    return f"{name}: exit {res.returncode} after {time.perf_counter() - t0:.0f} s"


def cmd_run(args) -> None:
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    names = [n for n, (g, *_) in RUNS.items() if args.set == g or (args.set == "all" and g not in LONG)]
    if args.names:
        names = [n for n in names if n in args.names.split(",")]
    with ThreadPoolExecutor(args.jobs) as ex:
        for msg in ex.map(lambda n: run_one(n, work), names):
            print(msg, flush=True)


def _push_days(rec: dict) -> float:
    """Days of push in a run file."""
    ser = rec["series"]
    days = np.asarray(ser["days"], float)[np.asarray(ser["phase"]) >= 2]
    return float(days.max()) if days.size else 0.0


def row_of(name: str, rec: dict) -> dict:
    """The CSV row of one run file: set-up, initial state, steady state, overlaps, cost."""
    s, cfg = rec["summary"], rec["config"]
    ini, end = s.get("initial", {}), s.get("overlap_end", {})
    settled = ini.get("overlap_settled", {})
    group, _, _, h_target = RUNS[name]
    fw, h0, phi0 = s.get("F_W_mean"), s.get("H0_mean"), s.get("phi0_mean")
    h_ini, g = ini.get("H_ini_mean_m"), cfg["geometry"]
    # the paper's phi_ini: ice volume over H_ini x L x W (10,900 icebergs in 378 m: 0.89)
    phi_ini = (float(np.sum(np.asarray(rec["size"], float) ** 3)) / (h_ini * g["length"] * g["width"])
               if h_ini else None)
    lo = eq5_force(0.5, h0) if h0 else None
    hi = eq5_force(1.0, h0) if h0 else None
    return {
        "run": name, "group": group, "status": rec["status"].split(":")[0],
        "push_days": _push_days(rec), "walls": cfg["geometry"]["walls"],
        "shape": cfg["particles"]["shape"], "n_icebergs": s.get("n_icebergs"),
        "youngs_modulus_pa": cfg["contact"]["youngs_modulus"], "dt_s": cfg["numerics"]["dt"],
        "speedup": cfg["protocol"]["speedup"], "buoyancy": cfg["water"]["buoyancy"],
        "deposit_friction": cfg["protocol"].get("deposit_friction", -1.0),
        "H_ini_target_m": h_target, "H_ini_m": h_ini, "phi_ini": phi_ini,
        "H0_m": h0, "H0_min_m": s.get("H0_spatial_min"), "H0_max_m": s.get("H0_spatial_max"),
        "phi0": phi0, "F_W_n_per_m": fw, "F_W_std": s.get("F_W_std"), "F_W_min": s.get("F_W_min"),
        "F_W_max": s.get("F_W_max"), "F_W_side": s.get("F_W_side_mean"),
        "F_W_bulge": s.get("F_W_bulge_mean"), "F_W_drag": s.get("F_W_drag_mean"),
        "terminus_stress_ratio": s.get("terminus_stress_ratio"),
        "eq5_phi0_0.5": lo, "eq5_phi0_1.0": hi,
        "F_W_over_eq5_phi0": s.get("F_W_over_eq5"),
        "band_position": (fw - lo) / (hi - lo) if fw and lo else None,  # 0: the 0.5 line, 1: the 1.0
        "overlap_settled_median": settled.get("median"), "overlap_settled_p95": settled.get("p95"),
        "overlap_settled_max": settled.get("max"), "overlap_end_median": end.get("median"),
        "overlap_end_p95": end.get("p95"), "overlap_end_max": end.get("max"),
        "wall_time_s": s.get("wall_time_s"), "ms_per_step": s.get("ms_per_step"),
        "steps": s.get("steps"),
    } | cube_columns(rec, fw)


def cube_columns(rec: dict, fw: float | None) -> dict:
    """The columns added by issue 31: H0 and phi0 by the paper's definitions for the cubes the
    spheres stand for (the cubes' extent, their volume less the overlap lenses), from the run's own
    series where it has them, else from its steady-window snapshots; F/W over Eq. 5 at them; the
    F/W trend over the window; Fig. 5b's peak and minimum."""
    from melange_cli.simulate.record import remeasure

    s = rec["summary"]
    m = remeasure(rec)
    if np.isfinite(s.get("H0_cube_mean") or np.nan):  # the run recorded them at every sample
        src = "series"
        h0, phi0 = s["H0_cube_mean"], s["phi0_cube_mean"]
        h0min, h0max = s["H0_cube_spatial_min"], s["H0_cube_spatial_max"]
        raw, lens, layers = s["phi0_cube_raw_mean"], s["lens_fraction0_mean"], s["layers0_mean"]
    else:
        src = f"{m['n_snapshots']} snapshots"
        h0, phi0, h0min, h0max = m["H0_cube"], m["phi0_cube"], m["H0_cube_min"], m["H0_cube_max"]
        raw, lens, layers = m["phi0_cube_raw"], m["lens_fraction0"], m["layers0"]
    ok = fw and np.isfinite(h0) and np.isfinite(phi0)
    eq5 = eq5_force(phi0, h0) if ok else None
    old = eq5_force(m["phi0_sphere"], m["H0_sphere"]) if np.isfinite(m["H0_sphere"]) else None
    lo, hi = (eq5_force(0.5, h0), eq5_force(1.0, h0)) if ok else (None, None)
    tr, co = m["F_W_trend"], m["F_W_collapse"]
    return {
        "cube_measured_from": src, "h0_sphere_snap_m": m["H0_sphere"], "phi0_sphere_snap": m["phi0_sphere"],
        "h0_cube_m": h0, "h0_cube_min_m": h0min, "h0_cube_max_m": h0max, "phi0_cube": phi0,
        "phi0_cube_no_lens": raw, "lens_fraction0": lens, "layers0": layers, "layers0_end": m["layers0_end"],
        "eq5_cube": eq5, "fw_over_eq5_cube": fw / eq5 if eq5 else None,
        "eq5_cube_phi0_0.5": lo, "eq5_cube_phi0_1.0": hi,
        "band_position_cube": (fw - lo) / (hi - lo) if lo else None,
        "eq5_sphere_over_cube_snap": old / eq5 if old and eq5 else None,
        "fw_trend_n_eff": tr["n_eff"], "fw_mean_se": tr["mean_se"], "fw_drift_rel": tr["drift_rel"],
        "fw_drift_ci_lo_rel": tr["drift_ci"][0] / tr["mean"] if tr["mean"] else None,
        "fw_drift_ci_hi_rel": tr["drift_ci"][1] / tr["mean"] if tr["mean"] else None,
        "fw_steady": tr["steady"], "fw_peak": co["F_W_peak"], "fw_peak_day": co["peak_day"],
        "fw_min_after_peak": co["F_W_min_after_peak"], "fw_min_day": co["min_day"],
        "collapsed": co["collapsed"], "monolayer_end": co["monolayer_end"],
    }  # fmt: skip


def _fmt(v, spec: str) -> str:
    return "" if v is None or (isinstance(v, float) and not np.isfinite(v)) else format(v, spec)


def _mega(v) -> str:
    """N/m as 10^6 N/m, two decimals ('' when missing)."""
    return _fmt(v / 1e6 if v is not None else None, ".2f")


def _label(r: dict, name: str | None = None) -> str:
    """The run's name, with the day a guard stopped it."""
    name = name or r["run"]
    return name if r["status"] == "complete" else f"{name} (stopped at day {r['push_days']:.1f})"


def table(rows: list[dict]) -> str:
    head = ("| run | N | S | H_ini target / reached (m) | phi_ini | H0 (m) | phi0 | F/W (10^6 N/m) "
            "| Eq. 5 at phi0 0.5 / 1.0 | position in the band | overlap settled / end, p95 (r) "
            "| wall time (min) |")
    out = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in rows:
        out.append(
            f"| {_label(r)} | {r['n_icebergs']} | {r['speedup']:g} | {r['H_ini_target_m']:.0f} / "
            f"{_fmt(r['H_ini_m'], '.0f')} | {_fmt(r['phi_ini'], '.2f')} | {_fmt(r['H0_m'], '.0f')} | "
            f"{_fmt(r['phi0'], '.2f')} | {_mega(r['F_W_n_per_m'])} ± {_mega(r['F_W_std'])} | "
            f"{_mega(r['eq5_phi0_0.5'])} / {_mega(r['eq5_phi0_1.0'])} | {_fmt(r['band_position'], '.2f')} | "
            f"{_fmt(r['overlap_settled_p95'], '.2f')} / {_fmt(r['overlap_end_p95'], '.2f')} | "
            f"{_fmt(r['wall_time_s'] / 60 if r['wall_time_s'] else None, '.1f')} |")
    return "\n".join(out)


def factor_table(rows: list[dict]) -> str:
    """One difference at a time on the thin pile (S_STUDY, each wall type): F/W against the base
    run's, and where it puts the pile in the band (0: the phi0 = 0.5 line, 1: the 1.0 line)."""
    by = {r["run"]: r for r in rows}
    out = ["| walls | change | F/W (10^6 N/m) | change in F/W | H0 (m) | phi0 | position in the band "
           "| drag's share of F/W |", "|---|---|---|---|---|---|---|---|"]
    for walls in ("straight", "rugged"):
        base = by.get(f"t1_{walls}_H84_S{S_STUDY:.0f}")
        if base is None:
            continue
        changes = [("none (base)", base)]
        changes += [(f"S = {s:g}", by[n]) for s in (20.0, 10.0, 5.0, 2.0, 1.0)
                    if (n := f"t1_{walls}_H84_S{s:.0f}") in by]
        changes += [(k, by[n]) for k in FACTORS if (n := f"{base['run']}_{k}") in by]
        for what, r in changes:
            ref = by.get(f"{base['run']}_{FACTOR_BASE[what]}", base) if what in FACTOR_BASE else base
            against = ("" if what not in FACTOR_BASE else f" (against {FACTOR_BASE[what]})"
                       if ref is not base else " (two changes, against the base)")
            label = _label(r, what + against)
            out.append(
                f"| {walls} | {label} | {_mega(r['F_W_n_per_m'])} | "
                f"{100 * (r['F_W_n_per_m'] / ref['F_W_n_per_m'] - 1):+.0f} % | {_fmt(r['H0_m'], '.0f')} | "
                f"{_fmt(r['phi0'], '.2f')} | {_fmt(r['band_position'], '.2f')} | "
                f"{_fmt(-r['F_W_drag'] / r['F_W_n_per_m'], '.2f')} |")
    return "\n".join(out)


def convention_table(rows: list[dict]) -> str:
    """F/W over Eq. 5 at each run's H0 and phi0 as simulated (the spheres' extent, iceberg volumes)
    and by the paper's definitions for the cubes they stand for (issue 31)."""
    out = ["| run | S | F/W (10^6 N/m) | H0 old / new (m) | phi0 old / new (no lens) | lens share | layers "
           "| Eq. 5 old / new (10^6 N/m) | F/W / Eq. 5 old / new | band position old / new |",
           "|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        eq5_old = eq5_force(r["phi0"], r["H0_m"]) if r["H0_m"] and r["phi0"] else None
        out.append(
            f"| {_label(r)} | {r['speedup']:g} | {_mega(r['F_W_n_per_m'])} | {_fmt(r['H0_m'], '.0f')} / "
            f"{_fmt(r['h0_cube_m'], '.0f')} | {_fmt(r['phi0'], '.2f')} / {_fmt(r['phi0_cube'], '.2f')} "
            f"({_fmt(r['phi0_cube_no_lens'], '.2f')}) | {_fmt(r['lens_fraction0'], '.3f')} | "
            f"{_fmt(r['layers0'], '.1f')} | {_mega(eq5_old)} / {_mega(r['eq5_cube'])} | "
            f"{_fmt(r['F_W_over_eq5_phi0'], '.2f')} / {_fmt(r['fw_over_eq5_cube'], '.2f')} | "
            f"{_fmt(r['band_position'], '.2f')} / {_fmt(r['band_position_cube'], '.2f')} |")
    return "\n".join(out)


def trend_table(rows: list[dict]) -> str:
    """Is F/W steady over the window (OLS drift with its 95 % interval, the samples' autocorrelation
    allowed for), and where it collapses, its peak and minimum (Fig. 5b)."""
    out = ["| run | F/W mean ± s.e. (10^6 N/m) | n_eff | drift over the window (% of mean) [95 % CI] "
           "| steady | peak / later minimum (10^6 N/m, day) | collapsed | one iceberg thick at the end |",
           "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        pct = [None if v is None else 100 * v for v in
               (r["fw_drift_rel"], r["fw_drift_ci_lo_rel"], r["fw_drift_ci_hi_rel"])]  # fmt: skip
        out.append(
            f"| {_label(r)} | {_mega(r['F_W_n_per_m'])} ± {_mega(r['fw_mean_se'])} | "
            f"{_fmt(r['fw_trend_n_eff'], '.0f')} | {_fmt(pct[0], '+.1f')} [{_fmt(pct[1], '+.1f')}, "
            f"{_fmt(pct[2], '+.1f')}] | {'yes' if r['fw_steady'] else 'no'} | {_mega(r['fw_peak'])} "
            f"(day {_fmt(r['fw_peak_day'], '.1f')}) / {_mega(r['fw_min_after_peak'])} (day "
            f"{_fmt(r['fw_min_day'], '.1f')}) | {'yes' if r['collapsed'] else 'no'} | "
            f"{'yes' if r['monolayer_end'] else 'no'} ({_fmt(r['layers0_end'], '.1f')} layers) |")
    return "\n".join(out)


def velocity_table(rows: list[dict]) -> str:
    """The paper's velocity test: the 281 m pile's F/W at each terminus speed against the paper's
    statement (over 21.6-86.4 m/day, F/W within 4 % on straight walls and 8 % on rugged ones), with
    the difference's standard error and the share of F/W the water drag carries."""
    out = ["| walls | S | V (m/day) | F/W ± std (10^6 N/m) | F/W / Eq. 5 old / new | against S = 1 ± s.e. "
           "| drag's share of F/W | the paper's largest difference |",
           "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for walls in ("straight", "rugged"):
        sel = sorted((r for r in rows if r["H_ini_target_m"] == 281.0 and r["walls"] == walls
                      and r["group"] in ("fig5", "velocity") and r["F_W_n_per_m"]),
                     key=lambda r: r["speedup"])  # fmt: skip
        ref = next((r for r in sel if r["speedup"] == 1.0), None)
        for r in sel:
            rel = 100 * (r["F_W_n_per_m"] / ref["F_W_n_per_m"] - 1) if ref else None
            # the ratio's standard error from each mean's (autocorrelation allowed for): + 0 for S = 1
            rel_se = ""
            if ref and r is not ref and r["fw_mean_se"] and ref["fw_mean_se"]:
                ratio = r["F_W_n_per_m"] / ref["F_W_n_per_m"]
                cv = np.hypot(r["fw_mean_se"] / r["F_W_n_per_m"], ref["fw_mean_se"] / ref["F_W_n_per_m"])
                rel_se = f" ± {100 * ratio * cv:.1f}"
            out.append(
                f"| {walls} | {r['speedup']:g} | {43.2 * r['speedup']:g} | {_mega(r['F_W_n_per_m'])} ± "
                f"{_mega(r['F_W_std'])} | {_fmt(r['F_W_over_eq5_phi0'], '.2f')} / "
                f"{_fmt(r['fw_over_eq5_cube'], '.2f')} | {_fmt(rel, '+.1f')}{rel_se} % | "
                f"{_fmt(-r['F_W_drag'] / r['F_W_n_per_m'], '.3f')} | "
                f"{100 * PAPER_VELOCITY_SPREAD[walls]:.0f} % (S = 0.5-2) |")
    return "\n".join(out)


def _speedup_series(rows: list[dict]) -> dict[tuple[str, float], list[dict]]:
    """(walls, H_ini target) -> the runs of the study's set-up at each speed-up S, by S."""
    out: dict[tuple[str, float], list[dict]] = {}
    for r in rows:
        if r["group"] in ("fig5", "speedup", "velocity") and r["F_W_n_per_m"]:
            out.setdefault((r["walls"], r["H_ini_target_m"]), []).append(r)
    return {k: sorted(v, key=lambda r: r["speedup"]) for k, v in out.items() if len(v) >= 2}


def power_fit(sel: list[dict]) -> tuple[float, float]:
    """F/W = F_1 S^p through the runs (least squares in log-log): (F_1 in N/m, p).  F/W falls by
    about the same fraction per halving of S (thin straight pile: 22, 21, 20 %), a power law."""
    p, logf1 = np.polyfit(np.log([r["speedup"] for r in sel]), np.log([r["F_W_n_per_m"] for r in sel]), 1)
    return float(np.exp(logf1)), float(p)


def speedup_fit(rows: list[dict]) -> str:
    """Per pile and wall type: F/W at each S, the change per halving of S, and the power law's F/W
    at the paper's terminus speed (S = 1) against Eq. 5's band."""
    out = []
    for (walls, h), sel in _speedup_series(rows).items():
        f1, p = power_fit(sel)
        last = sel[0]
        lo, hi = last["eq5_phi0_0.5"], last["eq5_phi0_1.0"]
        pts = ", ".join(f"S {r['speedup']:g}: {r['F_W_n_per_m'] / 1e6:.2f}" for r in sel)
        out.append(f"{walls}, H_ini {h:.0f} m: F/W (10^6 N/m) {pts}; {100 * (2**-p - 1):+.0f} % per halving "
                   f"of S; at S = 1 {f1 / 1e6:.2f}e6 N/m = {f1 / lo:.2f} x the phi0 = 0.5 line, "
                   f"{f1 / hi:.2f} x the 1.0 line (H0 {last['H0_m']:.0f} m at S = {last['speedup']:g})")
    return "\n".join(out)


# Fig. 5b's axes and colours by each convention: (title, H0, its min and max, phi0) columns
OLD = ("(b) H0, phi0 as simulated: spheres' extent (0.62 a), iceberg volumes", "H0_m", "H0_min_m",
       "H0_max_m", "phi0")
NEW = ("(c) the paper's for cubes: their extent (a/2), volumes less the overlap lenses", "h0_cube_m",
       "h0_cube_min_m", "h0_cube_max_m", "phi0_cube")


def _fig5b(fig, ax, rows: list[dict], conv: tuple) -> None:
    """Steady F/W against H0 with Eq. 5 at phi0 = 0.5 and 1.0, markers coloured by phi0, in one
    convention; a pile that collapses shows its peak and minimum joined by a grey line, the minimum
    a pentagram where it ends one iceberg thick (Fig. 5b); open markers: each series' lowest S."""
    title, hk, lok, hik, pk = conv
    shown = [r for r in rows if r["group"] == "fig5" and r["F_W_n_per_m"] and _num(r.get(hk))]
    if not shown:
        ax.set_title(title + " (no data)", fontsize=8)
        return
    h = np.linspace(0.0, 1.1 * max(r[hk] for r in shown), 100)
    for phi, ls in ((0.5, ":"), (1.0, "--")):
        ax.plot(h, eq5_force(phi, h) / 1e6, "k" + ls, lw=1, label=f"Eq. 5, phi0 = {phi}")
    for r in shown:
        if r.get("collapsed") in (True, "True"):
            lo, hi = float(r["fw_min_after_peak"]) / 1e6, float(r["fw_peak"]) / 1e6
            ax.plot([r[hk], r[hk]], [lo, hi], "-", color="0.5", lw=0.8, zorder=1)
            mono = r.get("monolayer_end") in (True, "True")
            ax.scatter([r[hk]], [lo], c=[r[pk]], cmap="viridis", vmin=0.4, vmax=0.9, s=90,
                       marker="*" if mono else "o", edgecolors="k", zorder=2)
            ax.scatter([r[hk]], [hi], c=[r[pk]], cmap="viridis", vmin=0.4, vmax=0.9, s=40,
                       marker="o" if r["walls"] == "straight" else "^", edgecolors="k", zorder=2)
        elif _num(r.get(lok)):
            ax.errorbar(r[hk], r["F_W_n_per_m"] / 1e6, yerr=r["F_W_std"] / 1e6,
                        xerr=[[r[hk] - r[lok]], [r[hik] - r[hk]]], fmt="none", ecolor="0.5",
                        elinewidth=0.7, zorder=1)  # fmt: skip
    sc = None
    for walls, marker in (("straight", "o"), ("rugged", "^")):
        sel = [r for r in shown if r["walls"] == walls and r.get("collapsed") not in (True, "True")]
        if sel:
            sc = ax.scatter([r[hk] for r in sel], [r["F_W_n_per_m"] / 1e6 for r in sel],
                            c=[r[pk] for r in sel], cmap="viridis", vmin=0.4, vmax=0.9,
                            s=65, marker=marker, edgecolors="k", zorder=2, label=f"{walls} walls")
    if sc is not None:
        fig.colorbar(sc, ax=ax, label="phi0 at the terminus")
    for (walls, _), sel in _speedup_series(rows).items():  # where each pile goes at lower S
        study = [r for r in sel if r["speedup"] == S_STUDY]
        low = sel[0]
        if not study or low["speedup"] >= S_STUDY or not _num(low.get(hk)):
            continue
        m = "o" if walls == "straight" else "^"
        ax.plot([study[0][hk], low[hk]], [study[0]["F_W_n_per_m"] / 1e6, low["F_W_n_per_m"] / 1e6],
                "-", color="0.5", lw=0.8, zorder=1)
        ax.plot(low[hk], low["F_W_n_per_m"] / 1e6, m, mfc="none", mec="k", ms=8, zorder=2)
        ax.annotate(f"S = {low['speedup']:g}", (low[hk], low["F_W_n_per_m"] / 1e6), fontsize=7,
                    xytext=(4, -10), textcoords="offset points")
    ax.set_xlabel("steady H0 (m)")
    ax.set_ylabel("steady F/W (10$^6$ N/m)")
    ax.set_title(title, fontsize=8)
    ax.legend(fontsize=7, loc="upper left")


def _num(v) -> bool:
    """A finite number (CSV text, None and NaN are not)."""
    return isinstance(v, int | float) and not isinstance(v, bool) and np.isfinite(v)


def figures(runs: dict, rows: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    FIGURES.mkdir(parents=True, exist_ok=True)
    colour = dict(zip(THICKNESSES, ("tab:red", "tab:blue", "tab:cyan", "k"), strict=True))
    fig, (a, b, c) = plt.subplots(1, 3, figsize=(18, 5.0))
    for r in rows:
        if r["group"] != "fig5":
            continue
        ser = runs[r["run"]]["series"]
        push = np.asarray(ser["phase"]) >= 2
        a.plot(np.asarray(ser["days"])[push], np.asarray(ser["F_W"])[push] / 1e6,
               ls="-" if r["walls"] == "rugged" else "--", color=colour[r["H_ini_target_m"]],
               label=f"H_ini {r['H_ini_target_m']:.0f} m, {r['walls']}")
    a.axvspan(5, 15, color="0.92", zorder=0)
    a.set(xlabel="terminus-equivalent time (days)", ylabel="F/W (10$^6$ N/m)",
          title=f"(a) F/W(t), Table 1's regime, S = {S_STUDY:g}")
    a.legend(fontsize=7, ncol=2)
    for panel, conv in ((b, OLD), (c, NEW)):
        _fig5b(fig, panel, rows, conv)
    fig.tight_layout()
    fig.savefig(FIGURES / "fig5_paper_regime.png", dpi=120)
    plt.close(fig)

    series = _speedup_series(rows)
    if series:
        fig, (ax, rel) = plt.subplots(1, 2, figsize=(12, 4.5))
        for (walls, h), sel in series.items():
            m = "o" if walls == "straight" else "^"
            sp = np.array([r["speedup"] for r in sel])
            fw = np.array([r["F_W_n_per_m"] for r in sel])
            rel.plot(sp, fw / fw[-1], m + "-", color=colour[h], label=f"{walls}, H_ini {h:.0f} m")
            if h != 84.0:
                continue
            ax.errorbar(sp, fw / 1e6, yerr=[r["F_W_std"] / 1e6 for r in sel], fmt=m + "-", capsize=3,
                        label=f"{walls}: F/W")
            ax.plot(sp, [-r["F_W_drag"] / 1e6 for r in sel], m + ":", mfc="none",
                    label=f"{walls}: water drag's share")
            f1, p = power_fit(sel)
            s_line = np.geomspace(1.0, sp.max(), 50)
            ax.plot(s_line, f1 * s_line**p / 1e6, "--", color="0.6", lw=1)
            ax.plot(1.0, f1 / 1e6, m, color="0.4", mfc="none", ms=9)
            if walls == "straight":  # both piles end near the same H0 (133-136 m): one pair of lines
                for phi, ls in ((0.5, ":"), (1.0, "--")):
                    ax.axhline(sel[0][f"eq5_phi0_{phi}"] / 1e6, color="k", ls=ls, lw=0.7,
                               label=f"Eq. 5, phi0 = {phi}, H0 {sel[0]['H0_m']:.0f} m")
        ax.set(xlabel="speed-up S of the terminus", ylabel="steady F/W (10$^6$ N/m)",
               title="H_ini 84 m pile (grey: the same drop per halving down to S = 1)")
        ax.legend(fontsize=7)
        rel.set(xlabel="speed-up S of the terminus", ylabel="F/W over F/W at the largest S",
                title="the thin and the thick pile against S")
        rel.legend(fontsize=7)
        for axis in (ax, rel):
            axis.set_xscale("log")
            axis.set_xticks([1, 2, 5, 10, 20, 40], ["1", "2", "5", "10", "20", "40"])
            axis.minorticks_off()
        fig.tight_layout()
        fig.savefig(FIGURES / "fig5_speedup.png", dpi=120)
        plt.close(fig)
    velocity_figure(runs, rows, plt)


def velocity_figure(runs: dict, rows: list[dict], plt) -> None:
    """The velocity test as the paper's SI shows it: the 281 m pile's F/W(t) at each terminus speed,
    one panel per wall type, the steady means over days 5-15 as lines, their spread in the title."""
    sel = [r for r in rows if r["H_ini_target_m"] == 281.0 and r["group"] in ("fig5", "velocity")]
    if not any(r["group"] == "velocity" for r in sel):
        return
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5), sharey=True)
    for ax, walls in zip(axes, ("straight", "rugged"), strict=True):
        mine = sorted((r for r in sel if r["walls"] == walls), key=lambda r: -r["speedup"])
        for r, colour in zip(mine, ("tab:red", "tab:blue", "k"), strict=False):
            ser = runs[r["run"]]["series"]
            push = np.asarray(ser["phase"]) >= 2
            label = f"S = {r['speedup']:g} ({43.2 * r['speedup']:g} m/day)"
            ax.plot(np.asarray(ser["days"])[push], np.asarray(ser["F_W"])[push] / 1e6, "-", lw=0.8,
                    color=colour, label=label)
            ax.plot([5, 15], [r["F_W_n_per_m"] / 1e6] * 2, "--", color=colour, lw=1.5)
        fw = [r["F_W_n_per_m"] for r in mine if r["speedup"] <= 2.0]
        spread = f"{100 * (max(fw) / min(fw) - 1):.0f} %" if len(fw) > 1 else "n/a"
        ax.axvspan(5, 15, color="0.92", zorder=0)
        ax.set(xlabel="terminus-equivalent time (days)",
               title=f"{walls} walls: F/W spread over S = 1-2 {spread} "
                     f"(paper, 21.6-86.4 m/day: {100 * PAPER_VELOCITY_SPREAD[walls]:.0f} %)")
        ax.title.set_fontsize(9)
        ax.legend(fontsize=7)
    axes[0].set_ylabel("F/W (10$^6$ N/m); dashed: steady mean, days 5-15")
    fig.tight_layout()
    fig.savefig(FIGURES / "fig5_velocity.png", dpi=120)
    plt.close(fig)


def cmd_report(args) -> None:
    from melange_cli.io.simrun import read_run

    work = Path(args.work)
    runs = {n: read_run(work / f"{n}.nc") for n in RUNS if (work / f"{n}.nc").exists()}
    if not runs:
        sys.exit(f"{work}: no run files; run `fig5.py run` first")
    # a run still going is left out; one a guard stopped is kept if its push reached the steady
    # window (its means cover the days it ran, `push_days` says how many)
    unfinished = {n: rec["status"] for n, rec in runs.items() if rec["status"] != "complete"
                  and not (rec["status"].startswith("failed") and _push_days(rec) > 5.0)}
    for n, status in unfinished.items():
        print(f"{n}: {status}, left out", file=sys.stderr)
    runs = {n: rec for n, rec in runs.items() if n not in unfinished}
    rows = [row_of(n, rec) for n, rec in runs.items()]
    append_rows(RESULTS, rows, widen=True)
    print(table(rows))
    print()
    print(factor_table(rows))
    print()
    print(speedup_fit(rows))
    print()
    print(convention_table(rows))
    print()
    print(trend_table(rows))
    print()
    print(velocity_table(rows))
    figures(runs, rows)


def cmd_status(args) -> None:
    """A line per run file: its status, the push days it reached and its wall time so far."""
    from melange_cli.io.simrun import read_run

    work = Path(args.work)
    for name, (group, *_) in RUNS.items():
        nc = work / f"{name}.nc"
        if nc.exists():
            rec = read_run(nc)
            print(f"{name:40s} {group:9s} {rec['status'].split(':')[0]:9s} day {_push_days(rec):5.2f} "
                  f"of {rec['config']['protocol']['duration_days']:g}, {rec['wall_time_s'] / 3600:.1f} h")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--set", default="fig5", help=f"group of runs, or all (but {', '.join(LONG)})")
    r.add_argument("--names", help="comma-separated run names")
    r.add_argument("--jobs", type=int, default=1)
    r.add_argument("--work", default=str(WORK))
    for name in ("report", "status"):
        sub.add_parser(name).add_argument("--work", default=str(WORK))
    args = ap.parse_args()
    {"run": cmd_run, "report": cmd_report, "status": cmd_status}[args.cmd](args)


if __name__ == "__main__":
    main()
