"""The run protocol of paper §3.4 and the run driver.

deposit (batches from one height, each settled with an extra settling damping) -> settle (no extra
damping, to static equilibrium) -> remove the end wall -> push the terminus at V x speed-up for the
configured number of (terminus-equivalent) days.  Samples, snapshots, guards, summary and the
LAMMPS-style end-of-run log are produced here; writing files is left to a ``writer`` callback
(:func:`melange_cli.io.simrun.write_run`).
"""

from __future__ import annotations

import json
import logging
import math
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..errors import MelangeError
from ..versions import library_versions, package_version
from . import diagnostics as D
from .boxgeom import VERTEX_SHARE
from .config import SimConfig, apply_overrides, from_dict
from .engine import Engine, Walls, contact_radius, critical_timestep, random_quaternions

log = logging.getLogger("melange_cli.simulate")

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
)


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


def timestep_check(cfg: SimConfig) -> dict:
    """Critical time steps of the smallest iceberg; raises MelangeError if dt is not safe.

    dt must be within ``dt_safe_fraction`` of min(Rayleigh, Hertz contact duration) and within the
    Verlet stability limit of a contact at the overlap guard (see :func:`.engine.critical_timestep`).
    """
    amin = cfg.smallest_size
    nu = cfg.numerics
    crit = critical_timestep(
        amin,
        cfg.particles.density,
        cfg.contact.youngs_modulus,
        cfg.contact.poisson_ratio,
        cfg.particles.shape,
        cfg.particles.clump_per_edge,
        nu.hertz_reference_speed,
        nu.max_overlap_fraction,
        cfg.contact.damping_ratio,
    )
    crit["dt_s"] = nu.dt
    crit["dt_max_s"] = min(nu.dt_safe_fraction * crit["critical_s"], crit["stiffness_limit_s"])
    crit["fraction_of_critical"] = nu.dt / crit["critical_s"]
    if nu.dt > crit["dt_max_s"] * (1 + 1e-12):
        raise MelangeError(
            f"dt = {nu.dt:g} s is not safe: smallest iceberg {amin:g} m, contact radius "
            f"{crit['contact_radius_m']:.2f} m, Rayleigh {crit['rayleigh_s']:.3f} s, Hertz contact duration "
            f"at "
            f"{crit['v_ref_m_s']:g} m/s {crit['hertz_contact_s']:.3f} s (dt beyond the safe "
            f"{nu.dt_safe_fraction:g} x {crit['critical_s']:.3f} s), stiffness limit at overlap "
            f"{nu.max_overlap_fraction:g} x radius {crit['stiffness_limit_s']:.3f} s -> dt must be <= "
            f"{crit['dt_max_s']:.3f} s"
        )
    return crit


RISING_PILE_PACKING = 0.4

# Largest contact overlap in a settled pile over the mean static Hertz overlap of a smallest iceberg
# under the pile's load (force chains carry several times the mean force).  Measured: half-size set,
# 400 m x 800 m, E = 26 MPa, spheres: settled max overlap 0.347 r against a mean estimate of 0.087 r;
# 2x2x2 clumps at E = 39 MPa reached 0.63 r while the third batch rose (estimate x 4: 0.91 r).
FORCE_CHAIN_OVERLAP_FACTOR = 4.0


