"""Numba compile time of each kernel group, cold (empty cache) and warm (cache filled), per process.

Each case runs in a fresh Python process, so nothing compiled in one case helps another; "cold"
points the numba cache at an empty folder, "warm" reruns the same case on the cache the cold run
filled.  The time is the first call of the case's kernels (compile or cache load, plus a run too
small to matter), measured inside the process after the imports.  With ``--against CHECKOUT`` the
other checkout runs each case at the same time as this one, on the other core.

    python benchmarks/bench_compile.py [--cases sphere,cube,box,profile] [--against CHECKOUT]

Appends one row per case and state to benchmarks/results/compile.csv (date, commit, machine).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))
from _results import append_rows  # noqa: E402

CASE = r"""
import json, sys, time
import numpy as np
case = sys.argv[1]
t0 = time.perf_counter()
if case == "profile":
    from melange_cli.science.profile import distance_to_polyline
    t1 = time.perf_counter()
    distance_to_polyline(np.arange(10.0), np.zeros(10), np.array([[0.0, 1.0, 5.0, 1.0]]))
else:
    from dataclasses import replace
    from melange_cli.simulate.config import SimConfig
    try:
        from melange_cli.simulate.build import make_engine, make_walls
    except ImportError:  # a checkout from before simulate/build.py
        from melange_cli.simulate.protocol import make_engine, make_walls
    t1 = time.perf_counter()
    rng = np.random.default_rng(1)
    a = np.full(8, 20.0)
    pos = np.column_stack([np.arange(8) * 30.0 + 30.0, np.full(8, 100.0), np.zeros(8)])
    cfg = SimConfig()
    cfg.particles.shape, cfg.numerics.dt = case, 0.05
    cfg.geometry.width, cfg.geometry.walls, cfg.geometry.floor_depth = 200.0, "rugged", 300.0
    e = make_engine(cfg, a, pos, walls=replace(make_walls(cfg), end=False))
    e.step(3)
t2 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "first_call_s": t2 - t1}))
"""


def run_case(case: str, cache: Path, tree: Path) -> subprocess.Popen:
    """Start one case in a fresh process on ``tree``'s melange_cli with numba's cache in ``cache``."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), MELANGE_CACHE_DIR=str(cache), PYTHONPATH=str(tree))
    env.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    # `python -c` puts its working folder first on sys.path, so it runs in the tree
    return subprocess.Popen([sys.executable, "-c", CASE, case], env=env, cwd=tree, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)  # fmt: skip


def finish(proc: subprocess.Popen, case: str) -> dict:
    out, err = proc.communicate()
    if proc.returncode:
        raise SystemExit(f"case {case} failed:\n{err}")
    return json.loads(out.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default="sphere,cube,box,profile")
    ap.add_argument("--against", type=Path,
                    help="another checkout, run side by side with this one (one core each): the only fair "
                         "comparison on a machine whose speed drifts")  # fmt: skip
    args = ap.parse_args()
    trees = {"this": ROOT} | ({"against": args.against.resolve()} if args.against else {})
    commits = {k: _commit_of(t) for k, t in trees.items()}
    rows = []
    for case in args.cases.split(","):
        with tempfile.TemporaryDirectory() as d:
            for state in ("cold", "warm"):  # warm: the same cache folders, filled by the cold run
                procs = {k: run_case(case, Path(d) / k, t) for k, t in trees.items()}
                for k, p in procs.items():
                    r = finish(p, case)
                    rows.append({"case": case, "state": state, "tree": k, "tree_commit": commits[k],
                                 "first_call_s": round(r["first_call_s"], 2),
                                 "import_s": round(r["import_s"], 2)})  # fmt: skip
                    print(f"{case:8s} {state} {k:8s} ({commits[k]}): first call {r['first_call_s']:7.2f} s")
    append_rows(HERE / "results" / "compile.csv", rows)


def _commit_of(tree: Path) -> str:
    out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=tree, capture_output=True, text=True)
    return out.stdout.strip() or "unknown"


if __name__ == "__main__":
    main()
