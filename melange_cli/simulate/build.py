"""From a run configuration to the engine: its parameter records, the container, the iceberg sizes
in deposition order and the loose lattice each batch starts from.

:func:`engine_params` is the one place where the configuration's keys become the engine's records
(:mod:`.kernels.params`); the defaults are the configuration's (:mod:`.config`).
"""

from __future__ import annotations

import math

import numpy as np

from .config import SimConfig
from .engine import Engine, contact_radius, effective_moduli
from .kernels import (
    ContactParams,
    DampingParams,
    EngineParams,
    FluidParams,
    LoopParams,
    ModelParams,
    StepParams,
    WallParams,
)


def make_walls(cfg: SimConfig) -> WallParams:
    """The container of a run: terminus at x = 0 and end wall at the fjord's length (the pile is
    deposited between them), side walls, floor, and the bulges of rugged walls from the terminus
    to ``fjord_length`` (0: four times the length), from the floor to one spacing above sea level."""
    g = cfg.geometry
    fl = g.fjord_length if g.fjord_length > 0 else 4.0 * g.length
    return WallParams(
        terminus=True, x_t=0.0, v_t=0.0, end=True, x_e=g.length, side=True, width=g.width, floor=True,
        z_floor=-g.floor_depth, rugged=g.walls == "rugged", bulge_size=g.bulge_size,
        bulge_thickness=g.bulge_thickness, bulge_spacing=g.bulge_spacing, bulge_x0=0.5 * g.bulge_spacing,
        bulge_z0=0.0, bulge_xmax=fl, bulge_zmin=-g.floor_depth, bulge_zmax=g.bulge_spacing,
        bulge_clearance=g.bulge_clearance,
    )  # fmt: skip


def engine_params(cfg: SimConfig, walls: WallParams | None = None) -> EngineParams:
    """The engine's records of a run configuration, in the container ``walls`` (default
    :func:`make_walls`): gravity straight down, buoyancy updated every ``buoyancy_interval``
    (rounded to steps, at least every step), the horizontal drag unscaled and no settling damping
    (the protocol's knobs change both)."""
    p, c, w, n = cfg.particles, cfg.contact, cfg.water, cfg.numerics
    e_pp, g_pp, e_pw, g_pw = effective_moduli(c.youngs_modulus, c.poisson_ratio)
    step = StepParams(
        contact=ContactParams(
            dt=n.dt, estar=e_pp, gstar=g_pp, estar_wall=e_pw, gstar_wall=g_pw, beta=c.damping_ratio,
            mu_p=c.friction_particle, mu_w=c.friction_wall,
        ),
        fluid=FluidParams(
            gravity=(0.0, 0.0, -w.gravity), rho_w=w.density, g=w.gravity, buoyancy=True,
            exact_buoyancy=w.buoyancy == "exact", drag=w.drag_coefficient, drag_h=1.0,
        ),
        walls=walls or make_walls(cfg),
        damping=DampingParams(settle_rate=0.0, local=c.local_damping),
    )  # fmt: skip
    model = ModelParams(shape=p.shape, clump_per_edge=p.clump_per_edge, density=p.density)
    every = max(int(round(w.buoyancy_interval / n.dt)), 1)
    loop = LoopParams(buoyancy_every=every, check_every=n.check_every, skin=n.skin, threads=n.threads)
    return EngineParams(step=step, model=model, loop=loop)


def make_engine(cfg: SimConfig, sizes, pos, quat=None, walls: WallParams | None = None) -> Engine:
    """An :class:`.engine.Engine` of icebergs of side ``sizes`` (m) at ``pos`` (m) with the run
    configuration's physics and numerics (:func:`engine_params`)."""
    return Engine(sizes, pos, quat, params=engine_params(cfg, walls))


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
