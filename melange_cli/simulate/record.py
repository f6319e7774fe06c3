"""What a run records and reports: its phases, the series sampled along it, the summary and the
LAMMPS-style end-of-run log (:class:`.protocol.Run` calls these on itself).
"""

from __future__ import annotations

import numpy as np

from ..versions import package_version
from ..warn import ignoring
from . import diagnostics as D

PHASES = ("deposit", "settle", "push", "done")
SERIES = (
    "time_s",
    "days",
    "phase",
    "x_terminus",
    "F_W",
    "F_W_inst",
    "F_W_side",
    "F_W_drag",
    "F_W_bulge",
    "F_W_glacio",
    "H0",
    "H0_min",
    "H0_max",
    "phi0",
    "length",
    "ke",
    "max_overlap",
    "overlap_median",
    "overlap_p95",
    "inertial_number",
    "n_contacts",
    "max_speed",
    *D.CUBE_SERIES,
)


def summary(run) -> dict:
    """The summary of a run (a :class:`.protocol.Run`): settings, the steady window's means, the
    thickness profile, overlaps, timing (empty-bin warnings silenced)."""
    with ignoring(RuntimeWarning):
        return _summary(run)


def _summary(run) -> dict:
    """:func:`summary` with numpy's warnings as they come."""
    cfg = run.cfg
    s = {k: np.asarray(v) for k, v in run.series.items()}
    T = cfg.protocol.duration_days
    w0, w1 = cfg.output.steady_window
    if T < w1:  # short runs: the same fractions of the run (5/16 .. 15/16)
        w0, w1 = T * 5 / 16, T * 15 / 16
    sel = (
        (s["phase"] == PHASES.index("push")) & (s["days"] >= w0) & (s["days"] <= w1)
        if s["days"].size
        else np.zeros(0, bool)
    )
    rho_i, rho_w, g = cfg.particles.density, cfg.water.density, cfg.water.gravity
    e = run.engine
    out = {
        "name": cfg.run.name,
        "version": package_version(),
        "status": run.st["status"],
        "n_icebergs": int(run.sizes_all.size),
        "shape": cfg.particles.shape,
        "walls": cfg.geometry.walls,
        "buoyancy": cfg.water.buoyancy,
        "dt_s": cfg.numerics.dt,
        "speedup": cfg.protocol.speedup,
        "terminus_velocity_m_day": cfg.protocol.terminus_velocity * cfg.protocol.speedup,
        "duration_days": T,
        "steady_window_days": [w0, w1],
        "n_samples_steady": int(sel.sum()),
        "inertial_number_nominal": run.inertial_nominal,
        "timestep": run.crit,
        "contact_regime": cfg.contact.regime,
        "overlap_estimate": run.overlap,
        # contact overlaps (fractions of the contact radius) at the end of the run
        "overlap_end": D.overlap_distribution(e.contact_overlaps()) if e else D.overlap_distribution([]),
        "drag_scaled_by_speedup": cfg.protocol.speedup_scales_drag,
        "initial": run.initial,
        "warnings": run.warnings,
        "wall_time_s": run.wall_time,
        "steps": e.counters.steps if e else 0,
        "simulated_time_s": e.time if e else 0.0,
    }
    if sel.any():
        fw, h0, phi0 = s["F_W"][sel], s["H0"][sel], s["phi0"][sel]
        h0m, phim = float(np.nanmean(h0)), float(np.nanmean(phi0))
        eq5 = D.eq5_force(phim, h0m, rho_i, rho_w, g)
        out.update(
            {
                "F_W_mean": float(np.mean(fw)),
                "F_W_min": float(np.min(fw)),
                "F_W_max": float(np.max(fw)),
                "F_W_std": float(np.std(fw)),
                "H0_mean": h0m,
                "H0_min": float(np.nanmin(h0)),
                "H0_max": float(np.nanmax(h0)),
                "H0_spatial_min": float(np.nanmean(s["H0_min"][sel])),
                "H0_spatial_max": float(np.nanmean(s["H0_max"][sel])),
                "phi0_mean": phim,
                "length_mean_m": float(np.nanmean(s["length"][sel])),
                "F_W_side_mean": float(np.mean(s["F_W_side"][sel])),
                "F_W_drag_mean": float(np.mean(s["F_W_drag"][sel])),
                "F_W_bulge_mean": float(np.mean(s["F_W_bulge"][sel])),
                "F_W_glacio_mean": float(np.nanmean(s["F_W_glacio"][sel])),
                "inertial_number_mean": float(np.nanmean(s["inertial_number"][sel])),
                "max_overlap": float(np.nanmax(s["max_overlap"][sel])),
                "overlap_median_mean": float(np.nanmean(s["overlap_median"][sel])),
                "overlap_p95_mean": float(np.nanmean(s["overlap_p95"][sel])),
                "eq5_F_W": eq5,
                "F_W_over_eq5": float(np.mean(fw)) / eq5 if eq5 > 0 else float("nan"),
                "eq5_F_W_phi0_0.5": D.eq5_force(0.5, h0m, rho_i, rho_w, g),
                "eq5_F_W_phi0_1.0": D.eq5_force(1.0, h0m, rho_i, rho_w, g),
            }
        )
        out.update(_cube_summary(s, sel, float(np.mean(fw)), rho_i, rho_w, g))
        out["F_W_trend"] = D.trend_test(s["days"][sel], fw)
        # the terminus's lateral stress ratio, and how Eq. 5 at (phi0, H0) compares with the
        # glaciostatic force of the particles themselves
        out["terminus_stress_ratio"] = out["F_W_mean"] / out["F_W_glacio_mean"]
        out["glacio_over_eq5"] = out["F_W_glacio_mean"] / eq5 if eq5 > 0 else float("nan")
        out["within_eq5_bounds"] = bool(
            out["eq5_F_W_phi0_0.5"] <= out["F_W_mean"] <= out["eq5_F_W_phi0_1.0"]
        )
    push = s["phase"] == PHASES.index("push") if s["days"].size else np.zeros(0, bool)
    if push.any():
        out["F_W_collapse"] = D.peak_and_minimum(s["days"][push], s["F_W"][push], s["layers0"][push])
    if run.x_edges is not None and run.profiles["H_x"]:
        hx = np.array(run.profiles["H_x"])
        if sel.any():
            prof = np.nanmean(hx[sel], axis=0)  # summary() silences empty-bin warnings
            xc = 0.5 * (run.x_edges[:-1] + run.x_edges[1:])
            # the seaward thickness gradient over the first 2 km of the melange (or its length)
            reach = min(2000.0, out.get("length_mean_m", 2000.0))
            good = np.isfinite(prof) & (xc <= reach)
            if good.sum() > 3:
                slope = np.polyfit(xc[good], prof[good], 1)[0]
                out["thickness_slope_m_per_km"] = float(slope * 1000)
                out["thickness_fit_reach_m"] = reach
            have = np.isfinite(prof)
            out["thickness_profile_m"] = {
                f"{d:g}": float(np.interp(d, xc[have], prof[have]))
                for d in (100.0, 500.0, 1000.0, 2000.0, 4000.0)
                if have.any() and xc[have].min() <= d <= xc[have].max()
            }
    if e is not None:
        c = e.counters
        out["ms_per_step"] = 1000 * sum(c.timers.values()) / max(c.steps, 1)
    return out


