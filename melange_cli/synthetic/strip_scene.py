"""The strip scene: its geometries, the analytic surfaces built from its parameters, and how they
are rendered into strip and mosaic pixels.

Build one with :func:`melange_cli.synthetic.strips.make_scene`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from datetime import UTC, datetime

import numpy as np
from shapely.geometry import LineString, Polygon

from .features import Blobs
from .frames import FjordFrame, LonLatGrid, RasterGrid, interp_matrix, polyline_distance
from .strip_spec import CRS, NODATA, SceneSpec, component_rng, iso_utc, parse_time

# class codes returned by Scene.classify
WATER, MELANGE, GLACIER, ROCK = 0, 1, 2, 3


def _resolution_label(res: float) -> str:
    """A pixel size (m) as written in file names: ``2``, ``0p5``."""
    return f"{int(res)}" if float(res).is_integer() else f"{res:g}".replace(".", "p")


def terminus_u_at(terminus_uv: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Along-fjord position u (m) of the terminus polyline (``(n, 2)`` u, v vertices) at ``v`` (m)."""
    return np.interp(v, terminus_uv[:, 1], terminus_uv[:, 0])


def front_u(front: dict, v: np.ndarray) -> np.ndarray:
    """Along-fjord position u (m) of the strip's mélange front at ``v`` (m): a sine about ``u_m``."""
    return front["u_m"] + front["amp_m"] * np.sin(2 * np.pi * v / front["wavelength_m"] + front["phase"])


def exponential_wedge(p: dict, d: np.ndarray) -> np.ndarray:
    """``z_far + (z0 - z_far) exp(-d / lambda)`` (m) at distance ``d`` (m) from the terminus."""
    return p["z_far_m"] + (p["z0_m"] - p["z_far_m"]) * np.exp(-d / p["lambda_m"])


