"""Figures: the distance × elevation density map with the mode profile (paper Fig. 1c–f, 6f–i)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .records import atomic_path


def plot_profile(prof, path: str | Path, title: str = "", overwrite: bool = False) -> None:
    """Density map (log colour) of elevation against distance from the terminus, Z(x) and Z0."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    xe, ze = prof.distance_edges, prof.elevation_edges
    dens = np.where(prof.density > 0, prof.density, np.nan).T
    fig, ax = plt.subplots(figsize=(8, 4.2), constrained_layout=True)
    vmax = np.nanmax(dens) if np.isfinite(dens).any() else 1
    mesh = ax.pcolormesh(xe / 1000, ze, dens, cmap="viridis", norm=LogNorm(1, max(vmax, 2)),
                         shading="flat")
    xc = 0.5 * (xe[:-1] + xe[1:])
    ax.plot(xc / 1000, prof.mode_profile, color="tab:blue", lw=1.8, label="mode profile Z(x)")
    ax.axhline(prof.z0_m, color="tab:red", lw=1, ls="--",
               label=f"Z0 = {prof.z0_m:.2f} ± {prof.z0_spread_m:.2f} m ({prof.z0_rule})")
    ax.set_xlabel("distance from terminus (km)")
    ax.set_ylabel("elevation above sea level (m)")
    ax.set_ylim(max(ze[0], -3), ze[-1])
    ax.set_title(title or "melange elevation profile", fontsize=9)
    ax.legend(loc="upper right", fontsize=8)
    fig.colorbar(mesh, ax=ax, label="number of pixels")
    with atomic_path(path, overwrite) as tmp:
        fig.savefig(tmp, dpi=120, format=Path(path).suffix.lstrip(".") or "png")
    plt.close(fig)