def overlap_check(cfg: SimConfig) -> dict:
    """Predicted contact overlap (fraction of the contact radius) of the settled pile.

    The skeleton stress at sea level is ``P = rho_i (1 - rho_i/rho_w) g phi H`` (paper Eq. 2), and
    ``phi H`` is the ice volume per fjord area, known before any step.  A smallest iceberg carries
    ``P a^2`` through one face and one Hertz contact of two equal spheres of the contact radius
    (clump spheres in cube mode; in box mode a corner against a face, one point of radius a/32).
    That overlap, as a fraction of the contact radius (box: a/2), is the mean static overlap; times
    :data:`FORCE_CHAIN_OVERLAP_FACTOR` it is the predicted largest overlap.

    ``contact.regime = "stiff"``: a predicted largest overlap beyond ``max_overlap_fraction`` is
    refused (the run would stop on the overlap guard), with the Young's modulus that would pass.
    ``"soft"`` (Table 1's E = 2.6 MPa in a thick pile): deep overlaps are the regime asked for, and
    the prediction is only reported (its factor was fitted to one stiff run; a settled soft pile
    overlaps far less than it says); only a mean static overlap beyond ``max_overlap_fraction`` is
    refused, since then the guard stops the run for certain.  ``numerics.overlap_check = false``
    refuses nothing.
    """
    p, g, c, w, nu = cfg.particles, cfg.geometry, cfg.contact, cfg.water, cfg.numerics
    a, _ = cfg.size_classes()
    cnt = cfg.class_counts()
    amin = cfg.smallest_size
    ice_per_area = float(np.sum(cnt * a**3)) / (g.length * cfg.clear_width)
    pressure = p.density * (1 - p.density / w.density) * w.gravity * ice_per_area
    # randomly oriented clumps touch edge to edge: one clump-sphere pair carries the face load
    r = float(contact_radius(p.shape, amin, p.clump_per_edge))
    # a true cube's corner pressed into a face is one of a face's four points: radius R/16
    r_hertz = r * VERTEX_SHARE**2 if p.shape == "box" else r
    estar = c.youngs_modulus / (2 * (1 - c.poisson_ratio**2))
    force = pressure * amin**2
    delta = (3 * force / (4 * estar * math.sqrt(r_hertz / 2))) ** (2 / 3)
    predicted = FORCE_CHAIN_OVERLAP_FACTOR * delta / r
    # overlap ~ E^(-2/3): the modulus that brings the prediction to the guard
    e_needed = c.youngs_modulus * (predicted / nu.max_overlap_fraction) ** 1.5
    out = {
        "regime": c.regime,
        "ice_volume_per_area_m": ice_per_area,
        "skeleton_pressure_pa": pressure,
        "mean_static_overlap": delta / r,
        "predicted_max_overlap": predicted,
        "youngs_modulus_needed_pa": e_needed,
    }
    if nu.overlap_check and c.regime == "soft" and delta / r > nu.max_overlap_fraction:
        raise MelangeError(
            f"contacts too soft for this pile even in the soft regime: E = {c.youngs_modulus:.3g} Pa, "
            f"{p.shape} contacts of the smallest iceberg ({amin:g} m) under the skeleton pressure "
            f"{pressure / 1e3:.0f} kPa overlap by {delta / r:.2f} x radius on average, beyond "
            f"max_overlap_fraction {nu.max_overlap_fraction:g}: raise contact.youngs_modulus to >= "
            f"{c.youngs_modulus * (delta / r / nu.max_overlap_fraction) ** 1.5:.2g} Pa or "
            "numerics.max_overlap_fraction (and lower dt)"
        )
    if nu.overlap_check and c.regime == "stiff" and predicted > nu.max_overlap_fraction:
        raise MelangeError(
            f"contacts too soft for this pile: E = {c.youngs_modulus:.3g} Pa, {p.shape} contacts of the "
            f"smallest iceberg ({amin:g} m) under the skeleton pressure {pressure / 1e3:.0f} kPa "
            f"(ice {ice_per_area:.0f} m per unit area) overlap by about {predicted:.2f} x radius in force "
            f"chains, beyond max_overlap_fraction {nu.max_overlap_fraction:g}: raise "
            f"contact.youngs_modulus to >= {e_needed:.2g} Pa (and lower dt), or accept deep overlaps "
            "with contact.regime = \"soft\" (docs/simulate_validation.md)"
        )
    return out


