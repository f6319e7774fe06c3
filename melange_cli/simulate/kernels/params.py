"""The step kernels' scalar parameters: typed records and the float64 vector they pack into.

The kernels take every scalar setting as one float64 vector (one argument that numba types once,
whatever the values; the driver updates single slots between calls).  The records below are the
way to build it: ``StepParams(contact, fluid, walls, damping).to_vector()``.  ``ModelParams`` and
``LoopParams`` hold the rest of what an engine is built from (``EngineParams``).  The records have
no defaults: the run configuration (:mod:`..config`) declares them, once.  The slots follow the
records' fields in declaration order (:data:`RECORDS`), numbered once in :func:`_layout`; the
``P_*`` indices the kernels read are derived from that numbering, so a field added to a record
gets a slot and no index can drift from its field.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Self

import numpy as np


class _Record:
    """The vector packing shared by the records (each field fills ``width`` consecutive slots)."""

    def to_vector(self, out: np.ndarray | None = None) -> np.ndarray:
        """Write the record's fields into their slots of ``out`` (a new zero vector of
        :data:`NPARAM` slots if None; booleans as 1.0 / 0.0) and return it."""
        out = np.zeros(NPARAM) if out is None else out
        for f in fields(self):  # type: ignore[arg-type]
            where = _SLOTS[type(self), f.name]
            value = np.asarray(getattr(self, f.name), float).ravel()
            if value.size != where.stop - where.start:
                raise ValueError(f"{type(self).__name__}.{f.name} takes {where.stop - where.start} values")
            out[where] = value
        return out

    @classmethod
    def from_vector(cls, vector: np.ndarray) -> Self:
        """The record read back from its slots of a parameter vector."""
        values = {}
        for f in fields(cls):  # type: ignore[arg-type]
            v = vector[_SLOTS[cls, f.name]]
            if v.size > 1:
                values[f.name] = tuple(map(float, v))
            else:
                values[f.name] = bool(v[0] > 0.5) if f.type == "bool" else float(v[0])
        return cls(**values)


@dataclass(frozen=True)
class ContactParams(_Record):
    """The Hertz-Mindlin contact law (:func:`.contact.contact_force`) and the time step.

    Attributes
    ----------
    dt : float
        Time step (s).
    estar, gstar : float
        Effective Young's and shear moduli E*, G* of ice-ice contacts (Pa).
    estar_wall, gstar_wall : float
        The same for ice against a rigid wall (Pa).
    beta : float
        Critical damping ratio of the normal and tangential dashpots (1).
    mu_p, mu_w : float
        Coulomb friction coefficients ice-ice and ice-wall (1).
    """

    dt: float
    estar: float
    gstar: float
    estar_wall: float
    gstar_wall: float
    beta: float
    mu_p: float
    mu_w: float


@dataclass(frozen=True)
class FluidParams(_Record):
    """Gravity, buoyancy and drag.

    Attributes
    ----------
    gravity : (float, float, float)
        Gravity vector (m/s2), three slots.
    rho_w : float
        Sea-water density (kg/m3).
    g : float
        |g| of the buoyant force (m/s2).
    buoyancy : bool
        Buoyancy on (updated every ``LoopParams.buoyancy_every`` steps and held in between).
    exact_buoyancy : bool
        The exact immersed volume of the oriented cube at its centre of buoyancy; otherwise the
        paper's surrogate sphere of equal volume.
    drag : float
        Drag coefficient Cw: the fraction of the critical damping of free heave that damps an
        immersed body (1; 0 = no drag).
    drag_h : float
        Factor on the horizontal drag (1 = plain; 1/speedup while pushing); heave and rotational
        drag are unchanged (1).
    """

    gravity: tuple[float, float, float] = field(metadata={"width": 3})
    rho_w: float
    g: float
    buoyancy: bool
    exact_buoyancy: bool
    drag: float
    drag_h: float


@dataclass(frozen=True)
class WallParams(_Record):
    """The container, as the wall kernels (:mod:`.fix_wall`) read it.

    Attributes
    ----------
    terminus : bool
        Terminus wall present: the plane x = x_t, normal +x (fjord at x > x_t).
    x_t, v_t : float
        Terminus position (m) and velocity (m/s, +x).
    end : bool
        End wall present: the plane x = x_e, normal -x.
    x_e : float
        End wall position (m).
    side : bool
        Side walls present, at y = 0 and y = width.
    width : float
        Fjord width W (m).
    floor : bool
        Floor present, at z = z_floor.
    z_floor : float
        Floor height (m, negative).
    rugged : bool
        Cuboid bulges on the side walls.
    bulge_size, bulge_thickness : float
        Bulge side a_r in x and z, and thickness h_r in y (m).
    bulge_spacing : float
        Bulge spacing d_r in x and z (m).
    bulge_x0, bulge_z0 : float
        x of the first bulge centre and z of a bulge-row centre (m).
    bulge_xmax, bulge_zmin, bulge_zmax : float
        Bulges exist for centre x <= bulge_xmax and z in [bulge_zmin, bulge_zmax] (m).
    bulge_clearance : float
        A bulge is dropped once its upstream face is closer than this to the terminus (m); the
        engine raises it to the largest contact diameter.
    """

    terminus: bool
    x_t: float
    v_t: float
    end: bool
    x_e: float
    side: bool
    width: float
    floor: bool
    z_floor: float
    rugged: bool
    bulge_size: float
    bulge_thickness: float
    bulge_spacing: float
    bulge_x0: float
    bulge_z0: float
    bulge_xmax: float
    bulge_zmin: float
    bulge_zmax: float
    bulge_clearance: float


@dataclass(frozen=True)
class DampingParams(_Record):
    """Damping of the bodies beyond the contacts' dashpots and the water drag.

    Attributes
    ----------
    settle_rate : float
        1/tau of the extra linear damping ``m v / tau`` while depositing (1/s); 0 = off.
    local : float
        PFC's local (non-viscous) damping coefficient alpha in [0, 1): each force and torque
        component loses ``alpha |F|`` against the motion (1); 0 = off.
    """

    settle_rate: float
    local: float


@dataclass(frozen=True)
class StepParams:
    """Every scalar parameter of the step kernels, one record per role."""

    contact: ContactParams
    fluid: FluidParams
    walls: WallParams
    damping: DampingParams

    def to_vector(self) -> np.ndarray:
        """The parameter vector (:data:`NPARAM` float64 slots) the kernels take."""
        out = np.zeros(NPARAM)
        for part in (self.contact, self.fluid, self.walls, self.damping):
            part.to_vector(out)
        return out

    @classmethod
    def from_vector(cls, vector: np.ndarray) -> StepParams:
        """The records read back from a parameter vector (e.g. after a run moved the terminus)."""
        return cls(*(rec.from_vector(vector) for rec in RECORDS))


@dataclass(frozen=True)
class ModelParams:
    """How an iceberg is modelled: what fixes the arrays and which kernels run (not in the vector).

    Attributes
    ----------
    shape : {"sphere", "cube", "box"}
        Contact geometry: one volume-equivalent sphere, a clump of ``clump_per_edge``^3 spheres
        inscribed in the cube, or the true cube (oriented-box contacts).
    clump_per_edge : int
        Spheres along a clump's edge (``cube``).
    density : float
        Ice density (kg/m3); mass rho a^3, inertia rho a^5 / 6.
    """

    shape: str
    clump_per_edge: int
    density: float


@dataclass(frozen=True)
class LoopParams:
    """The cadences of the compiled step loop and its neighbour list (not in the vector).

    Attributes
    ----------
    buoyancy_every : int
        Steps between buoyancy updates.
    check_every : int
        Steps between neighbour-list displacement checks.
    skin : float
        Neighbour-list skin (m); 0 = a quarter of the smallest contact radius.
    threads : int
        Threads the kernels run on; 0 = every core the process may use.
    """

    buoyancy_every: int
    check_every: int
    skin: float
    threads: int


@dataclass(frozen=True)
class EngineParams:
    """Everything an :class:`..engine.Engine` is built from besides its bodies."""

    step: StepParams
    model: ModelParams
    loop: LoopParams


RECORDS = (ContactParams, FluidParams, WallParams, DampingParams)  # in slot order


def _layout(records) -> tuple[dict[tuple[type, str], slice], int]:
    """The slots of every record field, numbered in order, and the vector's length."""
    slots = {}
    k = 0
    for rec in records:
        for f in fields(rec):
            width = f.metadata.get("width", 1)
            slots[rec, f.name] = slice(k, k + width)
            k += width
    return slots, k


