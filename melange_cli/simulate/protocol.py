"""The run protocol of paper §3.4 and the run driver.

deposit (batches from one height, each settled with an extra settling damping) -> settle (no extra
damping, to static equilibrium) -> remove the end wall -> push the terminus at V x speed-up for the
configured number of (terminus-equivalent) days.  Samples, snapshots, guards and restarts are
produced here; the checks before the first step are :mod:`.preflight`'s, the pile and the engine
:mod:`.build`'s, the summary and the LAMMPS-style end-of-run log :mod:`.record`'s; writing files is
left to a ``writer`` callback (:func:`melange_cli.io.simrun.write_run`).
"""

from __future__ import annotations

import json
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..errors import MelangeError
from ..versions import library_versions, package_version
from . import diagnostics as D
from .build import contact_extent, draw_sizes, make_engine, place_batch
from .config import SimConfig, apply_overrides, from_dict
from .engine import Engine, random_quaternions
from .preflight import deposit_check, overlap_check, run_warnings, timestep_check
from .record import PHASES, SERIES, log_text, summary

log = logging.getLogger("melange_cli.simulate")


class GuardTripped(MelangeError):
    """A run guard (NaN/Inf, overlap, kinetic energy) stopped the run."""


@dataclass(frozen=True)
class Progress:
    """What a run reports at every sample, for a progress display.

    Attributes
    ----------
    phase : str
        "deposit", "settle", "push" or "done".
    batch, batches : int
        Batches placed so far, and in all.
    time_s : float
        Simulated time since the first batch (s).
    days, total_days : float
        Terminus-equivalent days pushed (NaN before the push) and the push's length (d).
    F_W : float
        Terminus force per width over the last sampling interval (N/m).
    H0 : float
        Thickness at the terminus (m).
    phi0 : float
        Packing density at the terminus.
    max_overlap : float
        Largest contact overlap (fraction of the contact radius).
    wall_s : float
        Wall time of this run so far, earlier sessions of a resumed run included (s).
    left_s : float
        Estimated wall time to the end of the push (s): the steps left at this session's mean wall
        time per step; before the push, the push's steps only (settling may take longer).
    """

    phase: str
    batch: int
    batches: int
    time_s: float
    days: float
    total_days: float
    F_W: float
    H0: float
    phi0: float
    max_overlap: float
    wall_s: float
    left_s: float


