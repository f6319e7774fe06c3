"""Mixed precision against float64 on the thin straight pile at S = 2 (issue 31 item 3).

The sphere pair kernel went to mixed precision in 9729b68 (the contact law in float32); its parent
fc4f782 is the float64 engine.  The A/B runs the same pile (``t1_straight_H84_S2`` of
``fig5.py``: 2,422 icebergs, Table 1's regime, S = 2) on each of the two commits, one thread each,
from git worktrees, with a checkpoint (the run file's restart state) every half day, so that a
stopped run goes on with ``--resume``.

Usage::

    .venv/bin/python benchmarks/precision_ab.py commands [--work DIR]   # print them and the time
    .venv/bin/python benchmarks/precision_ab.py compare A.nc B.nc [C.nc ...] [--csv]

``compare`` reports, over days 5-15, the mean of F/W, H0 and phi0 (as simulated and by the
paper's definitions for cubes, from the snapshots) of each run with its standard error (the
samples' autocorrelation allowed for: AR(1) effective sample size, and one-day block means), and
each difference against the first run in units of the combined standard error (|z| < 2: within
the run-to-run noise; the two runs diverge chaotically within days, so they are two realizations
of the same pile).
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from fig5 import RUNS, WORK  # noqa: E402

from melange_cli.simulate.diagnostics import trend_test  # noqa: E402

ARMS = {"mixed": "9729b68", "float64": "fc4f782"}  # the commit that made the kernel mixed, its parent
RUN = "t1_straight_H84_S2"
CSV = ROOT / "benchmarks" / "results" / "precision_ab.csv"  # compare --csv appends here
# float64 over mixed ms/step near 2,400 spheres (simulate.csv: 1.11x at 1,008, 1.21x at 15,360)
FLOAT64_COST = 1.15


def commands(work: Path, trees: Path) -> list[str]:
    """The shell lines of the A/B: worktrees, then each arm's run (and its --resume line)."""
    _, base, over, _ = RUNS[RUN]
    sets = " ".join(f"--set {k}={v}" for k, v in (over | {"output.snapshot_days": 0.5}).items())
    py = ROOT / ".venv" / "bin" / "python"
    lines = [f"mkdir -p {work}"]
    for arm, ref in ARMS.items():
        tree = trees / arm
        lines.append(f"git -C {ROOT} worktree add --detach {tree} {ref}")
    for arm in ARMS:
        tree, nc = trees / arm, work / f"{arm}.nc"
        env = f"cd {tree} && MELANGE_CACHE_DIR={tree}/.numba PYTHONPATH={tree}"
        cli = f"{py} -c 'from melange_cli.cli import main; main()' simulate"
        lines.append(f"# {arm}: start (about the same time as the other; run both at once, one core each)")
        log = f"{work}/{arm}.log"
        lines.append(f"({env} nohup {cli} config/simulate/{base} -o {nc} --overwrite {sets} > {log} 2>&1 &)")
        lines.append(f"# {arm}: after a stop, from its last checkpoint")
        lines.append(f"({env} nohup {cli} --resume {nc} >> {log} 2>&1 &)")
    return lines


def estimate() -> str:
    """Wall time of each arm on one core, from the S = 2 run's own steps and ms/step (its run file
    if it is on disk, else its latest row in simulate_fig5.csv)."""
    nc = WORK / f"{RUN}.nc"
    if nc.exists():
        from melange_cli.io.simrun import read_run

        s = read_run(nc)["summary"]
        steps, ms, wall, src = s["steps"], s["ms_per_step"], s["wall_time_s"], str(nc)
    else:
        with open(ROOT / "benchmarks/results/simulate_fig5.csv", newline="") as f:
            rows = [r for r in csv.DictReader(f) if r["run"] == RUN]
        if not rows:
            return f"no run file or CSV row of {RUN}"
        r = max(rows, key=lambda r: r["date"])
        steps, ms, wall = float(r["steps"]), float(r["ms_per_step"]), float(r["wall_time_s"])
        src = f"simulate_fig5.csv ({r['date']}, {r['commit']})"
    loop = steps * ms / 1000
    over = wall / loop  # deposit, sampling, writing the run file
    return (f"{RUN} ({src}): {steps / 1e6:.2f} M steps x {ms:.3f} ms/step = {loop / 3600:.2f} h of steps, "
            f"{wall / 3600:.2f} h wall; mixed arm about {wall / 3600:.1f} h, float64 arm about "
            f"{FLOAT64_COST * loop * over / 3600:.1f} h on one core each (x{FLOAT64_COST} per step), "
            f"at once on two cores; a loaded machine (3-6 runs) doubles it")  # fmt: skip