_SLOTS, NPARAM = _layout(RECORDS)


def slot(record: type, name: str) -> int:
    """The (first) slot of field ``name`` of ``record`` in the parameter vector."""
    return _SLOTS[record, name].start


# the kernels' indices (numba reads these module globals as compile-time constants)
P_DT = slot(ContactParams, "dt")
P_ESTAR = slot(ContactParams, "estar")
P_GSTAR = slot(ContactParams, "gstar")
P_ESTAR_W = slot(ContactParams, "estar_wall")
P_GSTAR_W = slot(ContactParams, "gstar_wall")
P_BETA = slot(ContactParams, "beta")
P_MU_P = slot(ContactParams, "mu_p")
P_MU_W = slot(ContactParams, "mu_w")
P_GX = slot(FluidParams, "gravity")
P_GY = P_GX + 1
P_GZ = P_GX + 2
P_RHOW = slot(FluidParams, "rho_w")
P_G = slot(FluidParams, "g")
P_BUOYANCY = slot(FluidParams, "buoyancy")
P_EXACT = slot(FluidParams, "exact_buoyancy")
P_DRAG = slot(FluidParams, "drag")
P_DRAGH = slot(FluidParams, "drag_h")
P_TERMON = slot(WallParams, "terminus")
P_XT = slot(WallParams, "x_t")
P_VT = slot(WallParams, "v_t")
P_ENDON = slot(WallParams, "end")
P_XE = slot(WallParams, "x_e")
P_SIDEON = slot(WallParams, "side")
P_WIDTH = slot(WallParams, "width")
P_FLOORON = slot(WallParams, "floor")
P_ZFLOOR = slot(WallParams, "z_floor")
P_RUGGED = slot(WallParams, "rugged")
P_BSIZE = slot(WallParams, "bulge_size")
P_BTHICK = slot(WallParams, "bulge_thickness")
P_BSPACE = slot(WallParams, "bulge_spacing")
P_BX0 = slot(WallParams, "bulge_x0")
P_BZ0 = slot(WallParams, "bulge_z0")
P_BXMAX = slot(WallParams, "bulge_xmax")
P_BZMIN = slot(WallParams, "bulge_zmin")
P_BZMAX = slot(WallParams, "bulge_zmax")
P_BCLEAR = slot(WallParams, "bulge_clearance")
P_SETTLE = slot(DampingParams, "settle_rate")
P_LOCAL = slot(DampingParams, "local")

__all__ = [
    "RECORDS", "NPARAM", "ContactParams", "DampingParams", "EngineParams", "FluidParams", "LoopParams",
    "ModelParams", "StepParams", "WallParams", "slot",
    *sorted(name for name in dir() if name.startswith("P_")),
]  # fmt: skip
