"""The DEM engine: state arrays, one velocity-Verlet step, neighbour lists with persistent history.

The engine knows nothing about the protocol (batches, settling, pushing); :mod:`.protocol` drives it.
All loops over particles and contacts are numba kernels (:mod:`.kernels`); the Python ``step``
only sequences them and times each phase.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field

import numpy as np

from . import kernels as K


def effective_moduli(E: float, nu: float) -> tuple[float, float, float, float]:
    """E* and G* (Pa) for ice-ice contacts and for ice against a rigid wall.

    ice-ice: ``1/E* = 2 (1 - nu^2)/E`` and ``1/G* = 2 * 2 (2 - nu)(1 + nu)/E``;
    ice-rigid wall: the wall term drops out.
    """
    G = E / (2 * (1 + nu))
    e_pp = E / (2 * (1 - nu**2))
    g_pp = G / (2 * (2 - nu))
    return e_pp, g_pp, 2 * e_pp, 2 * g_pp


def clump_offsets(n: int) -> tuple[np.ndarray, float]:
    """Sphere centres (fractions of a, body frame) and radius (fraction of a) of an n x n x n clump.

    The spheres of radius a/(2n) touch the cube faces; for n >= 3 the interior spheres, which never
    touch anything, are left out.
    """
    c = (np.arange(n) + 0.5) / n - 0.5
    g = np.array(np.meshgrid(c, c, c, indexing="ij")).reshape(3, -1).T
    if n >= 3:
        g = g[np.any(np.abs(g) > c.max() - 1e-9, axis=1)]
    return g, 0.5 / n


def contact_radius(shape: str, a, clump_per_edge: int = 2):
    """Hertz radius (m) of one contact of an iceberg of side ``a`` (m): the volume-equivalent sphere
    (``sphere``), a clump sphere a/(2n) (``cube``), or the inscribed sphere a/2 (``box``)."""
    if shape == "sphere":
        return (3.0 * np.asarray(a) ** 3 / (4.0 * np.pi)) ** (1.0 / 3.0)
    return np.asarray(a) / (2.0 * clump_per_edge) if shape == "cube" else 0.5 * np.asarray(a)


def random_quaternions(n: int, rng: np.random.Generator) -> np.ndarray:
    """Uniformly random unit quaternions (Shoemake)."""
    u1, u2, u3 = rng.random((3, n))
    a, b = np.sqrt(1 - u1), np.sqrt(u1)
    return np.stack(
        [
            a * np.sin(2 * np.pi * u2),
            a * np.cos(2 * np.pi * u2),
            b * np.sin(2 * np.pi * u3),
            b * np.cos(2 * np.pi * u3),
        ],
        axis=1,
    )


@dataclass
class Counters:
    """Neighbour-list and guard bookkeeping for the end-of-run log."""

    steps: int = 0
    builds: int = 0
    dangerous: int = 0
    pairs_last: int = 0
    pairs_max: int = 0
    pairs_sum: float = 0.0
    cells: int = 0
    timers: dict = field(
        default_factory=lambda: dict.fromkeys(
            ("integrate", "neighbour", "buoyancy", "pair", "body"), 0.0
        )
    )


# the planes, in the order of kernels.NWALL's wall slots, as guard messages name them
WALL_NAMES = ("the terminus", "the end wall", "the side wall y = 0", "the side wall y = W", "the floor")

# The arrays that make a run restartable bit for bit (positions, velocities, forces, histories).
RESTART_ARRAYS = ("size", "pos", "vel", "omg", "quat", "rowptr", "pj", "hist", "whist", "bhist",
                  "bid", "force", "torque", "fb", "tb", "frac")


class Engine:
    """Cubic icebergs as rigid bodies with sphere, multi-sphere (clump) or true-cube contacts.

    Parameters
    ----------
    size : (N,) array
        Cube side lengths a (m).
    pos : (N, 3) array
        Centre positions (m); z = 0 is sea level.
    quat : (N, 4) array, optional
        Orientations (w, x, y, z); identity if omitted.
    params : kernels.EngineParams
        The step's physics (contact law, water, container, damping: :class:`.kernels.StepParams`),
        the iceberg model (:class:`.kernels.ModelParams`: ``sphere``, one volume-equivalent sphere;
        ``cube``, a clump of spheres of radius a/(2n) inscribed in the cube; ``box``, the true cube,
        oriented-box contacts of :mod:`.boxgeom`) and the loop's cadences
        (:class:`.kernels.LoopParams`).  :func:`.build.engine_params` makes them from a run
        configuration.
    vel, omg : (N, 3) arrays, optional
        Initial velocities (m/s) and angular velocities (1/s); zero if omitted.

    The kernels' parameter vector ``params`` holds the settings from then on (the protocol's knobs
    below write single slots); :attr:`walls` reads the container back from it.
    """

    def __init__(self, size, pos, quat=None, *, params: K.EngineParams, vel=None, omg=None):
        if np.size(size) == 0:
            raise ValueError("no bodies")
        self.model = params.model
        self.loop = params.loop
        self.params = params.step.to_vector()
        self.asked_clearance = params.step.walls.bulge_clearance  # raised to the contact diameter
        self._advance, self._body_forces = K.step_kernels(self.shape == "box")
        self.counters = Counters()
        self.time = 0.0
        self.size = np.empty(0)
        self.pos = np.zeros((0, 3))
        self.vel = np.zeros((0, 3))
        self.omg = np.zeros((0, 3))
        self.quat = np.zeros((0, 4))
        self.srad = np.empty(0)
        self.whist = np.zeros((0, K.NWALL, 3))
        self.bhist = np.zeros((0, K.NBSLOT, 3))
        self.bid = np.zeros((0, K.NBSLOT), np.int64)
        self.rowptr = np.zeros(1, np.int64)
        self.pi = np.zeros(0, np.int32)
        self.pj = np.zeros(0, np.int32)
        self.hist = np.zeros((0, 3))
        self.acc = np.zeros((0, 0, 6))
        self.pstats = np.zeros((0, 3))
        self.add_bodies(size, pos, quat, vel=vel, omg=omg)

    # ------------------------------------------------------------------ set-up
    def add_bodies(self, size, pos, quat=None, vel=None, omg=None) -> None:
        """Append bodies (their contact spheres go to the end, so existing pair indices survive)."""
        size = np.ascontiguousarray(size, float)
        pos = np.ascontiguousarray(pos, float).reshape(-1, 3)
        nnew = size.size
        if quat is None:
            quat = np.tile([1.0, 0.0, 0.0, 0.0], (nnew, 1))
        quat = np.asarray(quat, float).reshape(-1, 4)
        quat = quat / np.linalg.norm(quat, axis=1)[:, None]
        old_m = self.srad.size
        self.size = np.concatenate([self.size, size])
        self.pos = np.ascontiguousarray(np.concatenate([self.pos, pos]))
        self.vel = np.ascontiguousarray(
            np.concatenate([self.vel, np.zeros((nnew, 3)) if vel is None else vel])
        )
        self.omg = np.ascontiguousarray(
            np.concatenate([self.omg, np.zeros((nnew, 3)) if omg is None else omg])
        )
        self.quat = np.ascontiguousarray(np.concatenate([self.quat, quat]))
        self._place_spheres()
        n = self.size.size
        m = self.srad.size
        a = self.size
        self.mass = self.model.density * a**3
        self.inert = self.mass * a**2 / 6.0
        # drag: Cw (the parameter vector's) x the critical damping of free heave, 2 sqrt(m rho_w g a^2)
        self.cdrag = 2.0 * np.sqrt(self.mass * self.params[K.P_RHOW] * self.params[K.P_G] * a**2)
        self.rot = np.zeros((n, 3, 3))
        self.force = np.zeros((n, 3))
        self.torque = np.zeros((n, 3))
        self.fb = np.zeros((n, 3))
        self.tb = np.zeros((n, 3))
        self.frac = np.zeros(n)
        self.fdrag = np.zeros(n)
        self.bwall = np.zeros((n, 4))
        self.bov = np.zeros(n)
        self.ben = np.zeros(n)
        self.d2 = np.zeros(m)
        self.spos0 = np.zeros((m, 3))
        grow = m - old_m
        self.whist = np.concatenate([self.whist, np.zeros((grow, K.NWALL, 3))])
        self.wtouch = np.ones(m, np.uint8)  # 1: may hold wall springs (cleared by the next force call)
        self.bhist = np.concatenate([self.bhist, np.zeros((grow, K.NBSLOT, 3))])
        self.bid = np.concatenate([self.bid, np.full((grow, K.NBSLOT), -1, np.int64)])
        skin = self.loop.skin
        self.skin = skin if skin > 0 else 0.25 * float(self.srad.min())
        self.cell = 2.0 * float(self.srad.min()) + self.skin
        # pad the CSR with empty rows for the new spheres
        self.rowptr = np.concatenate([self.rowptr, np.full(grow, self.rowptr[-1], np.int64)])
        # the terminus overrides the bulges it reaches: none closer than the largest contact diameter, so
        # no iceberg is ever crushed between the terminus and a bulge face parallel to it
        reach = float(self.srad.max() + np.abs(self.soff).max() * math.sqrt(3.0))
        self.params[K.P_BCLEAR] = max(2.0 * reach, self.asked_clearance)
        self._update_spheres()
        self.rebuild()
        self._buoyancy()
        self._forces()

    def _place_spheres(self) -> None:
        """The contact spheres of every body: offsets, radii, owners, and where they are kept."""
        a = self.size
        n = a.size
        if self.shape in ("sphere", "box"):
            # box: the lists hold each cube's bounding sphere; the contacts are oriented boxes
            self.soff = np.zeros((n, 3))
            self.srad = contact_radius(self.shape, a) if self.shape == "sphere" else 0.5 * math.sqrt(3.0) * a
            self.sbody = np.arange(n, dtype=np.int64)
            self.bstart = np.arange(n + 1, dtype=np.int64)
            self.spos = self.pos
        else:
            off, rf = clump_offsets(self.model.clump_per_edge)
            ns = off.shape[0]
            self.soff = (off[None, :, :] * a[:, None, None]).reshape(-1, 3)
            self.srad = np.repeat(a * rf, ns)
            self.sbody = np.repeat(np.arange(n, dtype=np.int64), ns)
            self.bstart = np.arange(n + 1, dtype=np.int64) * ns
            self.spos = np.zeros((self.srad.size, 3))

    # ------------------------------------------------------------------ the kernels' records
    def records(self) -> tuple[K.Bodies, K.Spheres, K.Pairs, K.WallContacts, K.Water]:
        """The state arrays as the kernels take them (:mod:`.kernels.state`): bodies, contact
        spheres, pairs, wall contacts, water; made afresh at each call, since adding bodies and
        rebuilding the list replace arrays."""
        return (
            K.Bodies(self.pos, self.vel, self.omg, self.quat, self.rot, self.mass, self.inert, self.size,
                     self.force, self.torque),
            K.Spheres(self.spos, self.srad, self.sbody, self.soff, self.bstart, self.spos0, self.d2),
            K.Pairs(self.pi, self.pj, self.hist, self.acc, self.pstats),
            K.WallContacts(self.whist, self.wtouch, self.bhist, self.bid, self.bwall, self.bov, self.ben),
            K.Water(self.fb, self.tb, self.frac, self.cdrag, self.fdrag),
        )  # fmt: skip

    # ------------------------------------------------------------------ settings, and the protocol's knobs
    @property
    def shape(self) -> str:
        """Contact geometry: "sphere", "cube" (clumps) or "box" (true cubes)."""
        return self.model.shape

    @property
    def walls(self) -> K.WallParams:
        """The container now (the terminus moves; the bulge clearance is the one in use)."""
        return K.WallParams.from_vector(self.params)

    @property
    def dt(self) -> float:
        """Time step (s)."""
        return float(self.params[K.P_DT])

    @property
    def gravity(self) -> np.ndarray:
        """Gravity vector (m/s2): a view of the parameter vector's slots."""
        return self.params[K.P_GX : K.P_GZ + 1]

    @property
    def x_terminus(self) -> float:
        return float(self.params[K.P_XT])

    @x_terminus.setter
    def x_terminus(self, v: float) -> None:
        self.params[K.P_XT] = v

    def set_terminus_velocity(self, v: float) -> None:
        """Terminus speed (m/s, +x)."""
        self.params[K.P_VT] = v

    def set_end_wall(self, on: bool) -> None:
        self.params[K.P_ENDON] = float(on)

    def set_settling_damping(self, tau: float) -> None:
        """Extra linear damping m v / tau used while depositing (0 = off)."""
        self.params[K.P_SETTLE] = 1.0 / tau if tau > 0 else 0.0

    def set_particle_friction(self, mu: float) -> None:
        """Iceberg-iceberg Coulomb friction coefficient."""
        self.params[K.P_MU_P] = mu

    def set_dt(self, dt: float) -> None:
        self.params[K.P_DT] = dt

    def set_horizontal_drag_factor(self, f: float) -> None:
        """Scale the horizontal (x, y) drag by ``f`` (1 = the real drag, the default; 1/speedup while
        pushing only where the run asks for it, ``protocol.speedup_scales_drag``); vertical (heave)
        and rotational drag, which keep the sample-and-hold buoyancy stable, are unchanged."""
        self.params[K.P_DRAGH] = f

    def threads(self) -> int:
        """Threads the kernels run on: ``loop.threads`` if set, else every core this process may use
        (at most NUMBA_NUM_THREADS).  On an idle 2-core machine two threads are 1.5-1.8x faster than
        one on piles of 3,700-15,000 contact spheres; simulations that share the cores should set
        ``threads = 1`` each."""
        import numba

        cap = min(numba.config.NUMBA_NUM_THREADS, len(os.sched_getaffinity(0)))
        return max(1, min(self.loop.threads, cap)) if self.loop.threads else cap

    # ------------------------------------------------------------------ the step
    def _update_spheres(self):
        bodies, spheres = self.records()[:2]
        if self.shape == "cube":
            K.update_subspheres(bodies, spheres, self.threads())
        elif self.shape == "box":
            K.box_frames(bodies, self.threads())

    def rebuild(self) -> None:
        """Rebuild the neighbour list, carrying the tangential springs of surviving pairs."""
        rowptr, pj, pi, ncell = K.build_pairs(
            self.spos, self.srad, self.sbody, self.cell, self.skin, 4_000_000
        )
        hist = np.zeros((pj.size, 3))
        danger = K.remap_history(self.rowptr, self.pj, self.hist, rowptr, pj, self.spos, self.srad, hist)
        self.rowptr, self.pj, self.pi, self.hist = rowptr, pj, pi, hist
        k = pj.size
        self.spos0 = self.spos.copy()
        c = self.counters
        c.builds += 1
        c.dangerous += int(danger) if c.builds > 1 else 0
        c.pairs_last = k
        c.pairs_max = max(c.pairs_max, k)
        c.cells = int(ncell)

    def _buoyancy(self):
        if self.params[K.P_BUOYANCY] < 0.5:
            self.fb[:] = 0.0
            self.tb[:] = 0.0
            self.frac[:] = 0.0
            return
        bodies, *_, water = self.records()
        K.update_buoyancy(bodies, water, self.params, self.threads())

    def _chunk_buffers(self) -> int:
        """Size the per-thread pair-force buffers for the thread count; returns that count."""
        chunks = self.threads()
        if self.acc.shape[:2] != (chunks, self.srad.size):
            self.acc = np.zeros((chunks, self.srad.size, 6))
            self.pstats = np.zeros((chunks, 3))
        return chunks

    def _forces(self, half_dt: float = 0.0) -> None:
        """Contact, wall, body forces (and, with ``half_dt`` > 0, the closing half kick)."""
        t = time.perf_counter
        tm = self.counters.timers
        threads = self._chunk_buffers()
        t0 = t()
        bodies, spheres, pairs, walls, water = self.records()
        pair_forces = K.box_pair_forces if self.shape == "box" else K.pair_forces
        pair_forces(bodies, spheres, pairs, self.params, threads)
        t1 = t()
        self._body_forces(bodies, spheres, pairs, walls, water, self.params, half_dt, threads)
        t2 = t()
        tm["pair"] += t1 - t0
        tm["body"] += t2 - t1

    def step(self, nsteps: int = 1) -> None:
        """Advance ``nsteps`` velocity-Verlet steps.

        The steps run inside one compiled loop (:func:`kernels.advance_spheres` or ``advance_boxes``),
        which hands back to Python only when the neighbour list must be rebuilt; the section timers
        split the loop's wall time by its time-stamp-counter ticks."""
        import numba

        numba.set_num_threads(self._chunk_buffers())
        t = time.perf_counter
        tm = self.counters.timers
        c = self.counters
        dt = self.dt
        cycles = np.zeros(len(K.SECTIONS), np.int64)
        left = int(nsteps)
        while left > 0:
            cycles[:] = 0
            t0 = t()
            done, rebuild = self._advance(
                left, c.steps, self.loop.check_every, self.loop.buoyancy_every, self.skin, *self.records(),
                self.params, cycles,
            )  # fmt: skip
            wall = t() - t0
            ticks = int(cycles.sum())
            for name, n in zip(K.SECTIONS, cycles, strict=True):
                tm[name] += wall * n / ticks if ticks else 0.0
            for _ in range(done):  # the same rounding as one step at a time
                self.time += dt
            c.steps += done
            c.pairs_sum += (done - 1) * c.pairs_last if rebuild else done * c.pairs_last
            left -= done
            if rebuild:  # finish the step the loop stopped in, after its drift
                t1 = t()
                self.rebuild()
                c.pairs_sum += c.pairs_last
                t2 = t()
                if c.steps % self.loop.buoyancy_every == 0:
                    self._buoyancy()
                t3 = t()
                self._forces(0.5 * dt)
                tm["neighbour"] += t2 - t1
                tm["buoyancy"] += t3 - t2

    # ------------------------------------------------------------------ measurements
    def kinetic_energy(self) -> float:
        """Translational + rotational kinetic energy (J)."""
        return float(
            0.5 * np.sum(self.mass * np.sum(self.vel**2, 1))
            + 0.5 * np.sum(self.inert * np.sum(self.omg**2, 1))
        )

    def elastic_energy(self) -> float:
        """Hertz normal elastic energy of all pair and wall contacts (J), as of the last force call."""
        return float(self.pstats[:, 1].sum() + self.ben.sum())

    def potential_energy(self) -> float:
        """Gravitational potential energy -m g.x (J); buoyancy excluded."""
        return float(-np.sum(self.mass[:, None] * self.pos * self.gravity[None, :]))

    def max_overlap(self) -> float:
        """Largest contact overlap as a fraction of the smaller contact radius (box: a/2)."""
        return max(float(self.pstats[:, 0].max()), float(self.bov.max()))

    def _pair_overlaps(self) -> np.ndarray:
        return K.pair_overlaps(*self.records()[:3], self.shape == "box")

    def contact_overlaps(self) -> np.ndarray:
        """Overlap of every touching contact as a fraction of the smaller contact radius (box: a/2):
        the icebergs' pairs, then each iceberg's deepest wall or bulge contact (as of the last force
        call)."""
        ov = self._pair_overlaps()
        return np.concatenate([ov[ov > 0], self.bov[self.bov > 0]])

    def worst_contact(self) -> tuple[float, str]:
        """The largest overlap (as :meth:`max_overlap`) and where it is, for guard messages: the two
        icebergs, or the iceberg and the walls or bulges it touches, with sizes and places (m)."""
        ov = self._pair_overlaps()
        k = int(np.argmax(ov)) if ov.size else -1
        b = int(np.argmax(self.bov))

        def where(i: int) -> str:
            x, y, z = self.pos[i]
            return f"{i} ({self.size[i]:.1f} m, at x {x:.0f} y {y:.0f} z {z:.0f})"

        if k >= 0 and ov[k] >= self.bov[b]:
            i, j = self.sbody[self.pi[k]], self.sbody[self.pj[k]]
            return float(ov[k]), f"between icebergs {where(i)} and {where(j)}"
        s0, s1 = self.bstart[b], self.bstart[b + 1]
        w = self.walls
        if self.shape == "box":  # the cube's half extent along x, y, z
            ext = 0.5 * self.size[b] * np.abs(self.rot[b]).sum(1)
            lo, hi = self.pos[b] - ext, self.pos[b] + ext
        else:
            lo = (self.spos[s0:s1] - self.srad[s0:s1, None]).min(0)
            hi = (self.spos[s0:s1] + self.srad[s0:s1, None]).max(0)
        beyond = (
            w.terminus and lo[0] < w.x_t,
            w.end and hi[0] > w.x_e,
            w.side and lo[1] < 0.0,
            w.side and hi[1] > w.width,
            w.floor and lo[2] < w.z_floor,
        )
        walls = [name for name, on in zip(WALL_NAMES, beyond, strict=True) if on]
        sides = sorted({int(i) // K.BULGE_SIDE_KEY for i in self.bid[s0:s1].ravel() if i >= 0})
        walls += [f"a bulge on the side wall y = {w.width * s:g} m" for s in sides]
        return float(self.bov[b]), f"between iceberg {where(b)} and {' and '.join(walls) or 'a wall'}"

    def n_contacts(self) -> int:
        """Touching sphere pairs (wall contacts excluded), as of the last force call."""
        return int(self.pstats[:, 2].sum())

    def terminus_force(self) -> float:
        """Normal (x) force of the melange on the terminus (N, positive = pushing the terminus back)."""
        return float(self.bwall[:, 0].sum())

    def side_force(self) -> float:
        """x-force of the side walls (and bulges) on the melange (N; negative = resisting)."""
        return float(self.bwall[:, 1].sum())

    def bulge_force(self) -> float:
        """The part of :meth:`side_force` from the rugged walls' bulges (N)."""
        return float(self.bwall[:, 3].sum())

    def drag_force(self) -> float:
        """x-force of the water drag on the melange (N)."""
        return float(self.fdrag.sum())

    def health(self) -> tuple[float, float, bool]:
        """Kinetic energy (J), largest speed (m/s), all-finite flag."""
        ke, vmax, ok = K.health(self.records()[0])
        return float(ke), float(vmax), bool(ok)

    def half_height(self) -> np.ndarray:
        """Vertical half-extent of each body (m): r for spheres, the oriented cube's for cubes."""
        if self.shape == "sphere":
            return self.srad.copy()
        q = self.quat
        w, x, y, z = q.T
        r20 = 2 * (x * z - w * y)
        r21 = 2 * (y * z + w * x)
        r22 = 1 - 2 * (x * x + y * y)
        return 0.5 * self.size * (np.abs(r20) + np.abs(r21) + np.abs(r22))

    # ------------------------------------------------------------------ restart
    def state(self) -> dict:
        """Everything needed to continue bit-for-bit from here (arrays copied)."""
        arrays = {k: getattr(self, k).copy() for k in RESTART_ARRAYS}
        return {**arrays, "time": self.time, "x_t": self.x_terminus}

    def load_state(self, st: dict) -> None:
        """Restore positions, velocities, forces and contact history written by :meth:`state`.

        The neighbour list is rebuilt (a superset of the touching pairs, whose springs are carried
        over), and the stored forces are used for the first half kick, so the continuation is exact.
        """
        for k in RESTART_ARRAYS:
            if k not in ("size", "rowptr", "pj", "hist"):  # the pair list is rebuilt below
                getattr(self, k)[:] = st[k]
        self.rowptr = np.ascontiguousarray(st["rowptr"], np.int64)
        self.pj = np.ascontiguousarray(st["pj"], np.int32)
        self.hist = np.ascontiguousarray(st["hist"], float)
        self.time = float(st["time"])
        self.x_terminus = float(st["x_t"])
        self._update_spheres()
        self.rebuild()
        self.counters.builds -= 1


def critical_timestep(
    size_min: float,
    density: float,
    E: float,
    nu: float,
    shape: str,
    clump_per_edge: int,
    *,
    v_ref: float,
    overlap: float,
    beta: float,
    coordination: float = 6.0,
) -> dict:
    """Critical time steps (s) for the smallest iceberg.

    Rayleigh: ``dt_R = pi R sqrt(rho/G) / (0.1631 nu + 0.8766)`` with R the smallest contact-sphere
    radius.  Hertz: duration of a head-on collision of two smallest icebergs at ``v_ref`` (m/s),
    ``t_c = 2 * 1.4716 * d_max / v`` with ``d_max = (15 m* v^2 / (16 E* sqrt(R*)))^(2/5)``.
    Stiffness: the stability limit of velocity Verlet for the stiffest mode of one contact at the
    guard overlap (``overlap`` x R), ``dt_s = 2 (sqrt(1 + z^2) - z) / w``, where the tangential mode
    couples to rotation (effective mass m* / (1 + R^2 m/I)) and z is its damping ratio, and w is
    raised by sqrt(``coordination``) for a small iceberg caged by that many contacts; Hertz
    contacts stiffen with overlap, so this limit binds for soft, heavily loaded icebergs.  Box
    contacts add the damping limit of their faces' rocking and twisting dashpots.
    """
    G = E / (2 * (1 + nu))
    r = float(contact_radius(shape, size_min, clump_per_edge))
    dt_r = math.pi * r * math.sqrt(density / G) / (0.1631 * nu + 0.8766)
    m = density * size_min**3
    mstar = m / 2
    rstar = r / 2
    estar, gstar = effective_moduli(E, nu)[:2]
    dmax = (15 * mstar * v_ref**2 / (16 * estar * math.sqrt(rstar))) ** 0.4
    t_c = 2 * 1.4715973 * dmax / v_ref
    delta = overlap * r
    sq = math.sqrt(rstar * delta)
    inert = m * size_min**2 / 6
    m_t = mstar / (1 + r * r * m / inert)
    w_n = math.sqrt(2 * estar * sq / mstar)
    kt = 8 * gstar * sq
    w_t = math.sqrt(kt / m_t)
    z_n = beta
    z_t = 2 * beta * math.sqrt(mstar * kt) / (2 * math.sqrt(kt * m_t))
    dt_s = min(2 * (math.sqrt(1 + z * z) - z) / w for z, w in ((z_n, w_n), (z_t, w_t))) / math.sqrt(
        coordination
    )
    if shape == "box":
        # a face's point dashpots against rocking (rate 1.5 cn / m) and twisting (3 ct / m) are
        # explicit damping: stable while the rate summed over the contacts, times dt, stays below 2
        cn = 2 * beta * math.sqrt(mstar * 2 * estar * sq)
        ct = 2 * beta * math.sqrt(mstar * kt)
        dt_s = min(dt_s, 2 / (coordination * max(1.5 * cn, 3 * ct) / m))
    return {
        "contact_radius_m": r,
        "rayleigh_s": dt_r,
        "hertz_contact_s": t_c,
        "v_ref_m_s": v_ref,
        "stiffness_limit_s": dt_s,
        "critical_s": min(dt_r, t_c),
    }
