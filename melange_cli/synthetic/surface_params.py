"""The random parameters of a strip scene's surfaces, drawn from its seed: the wedge and offset, the
shores, the mélange front, the glacier, the rock, the geoid, the tide and the plane-wave textures.

Each component draws from its own stream (:func:`~melange_cli.synthetic.strip_spec.component_rng`),
in a fixed order, so that a scene is the same whatever else changes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from datetime import timedelta

import numpy as np

from .features import Waves
from .strip_spec import MAX_WEDGE_DROP_200M, TIDE_CONSTITUENTS, SceneSpec, component_rng, parse_time


def draw_surface_parameters(spec: SceneSpec) -> dict:
    """The surfaces' parameters drawn from the ``"parameters"`` stream (m unless the key says).

    Returns
    -------
    dict
        ``offset_m``, ``wedge``, ``shore``, ``front``, ``glacier``, ``rock``, ``geoid`` (its
        ``lon_ref`` and ``lat_ref`` None until the scene's lon/lat are known), ``mosaic_melange``
        and ``terminus`` (bow, obliquity and the displacements of the other dates' lines).
    """
    sp = spec.params
    r_par = component_rng(spec.seed, "parameters")
    # drawn offsets keep |offset| >= 0.5 m so that forgetting to apply it shows
    drawn_offset = float(r_par.choice([-1.0, 1.0]) * r_par.uniform(0.5, 3.0))
    offset = spec.offset_m if spec.offset_m is not None else drawn_offset
    drawn_z0 = float(r_par.uniform(8.0, 25.0))  # always drawn: later draws stay the same
    z0 = spec.z0_m if spec.z0_m is not None else drawn_z0
    z_far = float(r_par.uniform(0.5, 1.0))
    lam_drawn = float(r_par.uniform(3000.0, 5000.0))
    # keep the drop in the first 200 m below MAX_WEDGE_DROP_200M
    lam_min = -200.0 / math.log(1.0 - MAX_WEDGE_DROP_200M / (z0 - z_far))
    lam = max(lam_drawn, lam_min)
    shore = {
        "half_width_m": 0.5 * sp.fjord_width_m,
        "mod": 0.03,
        "wavelength_m": 0.9 * sp.melange_length_m + 700,
        "phase": float(r_par.uniform(0, 2 * np.pi)),
    }
    bow = float(r_par.uniform(20.0, 50.0)) * sp.fjord_width_m / 1200.0
    glacier = {
        "front_m": float(r_par.uniform(66.0, 76.0)),
        "far_m": float(r_par.uniform(150, 200)),
        "scale_m": float(r_par.uniform(600.0, 900.0)),
        "upstream_slope": 0.004,
        "dome_m": 4.0,
    }
    rock = {
        "shore_m": 5.0,
        "height_m": float(r_par.uniform(350.0, 420.0)),
        "scale_m": 1400.0,
        "taper_m": 400.0,
    }
    disp_before = float(r_par.uniform(300.0, 600.0))
    disp_after = float(r_par.uniform(300.0, 600.0))
    geoid = {
        "lon_ref": None,
        "lat_ref": None,
        "n0_m": float(r_par.uniform(37.0, 40.0)),
        "dn_dlon": 6.0,
        "dn_dlat": 12.0,
        "dn_dlonlat": 2.0,
    }
    front = {
        "u_m": bow + sp.melange_length_m,
        "amp_m": 0.04 * sp.fjord_width_m,
        "wavelength_m": 0.9 * sp.fjord_width_m,
        "phase": float(r_par.uniform(0, 2 * np.pi)),
        "mosaic_length_m": 0.6 * sp.melange_length_m,
    }
    mosaic_melange = {"z0_m": float(r_par.uniform(1.0, 2.0)), "z_far_m": 0.3, "lambda_m": 1500.0}
    return {
        "offset_m": offset,
        "wedge": {"z0_m": z0, "z_far_m": z_far, "lambda_m": lam, "lambda_drawn_m": lam_drawn},
        "shore": shore,
        "front": front,
        "glacier": glacier,
        "rock": rock,
        "geoid": geoid,
        "mosaic_melange": mosaic_melange,
        "terminus": {
            "bow_m": bow,
            "obliquity_deg": spec.terminus_obliquity_deg,
            "displacement_before_m": disp_before,
            "displacement_after_m": -disp_after,
        },
    }


def widest_half_width(shore: dict) -> float:
    """The largest distance (m) of a shore from the centreline, ``half_width (1 + mod)``."""
    return shore["half_width_m"] * (1 + shore["mod"])


def shore_half_width(shore: dict, u: np.ndarray) -> np.ndarray:
    """Distance (m) of the shores from the centreline at along-fjord ``u`` (m, float64).

    The scene's class boundaries evaluate the same curve on float32 coordinates
    (``Scene._half_width``); the geometry (fjord polygon, rock segments, bergs) uses this one.
    """
    return shore["half_width_m"] * (
        1 + shore["mod"] * np.sin(2 * np.pi * u / shore["wavelength_m"] + shore["phase"])
    )


def melange_length(pars: dict) -> float:
    """Along-fjord length (m) of the mélange on the centreline, terminus to front."""
    return pars["front"]["u_m"] - pars["terminus"]["bow_m"]


@dataclass(frozen=True)
class TideSeries:
    """Hourly tide samples and the tide at the acquisition.

    Attributes
    ----------
    epoch_s : ndarray
        POSIX times (s) of the hourly samples, +-3 days around the acquisition.
    tide_m : ndarray
        Tide (m) at those times, rounded to mm.
    at_acquisition_m : float
        The truth: the samples interpolated linearly at the acquisition time (m).
    phases_deg : dict
        Phase (degrees) of each constituent at the acquisition.
    scale : float
        Factor (m) from the constituents' relative amplitudes to metres.
    """

    epoch_s: np.ndarray
    tide_m: np.ndarray
    at_acquisition_m: float
    phases_deg: dict
    scale: float


def tide_samples(spec: SceneSpec) -> TideSeries:
    """Hourly samples over +-3 days of M2 + S2 + K1 scaled to ``tide_range_m`` (the ``"tide"`` stream).

    Phases are redrawn until the tide at the acquisition is >= 20 % of the range from 0.
    """
    acq = parse_time(spec.acquisition)
    r_tide = component_rng(spec.seed, "tide")
    t_start = (acq - timedelta(days=3)).replace(minute=0, second=0, microsecond=0)
    t_end = acq + timedelta(days=3)
    if t_end.minute or t_end.second or t_end.microsecond:
        t_end = t_end.replace(minute=0, second=0, microsecond=0) + timedelta(hours=1)
    n_hours = int(round((t_end - t_start).total_seconds() / 3600.0)) + 1
    epochs = t_start.timestamp() + 3600.0 * np.arange(n_hours)
    hours = (epochs - acq.timestamp()) / 3600.0
    for _ in range(1000):
        phases = {name: float(r_tide.uniform(0.0, 360.0)) for name in TIDE_CONSTITUENTS}
        raw = sum(
            a * np.cos(np.radians(s * hours + phases[name])) for name, (s, a) in TIDE_CONSTITUENTS.items()
        )
        at_acq = sum(a * math.cos(math.radians(phases[name])) for name, (_, a) in TIDE_CONSTITUENTS.items())
        if abs(at_acq) >= 0.2 * float(raw.max() - raw.min()):
            break
    scale = spec.tide_range_m / float(raw.max() - raw.min()) if raw.max() > raw.min() else 0.0
    tide_m = np.round(raw * scale, 3) + 0.0
    tide_truth = float(np.interp(acq.timestamp(), epochs, tide_m))
    return TideSeries(epochs, tide_m, tide_truth, phases, scale)


def texture_waves(spec: SceneSpec) -> dict[str, Waves]:
    """Plane waves (the ``"waves"`` stream): rock relief, glacier texture, mélange roughness (strip
    and mosaic) and water waves, by name; wavelengths and amplitudes in m."""
    r_w = component_rng(spec.seed, "waves")
    n_rough = 12
    return {
        "rock": Waves.random(r_w, np.array([3000.0, 1400.0, 600.0]), np.array([20.0, 12.0, 6.0])),
        "glacier": Waves.random(r_w, np.array([300.0, 150.0, 80.0]), np.array([1.0, 0.6, 0.4])),
        "rough": Waves.random(
            r_w,
            r_w.uniform(12.0, 60.0, n_rough),
            np.full(n_rough, spec.roughness_m * math.sqrt(2.0 / n_rough)),
        ),
        "rough_mosaic": Waves.random(r_w, r_w.uniform(15.0, 60.0, 6), np.full(6, 0.08)),
        "water": Waves.random(r_w, np.array([31.0, 47.0]), np.array([0.02, 0.015])),
    }