def window_stats(days, y, block_days: float = 1.0) -> dict:
    """Mean of ``y`` over the samples with its standard errors: AR(1) effective size
    (:func:`trend_test`) and one-day block means, and the trend's relative drift."""
    tr = trend_test(days, y)
    ok = np.isfinite(y)
    d, v = np.asarray(days)[ok], np.asarray(y)[ok]
    blocks = np.floor((d - d.min()) / block_days)
    means = np.array([v[blocks == b].mean() for b in np.unique(blocks)])
    se_block = float(np.std(means, ddof=1) / math.sqrt(means.size)) if means.size > 2 else float("nan")
    return {"mean": tr["mean"], "se": max(tr["mean_se"], se_block), "se_ar1": tr["mean_se"],
            "se_block": se_block, "drift_rel": tr["drift_rel"], "steady": tr["steady"]}  # fmt: skip


def measures(nc: Path) -> dict[str, dict]:
    """Window statistics of F/W, H0 and phi0 (series) and the cube-convention H0 and phi0 (the
    steady-window snapshots, :func:`melange_cli.simulate.record.remeasure`) of one run file."""
    from melange_cli.io.simrun import read_run
    from melange_cli.simulate.record import remeasure

    rec = read_run(nc)
    s = {k: np.asarray(v, float) for k, v in rec["series"].items()}
    w0, w1 = rec["summary"].get("steady_window_days", [5.0, 15.0])
    sel = (s["phase"] == 2) & (s["days"] >= w0) & (s["days"] <= w1)
    out = {k: window_stats(s["days"][sel], s[k][sel]) for k in ("F_W", "H0", "phi0")}
    snaps = [sn for sn in rec["snapshots"] if sn["phase"] == 2 and w0 <= sn["days"] <= w1]
    per = []
    for sn in snaps:  # one snapshot at a time: the cube convention's spread over the window
        one = dict(rec, snapshots=[sn])
        m = remeasure(one, (w0, w1))
        per.append((sn["days"], m["H0_cube"], m["phi0_cube"]))
    if len(per) > 3:
        d, h, p = (np.array(c) for c in zip(*per, strict=True))
        out["H0_cube"], out["phi0_cube"] = window_stats(d, h), window_stats(d, p)
    out["_status"] = rec["status"]
    return out


def comparison_rows(paths: list[Path]) -> list[dict]:
    """One row per run and quantity: window mean, its standard error, drift, and the difference
    against the first run (relative, and z = difference / sqrt(se_a^2 + se_b^2))."""
    runs = {p.stem: measures(p) for p in paths}
    names = list(runs)
    ref = names[0]
    keys = [k for k in ("F_W", "H0", "phi0", "H0_cube", "phi0_cube") if all(k in runs[n] for n in names)]
    rows = []
    for n in names:
        for k in keys:
            a, b = runs[n][k], runs[ref][k]
            diff = a["mean"] - b["mean"]
            rows.append({"run": n, "reference": ref, "status": runs[n]["_status"], "quantity": k,
                         "mean": a["mean"], "se": a["se"], "drift_rel": a["drift_rel"],
                         "diff_rel": "" if n == ref else diff / b["mean"],
                         "z": "" if n == ref else diff / math.hypot(a["se"], b["se"])})
    return rows


def compare(rows: list[dict]) -> str:
    lines = [f"over the steady window; differences against {rows[0]['reference']}, "
             "z = difference / sqrt(se_a^2 + se_b^2)", "",
             "| run | status | quantity | mean ± se | drift (% of mean) | difference | z |",
             "|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        rel = "" if r["diff_rel"] == "" else f"{100 * r['diff_rel']:+.2f} %"
        z = "" if r["z"] == "" else f"{r['z']:+.2f}"
        lines.append(f"| {r['run']} | {r['status']} | {r['quantity']} | {r['mean']:.4g} ± {r['se']:.2g} | "
                     f"{100 * r['drift_rel']:+.1f} | {rel} | {z} |")  # fmt: skip
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("commands")
    c.add_argument("--work", default=str(ROOT / "benchmarks" / "data" / "precision_ab"))
    c.add_argument("--trees", default=str(ROOT.parent / "ab_trees"))
    p = sub.add_parser("compare")
    p.add_argument("runs", nargs="+", type=Path)
    p.add_argument("--csv", action="store_true", help=f"append the rows to {CSV.relative_to(ROOT)}")
    args = ap.parse_args()
    if args.cmd == "commands":
        print("\n".join(commands(Path(args.work), Path(args.trees))))
        print(f"# {estimate()}")
    else:
        rows = comparison_rows(args.runs)
        print(compare(rows))
        if args.csv:
            sys.path.insert(0, str(ROOT / "benchmarks"))
            from _results import append_rows

            append_rows(CSV, rows)
            print(f"appended {len(rows)} rows to {CSV}")


if __name__ == "__main__":
    main()
