"""The truth of a strip scene: the analytic part known from its parameters (truth.json), the geoid
grids' interpolation errors, and the statistics of the strip's valid pixels gathered while it is
written.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import MelangeError
from .strip_scene import MELANGE, Scene
from .strip_spec import ICEBERG_MIN_M, SEA_LEVEL_BIN_M, TIDE_CONSTITUENTS, iso_utc, parse_time
from .surface_params import TideSeries, melange_length


class StripStats:
    """Accumulates, window by window, the truth that depends on the strip's valid pixels.

    Parameters
    ----------
    scene : Scene
        The scene being written.
    """

    _EDGES = np.arange(-40.0, 400.0 + SEA_LEVEL_BIN_M / 2, SEA_LEVEL_BIN_M)

    def __init__(self, scene: Scene):
        self.scene = scene
        self.n_sum = 0.0
        self.n_count = 0
        self.n_min = math.inf
        self.n_max = -math.inf
        self.hist = np.zeros(len(self._EDGES) - 1, np.int64)
        self.footprint = 0
        self.holes = 0
        self.valid = 0
        self.melange = 0
        self.melange_berg = 0

    def add(self, values: np.ndarray, aux: dict, in_fjord: np.ndarray) -> None:
        """Add one window: strip ``values``, ``aux`` from render_strip, ``in_fjord`` mask."""
        self.footprint += int(aux["footprint"].sum())
        self.holes += int((aux["footprint"] & aux["hole"]).sum())
        valid = aux["valid"]
        self.valid += int(valid.sum())
        if aux["cls"] is None:
            return
        sel = valid & in_fjord
        if sel.any():
            n = aux["geoid"][sel]
            self.n_sum += float(n.sum())
            self.n_count += int(n.size)
            self.n_min = min(self.n_min, float(n.min()))
            self.n_max = max(self.n_max, float(n.max()))
            corr = values[sel].astype(float) + self.scene.truth["offset_m"] - n
            corr -= self.scene.truth["tide_m"]
            self.hist += np.histogram(corr, self._EDGES)[0]
        mel = valid & (aux["cls"] == MELANGE)
        self.melange += int(mel.sum())
        self.melange_berg += int((mel & (aux["bump"] > 0)).sum())

    def result(self) -> dict:
        """The accumulated truth entries."""
        if self.n_count == 0:
            raise MelangeError("no valid strip pixel inside the fjord polygon")
        k = int(np.argmax(self.hist))
        lo, hi = float(self._EDGES[k]), float(self._EDGES[k + 1])
        return {
            "geoid_m": self.n_sum / self.n_count,
            "geoid_min_m": self.n_min,
            "geoid_max_m": self.n_max,
            "fjord_valid_pixels": self.n_count,
            "strip_valid_pixels": self.valid,
            "hole_fraction": self.holes / max(self.footprint, 1),
            "berg_area_fraction": self.melange_berg / max(self.melange, 1),
            "sea_level_peak_m": 0.5 * (lo + hi),
            "sea_level_peak_bin_m": [lo, hi],
        }


def _bilinear(values: np.ndarray, col: np.ndarray, row: np.ndarray) -> np.ndarray:
    """Bilinear interpolation of a grid at fractional cell-centre indices (col, row)."""
    c0 = np.clip(np.floor(col).astype(int), 0, values.shape[1] - 2)
    r0 = np.clip(np.floor(row).astype(int), 0, values.shape[0] - 2)
    fc, fr = col - c0, row - r0
    v = values.astype(float)
    top = v[r0, c0] * (1 - fc) + v[r0, c0 + 1] * fc
    bot = v[r0 + 1, c0] * (1 - fc) + v[r0 + 1, c0 + 1] * fc
    return top * (1 - fr) + bot * fr


def geoid_bilinear_errors(scene: Scene, n: int = 121) -> dict[str, float]:
    """Max |bilinear(written grid) - N| (m) over an n x n lattice spanning the mosaic.

    Returns
    -------
    dict
        ``{"geoid_egm_like.tif": err, "geoid_3413.nc": err}`` in metres (``geoid_3031.nc``
        for a southern scene).
    """
    mb = scene.mosaic_grid.bounds
    x, y = np.meshgrid(np.linspace(mb[0], mb[2], n), np.linspace(mb[1], mb[3], n))
    truth = scene.geoid(x, y)
    gl = scene.geoid_lonlat_grid
    lon, lat = scene.lonlat(x, y)
    e1 = (
        _bilinear(
            scene.geoid_lonlat_values(),
            (lon - gl.lon_min) / gl.cell - 0.5,
            (gl.lat_max - lat) / gl.cell - 0.5,
        )
        - truth
    )
    g = scene.geoid_xy_grid
    e2 = _bilinear(scene.geoid_xy_values(), (x - g.x_min) / g.res - 0.5, (g.y_max - y) / g.res - 0.5) - truth
    return {"geoid_egm_like.tif": float(np.abs(e1).max()),
            geoid_nc_name(scene.crs): float(np.abs(e2).max())}


def geoid_nc_name(crs: str) -> str:
    """The BedMachine-like geoid file of a scene in ``crs``: ``geoid_3413.nc``, ``geoid_3031.nc``."""
    return f"geoid_{crs.split(':')[-1]}.nc"


def analytic_truth(scene: Scene, tide: TideSeries) -> dict:
    """The analytic part of truth.json (write_scene adds the pixel statistics), from the scene and
    its tide series (m, degrees)."""
    spec = scene.spec
    acq = parse_time(spec.acquisition)
    w = scene.pars["wedge"]
    d_prof = np.array([0.0, 25.0, 50.0, 100.0, 200.0, 500.0, 1000.0, 2000.0])
    errs = geoid_bilinear_errors(scene)
    tall = scene.tall
    return {
        "crs": scene.crs,
        "acquisition_time": iso_utc(acq),
        "terminus_date": scene.termini[0][0],
        "strip_file": scene.strip_file,
        "mosaic_file": scene.mosaic_file,
        "strip_resolution_m": spec.strip_resolution_m,
        "mosaic_resolution_m": spec.mosaic_res,
        "offset_m": scene.pars["offset_m"],
        "tide_m": tide.at_acquisition_m,
        "noise_m": spec.noise_m,
        "mosaic_noise_m": spec.mosaic_noise_m,
        "height_quantum_m": spec.height_quantum_m,
        "z0_m": float(scene.wedge(0.0)),
        "z_at_200m_m": float(scene.wedge(200.0)),
        "wedge": {
            "formula": "Z(d) = z_far + (z0 - z_far) * exp(-d / lambda), d = Euclidean distance "
            "(m) to the true terminus polyline",
            **w,
            "roughness_std_m": spec.roughness_m,
            "profile_m": [[float(d), float(scene.wedge(d))] for d in d_prof],
        },
        "seaward_xy": list(scene.seaward_xy),
        "iceberg_count_above_30m": int(np.sum(tall.height > ICEBERG_MIN_M)),
        "tall_icebergs": [
            {
                "x": round(float(x), 2),
                "y": round(float(y), 2),
                "freeboard_m": float(h),
                "semi_axes_m": [float(a), float(b)],
            }
            for x, y, h, a, b in zip(tall.x, tall.y, tall.height, tall.a, tall.b, strict=True)
        ],
        "small_berg_count": len(scene.bergs),
        "hole_count": len(scene.holes),
        "geoid_bilinear_max_error_m": max(errs.values()),
        "geoid_bilinear_error_by_file_m": errs,
        "geoid_model": {
            "formula": "N = n0 + a*(lon-lon_ref) + b*(lat-lat_ref) + c*(lon-lon_ref)*(lat-lat_ref)",
            **scene.pars["geoid"],
        },
        "tide_model": {
            "constituents": {
                name: {
                    "speed_deg_per_h": s,
                    "amplitude_m": a * tide.scale,
                    "phase_deg_at_acquisition": tide.phases_deg[name],
                }
                for name, (s, a) in TIDE_CONSTITUENTS.items()
            },
            "truth_rule": "np.interp(acquisition epoch s, sample epoch s, tide_m) of tide.csv",
        },
        "fjord": {
            "width_m": spec.params.fjord_width_m,
            "angle_deg": spec.fjord_angle_deg,
            "curvature_per_km": spec.curvature_per_km,
            "melange_length_m": melange_length(scene.pars),
            "terminus_obliquity_deg": spec.terminus_obliquity_deg,
            "terminus_xy": scene.terminus_xy.tolist(),
        },
        "glacier": scene.pars["glacier"],
        "rock_segments": [sid for sid, _ in scene.rock_segments],
        "sea_level_check": "the peak of a 0.25 m histogram of corrected elevations "
        "(strip + offset - N - tide) over the fjord polygon must be >= 0; "
        "sea_level_peak_m is that peak (bin edges at multiples of 0.25 m) "
        "for this strip, expected to pass",
        "spec": spec.as_dict(),
    }