def _cube_summary(s: dict, sel, fw: float, rho_i: float, rho_w: float, g: float) -> dict:
    """The steady window's H0 and phi0 by the paper's definitions for cubes (series ``H0_cube``,
    ``phi0_cube``: :func:`.diagnostics.cube_measures`) and F/W over Eq. 5 at them; empty where the
    series lacks any of the window (a run file written before they were recorded, or resumed from
    one: :func:`remeasure` has them from the snapshots)."""
    h0 = s["H0_cube"][sel]
    if not (np.isfinite(h0) | ~np.isfinite(s["H0"][sel])).all() or not np.isfinite(h0).any():
        return {}
    h0m, phim = float(np.nanmean(h0)), float(np.nanmean(s["phi0_cube"][sel]))
    eq5 = D.eq5_force(phim, h0m, rho_i, rho_w, g)
    return {
        "H0_cube_mean": h0m,
        "H0_cube_spatial_min": float(np.nanmean(s["H0_cube_min"][sel])),
        "H0_cube_spatial_max": float(np.nanmean(s["H0_cube_max"][sel])),
        "phi0_cube_mean": phim,
        "phi0_cube_raw_mean": float(np.nanmean(s["phi0_cube_raw"][sel])),
        "lens_fraction0_mean": float(np.nanmean(s["lens_fraction0"][sel])),
        "layers0_mean": float(np.nanmean(s["layers0"][sel])),
        "eq5_F_W_cube": eq5,
        "F_W_over_eq5_cube": fw / eq5 if eq5 > 0 else float("nan"),
    }


def remeasure(rec: dict, window=None) -> dict:
    """H0 and phi0 of a run file's steady-window snapshots by both conventions, with the F/W trend
    test and Fig. 5b's peak and minimum: a run written before the cube series were recorded,
    re-reported from its particles (``rec`` from :func:`melange_cli.io.simrun.read_run`).

    Returns the snapshot means ``H0_sphere``/``phi0_sphere`` (the convention of the run's own
    ``H0``/``phi0`` series, for a check against them), the :data:`.diagnostics.CUBE_SERIES` means,
    ``n_snapshots``, ``layers0_end`` (the last push snapshot's), ``F_W_trend`` and ``F_W_collapse``.
    """
    with ignoring(RuntimeWarning):
        return _remeasure(rec, window)