def draw_sizes(cfg: SimConfig) -> tuple[np.ndarray, np.ndarray]:
    """All iceberg sizes (m) in deposition order and the batch boundaries (indices)."""
    a, _ = cfg.size_classes()
    cnt = cfg.class_counts()
    sizes = np.repeat(a, cnt)
    rng = np.random.default_rng(cfg.run.seed)
    rng.shuffle(sizes)
    nb = cfg.protocol.batches
    bounds = np.linspace(0, sizes.size, nb + 1).round().astype(int)
    return sizes, bounds


def contact_extent(cfg: SimConfig, a: np.ndarray) -> np.ndarray:
    """Diameter (m) of the sphere bounding an iceberg's contact geometry."""
    if cfg.particles.shape == "sphere":
        return 2.0 * contact_radius("sphere", a)
    if cfg.particles.shape == "box":
        return math.sqrt(3.0) * a
    n = cfg.particles.clump_per_edge
    return math.sqrt(3.0) * a * (1 - 1 / n) + a / n


def place_batch(
    cfg: SimConfig, sizes: np.ndarray, z_from: float, rng: np.random.Generator, downward: bool = False
) -> np.ndarray:
    """Loose lattice positions (m) for one batch: one layer band per size class, random class order.

    The band starts at ``z_from`` and grows upward (``downward=False``, dropping from a height) or
    downward (``downward=True``, rising under buoyancy from a depth).
    """
    g = cfg.geometry
    ylo = g.bulge_thickness if g.walls == "rugged" else 0.0
    yhi = g.width - ylo
    pos = np.zeros((sizes.size, 3))
    z = z_from
    classes = np.unique(sizes)
    rng.shuffle(classes)
    sign = -1.0 if downward else 1.0
    for a in classes:
        idx = np.flatnonzero(sizes == a)
        s = 1.05 * float(contact_extent(cfg, np.array([a]))[0])
        nx = max(int((g.length - s) // s) + 1, 1)
        ny = max(int((yhi - ylo - s) // s) + 1, 1)
        per = nx * ny
        nl = int(math.ceil(idx.size / per))
        sites = rng.permutation(nl * per)[: idx.size]
        ix, iy, il = sites % nx, (sites // nx) % ny, sites // per
        jit = (rng.random((idx.size, 2)) - 0.5) * 0.02 * s
        pos[idx, 0] = 0.5 * s + ix * (g.length - s) / max(nx - 1, 1) + jit[:, 0]
        pos[idx, 1] = ylo + 0.5 * s + iy * (yhi - ylo - s) / max(ny - 1, 1) + jit[:, 1]
        pos[idx, 2] = z + sign * (0.5 * s + il * s)
        z += sign * nl * s
    return pos


def batch_height(cfg: SimConfig, sizes: np.ndarray) -> float:
    """Height (m) of the loose lattice band :func:`place_batch` builds for these sizes."""
    pos = place_batch(cfg, sizes, 0.0, np.random.default_rng(0))
    return float(pos[:, 2].max() + 0.55 * contact_extent(cfg, sizes).max()) if sizes.size else 0.0


def make_walls(cfg: SimConfig) -> Walls:
    g = cfg.geometry
    fl = g.fjord_length if g.fjord_length > 0 else 4.0 * g.length
    return Walls(
        terminus=True,
        x_t=0.0,
        v_t=0.0,
        end=True,
        x_e=g.length,
        side=True,
        width=g.width,
        floor=True,
        z_floor=-g.floor_depth,
        rugged=g.walls == "rugged",
        bulge_size=g.bulge_size,
        bulge_thickness=g.bulge_thickness,
        bulge_spacing=g.bulge_spacing,
        bulge_x0=0.5 * g.bulge_spacing,
        bulge_z0=0.0,
        bulge_xmax=fl,
        bulge_zmin=-g.floor_depth,
        bulge_zmax=g.bulge_spacing,
        bulge_clearance=g.bulge_clearance,
    )


def make_engine(cfg: SimConfig, sizes, pos, quat=None, walls: Walls | None = None) -> Engine:
    """An :class:`Engine` with the run configuration's physics and numerics."""
    p, c, w, n = cfg.particles, cfg.contact, cfg.water, cfg.numerics
    every = max(int(round(w.buoyancy_interval / n.dt)), 1)
    return Engine(
        sizes,
        pos,
        quat,
        shape=p.shape,
        clump_per_edge=p.clump_per_edge,
        density=p.density,
        E=c.youngs_modulus,
        nu=c.poisson_ratio,
        mu_p=c.friction_particle,
        mu_w=c.friction_wall,
        beta=c.damping_ratio,
        rho_w=w.density,
        g=w.gravity,
        buoyancy=w.buoyancy,
        buoyancy_every=every,
        drag=w.drag_coefficient,
        dt=n.dt,
        skin=n.skin,
        walls=walls or make_walls(cfg),
        check_every=n.check_every,
        threads=n.threads or None,
        local_damping=c.local_damping,
    )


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
        self.warnings: list[str] = []
        inom = cfg.nominal_inertial_number()
        self.inertial_nominal = inom
        if inom > 1e-3:
            self.warnings.append(
                f"nominal inertial number {inom:.2e} > 1e-3 (speedup {cfg.protocol.speedup:g}): "
                "the flow may no longer be quasi-static"
            )
        self.sizes_all, self.bounds = draw_sizes(cfg)
        # sample-and-hold buoyancy lags the heave by ~interval/2: a negative damping ~ w h / 4 that the
        # heave drag (damping ratio Cw) must beat
        amin = float(self.sizes_all.min())
        w_heave = math.sqrt(cfg.water.density * cfg.water.gravity / (cfg.particles.density * amin))
        lag = w_heave * max(cfg.water.buoyancy_interval, cfg.numerics.dt) / 4
        if lag > 0.5 * cfg.water.drag_coefficient:
            self.warnings.append(
                f"buoyancy_interval {cfg.water.buoyancy_interval:g} s is long against the heave period "
                f"{2 * math.pi / w_heave:.1f} s of the smallest iceberg ({amin:g} m): the hold lag "
                f"(w h / 4 = {lag:.2f}) outweighs the heave drag (Cw / 2 = "
                f"{0.5 * cfg.water.drag_coefficient:g}); transients are amplified (measured: a lone 17.7 m "
                "iceberg displaced 2 m swings 13 m, keeps a 0.04-0.3 m limit cycle at 5 s; at 0.5 s it comes "
                "to rest)"
            )
        if cfg.protocol.deposit == "rise":
            # the pile after k batches drafts ~ k/nb of the total; the next batch hangs below it.  A
            # pile still loose from the rise packs at ~0.4 (measured: 0.50 after 2 of 3 paper batches)
            a = self.sizes_all
            g = cfg.geometry
            clear = cfg.clear_width
            draft_tot = (
                float(np.sum(a**3))
                / (min(cfg.particles.initial_packing, RISING_PILE_PACKING) * g.length * clear)
                * cfg.particles.density
                / cfg.water.density
            )
            nb = cfg.protocol.batches
            for k in range(nb):
                hb = batch_height(cfg, a[self.bounds[k] : self.bounds[k + 1]])
                need = draft_tot * k / nb + cfg.protocol.deposit_height + hb
                if need > g.floor_depth:
                    raise MelangeError(
                        f"batch {k + 1} of {nb} needs {need:.0f} m below sea level to be deposited "
                        f"(pile draft {draft_tot * k / nb:.0f} m + gap + loose batch {hb:.0f} m) but "
                        f"the floor is {g.floor_depth:g} m deep: deepen geometry.floor_depth or use "
                        "more batches"
                    )
        self.series = {k: [] for k in SERIES}
        self.profiles = {"phi_x": [], "H_x": [], "u_x": []}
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

    def _snapshot(self, write=True):
        e = self.engine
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

    # ------------------------------------------------------------------ the loop
    def run(self) -> dict:
        """Run (or continue) the protocol to the end; returns the summary."""
        t_wall0 = time.perf_counter()
        self._t_wall0 = t_wall0
        self._rate_from = None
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
            "phi_ini": float(np.sum(self.sizes_all**3)
                             / (thick.mean() * self.cfg.geometry.length * self.cfg.geometry.width)),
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
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            return self._make_summary()

    def _make_summary(self) -> dict:
        cfg = self.cfg
        s = {k: np.asarray(v) for k, v in self.series.items()}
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
        e = self.engine
        out = {
            "name": cfg.run.name,
            "version": package_version(),
            "status": self.st["status"],
            "n_icebergs": int(self.sizes_all.size),
            "shape": cfg.particles.shape,
            "walls": cfg.geometry.walls,
            "buoyancy": cfg.water.buoyancy,
            "dt_s": cfg.numerics.dt,
            "speedup": cfg.protocol.speedup,
            "terminus_velocity_m_day": cfg.protocol.terminus_velocity * cfg.protocol.speedup,
            "duration_days": T,
            "steady_window_days": [w0, w1],
            "n_samples_steady": int(sel.sum()),
            "inertial_number_nominal": self.inertial_nominal,
            "timestep": self.crit,
            "contact_regime": cfg.contact.regime,
            "overlap_estimate": self.overlap,
            # contact overlaps (fractions of the contact radius) at the end of the run
            "overlap_end": D.overlap_distribution(e.contact_overlaps()) if e else D.overlap_distribution([]),
            "drag_scaled_by_speedup": cfg.protocol.speedup_scales_drag,
            "initial": self.initial,
            "warnings": self.warnings,
            "wall_time_s": self.wall_time,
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
            # the terminus's lateral stress ratio, and how Eq. 5 at (phi0, H0) compares with the
            # glaciostatic force of the particles themselves
            out["terminus_stress_ratio"] = out["F_W_mean"] / out["F_W_glacio_mean"]
            out["glacio_over_eq5"] = out["F_W_glacio_mean"] / eq5 if eq5 > 0 else float("nan")
            out["within_eq5_bounds"] = bool(
                out["eq5_F_W_phi0_0.5"] <= out["F_W_mean"] <= out["eq5_F_W_phi0_1.0"]
            )
        if hasattr(self, "x_edges") and self.profiles["H_x"]:
            hx = np.array(self.profiles["H_x"])
            if sel.any():
                prof = np.nanmean(hx[sel], axis=0)  # make_summary silences empty-bin warnings
                xc = 0.5 * (self.x_edges[:-1] + self.x_edges[1:])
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

    def log_text(self) -> str:
        """LAMMPS-style end-of-run log: input, neighbour settings and counts, timing, guards."""
        e = self.engine
        cfg = self.cfg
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
            f"time step {e.dt:g} s = {self.crit['fraction_of_critical']:.3f} x critical "
            f"(Rayleigh {self.crit['rayleigh_s']:.3f} s, Hertz {self.crit['hertz_contact_s']:.3f} s)",
            f"buoyancy {e.buoyancy_mode} every {e.buoyancy_every} steps; drag Cw {e.drag:g}"
            f"{', horizontal drag / speedup while pushing' if cfg.protocol.speedup_scales_drag else ''}",
            f"contact regime {cfg.contact.regime}: E {cfg.contact.youngs_modulus:.3g} Pa, damping ratio "
            f"{cfg.contact.damping_ratio:g}, local damping {cfg.contact.local_damping:g}",
            "",
            "# neighbour list",
            f"skin {e.skin:.3f} m, cell {e.cell:.3f} m (per-sphere stencil), check every {e.check_every} "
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
            f"status: {self.st['status']}",
            f"max overlap now {e.max_overlap():.3f} x radius (limit {cfg.numerics.max_overlap_fraction:g})",
            f"warnings: {'; '.join(self.warnings) if self.warnings else 'none'}",
            f"wall time {self.wall_time:.1f} s",
        ]
        return "\n".join(lines) + "\n"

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
            "x_edges": getattr(self, "x_edges", np.arange(151) * 67.0),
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
