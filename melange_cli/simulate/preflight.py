"""What is checked before a run's first step: the time step against the critical ones, the pile's
predicted contact overlaps against the guard, whether every batch of a rising deposit fits above
the floor, and the warnings of a regime the model may not hold in.  Each refusal is a
:class:`~melange_cli.errors.MelangeError` with the numbers.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import MelangeError
from .boxgeom import VERTEX_SHARE
from .build import batch_height
from .config import SimConfig
from .engine import contact_radius, critical_timestep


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
        v_ref=nu.hertz_reference_speed,
        overlap=nu.max_overlap_fraction,
        beta=cfg.contact.damping_ratio,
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


def run_warnings(cfg: SimConfig, sizes: np.ndarray) -> list[str]:
    """Warnings of a run of icebergs of side ``sizes`` (m): a nominal inertial number beyond the
    quasi-static regime, and a buoyancy update too slow for the smallest iceberg's heave."""
    out = []
    inom = cfg.nominal_inertial_number()
    if inom > 1e-3:
        out.append(
            f"nominal inertial number {inom:.2e} > 1e-3 (speedup {cfg.protocol.speedup:g}): "
            "the flow may no longer be quasi-static"
        )
    # sample-and-hold buoyancy lags the heave by ~interval/2: a negative damping ~ w h / 4 that the
    # heave drag (damping ratio Cw) must beat
    amin = float(sizes.min())
    w_heave = math.sqrt(cfg.water.density * cfg.water.gravity / (cfg.particles.density * amin))
    lag = w_heave * max(cfg.water.buoyancy_interval, cfg.numerics.dt) / 4
    if lag > 0.5 * cfg.water.drag_coefficient:
        out.append(
            f"buoyancy_interval {cfg.water.buoyancy_interval:g} s is long against the heave period "
            f"{2 * math.pi / w_heave:.1f} s of the smallest iceberg ({amin:g} m): the hold lag "
            f"(w h / 4 = {lag:.2f}) outweighs the heave drag (Cw / 2 = "
            f"{0.5 * cfg.water.drag_coefficient:g}), so heave transients grow into a limit cycle: "
            "lower water.buoyancy_interval (docs/simulate_validation.md, section 5)"
        )
    return out


def deposit_check(cfg: SimConfig, sizes: np.ndarray, bounds: np.ndarray) -> None:
    """Refuse a rising deposit (``protocol.deposit = "rise"``) whose batches, icebergs of side
    ``sizes`` (m) split at ``bounds``, would not fit between the pile's draft and the floor."""
    if cfg.protocol.deposit != "rise":
        return
    # the pile after k batches drafts ~ k/nb of the total; the next batch hangs below it.  A pile
    # still loose from the rise packs at ~0.4 (measured: 0.50 after 2 of 3 paper batches)
    g = cfg.geometry
    packing = min(cfg.particles.initial_packing, RISING_PILE_PACKING)
    draft_tot = (
        float(np.sum(sizes**3)) / (packing * g.length * cfg.clear_width) * cfg.particles.density
        / cfg.water.density
    )  # fmt: skip
    nb = cfg.protocol.batches
    for k in range(nb):
        hb = batch_height(cfg, sizes[bounds[k] : bounds[k + 1]])
        need = draft_tot * k / nb + cfg.protocol.deposit_height + hb
        if need > g.floor_depth:
            raise MelangeError(
                f"batch {k + 1} of {nb} needs {need:.0f} m below sea level to be deposited "
                f"(pile draft {draft_tot * k / nb:.0f} m + gap + loose batch {hb:.0f} m) but "
                f"the floor is {g.floor_depth:g} m deep: deepen geometry.floor_depth or use "
                "more batches"
            )
