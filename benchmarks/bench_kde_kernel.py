"""The kde mode rule's smoothing kernel: the Fourier-domain Gaussian it uses against
``scipy.ndimage.gaussian_filter1d``'s sampled one (issue 27 item 5).

```
.venv/bin/python benchmarks/bench_kde_kernel.py     # the 12 small geometries of bench_accuracy
```

Appends one row per geometry and dz (dx = 50 m) to ``results/kde_kernel.csv``: the truth Z0 and
the Z0 error (m) with each kernel, same bandwidth rule (:func:`_kde_bandwidth`), same zero
boundary. ``fourier``: the spectrum times exp(−2π²σ²f²) (what the profile step does,
``scipy.ndimage.fourier_gaussian``); ``sampled``: the Gaussian sampled at whole bins, normalised
(``gaussian_filter1d(mode="constant", truncate=6)``), the textbook binned KDE. They agree where
the kernel is wider than about a bin (dz = 0.1 m) or not applied (rows under a quarter bin, most
of dz = 1 m), and differ by up to about 1 cm in between.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))
import bench_accuracy as acc  # noqa: E402
from _results import append_rows  # noqa: E402


def sampled_rows(hist: np.ndarray, sigma_bins: np.ndarray) -> np.ndarray:
    """Each row filtered by ``gaussian_filter1d`` with its own width (bins), zero beyond the ends."""
    from scipy.ndimage import gaussian_filter1d

    h = hist.astype(float)
    return np.stack([gaussian_filter1d(r, float(s), mode="constant", cval=0.0, truncate=6.0)
                     for r, s in zip(h, sigma_bins, strict=True)]) if h.size else h


def main() -> int:
    import melange_cli.science.profile as prof

    fourier = prof._smooth_rows
    spec_cls, _ = acc._generator()
    rows = []
    try:
        for name, (kw, which) in acc.GEOMETRIES.items():
            if name == "large":
                continue
            d, z, truth, dmax = acc.scene_points(spec_cls(**kw))
            for dz in acc.DZS:
                err = {}
                for kernel, fn in (("fourier", fourier), ("sampled", sampled_rows)):
                    prof._smooth_rows = fn
                    a = prof.ProfileAccumulator(prof.Bins(50.0, dz), dmax)
                    a.add(d, z)
                    err[kernel] = a.finish("max", 5, "kde").z0_m - truth
                rows.append(dict(set=which, scene=name, dx=50.0, dz=dz, truth_z0_m=round(truth, 4),
                                 error_fourier_m=round(err["fourier"], 5),
                                 error_sampled_m=round(err["sampled"], 5),
                                 difference_m=round(err["sampled"] - err["fourier"], 5)))
                print(rows[-1], flush=True)
    finally:
        prof._smooth_rows = fourier
    append_rows(ROOT / "benchmarks" / "results" / "kde_kernel.csv", rows)
    e = {k: np.array([r[f"error_{k}_m"] for r in rows]) for k in ("fourier", "sampled")}
    for k, v in e.items():
        print(f"{k}: max |e| {np.abs(v).max():.4f} m, RMS {np.sqrt((v ** 2).mean()):.4f} m")
    print(f"max |difference| {max(abs(r['difference_m']) for r in rows):.4f} m")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
