"""Compiled (numba) kernels of the DEM time step, one module per role as LAMMPS splits its styles.

Everything that loops over particles ("bodies"), contact spheres ("sub-spheres") or contacts lives
here; the Python driver (:mod:`..engine`) only calls these kernels.  Units are SI throughout (m, s,
kg, N, Pa).

=================  ======================================================================
``params``         the typed parameter records and the float64 vector they pack into
``state``          the state arrays, grouped as the typed records the kernels take
``contact``        vector helpers and the Hertz-Mindlin contact law every contact shares
``neighbor``       contact-sphere positions, displacement check, cells, pair list, spring remap
``pair_sphere``    pair forces of contact spheres (spheres, clump sub-spheres)
``pair_box``       pair forces of true cubes (oriented boxes), body frames, pair overlaps
``fix_wall``       terminus, end and side walls, floor, bulges, with their springs
``fix_buoyancy``   buoyancy: surrogate sphere or exact immersed cube, held between updates
``fix_viscous``    water drag and the settling damping
``integrate``      kick/drift, body forces and closing kick, the step loop, its timers, health
``specialise``     compile-time specialisation of a template on module constants (``BOX``)
``threads``        each kernel's loops on the calling thread or numba's pool, written once
=================  ======================================================================

Each module caches its kernels in its own folder, keyed by its sources and those it compiles in
(:mod:`._cache`).  Each force module (``fix_wall``, ``fix_buoyancy``, ``fix_viscous``) has one entry,
``apply(b, ..., params, load) -> load``: the force and torque of body ``b`` with its part added.

Data layout
-----------
Bodies (N): ``pos (N,3)``, ``vel (N,3)``, ``omg (N,3)`` (angular velocity, world frame), ``quat (N,4)``
(w, x, y, z), ``mass (N)``, ``inert (N)`` (cube inertia is isotropic, I = m a^2/6, so there is no
gyroscopic term), ``size (N)`` (cube side a).

Sub-spheres (M): the contact geometry.  In sphere mode there is one sphere per body (M = N, the
volume-equivalent radius); in clump mode each cube carries ``n^3`` (n = 2) or ``n^3 - (n-2)^3`` (n >= 3,
surface only) spheres of radius a/(2n).  ``sbody (M)`` is the owning body, ``soff (M,3)`` the offset
in the body frame, ``srad (M)`` the radius, ``spos (M,3)`` the world position.  Sub-spheres of a body
are contiguous: ``bstart (N+1)``.  In box mode (true cubes) the lists hold one bounding sphere per
body (M = N, radius sqrt(3) a/2) and the contacts are oriented boxes (:mod:`..boxgeom`), with the
body axes in ``rot (N,3,3)``.  Pairs, walls and the contact law: see :mod:`.neighbor`,
:mod:`.fix_wall` and :mod:`.contact`.
"""

from .contact import rotate_vector
from .fix_buoyancy import CUBE_FACES, CUBE_NORMALS, cube_immersed
from .fix_buoyancy import update as update_buoyancy
from .fix_wall import BULGE_SIDE_KEY
from .integrate import (
    SECTIONS,
    advance_boxes,
    advance_spheres,
    body_forces_boxes,
    body_forces_spheres,
    health,
    kick_drift,
    step_kernels,
    step_kernels_cached,
)
from .neighbor import build_pairs, displacement_top2, remap_history, update_subspheres
from .pair_box import box_frames, box_pair_forces, pair_overlaps
from .pair_sphere import pair_forces
from .params import *  # noqa: F403 - the records, NPARAM and the P_* slot indices
from .params import __all__ as _params_all
from .specialise import specialise
from .state import NBSLOT, NWALL, Bodies, Pairs, Spheres, WallContacts, Water

__all__ = [
    "BULGE_SIDE_KEY", "NBSLOT", "NWALL", "SECTIONS", "CUBE_FACES", "CUBE_NORMALS", "Bodies", "Pairs",
    "Spheres", "WallContacts", "Water", "advance_boxes", "advance_spheres", "body_forces_boxes",
    "body_forces_spheres", "box_frames", "box_pair_forces", "build_pairs", "cube_immersed",
    "displacement_top2", "health", "kick_drift", "pair_forces", "pair_overlaps", "remap_history",
    "rotate_vector", "specialise", "step_kernels", "step_kernels_cached", "update_buoyancy",
    "update_subspheres", *_params_all,
]  # fmt: skip
