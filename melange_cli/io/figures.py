"""Figures: the distance × elevation density map with the mode profile (paper Fig. 1c–f, 6f–i)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .records import atomic_path


def _figure(figsize: tuple[float, float]):
    """A figure outside pyplot's global state, so strips plotted on Dask's threads do not race."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, layout="constrained")
    return fig, fig.subplots()


def _save(fig, path: str | Path, overwrite: bool) -> None:
    with atomic_path(path, overwrite) as tmp:
        fig.savefig(tmp, dpi=120, format=Path(path).suffix.lstrip(".") or "png")


def plot_profile(prof, path: str | Path, title: str = "", overwrite: bool = False) -> None:
    """Density map (log colour) of elevation against distance from the terminus, Z(x) and Z0."""
    from matplotlib.colors import LogNorm

    xe, ze = prof.distance_edges, prof.elevation_edges
    dens = np.where(prof.density > 0, prof.density, np.nan).T
    fig, ax = _figure((8, 4.2))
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
    _save(fig, path, overwrite)


def plot_summary(catalog, path: str | Path, overwrite: bool = False) -> None:
    """Paper Fig. 7b: Z0 of every usable strip against its date, advance vs retreat, with
    secondary axes for H0 and F/W (central densities and φ0)."""
    import pandas as pd

    from .. import physics
    from ..config import PHI0, RHO_I, RHO_W
    from ..summary import usable

    use = usable(catalog)
    fig, ax = _figure((8, 5))
    styles = {"advance": dict(marker="^", color="tab:red", label="terminus advancing"),
              "retreat": dict(marker="o", color="black", mfc="none", label="terminus retreating")}
    for state, st in styles.items():
        g = use[use["state"] == state]
        t = pd.to_datetime(g["acquisition_time"], utc=True, format="ISO8601")
        ax.plot(g["z0_m"].astype(float), t, ls="none", ms=6, **st)
    ax.set_xlabel("melange freeboard at the terminus Z0 (m)")
    ax.set_ylabel("acquisition date")
    ri, rw, phi = RHO_I.value, RHO_W.value, PHI0.value
    ax.set_xlim(left=0)
    top = ax.secondary_xaxis(
        "top", functions=(lambda z: physics.thickness(z, ri, rw),
                          lambda h: physics.freeboard(h, ri, rw)))
    top.set_xlabel("thickness H0 (m)")
    k = float(physics.force_per_width(1.0, ri, rw, phi))  # F/W = k Z0²
    bottom = ax.secondary_xaxis(
        -0.16, functions=(lambda z: k * np.square(np.clip(z, 0, None)),
                          lambda f: np.sqrt(np.clip(f, 0, None) / k)))
    bottom.set_xlabel(f"buttressing force F/W (N/m) at φ0 = {phi:g}")
    ax.legend(loc="best", fontsize=8)
    fig.suptitle(f"{len(use)} strips ({(use['state'] == 'advance').sum()} advance, "
                 f"{(use['state'] == 'retreat').sum()} retreat)", fontsize=9)
    _save(fig, path, overwrite)