@dataclass
class Scene:
    """A synthetic scene: geometries, analytic surfaces and the truth they were built from.

    Build with :func:`~melange_cli.synthetic.strips.make_scene`. Methods taking ``xs, ys`` work on
    a grid of pixel centres (``xs`` ascending columns, ``ys`` descending rows, metres of the
    scene's CRS) and return arrays of shape ``(len(ys), len(xs))``; methods taking ``x, y`` accept
    arrays of any shape.
    """

    spec: SceneSpec
    frame: FjordFrame
    pars: dict
    terminus_uv: np.ndarray  # (n, 2) u, v vertices of the true terminus
    terminus_xy: np.ndarray  # (n, 2) vertices in the scene's CRS (rounded to 0.01 m)
    termini: list[tuple[str, LineString]]  # (date, line) true first
    fjord: Polygon
    footprint: Polygon
    rock_segments: list[tuple[str, LineString]]
    seaward_xy: tuple[float, float]
    bergs: Blobs
    tall: Blobs
    holes: Blobs
    strip_grid: RasterGrid
    mosaic_grid: RasterGrid
    geoid_lonlat_grid: LonLatGrid
    geoid_xy_grid: RasterGrid
    tide_epoch_s: np.ndarray
    tide_m: np.ndarray
    truth: dict
    waves: dict = field(default_factory=dict, repr=False)  # name -> Waves (the textures, m)
    # [rho0, scale, coefs...] of latitude(polar radius), see frames.latitude_polynomial
    latitude_fit: np.ndarray = field(default=None, repr=False)  # type: ignore[assignment]

    # ---------------------------------------------------------------- names
    @property
    def strip_file(self) -> str:
        """File name of the strip DEM (SETSM convention, date and resolution from the spec)."""
        date = parse_time(self.spec.acquisition).strftime("%Y%m%d")
        res = _resolution_label(self.spec.strip_resolution_m)
        return f"SETSM_s2s041_WV01_{date}_102001008A3B4C00_102001008D5E6F00_{res}m_lsf_seg1_dem.tif"

    @property
    def mosaic_file(self) -> str:
        """File name of the reference mosaic."""
        res = _resolution_label(self.spec.mosaic_res)
        return f"mosaic_tile_{res}m.tif" if self.spec.params.mosaic_tile_m else f"mosaic_{res}m.tif"

    # ---------------------------------------------------------------- geoid
    @property
    def crs(self) -> str:
        """The scene's CRS (EPSG:3413, or EPSG:3031 for a southern scene)."""
        return self.spec.crs

    def lonlat(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Longitude and latitude (degrees) of points (m) of the scene's CRS, analytic and fast.

        Longitude is exact (EPSG:3413: ``-45 + atan2(x, -y)``; EPSG:3031: ``atan2(x, y)``);
        latitude is a quartic in the polar radius fitted to pyproj (max error < 1e-9 degrees
        over the scene).
        """
        x = np.asarray(x, float)
        y = np.asarray(y, float)
        if self.crs == CRS:
            lon = np.degrees(np.arctan2(x, -y))
            lon -= 45.0
        else:
            lon = np.degrees(np.arctan2(x, y))
        rho0, scale, coef = self.latitude_fit[0], self.latitude_fit[1], self.latitude_fit[2:]
        t = np.sqrt(x * x + y * y)
        t -= rho0
        t /= scale
        lat = np.full(t.shape, coef[-1])
        for c in coef[-2::-1]:  # Horner, in place
            lat *= t
            lat += c
        return lon, lat

    def geoid_lonlat(self, lon: np.ndarray, lat: np.ndarray) -> np.ndarray:
        """Geoid undulation N (m) at longitude/latitude (degrees): bilinear in lon and lat."""
        g = self.pars["geoid"]
        dlon = np.asarray(lon, float) - g["lon_ref"]
        dlat = np.asarray(lat, float) - g["lat_ref"]
        return g["n0_m"] + g["dn_dlon"] * dlon + g["dn_dlat"] * dlat + g["dn_dlonlat"] * dlon * dlat

    def geoid(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Geoid undulation N (m) at points (m) of the scene's CRS, exact."""
        return self.geoid_lonlat(*self.lonlat(x, y))

    def geoid_grid(self, xs: np.ndarray, ys: np.ndarray, step: int = 32) -> np.ndarray:
        """N (m) on a pixel-centre grid, as written in the rasters.

        N is evaluated exactly every ``step`` pixels (and on the last row/column) and bilinearly
        interpolated in between; over <= 64 m x ``step`` cells the error is below 1e-6 m,
        under float32 resolution of N.
        """
        xs = np.asarray(xs, float)
        ys = np.asarray(ys, float)
        if len(xs) < 2 or len(ys) < 2:
            return self.geoid(xs[None, :], ys[:, None])
        ix = np.unique(np.r_[np.arange(0, len(xs), step), len(xs) - 1])
        iy = np.unique(np.r_[np.arange(0, len(ys), step), len(ys) - 1])
        coarse = self.geoid(xs[ix][None, :], ys[iy][:, None])
        return interp_matrix(len(ys), iy) @ coarse @ interp_matrix(len(xs), ix).T

    def geoid_lonlat_values(self) -> np.ndarray:
        """The EPSG:4326 geoid grid (float32, rows north to south), values at cell centres."""
        gg = self.geoid_lonlat_grid
        return self.geoid_lonlat(gg.lons()[None, :], gg.lats()[:, None]).astype(np.float32)

    def geoid_xy_values(self) -> np.ndarray:
        """The projected (scene CRS) geoid grid (float32, rows north to south), values at cell
        centres."""
        g = self.geoid_xy_grid
        return self.geoid(g.xs()[None, :], g.ys()[:, None]).astype(np.float32)

    # ---------------------------------------------------------------- tide
    def tide(self, epoch_s: np.ndarray | float) -> np.ndarray:
        """Tide (m) at POSIX times (s): linear interpolation of the hourly samples."""
        return np.interp(epoch_s, self.tide_epoch_s, self.tide_m)

    def tide_times_iso(self) -> list[str]:
        """The hourly sample times as UTC ISO 8601 strings."""
        return [iso_utc(datetime.fromtimestamp(int(t), UTC)) for t in self.tide_epoch_s]

    # ---------------------------------------------------------------- classification
    def _uv32(self, dx: np.ndarray, dy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Fjord coordinates (float32, m) of offsets from the origin (m, broadcastable).

        float32 keeps mm precision within 50 km of the terminus and halves memory traffic;
        every class boundary and the footprint use these values, on grids and points alike.
        """
        return self.frame.to_uv_local(np.asarray(dx, np.float32), np.asarray(dy, np.float32))

    def _half_width(self, u: np.ndarray) -> np.ndarray:
        p = self.pars["shore"]
        arg = u * (2.0 * math.pi / p["wavelength_m"]) + p["phase"]
        return p["half_width_m"] * (1.0 + p["mod"] * np.sin(arg))

    def _terminus_u(self, v: np.ndarray) -> np.ndarray:
        return terminus_u_at(self.terminus_uv, v)

    def _front_u(self, v: np.ndarray, which: str) -> np.ndarray:
        p = self.pars["front"]
        if which == "mosaic":
            return self._terminus_u(v) + p["mosaic_length_m"]
        return front_u(p, v)

    def _classify_uv(self, u: np.ndarray, v: np.ndarray, which: str = "strip"):
        """Class codes (int8) and distance beyond the shore (m, < 0 inside the fjord)."""
        beyond = np.abs(v)
        beyond -= self._half_width(u)
        lo, hi = self.pars["u_limits_m"]
        if u.size and (u.min() < lo or u.max() > hi):
            beyond = np.maximum(beyond, np.maximum(lo - u, u - hi))
        inside = beyond < 0
        cls = np.full(np.shape(u), ROCK, np.int8)
        if inside.any():
            ui, vi = u[inside], v[inside]
            ut = self._terminus_u(vi)
            cls[inside] = np.where(ui < ut, GLACIER, np.where(ui < self._front_u(vi, which), MELANGE, WATER))
        return cls, beyond

    def classify(self, x: np.ndarray, y: np.ndarray, which: str = "strip") -> np.ndarray:
        """Class of EPSG:3413 points: 0 water, 1 mélange, 2 glacier, 3 rock (int8).

        ``which`` is "strip" (the acquisition date) or "mosaic".
        """
        u, v = self._uv32(np.asarray(x, float) - self.frame.x0, np.asarray(y, float) - self.frame.y0)
        return self._classify_uv(u, v, which)[0]

    def distance_to_terminus(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Euclidean distance d (m) from EPSG:3413 points to the true terminus polyline."""
        return polyline_distance(
            np.asarray(x, float), np.asarray(y, float), self.terminus_xy[:, 0], self.terminus_xy[:, 1]
        )

    def wedge(self, d: np.ndarray) -> np.ndarray:
        """Mélange freeboard wedge Z(d) (m) at distance d (m) from the terminus."""
        return exponential_wedge(self.pars["wedge"], np.asarray(d, float))

    def footprint_mask(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """True where EPSG:3413 points are inside the strip footprint (before holes)."""
        u, v = self._uv32(np.asarray(x, float) - self.frame.x0, np.asarray(y, float) - self.frame.y0)
        return self._footprint_uv(u, v)

    def _footprint_uv(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        f = self.pars["footprint"]
        lc, hc = f["cut_m"]
        ok = (u >= f["u_min_m"]) & (u <= f["u_max_m"]) & (np.abs(v) <= f["v_max_m"])
        return ok & (lc * (v + f["v_max_m"]) - hc * (u - (f["u_max_m"] - lc)) >= 0.0)

    # ---------------------------------------------------------------- surfaces
    def _rock(self, r: np.ndarray, relief: np.ndarray) -> np.ndarray:
        """Bedrock height above the geoid (m) at distance r beyond the shore (m), in place."""
        p = self.pars["rock"]
        r = np.maximum(r, 0.0)
        taper = np.exp(r * (-1.0 / p["taper_m"]))
        np.subtract(1.0, taper, out=taper)
        taper *= relief
        base = np.exp(r * (-1.0 / p["scale_m"]))
        base *= -p["height_m"]
        base += p["shore_m"] + p["height_m"]
        base += taper
        return base

    def _glacier(self, u: np.ndarray, v: np.ndarray, texture: np.ndarray) -> np.ndarray:
        p = self.pars["glacier"]
        delta = np.maximum(self._terminus_u(v) - u, 0.0)
        w = self._half_width(u)
        return (
            p["far_m"]
            - (p["far_m"] - p["front_m"]) * np.exp(-delta / p["scale_m"])
            + p["upstream_slope"] * np.maximum(delta - 3000.0, 0.0)
            - p["dome_m"] * (v / w) ** 2
            + texture
        )

    def surfaces(
        self,
        xs: np.ndarray,
        ys: np.ndarray,
        which: str = "strip",
        *,
        bergs: bool = True,
        uv: tuple | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Noise-free surfaces on a pixel-centre grid.

        Parameters
        ----------
        xs, ys : ndarray
            Pixel-centre coordinates (m), ``xs`` ascending, ``ys`` descending.
        which : {"strip", "mosaic"}
            The strip's date (wedge mélange, bergs) or the mosaic's (thin mélange).
        bergs : bool
            Include small and tall icebergs (strip only).
        uv : tuple of ndarray, optional
            Precomputed fjord coordinates of the grid (as from ``_uv32``).

        Returns
        -------
        z : ndarray of float64
            Height (m): above the instantaneous sea surface for water and mélange, above the
            geoid for rock and glacier.
        cls : ndarray of int8
            Class codes (0 water, 1 mélange, 2 glacier, 3 rock).
        bump : ndarray of float64
            Small-berg and tall-iceberg heights painted on the mélange (m, strip only; zeros
            elsewhere).
        """
        xs = np.asarray(xs, float)
        ys = np.asarray(ys, float)
        x0, y0 = self.frame.x0, self.frame.y0
        dxs, dys = xs - x0, ys - y0
        shape = (len(ys), len(xs))
        u, v = self._uv32(dxs[None, :], dys[:, None]) if uv is None else uv
        u, v = np.broadcast_to(u, shape), np.broadcast_to(v, shape)
        cls, beyond = self._classify_uv(u, v, which)
        # rock everywhere (cheap, float32), then the fjord classes overwrite their pixels
        z = self._rock(beyond, self.waves["rock"].grid(dxs, dys, np.float32)).astype(np.float64)
        bump = np.zeros(shape)
        if (cls == ROCK).all():
            return z, cls, bump
        glac = cls == GLACIER
        if glac.any():
            z[glac] = self._glacier(u[glac], v[glac], self.waves["glacier"].grid(dxs, dys)[glac])
        wat = cls == WATER
        if wat.any():
            z[wat] = self.waves["water"].grid(dxs, dys)[wat]
        mel = cls == MELANGE
        if mel.any():
            rows, cols = np.nonzero(mel)
            d = polyline_distance(xs[cols], ys[rows], self.terminus_xy[:, 0], self.terminus_xy[:, 1])
            if which == "strip":
                zm = self.wedge(d) + self.waves["rough"].grid(dxs, dys)[mel]
                if bergs:
                    self.bergs.paint(xs, ys, bump)
                    tall = np.zeros(shape)
                    self.tall.paint(xs, ys, tall)
                    zm = np.maximum(zm + bump[mel], tall[mel])
                    bump = np.where(mel, np.maximum(bump, tall), 0.0)
            else:
                zm = (
                    exponential_wedge(self.pars["mosaic_melange"], d)
                    + self.waves["rough_mosaic"].grid(dxs, dys)[mel]
                )
            z[mel] = zm
        return z, cls, bump

    def corrected_truth(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        """Noise-free ``strip + offset - N - tide`` (m) on a grid, without holes or footprint.

        Floating surfaces give their height above the sea surface; land gives ``topo - tide``.
        """
        z, cls, _ = self.surfaces(xs, ys, "strip")
        return np.where(cls >= GLACIER, z - self.truth["tide_m"], z)

    def _quantize(self, h: np.ndarray) -> np.ndarray:
        """Round heights (m, float64, modified in place) to the quantum; float32 result."""
        q = self.spec.height_quantum_m
        h *= 1.0 / q
        np.rint(h, out=h)
        h *= q
        return h.astype(np.float32)

    def render_strip(self, xs: np.ndarray, ys: np.ndarray, key: tuple[int, int]) -> tuple[np.ndarray, dict]:
        """Strip DEM values (float32, NODATA outside the footprint and in holes) on a grid.

        Parameters
        ----------
        xs, ys : ndarray
            Pixel-centre coordinates (m) of the window.
        key : tuple of int
            (row0, col0) of the window: seeds its noise so a window is reproducible alone.

        Returns
        -------
        values : ndarray of float32
            ``h - offset + noise`` rounded to ``height_quantum_m``, ellipsoidal metres.
        aux : dict
            ``cls`` (class codes), ``geoid`` (N, m), ``bump`` (berg heights, m), ``valid``,
            ``footprint`` and ``hole`` masks of the window.
        """
        xs = np.asarray(xs, float)
        ys = np.asarray(ys, float)
        shape = (len(ys), len(xs))
        uv = self._uv32((xs - self.frame.x0)[None, :], (ys - self.frame.y0)[:, None])
        foot = np.broadcast_to(self._footprint_uv(*uv), shape)
        hole = np.zeros(shape, bool)
        if not foot.any():
            vals = np.full(shape, NODATA, np.float32)
            return vals, {
                "cls": None,
                "geoid": None,
                "bump": None,
                "valid": foot,
                "footprint": foot,
                "hole": hole,
            }
        self.holes.paint(xs, ys, hole)
        z, cls, bump = self.surfaces(xs, ys, "strip", uv=uv)
        n = self.geoid_grid(xs, ys)
        h = z + n
        h[cls < GLACIER] += self.truth["tide_m"]
        h -= self.truth["offset_m"]
        noise = component_rng(self.spec.seed, "strip-noise", *key).standard_normal(shape, np.float32)
        noise *= self.spec.noise_m
        h += noise
        vals = self._quantize(h)
        valid = foot & ~hole
        vals[~valid] = NODATA
        return vals, {"cls": cls, "geoid": n, "bump": bump, "valid": valid, "footprint": foot, "hole": hole}

    def render_mosaic(self, xs: np.ndarray, ys: np.ndarray, key: tuple[int, int]) -> np.ndarray:
        """Mosaic DEM values (float32, ellipsoidal m, tide 0, no offset) on a grid.

        The noise is triangular (sum of two uniforms) with standard deviation
        ``mosaic_noise_m``, bounded by +-2.45 ``mosaic_noise_m``.
        """
        z, _, _ = self.surfaces(xs, ys, "mosaic")
        z += self.geoid_grid(xs, ys)
        uni = component_rng(self.spec.seed, "mosaic-noise", *key).random((2, *z.shape), np.float32)
        tri = uni[0]
        tri += uni[1]
        tri -= 1.0
        tri *= self.spec.mosaic_noise_m * math.sqrt(6.0)
        z += tri
        return self._quantize(z)
