"""Check of ``melange simulate --export-lammps``: the same push in our engine and in LAMMPS.

A small pile (``config/simulate/small_demo.toml``, one thread, pushed for ``--start`` days so that
the run file holds a pushed restart state) is continued for ``--days`` more days twice from that
state: by ``melange simulate --resume`` and by the exported deck under ``mpirun -np RANKS lmp``
(``pip install 'lammps[mpi]'``, the ``bench`` extra; found in ``.venv/bin``).  The terminus F/W of
both (means over each sample interval) is compared over the last ``--window`` fraction of the push
(the deck starts with the contacts' tangential springs at zero; the first part is their transient).

Usage::

    .venv/bin/python benchmarks/lammps_export_check.py                 # about a minute of CPU
    .venv/bin/python benchmarks/lammps_export_check.py --days 1 --ranks 1

Appends one row to ``benchmarks/results/lammps_export.csv`` (date, commit, machine first): the mean
F/W of each engine over the window, its standard deviation (noise; also about a straight-line fit,
since F/W still rises in an early push), and the ratio ours / LAMMPS.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
sys.path.insert(0, str(ROOT / "benchmarks"))
from _results import append_rows  # noqa: E402

MELANGE = ROOT / ".venv" / "bin" / "melange"


def melange(*args: str) -> float:
    """Run ``melange -q ARGS`` (one thread); returns its wall time (s)."""
    env = dict(os.environ, NUMBA_NUM_THREADS="1")
    t0 = time.perf_counter()
    res = subprocess.run([str(MELANGE), "-q", *args], env=env, capture_output=True, text=True)
    if res.returncode != 0:
        raise SystemExit(f"melange {' '.join(args)} failed: {res.stderr[-2000:]}")
    return time.perf_counter() - t0


def ours_series(run_nc: Path, start: float) -> tuple[np.ndarray, np.ndarray]:
    """Days and F/W (N/m) of the push samples after ``start`` days in our run file."""
    sys.path.insert(0, str(ROOT))
    from melange_cli.io.simrun import read_run

    s = read_run(run_nc)["series"]
    days, fw, phase = (np.asarray(s[k], float) for k in ("days", "F_W", "phase"))
    keep = (phase >= 2) & (days > start + 1e-9)
    return days[keep], fw[keep]


def lammps_series(deck_dir: Path) -> tuple[np.ndarray, np.ndarray]:
    """Days and F/W (N/m) of the deck's ``fw.melange.txt``, the days from the deck's own formula."""
    deck = (deck_dir / "in.melange").read_text()
    m = re.search(r"variable days equal \(step-(\d+)\)\*dt\*([0-9.eE+-]+)/86400\+([0-9.eE+-]+)", deck)
    dt = float(re.search(r"^timestep ([0-9.eE+-]+)", deck, re.M).group(1))
    step0, speedup, day0 = int(m.group(1)), float(m.group(2)), float(m.group(3))
    rows = np.loadtxt(deck_dir / "fw.melange.txt", comments="#", ndmin=2)
    return (rows[:, 0] - step0) * dt * speedup / 86400.0 + day0, rows[:, 1]


def window_stats(days: np.ndarray, fw: np.ndarray, lo: float, hi: float) -> dict:
    """Mean, standard deviation and the standard deviation about a straight line of F/W in [lo, hi]."""
    sel = (days >= lo) & (days <= hi + 1e-9)
    d, f = days[sel], fw[sel]
    resid = f - np.polyval(np.polyfit(d, f, 1), d) if d.size > 2 else f - f.mean()
    return {"n": int(sel.sum()), "mean": float(f.mean()), "std": float(f.std()),
            "std_detrended": float(resid.std())}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=str(ROOT / "config" / "simulate" / "small_demo.toml"))
    ap.add_argument("--start", type=float, default=0.05, help="days pushed before the export")
    ap.add_argument("--days", type=float, default=0.5, help="days pushed from the export")
    ap.add_argument("--window", type=float, default=0.75, help="last fraction of the push compared")
    ap.add_argument("--ranks", type=int, default=2, help="MPI ranks of the LAMMPS run")
    ap.add_argument("--keep", help="keep the run files and the deck in this folder")
    args = ap.parse_args()
    lmp = shutil.which("lmp", path=str(ROOT / ".venv" / "bin"))
    mpirun = shutil.which("mpirun", path=str(ROOT / ".venv" / "bin"))
    if not lmp or not mpirun:
        raise SystemExit("LAMMPS not installed: .venv/bin/python -m pip install 'lammps[mpi]'")
    work = Path(args.keep or tempfile.mkdtemp(prefix="lammps_export_check."))
    work.mkdir(parents=True, exist_ok=True)
    pile, ours, deck = work / "pile.nc", work / "ours.nc", work / "deck"
    end = args.start + args.days
    common = ["--set", "output.sample_days=0.01"]
    melange("simulate", args.config, "-o", str(pile), "--overwrite", "--set", "numerics.threads=1",
            "--set", f"protocol.duration_days={args.start}", "--set", f"output.snapshot_days={args.start}",
            *common)  # fmt: skip
    wall_ours = melange("simulate", "--resume", str(pile), "-o", str(ours), "--overwrite",
                        "--set", f"protocol.duration_days={end}", *common)  # fmt: skip
    melange("simulate", "--resume", str(pile), "--export-lammps", str(deck), "--overwrite",
            "--set", f"protocol.duration_days={end}", *common)  # fmt: skip
    env = dict(os.environ, LD_LIBRARY_PATH=str(ROOT / ".venv" / "lib"), OMP_NUM_THREADS="1")
    t0 = time.perf_counter()
    res = subprocess.run([mpirun, "-np", str(args.ranks), lmp, "-in", "in.melange", "-log", "log.lammps"],
                         cwd=deck, env=env, capture_output=True, text=True)  # fmt: skip
    wall_lmp = time.perf_counter() - t0
    if res.returncode != 0:
        raise SystemExit(f"LAMMPS failed: {(res.stderr or res.stdout)[-2000:]}")
    version = re.search(r"LAMMPS \(([^)]*)\)", res.stdout)
    lo, hi = end - args.window * args.days, end
    a = window_stats(*ours_series(ours, args.start), lo, hi)
    b = window_stats(*lammps_series(deck), lo, hi)
    row = {
        "config": Path(args.config).name,
        "n_icebergs": int(re.search(r"^(\d+) atoms", (deck / "data.melange").read_text(), re.M).group(1)),
        "push_from_days": args.start,
        "push_days": args.days,
        "window_days": f"{lo:.4g}-{hi:.4g}",
        "lammps_ranks": args.ranks,
        "lammps_version": version.group(1) if version else "",
        "fw_ours_mean": f"{a['mean']:.6g}",
        "fw_ours_std": f"{a['std']:.4g}",
        "fw_ours_std_detrended": f"{a['std_detrended']:.4g}",
        "fw_lammps_mean": f"{b['mean']:.6g}",
        "fw_lammps_std": f"{b['std']:.4g}",
        "fw_lammps_std_detrended": f"{b['std_detrended']:.4g}",
        "ratio_ours_over_lammps": f"{a['mean'] / b['mean']:.4f}",
        "samples_ours_lammps": f"{a['n']}/{b['n']}",
        "wall_s_ours": f"{wall_ours:.1f}",
        "wall_s_lammps": f"{wall_lmp:.1f}",
    }
    append_rows(RESULTS / "lammps_export.csv", [row])
    for k, v in row.items():
        print(f"{k}: {v}")
    if not args.keep:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
