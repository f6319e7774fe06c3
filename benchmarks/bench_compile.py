"""Numba compile time of each kernel group, cold (empty cache) and warm (cache filled), per process.

Each case runs in a fresh Python process, so nothing compiled in one case helps another; "cold"
points the numba cache at an empty folder, "warm" reruns the same case on the cache the cold run
filled.  The time is the first call of the case's kernels (compile or cache load, plus a run too
small to matter), measured inside the process after the imports.

    python benchmarks/bench_compile.py [--cases sphere,cube,box,profile] [--repeat 1] [--tree CHECKOUT]

Appends one row per case and state to benchmarks/results/compile.csv (date, commit, machine).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from _results import append_rows  # noqa: E402

CASE = r"""
import json, sys, time
import numpy as np
case = sys.argv[1]
t0 = time.perf_counter()
if case == "profile":
    from melange_cli.profile import distance_to_polyline
    t1 = time.perf_counter()
    distance_to_polyline(np.arange(10.0), np.zeros(10), np.array([[0.0, 1.0, 5.0, 1.0]]))
else:
    from melange_cli.simulate.engine import Engine, Walls
    t1 = time.perf_counter()
    rng = np.random.default_rng(1)
    a = np.full(8, 20.0)
    pos = np.column_stack([np.arange(8) * 30.0 + 30.0, np.full(8, 100.0), np.zeros(8)])
    e = Engine(a, pos, shape=case, dt=0.05, walls=Walls(width=200.0, rugged=True, z_floor=-300.0))
    e.step(3)
t2 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "first_call_s": t2 - t1}))
"""


def run_case(case: str, cache: Path, tree: Path | None) -> dict:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), MELANGE_CACHE_DIR=str(cache))
    if tree is not None:  # another checkout's melange_cli first on the path
        env["PYTHONPATH"] = str(tree)
    env.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", CASE, case], env=env, capture_output=True, text=True)
    if out.returncode:
        raise SystemExit(f"case {case} failed:\n{out.stderr}")
    rec = json.loads(out.stdout.strip().splitlines()[-1])
    rec["process_s"] = time.perf_counter() - t0
    return rec


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default="sphere,cube,box,profile")
    ap.add_argument("--repeat", type=int, default=1, help="cold/warm pairs per case (median reported)")
    ap.add_argument("--label", default="", help="a note for the rows (e.g. 'before')")
    ap.add_argument("--tree", type=Path, help="measure the melange_cli of this checkout instead")
    args = ap.parse_args()
    rows = []
    for case in args.cases.split(","):
        cold, warm = [], []
        for _ in range(args.repeat):
            with tempfile.TemporaryDirectory() as d:
                cold.append(run_case(case, Path(d), args.tree))
                warm.append(run_case(case, Path(d), args.tree))
        for state, recs in (("cold", cold), ("warm", warm)):
            recs.sort(key=lambda r: r["first_call_s"])
            r = recs[len(recs) // 2]
            rows.append({"case": case, "state": state, "label": args.label,
                         "first_call_s": round(r["first_call_s"], 2), "import_s": round(r["import_s"], 2),
                         "process_s": round(r["process_s"], 2), "repeats": args.repeat})  # fmt: skip
            print(f"{case:8s} {state}: first call {r['first_call_s']:7.2f} s  (import {r['import_s']:.2f} s)")
    append_rows(HERE / "results" / "compile.csv", rows)


if __name__ == "__main__":
    main()
