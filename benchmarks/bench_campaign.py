"""Benchmark the synthetic 32-terminus campaign: `melange catalog` for every terminus with
-j 1 and -j 2, wall time, peak memory and per-strip time; results checked against the truth.

Usage: python benchmarks/bench_campaign.py [--campaign benchmarks/data/campaign] [--termini N]
Appends one row per -j to benchmarks/results/campaign.csv (date, commit, machine) and prints a summary.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
MELANGE = str(Path(sys.executable).with_name("melange"))
sys.path.insert(0, str(ROOT / "benchmarks"))
from _results import append_rows, machine  # noqa: E402


def markdown(df: pd.DataFrame) -> str:
    """A pipe table (no tabulate dependency)."""
    lines = ["| " + " | ".join(map(str, df.columns)) + " |", "|" + "---|" * len(df.columns)]
    for row in df.itertuples(index=False):
        lines.append("| " + " | ".join(f"{v:.4g}" if isinstance(v, float) else str(v)
                                       for v in row) + " |")
    return "\n".join(lines)


def run_child(cmd: list[str]) -> tuple[float, float]:
    """Wall time (s) and peak RSS (MB) of one child process."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    _, status, ru = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    if os.waitstatus_to_exitcode(status) != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed: {proc.stderr.read()[-2000:]}")
    return wall, ru.ru_maxrss / 1024


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--campaign", default=str(ROOT / "benchmarks/data/campaign"))
    ap.add_argument("--termini", type=int, default=32)
    a = ap.parse_args(argv)
    camp = Path(a.campaign)
    if not (camp / "truth.csv").exists():
        subprocess.run([sys.executable, str(ROOT / "benchmarks/campaign.py"), str(camp),
                        "--termini", str(a.termini)], check=True)
    configs = sorted((camp / "config").glob("*.toml"))[: a.termini]
    truth = pd.read_csv(camp / "truth.csv")
    rows, cats = [], {}
    for jobs in (1, 2):
        out = camp / f"catalogs_j{jobs}"
        shutil.rmtree(out, ignore_errors=True)
        out.mkdir()
        t0, peak = time.perf_counter(), 0.0
        for cfg in configs:
            _, rss = run_child([MELANGE, "catalog", "--terminus", str(cfg), "-o",
                                str(out / f"{cfg.stem}.csv"), "-j", str(jobs)])
            peak = max(peak, rss)
            print(f"\r-j {jobs}: {cfg.stem}", end="", file=sys.stderr)
        wall = time.perf_counter() - t0
        csvs = sorted(out.glob("t*.csv"))
        sw, _ = run_child([MELANGE, "summarize", *map(str, csvs), "-o", str(out / "summary.csv"),
                           "--plot", str(out / "summary.png")])
        cat = pd.concat([pd.read_csv(c) for c in csvs], ignore_index=True)
        cats[jobs] = cat
        ok = cat[cat.status == "ok"]
        rows.append(dict(jobs=jobs, termini=len(configs), strips=len(cat), ok=len(ok),
                         failed=int((cat.status == "failed").sum()),
                         skipped=int((cat.status == "skipped").sum()),
                         flagged=int((cat.status == "flagged").sum()),
                         wall_s=round(wall, 1), summarize_s=round(sw, 2),
                         peak_rss_mb_per_catalog=round(peak, 1),
                         strip_time_median_s=round(ok.run_time_s.median(), 2),
                         strip_time_p90_s=round(ok.run_time_s.quantile(0.9), 2),
                         strips_per_min=round(len(cat) / wall * 60, 1)))
    print(file=sys.stderr)
    vol = ["run_time_s", "records"]
    a1 = cats[1].drop(columns=vol).sort_values("strip").reset_index(drop=True)
    a2 = cats[2].drop(columns=vol).sort_values("strip").reset_index(drop=True)
    identical = a1.equals(a2)
    cat = cats[1]
    cat["name"] = cat.strip.str.split("/").str[-1]
    truth = truth.rename(columns={"strip": "name"})
    m = cat.merge(truth, on=["terminus_id", "name"], suffixes=("", "_true"))
    good = m[m.status == "ok"]
    z0_err = (good.z0_m - good.z0_m_true).abs()
    off_err = (good.offset_m - good.offset_m_true).abs()
    state_agree = float((good.state == good.state_true).mean())
    broken = m[m.broken.notna() & (m.broken != "")]
    checks = {  # the same for both -j rows
        "catalogs_identical": identical,
        "z0_abs_error_median_m": round(z0_err.median(), 3),
        "z0_abs_error_max_m": round(z0_err.max(), 3),
        "offset_abs_error_median_m": round(off_err.median(), 3),
        "offset_abs_error_max_m": round(off_err.max(), 3),
        "state_agreement": round(state_agree, 3),
    }
    df = pd.DataFrame(rows)
    append_rows(ROOT / "benchmarks/results/campaign.csv", [{**r, **checks} for r in rows])
    summary = pd.read_csv(camp / "catalogs_j1" / "summary.csv")
    allrows = summary[summary.terminus_id == "ALL"][["state", "n_strips", "z0_mean_m", "h0_m",
                                                     "h0_low_m", "h0_high_m", "fw_n_per_m"]]
    md = [
        "# Synthetic 32-terminus campaign (`melange catalog` per terminus, then `summarize`)", "",
        f"Machine: {machine()}; {time.strftime('%Y-%m-%d')}. Rows appended to "
        "benchmarks/results/campaign.csv.", "",
        markdown(df), "",
        f"- -j 1 and -j 2 catalogs identical (all columns but run time and record paths): "
        f"**{identical}**.",
        f"- Against the truth ({len(good)} ok strips): |Z0 error| median {z0_err.median():.3f} m, "
        f"max {z0_err.max():.3f} m; |offset error| median {off_err.median():.3f} m, max "
        f"{off_err.max():.3f} m; terminus state agrees for {state_agree:.0%}.",
        "- Broken strips: " + "; ".join(f"{b.broken} → {b.status}" for b in broken.itertuples()),
        "- Peak memory is the largest RSS of one `melange catalog` process "
        "(with -j 2 the main process; each worker is a separate process of similar size).",
        "", "All-termini summary (-j 1):", "", markdown(allrows), "",
    ]
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    sys.exit(main())