def _remeasure(rec: dict, window) -> dict:
    """:func:`remeasure` with numpy's warnings as they come."""
    cfg = rec["config"]
    summ = rec.get("summary") or {}
    w0, w1 = window or summ.get("steady_window_days") or cfg["output"]["steady_window"]
    ser = {k: np.asarray(v, float) for k, v in rec["series"].items()}
    push = ser["phase"] == PHASES.index("push")
    size_all = np.asarray(rec["sizes_all"], float)
    shape, width = cfg["particles"]["shape"], cfg["geometry"]["width"]
    rows, last = [], None
    for sn in rec["snapshots"]:
        if sn["phase"] < PHASES.index("push") or not push.any():
            continue
        n = sn["n"]
        pos, vel = np.asarray(sn["pos"], float), np.asarray(sn["vel"], float)
        a, quat = size_all[:n], np.asarray(sn["quat"], float)
        x_t = float(np.interp(sn["time_s"], ser["time_s"][push], ser["x_terminus"][push]))
        hh, _ = D.half_heights(a, shape, quat)
        old = D.melange_profile(pos, vel, a, hh, x_t, width)
        new = D.cube_measures(pos, vel, a, shape, quat, x_t, width)
        last = new
        if w0 <= sn["days"] <= w1:
            rows.append({"H0_sphere": old.H0, "phi0_sphere": old.phi0} | new)
    out = {k: float(np.nanmean([r[k] for r in rows])) if rows else float("nan")
           for k in ("H0_sphere", "phi0_sphere", *D.CUBE_SERIES)}  # fmt: skip
    out["n_snapshots"] = len(rows)
    out["layers0_end"] = last["layers0"] if last else float("nan")
    sel = push & (ser["days"] >= w0) & (ser["days"] <= w1)
    out["F_W_trend"] = D.trend_test(ser["days"][sel], ser["F_W"][sel])
    lay = ser.get("layers0")
    out["F_W_collapse"] = D.peak_and_minimum(ser["days"][push], ser["F_W"][push],
                                             lay[push] if lay is not None else None)  # fmt: skip
    if lay is None or not np.isfinite(lay[push]).any():
        out["F_W_collapse"]["layers_end"] = out["layers0_end"]
        out["F_W_collapse"]["monolayer_end"] = bool(out["layers0_end"] < D.MONOLAYER_LAYERS)
    return out


def log_text(run) -> str:
    """The LAMMPS-style end-of-run log of a run (a :class:`.protocol.Run`): input, neighbour settings
    and counts, timing, guards."""
    e = run.engine
    cfg = run.cfg
    c = e.counters
    tot = sum(c.timers.values())
    lines = [
        f"melange simulate {package_version()} -- end-of-run log",
        "",
        "# input (full configuration)",
        cfg.to_toml(),
        "# model",
        f"icebergs {e.size.size} (sizes {', '.join(f'{a:g}' for a in np.unique(e.size))} m), shape "
        f"{e.shape}{f' clump {cfg.particles.clump_per_edge}^3' if e.shape == 'cube' else ''}, "
        f"contact spheres {e.srad.size}",
        f"time step {e.dt:g} s = {run.crit['fraction_of_critical']:.3f} x critical "
        f"(Rayleigh {run.crit['rayleigh_s']:.3f} s, Hertz {run.crit['hertz_contact_s']:.3f} s)",
        f"buoyancy {cfg.water.buoyancy} every {e.loop.buoyancy_every} steps; drag Cw "
        f"{cfg.water.drag_coefficient:g}"
        f"{', horizontal drag / speedup while pushing' if cfg.protocol.speedup_scales_drag else ''}",
        f"contact regime {cfg.contact.regime}: E {cfg.contact.youngs_modulus:.3g} Pa, damping ratio "
        f"{cfg.contact.damping_ratio:g}, local damping {cfg.contact.local_damping:g}",
        "",
        "# neighbour list",
        f"skin {e.skin:.3f} m, cell {e.cell:.3f} m (per-sphere stencil), check every {e.loop.check_every} "
        f"steps, rebuild when the two largest displacements sum beyond the skin",
        f"cells {c.cells}, pairs now {c.pairs_last}, max {c.pairs_max}, mean "
        f"{c.pairs_sum / max(c.steps, 1):.0f}, neighbours/sphere {2 * c.pairs_last / e.srad.size:.2f}",
        f"total # of neighbor list builds = {c.builds}",
        f"dangerous builds = {c.dangerous}",
        "",
        f"# timing: {c.steps} steps, {e.time:.1f} s simulated, loop time {tot:.2f} s, "
        f"{1000 * tot / max(c.steps, 1):.3f} ms/step, "
        f"{e.size.size * c.steps / max(tot, 1e-12):.3g} particle-steps/s",
        "section    |  time (s) |  %total",
    ]
    for k, v in c.timers.items():
        lines.append(f"{k:<10} | {v:9.3f} | {100 * v / max(tot, 1e-12):6.2f}")
    lines += [
        "",
        "# guards",
        f"status: {run.st['status']}",
        f"max overlap now {e.max_overlap():.3f} x radius (limit {cfg.numerics.max_overlap_fraction:g})",
        f"warnings: {'; '.join(run.warnings) if run.warnings else 'none'}",
        f"wall time {run.wall_time:.1f} s",
    ]
    return "\n".join(lines) + "\n"
