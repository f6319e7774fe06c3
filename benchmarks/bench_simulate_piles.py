"""ms per step of the DEM engine on real piles: the restart states of the validation run files.

The lattice benchmark (``bench_simulate.py``) has every pair touching and icebergs in index order.
A real pile has pairs in the skin, an 8 : 1 size range, walls and bulges, icebergs scattered in
memory, and neighbour-list builds at the rate the flow sets.  This loads the last snapshot of each
run file in ``benchmarks/data/simulate/`` (made by ``sim_validation.py run``), continues the push
for a fixed number of steps on one thread, and reports ms/step with the time per section.  With
``--tree`` it alternates with another checkout of the code (for example a ``git worktree`` of an
older commit), so that both are timed in the same minutes of this shared machine.

Usage::

    .venv/bin/python benchmarks/bench_simulate_piles.py [--steps 1500] [--rounds 2]
    git worktree add /tmp/before <commit>
    .venv/bin/python benchmarks/bench_simulate_piles.py --tree /tmp/before
    .venv/bin/python benchmarks/bench_simulate_piles.py --work DIR --piles t1_rugged_H84_S10  # fig5.py runs

Appends one row per pile and code (``this``, ``other``) to ``benchmarks/results/simulate_piles.csv``
(date, commit, machine; ``code_commit`` is the timed checkout's commit) and prints the table.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
WORK = ROOT / "benchmarks" / "data" / "simulate"
RESULTS = ROOT / "benchmarks" / "results"
PILES = ("paper_thick_straight", "paper_thick_rugged", "reduced_thick_rugged", "reduced75_cube")
sys.path.insert(0, str(ROOT / "benchmarks"))
from _results import append_rows, commit  # noqa: E402


def worker(tree: str, nc: str, steps: int) -> dict:
    """Continue the run file's last snapshot for ``steps`` steps on one thread (code from ``tree``)."""
    sys.path.insert(0, tree)
    import numba
    from bench_simulate import timed_steps

    from melange_cli.io.simrun import read_run
    from melange_cli.simulate.protocol import Run

    numba.set_num_threads(1)
    run = Run.from_record(read_run(nc))
    e = run.engine
    e.threads_cfg = 1
    wall, builds = timed_steps(e, 50, steps, repeats=1)
    t1 = time.perf_counter()
    for _ in range(5):
        e.rebuild()
    build_ms = 1e3 * (time.perf_counter() - t1) / 5
    return {
        "icebergs": int(e.size.size),
        "contact_spheres": int(e.srad.size),
        "shape": e.shape,
        "ms_per_step": 1e3 * wall / steps,
        "builds": builds,
        "build_ms": build_ms,
        "sections_ms": {k: round(1e3 * v / steps, 3) for k, v in e.counters.timers.items() if v > 0},
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=1500)
    ap.add_argument("--rounds", type=int, default=2, help="alternations; the best of them is kept")
    ap.add_argument("--tree", help="another checkout to time against, alternating with this one")
    ap.add_argument("--piles", default=",".join(PILES), help="run-file names (without .nc) in --work")
    ap.add_argument("--work", default=str(WORK), help="folder of the run files")
    ap.add_argument("--worker", nargs=3, metavar=("TREE", "NC", "STEPS"))
    args = ap.parse_args()
    if args.worker:
        tree, nc, steps = args.worker
        print(json.dumps(worker(tree, nc, int(steps))))
        return
    trees = {"this": str(ROOT)} | ({"other": str(Path(args.tree).resolve())} if args.tree else {})
    best: dict[tuple[str, str], dict] = {}
    for pile in args.piles.split(","):
        nc = Path(args.work) / f"{pile}.nc"
        if not nc.exists():
            print(f"{nc}: missing (run benchmarks/sim_validation.py run first); skipped", flush=True)
            continue
        for _ in range(args.rounds):
            for label, tree in trees.items():
                out = subprocess.run(
                    [sys.executable, __file__, "--worker", tree, str(nc), str(args.steps)],
                    capture_output=True,
                    text=True,
                )
                if out.returncode != 0:
                    print(f"{pile} ({label}): failed: {out.stderr.strip()[-300:]}", flush=True)
                    continue
                r = json.loads(out.stdout.strip().splitlines()[-1])
                print(f"{pile:22s} {label:5s} {r['ms_per_step']:7.3f} ms/step {r['sections_ms']}", flush=True)
                key = (pile, label)
                if key not in best or r["ms_per_step"] < best[key]["ms_per_step"]:
                    best[key] = r
    if not best:
        sys.exit("no run files to time")
    commits = {"this": commit()} | ({"other": _commit_of(trees["other"])} if args.tree else {})
    rows = []
    for (pile, label), r in best.items():
        rows.append(
            {
                "pile": pile,
                "code": label,
                "code_commit": commits[label],
                "steps": args.steps,
                "rounds": args.rounds,
                "icebergs": r["icebergs"],
                "contact_spheres": r["contact_spheres"],
                "shape": r["shape"],
                "ms_per_step": f"{r['ms_per_step']:.4f}",
                "builds": r["builds"],
                "build_ms": f"{r['build_ms']:.2f}",
                "sections_ms": json.dumps(r["sections_ms"]),
            }
        )
    append_rows(RESULTS / "simulate_piles.csv", rows)
    lines = [
        f"# engine on real piles ({time.strftime('%Y-%m-%d %H:%M')}), 1 thread, {args.steps} steps, "
        f"best of {args.rounds}",
        "",
        f"code: this = {ROOT}" + (f"; other = {trees['other']}" if args.tree else ""),
        "",
        "| pile | icebergs | contact spheres | code | ms/step | builds | ms per build | ms/step by section |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for (pile, label), r in best.items():
        sec = ", ".join(f"{k} {v:.2f}" for k, v in r["sections_ms"].items())
        lines.append(
            f"| {pile} | {r['icebergs']} | {r['contact_spheres']} | {label} | {r['ms_per_step']:.2f} | "
            f"{r['builds']} | {r['build_ms']:.1f} | {sec} |"
        )
    if args.tree:
        lines += ["", "| pile | speed-up of this over other |", "|---|---|"]
        for pile in dict.fromkeys(p for p, _ in best):
            if (pile, "this") in best and (pile, "other") in best:
                ratio = best[(pile, "other")]["ms_per_step"] / best[(pile, "this")]["ms_per_step"]
                lines.append(f"| {pile} | {ratio:.2f}x |")
    print("\n".join(lines))


def _commit_of(tree: str) -> str:
    out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=tree, capture_output=True, text=True)
    return out.stdout.strip() or "unknown"


if __name__ == "__main__":
    main()
