"""Figures: the distance × elevation density map with the mode profile (paper Fig. 1c–f, 6f–i)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import MelangeError
from .records import atomic_path


def figure_format(path: str | Path, option: str = "--plot") -> str:
    """The matplotlib format of a figure path from its suffix (``png`` without one).

    Raises MelangeError naming ``option`` and the formats matplotlib writes when the suffix is
    not one of them, so a command can refuse it before any work.
    """
    from matplotlib.backend_bases import FigureCanvasBase

    fmt = Path(path).suffix.lstrip(".").lower() or "png"
    supported = FigureCanvasBase.get_supported_filetypes()
    if fmt not in supported:
        raise MelangeError(f"{option}: matplotlib cannot write .{fmt} figures; use one of "
                           f"{', '.join('.' + k for k in sorted(supported))}", path)
    return fmt


def _figure(figsize: tuple[float, float]):
    """A figure outside pyplot's global state, so strips plotted on Dask's threads do not race."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, layout="constrained")
    return fig, fig.subplots()


def _save(fig, path: str | Path, overwrite: bool, atomic: bool = True,
          fmt: str | None = None) -> None:
    fmt = fmt or figure_format(path)
    if not atomic:
        fig.savefig(path, dpi=120, format=fmt)
        return
    with atomic_path(path, overwrite) as tmp:
        fig.savefig(tmp, dpi=120, format=fmt)


def plot_profile(prof, path: str | Path, title: str = "", overwrite: bool = False, *,
                 atomic: bool = True, fmt: str | None = None) -> None:
    """Density map (log colour) of elevation against distance from the terminus, Z(x) and Z0.

    ``atomic=False`` writes straight to ``path`` (a temporary of an OutputSet) in format ``fmt``
    (from :func:`figure_format` of the final name).
    """
    from matplotlib.colors import LogNorm

    xe, ze = prof.distance_edges, prof.elevation_edges
    dens = np.where(prof.density > 0, prof.density, np.nan).T
    fig, ax = _figure((8, 4.2))
    vmax = np.nanmax(dens) if np.isfinite(dens).any() else 1
    mesh = ax.pcolormesh(xe / 1000, ze, dens, cmap="viridis", norm=LogNorm(1, max(vmax, 2)),
                         shading="flat")
    xc = 0.5 * (xe[:-1] + xe[1:])
    ax.plot(xc / 1000, prof.mode_profile, color="tab:blue", lw=1.8, label="mode profile Z(x)")
    w = getattr(prof, "z0_within_m", 200.0)
    rule = "highest Z(x)" if prof.z0_rule == "max" else "mean of the points"
    ax.axvspan(0.0, w / 1000, color="tab:orange", alpha=0.25, lw=0, zorder=2,
               label=f"Z0 window: {rule} within {w:g} m")
    ax.axvline(w / 1000, color="tab:orange", lw=1.2, ls=":", zorder=3)
    ax.axvline(0.0, color="black", lw=1.5, zorder=3, label="terminus")
    ax.set_xlim(-0.02 * xe[-1] / 1000, xe[-1] / 1000)
    ax.axhline(prof.z0_m, color="tab:red", lw=1, ls="--",
               label=f"Z0 = {prof.z0_m:.2f} ± {prof.z0_spread_m:.2f} m ({prof.z0_rule})")
    ax.set_xlabel("distance from terminus (km)")
    ax.set_ylabel("elevation above sea level (m)")
    ax.set_ylim(max(ze[0], -3), ze[-1])
    ax.set_title(title or "melange elevation profile", fontsize=9)
    ax.legend(loc="upper right", fontsize=8)
    fig.colorbar(mesh, ax=ax, label="number of pixels")
    _save(fig, path, overwrite, atomic, fmt)


def _power_of_ten(value: float) -> int:
    return int(np.floor(np.log10(value))) if value > 0 and np.isfinite(value) else 0