class Run:
    """One simulation: protocol state, engine, records.

    Parameters
    ----------
    cfg : SimConfig
        The run configuration (validated).
    writer : callable, optional
        ``writer(record: dict)`` called at every snapshot and at the end (writes the run file).
    progress : callable, optional
        ``progress(p: Progress)`` called at every sample (:class:`Progress`).
    """

    def __init__(self, cfg: SimConfig, writer: Callable | None = None, progress: Callable | None = None):
        self.cfg = cfg
        self.writer = writer
        self.progress = progress
        self.crit = timestep_check(cfg)
        self.overlap = overlap_check(cfg)
        self.inertial_nominal = cfg.nominal_inertial_number()
        self.sizes_all, self.bounds = draw_sizes(cfg)
        self.warnings: list[str] = run_warnings(cfg, self.sizes_all)
        deposit_check(cfg, self.sizes_all, self.bounds)
        self.series = {k: [] for k in SERIES}
        self.profiles = {"phi_x": [], "H_x": [], "u_x": []}
        self.x_edges: np.ndarray | None = None  # the profiles' bin edges (m), from the first sample
        self.snapshots: list[dict] = []
        self.engine: Engine | None = None
        self.st = {
            "phase": "deposit",
            "batch": 0,
            "placed": 0,
            "phase_t0": 0.0,
            "push_t0": float("nan"),
            "next_sample": 0.0,
            "next_snap": 0.0,
            "status": "running",
        }
        self.restart: dict | None = None
        self.wall_time = 0.0
        self.wall_time_prev = 0.0
        self._t_wall0 = time.perf_counter()  # this session's start (run() resets it)
        self._rate_from: tuple[float, int] | None = None  # wall time and step of its first sample
        self._facc = np.zeros(4)
        self._nacc = 0
        self.summary: dict = {}
        self.initial: dict = {}
        self.stop_requested = False  # set by request_stop(), e.g. from a signal handler
        self.checkpoint_s: float | None = None  # write the restart state this often (wall s); None: never
        self._last_write = time.perf_counter()
        self.stopped = False  # run() returned early on request; the run file can be resumed

    # ------------------------------------------------------------------ helpers
    @property
    def days(self) -> float:
        """Terminus-equivalent days since the push started (NaN before)."""
        e = self.engine
        t0 = self.st["push_t0"]
        if e is None or not math.isfinite(t0):
            return float("nan")
        return (e.time - t0) * self.cfg.protocol.speedup / 86400.0

    def _place_next_batch(self):
        e = self.engine
        k = self.st["placed"]
        lo, hi = self.bounds[k], self.bounds[k + 1]
        sizes = self.sizes_all[lo:hi]
        rng = np.random.default_rng([self.cfg.run.seed, k])
        pr = self.cfg.protocol
        if pr.deposit == "drop":  # from a height above the sea (or above the pile)
            z0 = pr.deposit_height
            if e is not None:
                z0 = max(z0, float(np.max(e.pos[:, 2] + e.half_height())) + 2.0)
        else:  # from a depth below the sea (or below the pile), rising
            z0 = -pr.deposit_height
            if e is not None:
                z0 = min(z0, float(np.min(e.pos[:, 2] - e.half_height())) - pr.deposit_height)
        pos = place_batch(self.cfg, sizes, z0, rng, downward=pr.deposit == "rise")
        if pos[:, 2].min() - 0.55 * contact_extent(self.cfg, sizes).max() < -self.cfg.geometry.floor_depth:
            moving = self.st.get("moving", 0.0)
            hint = (
                f"batch {k} was still moving at {moving:.2g} m/s when protocol.batch_time_max "
                f"({pr.batch_time_max:g} s) ran out: raise it (on --resume: --set "
                "protocol.batch_time_max=...) or deepen geometry.floor_depth"
                if moving >= pr.settle_speed
                else "deepen geometry.floor_depth"
            )
            raise MelangeError(
                f"batch {k + 1} does not fit above the floor ({self.cfg.geometry.floor_depth:g} m "
                f"deep) when deposited from z = {z0:.0f} m; {hint}"
            )
        quat = (
            random_quaternions(sizes.size, rng)
            if (self.cfg.particles.random_orientation and self.cfg.particles.shape != "sphere")
            else None
        )
        if e is None:
            self.engine = make_engine(self.cfg, sizes, pos, quat)
            self.engine.set_settling_damping(self.cfg.protocol.settle_damping_time)
            self._deposit_settings()
        else:
            e.add_bodies(sizes, pos, quat)
        self.st["placed"] = k + 1
        self.st["phase_t0"] = self.engine.time
        log.info("batch %d: %d icebergs placed from z = %.1f m", k + 1, sizes.size, z0)

    def _guard(self):
        e = self.engine
        ke, vmax, ok = e.health()
        n = self.cfg.numerics
        if not ok:
            raise GuardTripped(
                f"non-finite positions or velocities at t = {e.time:.1f} s (step {e.counters.steps})"
            )
        if vmax > n.max_speed:
            raise GuardTripped(
                f"an iceberg moves at {vmax:.1f} m/s > max_speed {n.max_speed:g} m/s at "
                f"t = {e.time:.1f} s: kinetic-energy blow-up (dt {e.dt:g} s too large?)"
            )
        vbar = math.sqrt(2 * ke / e.mass.sum())
        if vbar > 0.5 * n.max_speed:
            raise GuardTripped(
                f"mean speed {vbar:.1f} m/s > {0.5 * n.max_speed:g} m/s at t = {e.time:.1f} s: "
                "kinetic-energy blow-up"
            )
        ov = e.max_overlap()
        if ov > n.max_overlap_fraction:
            raise GuardTripped(
                f"contact overlap {ov:.2f} x radius {e.worst_contact()[1]} > max_overlap_fraction "
                f"{n.max_overlap_fraction:g} at t = {e.time:.1f} s (contacts too soft or dt too large)"
            )
        return vmax

    def _sample(self, inst_force: float):
        e = self.engine
        cfg = self.cfg
        W = cfg.geometry.width
        hh = e.half_height()
        dg = D.melange_profile(e.pos, e.vel, e.size, hh, e.x_terminus, W)
        fw = self._facc / max(self._nacc, 1)
        self._facc[:] = 0.0
        self._nacc = 0
        rho_i = cfg.particles.density
        p_eq5 = (
            D.eq5_force(dg.phi0, dg.H0, rho_i, cfg.water.density, cfg.water.gravity) / dg.H0
            if dg.H0 and math.isfinite(dg.H0) and math.isfinite(dg.phi0) and dg.H0 > 0
            else float("nan")
        )
        vpush = e.walls.v_t
        inum = (
            D.inertial_number(
                vpush / dg.length if dg.length > 0 else float("nan"), float(np.mean(e.size)), p_eq5, rho_i
            )
            if vpush > 0
            else float("nan")
        )
        ke, vmax, _ = e.health()
        ovd = D.overlap_distribution(e.contact_overlaps())
        row = {
            "time_s": e.time,
            "days": self.days,
            "phase": PHASES.index(self.st["phase"]),
            "x_terminus": e.x_terminus,
            "F_W": fw[0] / W,
            "F_W_inst": inst_force / W,
            "F_W_side": fw[1] / W,
            "F_W_drag": fw[2] / W,
            "F_W_bulge": fw[3] / W,
            "F_W_glacio": D.glaciostatic_force(
                e.pos[:, 0], e.pos[:, 2], e.mass * cfg.water.gravity - e.fb[:, 2], e.x_terminus, W
            ),
            "H0": dg.H0,
            "H0_min": dg.H0_min,
            "H0_max": dg.H0_max,
            "phi0": dg.phi0,
            "length": dg.length,
            "ke": ke,
            "max_overlap": e.max_overlap(),
            "overlap_median": ovd["median"],
            "overlap_p95": ovd["p95"],
            "inertial_number": inum,
            "n_contacts": e.n_contacts(),
            "max_speed": vmax,
        }
        pairs = (e.pi, e.pj) if e.shape == "sphere" else None
        row |= D.cube_measures(e.pos, e.vel, e.size, e.shape, e.quat, e.x_terminus, W, pairs=pairs)
        for k in SERIES:
            self.series[k].append(float(row[k]))
        self.profiles["phi_x"].append(dg.phi_x.astype(np.float32))
        self.profiles["H_x"].append(dg.H_x.astype(np.float32))
        self.profiles["u_x"].append(dg.u_x.astype(np.float32))
        self.x_edges = dg.x_edges
        if self.progress:
            self.progress(self._progress(row))
        return dg

    def _progress(self, row: dict) -> Progress:
        e = self.engine
        cfg = self.cfg
        now = time.perf_counter()
        if self._rate_from is None:  # this session's first sample: loading and compiling are behind it
            self._rate_from = (now, e.counters.steps)
        steps = e.counters.steps - self._rate_from[1]
        rate = (now - self._rate_from[0]) / steps if steps > 0 else float("nan")
        days_done = self.days if math.isfinite(self.days) else 0.0
        steps_per_day = 86400.0 / cfg.protocol.speedup / e.dt
        left_steps = max(cfg.protocol.duration_days - days_done, 0.0) * steps_per_day
        left = left_steps * rate
        return Progress(
            phase=self.st["phase"],
            batch=int(self.st["placed"]),
            batches=cfg.protocol.batches,
            time_s=e.time,
            days=self.days,
            total_days=cfg.protocol.duration_days,
            F_W=row["F_W"],
            H0=row["H0"],
            phi0=row["phi0"],
            max_overlap=row["max_overlap"],
            wall_s=self.wall_time_prev + now - self._t_wall0,
            left_s=left,
        )

    def request_stop(self) -> None:
        """Stop at the next force sample: the restart state is written and ``run()`` returns with
        ``stopped`` set and the status still ``running``, so ``--resume`` continues exactly."""
        self.stop_requested = True

    def _snapshot(self, write=True, particles=True):
        """Keep the restart state and write the run file; ``particles``: also a particle snapshot
        (one per ``output.snapshot_days``; a stop on request keeps only the restart state)."""
        e = self.engine
        if particles:
            self.snapshots.append(
                {
                    "time_s": e.time,
                    "days": self.days,
                    "phase": PHASES.index(self.st["phase"]),
                    "n": e.size.size,
                    "pos": e.pos.astype(np.float32),
                    "vel": e.vel.astype(np.float32),
                    "quat": e.quat.astype(np.float32),
                }
            )
        self.st["facc"] = self._facc.tolist()
        self.st["nacc"] = self._nacc
        self.restart = {
            **e.state(),
            "run_state": json.dumps(self.st),
            "counters": json.dumps(
                {k: v for k, v in vars(e.counters).items() if k != "timers"} | {"timers": e.counters.timers}
            ),
        }
        if write and self.writer:
            self.writer(self.record())
            self._last_write = time.perf_counter()

    def _checkpoint_due(self) -> bool:
        return self.checkpoint_s is not None and time.perf_counter() - self._last_write >= self.checkpoint_s

    # ------------------------------------------------------------------ the loop
    def run(self) -> dict:
        """Run (or continue) the protocol to the end, or to a requested stop; returns the summary."""
        t_wall0 = time.perf_counter()
        self._t_wall0 = t_wall0
        self._rate_from = None
        self._last_write = t_wall0
        cfg = self.cfg
        pr, out, nu = cfg.protocol, cfg.output, cfg.numerics
        try:
            if self.engine is None:
                self._place_next_batch()
            e = self.engine
            fe = out.force_every
            steps_since_guard = self.st.get("since_guard", 0)
            while self.st["phase"] != "done":
                e.step(fe)
                steps_since_guard += fe
                self._facc += (e.terminus_force(), e.side_force(), e.drag_force(), e.bulge_force())
                self._nacc += 1
                phase = self.st["phase"]
                if steps_since_guard >= nu.guard_every:
                    steps_since_guard = 0
                    vmax = self._guard()
                    tph = e.time - self.st["phase_t0"]
                    if phase == "deposit":
                        if (tph >= pr.batch_time_min and vmax < pr.settle_speed) or tph >= pr.batch_time_max:
                            log.info(
                                "batch %d settled after %.0f s (max speed %.3g m/s)",
                                self.st["placed"],
                                tph,
                                vmax,
                            )
                            self.st["moving"] = vmax
                            if vmax >= pr.settle_speed:
                                self.warnings.append(
                                    f"batch {self.st['placed']} still moved at {vmax:.2g} m/s when "
                                    f"protocol.batch_time_max ({pr.batch_time_max:g} s) ran out"
                                )
                            if self.st["placed"] < pr.batches:
                                self._snapshot()
                                self._place_next_batch()
                                e = self.engine
                            else:
                                e.set_settling_damping(0.0)
                                self.st["phase"] = "settle"
                                self.st["phase_t0"] = e.time
                    elif phase == "settle":
                        if (tph >= pr.batch_time_min and vmax < pr.settle_speed) or tph >= pr.settle_time_max:
                            self._begin_push(vmax, tph)
                    elif phase == "push" and self.days >= pr.duration_days - 1e-9:
                        self.st["phase"] = "done"
                        self._sample(e.terminus_force())
                        break
                # sampling
                if self.st["phase"] in ("deposit", "settle"):
                    if e.time >= self.st["next_sample"]:
                        self._sample(e.terminus_force())
                        self.st["next_sample"] = e.time + out.settle_sample_s
                elif self.st["phase"] == "push":
                    d = self.days
                    if d >= self.st["next_sample"] - 1e-9:
                        self._sample(e.terminus_force())
                        self.st["next_sample"] += out.sample_days
                    if d >= self.st["next_snap"] - 1e-9:
                        self.st["next_snap"] += out.snapshot_days
                        self.wall_time = self.wall_time_prev + time.perf_counter() - t_wall0
                        self.st["since_guard"] = steps_since_guard
                        self._snapshot()
                if self.stop_requested or self._checkpoint_due():
                    self.wall_time = self.wall_time_prev + time.perf_counter() - t_wall0
                    self.st["since_guard"] = steps_since_guard
                    if self.stop_requested:
                        self.summary = self.make_summary()
                    self._snapshot(particles=False)
                    if self.stop_requested:
                        self.stopped = True
                        return self.summary
            self.st["status"] = "complete"
        except GuardTripped as exc:
            self.st["status"] = f"failed: {exc.message}"
            self.wall_time = self.wall_time_prev + time.perf_counter() - t_wall0
            self.summary = self.make_summary()
            if self.writer:
                self.writer(self.record(keep_restart=True))
            raise
        self.wall_time = self.wall_time_prev + time.perf_counter() - t_wall0
        self._snapshot(write=False)
        self.summary = self.make_summary()
        if self.writer:
            self.writer(self.record())
        return self.summary

    def _begin_push(self, vmax, tph):
        e = self.engine
        dg = self._sample(e.terminus_force())
        hh = e.half_height()
        thick = D.cylinder_thickness(
            e.pos[:, 0].copy(), e.pos[:, 1].copy(), e.pos[:, 2] + hh, e.pos[:, 2] - hh, 80.0
        )
        self.initial = {
            "settle_time_s": e.time,
            "settle_max_speed_m_s": vmax,
            "H_ini_mean_m": float(thick.mean()),
            # the paper's phi_ini: the ice volume over H_ini x L x W (10,900 icebergs, 378 m: 0.89)
            "phi_ini": float(
                np.sum(self.sizes_all**3)
                / (thick.mean() * self.cfg.geometry.length * self.cfg.geometry.width)
            ),
            "H0_settled_m": dg.H0,
            "phi0_settled": dg.phi0,
            "max_overlap_settled": e.max_overlap(),
            # soft contacts: phi0_settled counts the overlapped ice twice
            "overlap_settled": D.overlap_distribution(e.contact_overlaps()),
            # the settled pile at rest between terminus and end wall: its lateral stress ratio
            "F_W_settled": self.series["F_W_inst"][-1],
            "F_W_glacio_settled": self.series["F_W_glacio"][-1],
            "stress_ratio_settled": self.series["F_W_inst"][-1] / self.series["F_W_glacio"][-1]
            if self.series["F_W_glacio"][-1] > 0
            else float("nan"),
        }
        log.info(
            "settled after %.0f s of undamped settling (max speed %.3g m/s); H_ini = %.1f m",
            tph,
            vmax,
            thick.mean(),
        )
        self._snapshot()
        self._push_settings()
        self.st["phase"] = "push"
        self.st["phase_t0"] = e.time
        self.st["push_t0"] = e.time
        self.st["next_sample"] = 0.0
        self.st["next_snap"] = 0.0

    def _deposit_settings(self):
        if self.cfg.protocol.deposit_friction >= 0:
            self.engine.set_particle_friction(self.cfg.protocol.deposit_friction)

    def _push_settings(self):
        e = self.engine
        cfg = self.cfg
        e.set_particle_friction(cfg.contact.friction_particle)
        e.set_end_wall(False)
        e.set_settling_damping(0.0)
        e.set_terminus_velocity(cfg.terminus_speed)
        if cfg.protocol.speedup_scales_drag:
            e.set_horizontal_drag_factor(1.0 / cfg.protocol.speedup)

    # ------------------------------------------------------------------ summary and log
    def make_summary(self) -> dict:
        """The run's summary (:func:`.record.summary`)."""
        return summary(self)

    def log_text(self) -> str:
        """The LAMMPS-style end-of-run log (:func:`.record.log_text`)."""
        return log_text(self)

    # ------------------------------------------------------------------ records (for io.simrun)
    def record(self, keep_restart: bool = False) -> dict:
        """Everything the run file holds (see :func:`melange_cli.io.simrun.write_run`)."""
        return {
            "config": self.cfg.to_dict(),
            "config_toml": self.cfg.to_toml(),
            "version": package_version(),
            "library_versions": library_versions(),
            "status": self.st["status"],
            "series": self.series,
            "profiles": self.profiles,
            "x_edges": self.x_edges if self.x_edges is not None else np.arange(151) * 67.0,
            "snapshots": self.snapshots,
            "size": self.engine.size if self.engine is not None else np.zeros(0),
            "restart": self.restart,
            "summary": self.summary or self.make_summary(),
            "log": self.log_text() if self.engine is not None else "",
            "wall_time_s": self.wall_time,
            "sizes_all": self.sizes_all,
        }

    @classmethod
    def from_record(cls, rec: dict, writer=None, progress=None, overrides: dict | None = None) -> Run:
        """Continue a run from the restart state of its run file."""
        cfg = from_dict(apply_overrides(rec["config"], overrides))
        run = cls(cfg, writer=writer, progress=progress)
        rs = rec["restart"]
        if rs is None:
            raise MelangeError("the run file holds no restart state")
        n = rs["pos"].shape[0]
        run.engine = make_engine(cfg, rs["size"], rs["pos"], rs["quat"])
        run.engine.load_state(rs)
        st = json.loads(rs["run_state"])
        run.st = st
        run._facc = np.asarray(st.get("facc", [0.0] * 4), float)
        run._nacc = int(st.get("nacc", 0))
        run.st["status"] = "running"
        if st["phase"] == "done" and run.days < cfg.protocol.duration_days - 1e-9:
            st["phase"] = "push"  # a longer protocol.duration_days extends a finished run
        cnt = json.loads(rs["counters"])
        for k, v in cnt.items():
            if k == "timers":
                run.engine.counters.timers.update(v)
            else:
                setattr(run.engine.counters, k, v)
        if st["phase"] == "deposit":
            run.engine.set_settling_damping(cfg.protocol.settle_damping_time)
        else:
            run.engine.set_settling_damping(0.0)
        if st["phase"] in ("push", "done"):
            run._push_settings()
        else:
            run._deposit_settings()
        # keep records up to the restart time only
        t_r = float(rs["time"])
        ser = rec["series"]
        keep = np.asarray(ser["time_s"]) <= t_r + 1e-9
        # series added since the run file was written are NaN up to the restart
        nan = np.full(keep.size, np.nan)
        run.series = {k: list(np.asarray(ser.get(k, nan))[keep]) for k in SERIES}
        run.profiles = {k: [np.asarray(x) for x in np.asarray(v)[keep]] for k, v in rec["profiles"].items()}
        run.x_edges = np.asarray(rec["x_edges"])
        run.snapshots = [s for s in rec["snapshots"] if s["time_s"] <= t_r + 1e-9]
        run.initial = rec["summary"].get("initial", {}) if rec.get("summary") else {}
        run.wall_time_prev = float(rec.get("wall_time_s", 0.0))
        run.restart = rs
        assert n == run.engine.size.size
        return run