def plot_summary(catalog, path: str | Path, overwrite: bool = False, *, atomic: bool = True,
                 fmt: str | None = None) -> None:
    """Paper Fig. 7b: Z0 of every usable strip against its date, one colour per terminus, filled
    triangles advancing and open circles retreating; the mean Z0 of each state over all termini
    as a line with its error band (± the Z0 error), and secondary axes for H0 and F/W (central
    densities and φ0)."""
    import pandas as pd
    from matplotlib.lines import Line2D
    from matplotlib.ticker import FuncFormatter

    from ..config import PHI0, RHO_I, RHO_W, Z0_ERROR_M
    from ..science import physics
    from ..science.summary import STATES, usable

    use = usable(catalog)
    termini = sorted(use["terminus_id"].astype(str).unique())
    colours = dict(zip(termini, (f"C{i % 10}" for i in range(len(termini))), strict=True))
    markers = {"advance": dict(marker="^"), "retreat": dict(marker="o", mfc="none")}
    fig, ax = _figure((8.5, 5.2))
    for tid in termini:
        for state in STATES:
            g = use[(use["terminus_id"].astype(str) == tid) & (use["state"] == state)]
            t = pd.to_datetime(g["acquisition_time"], utc=True, format="ISO8601")
            ax.plot(g["z0_m"].astype(float), t, ls="none", ms=6, color=colours[tid], **markers[state])
    err = Z0_ERROR_M
    for state, ls in zip(STATES, ("-", "--"), strict=True):
        z = use.loc[use["state"] == state, "z0_m"].astype(float)
        if z.size:
            m = float(z.mean())
            ax.axvspan(max(m - err, 0.0), m + err, color="0.5", alpha=0.12, lw=0)
            ax.axvline(m, color="0.25", lw=1.2, ls=ls)
            ax.annotate(f"mean {state}\n{m:.1f} ± {err:g} m", (m, 1.0), xycoords=("data", "axes fraction"),
                        xytext=(3, -4), textcoords="offset points", va="top", fontsize=7)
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
    n = _power_of_ten(k * ax.get_xlim()[1] ** 2)
    bottom.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v / 10**n:g}"))
    bottom.set_xlabel(f"buttressing force F/W (10$^{{{n}}}$ N/m) at φ0 = {phi:g}")
    words = {"advance": "terminus advancing", "retreat": "terminus retreating"}
    handles = [Line2D([], [], ls="none", color="0.2", label=words[s], **markers[s]) for s in STATES]
    handles += [Line2D([], [], ls="none", marker="s", color=colours[t], label=t) for t in termini]
    ax.legend(handles=handles, loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=7,
              title="state / terminus", title_fontsize=7)
    fig.suptitle(f"{len(use)} strips over {len(termini)} termini ({(use['state'] == 'advance').sum()} "
                 f"advance, {(use['state'] == 'retreat').sum()} retreat)", fontsize=9)
    _save(fig, path, overwrite, atomic, fmt)


def plot_found_fjord(path: str | Path, found, title: str = "", fmt: str | None = None) -> None:
    """The heights a fjord was found on (m above sea level), the fjord and glacier reach
    outlined, the ice cliff, the point given and the seaward point (``termini init --plot``)."""
    g, f = found.heights, found.found
    fig, ax = _figure((7.0, 6.0))
    x0, y0, x1, y1 = g.bounds
    img = ax.imshow(np.clip(g.values, -5, 150), extent=(x0 / 1e3, x1 / 1e3, y0 / 1e3, y1 / 1e3),
                    cmap="terrain", vmin=-5, vmax=150, interpolation="nearest")
    fig.colorbar(img, ax=ax, label="height above sea level (m)", shrink=0.8)
    xs, ys = g.centres()
    ax.contour(xs / 1e3, ys / 1e3, f.mask.astype(float), levels=[0.5], colors="navy",
               linewidths=1.2)
    ax.contour(xs / 1e3, ys / 1e3, f.polygon_mask.astype(float), levels=[0.5], colors="white",
               linewidths=0.8, linestyles="--")
    r, c = np.nonzero(f.cliff)
    ax.plot(xs[c] / 1e3, ys[r] / 1e3, ",", color="red")
    ax.plot(*(np.array(found.point) / 1e3), "o", mfc="none", mec="k", label="point given")
    ax.plot(*(np.array(found.seaward) / 1e3), "s", mfc="none", mec="navy", label="seaward point")
    ax.plot([], [], color="navy", label="fjord (water and mélange)")
    ax.plot([], [], color="white", ls="--", label="polygon (with glacier reach)")
    ax.plot([], [], color="red", label="ice cliff")
    ax.set_xlabel(f"x (km, {found.crs})")
    ax.set_ylabel(f"y (km, {found.crs})")
    ax.set_aspect("equal")
    ax.legend(loc="upper left", bbox_to_anchor=(1.25, 1.0), fontsize=8, framealpha=0.9)
    s = found.summary
    ax.set_title(f"{title}\n{s['area_km2']:g} km², mean width {s['mean_width_m']:g} m, "
                 f"confidence {s['confidence']:g}", fontsize=9)
    _save(fig, path, overwrite=True, atomic=False, fmt=fmt)
