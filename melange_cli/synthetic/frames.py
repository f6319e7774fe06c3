"""Coordinate frames and grids of a strip scene: fjord coordinates (u, v), raster and lon/lat grids.

Also the small kernels the scene is built on: distance to a polyline, linear interpolation
weights between grid knots and the latitude of a polar stereographic radius.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import MelangeError
from .strip_spec import CRS


@dataclass(frozen=True)
class FjordFrame:
    """Local fjord coordinates (u along the axis, v across, metres) <-> the scene's CRS (metres).

    Attributes
    ----------
    x0, y0 : float
        Position (m, the scene's CRS) of the origin, on the centreline at the terminus.
    angle_rad : float
        Direction of the fjord axis at the origin, from +x, counter-clockwise (radians).
    curvature : float
        Centreline curvature (1/m); positive bends towards +v. 0 = straight.
    """

    x0: float
    y0: float
    angle_rad: float
    curvature: float = 0.0

    def to_uv_local(self, dx: np.ndarray, dy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(u, v) in metres from offsets ``dx = x - x0``, ``dy = y - y0`` (metres)."""
        c, s = math.cos(self.angle_rad), math.sin(self.angle_rad)
        a = dx * c + dy * s
        b = dy * c - dx * s
        if self.curvature == 0.0:
            return a, b
        radius = 1.0 / self.curvature
        sg = math.copysign(1.0, radius)
        rho = np.hypot(a, b - radius)
        v = radius - sg * rho
        u = radius * np.arctan2(a * sg, (radius - b) * sg)
        return u, v

    def to_uv(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(u, v) in metres of points (metres) of the scene's CRS."""
        return self.to_uv_local(np.asarray(x, float) - self.x0, np.asarray(y, float) - self.y0)

    def to_xy(self, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(x, y) in metres, the scene's CRS, of fjord coordinates (u, v) in metres."""
        u = np.asarray(u, float)
        v = np.asarray(v, float)
        if self.curvature == 0.0:
            a, b = u, v
        else:
            radius = 1.0 / self.curvature
            sg = math.copysign(1.0, radius)
            rho = sg * (radius - v)
            phi = u / radius
            a = sg * rho * np.sin(phi)
            b = radius - sg * rho * np.cos(phi)
        c, s = math.cos(self.angle_rad), math.sin(self.angle_rad)
        return self.x0 + a * c - b * s, self.y0 + a * s + b * c


@dataclass(frozen=True)
class RasterGrid:
    """A north-up raster grid in the scene's CRS (EPSG:3413 or EPSG:3031).

    Attributes
    ----------
    x_min, y_max : float
        Upper-left corner (m).
    res : float
        Pixel size (m).
    width, height : int
        Size in pixels.
    """

    x_min: float
    y_max: float
    res: float
    width: int
    height: int

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(left, bottom, right, top) in metres."""
        return (
            self.x_min,
            self.y_max - self.height * self.res,
            self.x_min + self.width * self.res,
            self.y_max,
        )

    @property
    def transform(self) -> tuple[float, float, float, float, float, float]:
        """GDAL-order affine coefficients (a, b, c, d, e, f) as used by ``Affine``."""
        return (self.res, 0.0, self.x_min, 0.0, -self.res, self.y_max)

    def xs(self, c0: int = 0, c1: int | None = None) -> np.ndarray:
        """Pixel-centre x (m) of columns ``c0:c1``."""
        c1 = self.width if c1 is None else c1
        return self.x_min + (np.arange(c0, c1) + 0.5) * self.res

    def ys(self, r0: int = 0, r1: int | None = None) -> np.ndarray:
        """Pixel-centre y (m) of rows ``r0:r1`` (descending)."""
        r1 = self.height if r1 is None else r1
        return self.y_max - (np.arange(r0, r1) + 0.5) * self.res

    def windows(self, block: int, max_pixels: int = 2**21) -> list[tuple[int, int, int, int]]:
        """Block-aligned windows ``(row0, row1, col0, col1)`` of at most ~``max_pixels``."""
        ncols = max(block, (max_pixels // block) // block * block)
        out = []
        for r0 in range(0, self.height, block):
            for c0 in range(0, self.width, ncols):
                out.append((r0, min(r0 + block, self.height), c0, min(c0 + ncols, self.width)))
        return out

    @staticmethod
    def around(bounds: tuple[float, float, float, float], res: float) -> RasterGrid:
        """The smallest grid with pixel edges at multiples of ``res`` covering ``bounds``."""
        left = math.floor(bounds[0] / res) * res
        bottom = math.floor(bounds[1] / res) * res
        right = math.ceil(bounds[2] / res) * res
        top = math.ceil(bounds[3] / res) * res
        return RasterGrid(left, top, res, int(round((right - left) / res)), int(round((top - bottom) / res)))


@dataclass(frozen=True)
class LonLatGrid:
    """A north-up grid in EPSG:4326 (degrees) with cell-centre values."""

    lon_min: float
    lat_max: float
    cell: float
    width: int
    height: int

    @property
    def transform(self) -> tuple[float, float, float, float, float, float]:
        """GDAL-order affine coefficients in degrees."""
        return (self.cell, 0.0, self.lon_min, 0.0, -self.cell, self.lat_max)

    def lons(self) -> np.ndarray:
        """Cell-centre longitudes (degrees east)."""
        return self.lon_min + (np.arange(self.width) + 0.5) * self.cell

    def lats(self) -> np.ndarray:
        """Cell-centre latitudes (degrees north, descending)."""
        return self.lat_max - (np.arange(self.height) + 0.5) * self.cell


def polyline_distance(px: np.ndarray, py: np.ndarray, vx: np.ndarray, vy: np.ndarray) -> np.ndarray:
    """Euclidean distance (m) from points to the polyline with vertices (vx, vy)."""
    best = np.full(np.broadcast(px, py).shape, np.inf)
    for i in range(len(vx) - 1):
        ax, ay = vx[i], vy[i]
        ex, ey = vx[i + 1] - ax, vy[i + 1] - ay
        t = np.clip(((px - ax) * ex + (py - ay) * ey) / (ex * ex + ey * ey), 0.0, 1.0)
        d2 = (px - ax - t * ex) ** 2 + (py - ay - t * ey) ** 2
        np.minimum(best, d2, out=best)
    return np.sqrt(best)


def interp_matrix(n: int, knots: np.ndarray) -> np.ndarray:
    """(n, len(knots)) matrix of linear-interpolation weights from ``knots`` to ``0..n-1``."""
    t = np.arange(n, dtype=float)
    k = np.clip(np.searchsorted(knots, t, "right") - 1, 0, len(knots) - 2)
    f = (t - knots[k]) / (knots[k + 1] - knots[k])
    w = np.zeros((n, len(knots)))
    w[np.arange(n), k] = 1.0 - f
    w[np.arange(n), k + 1] = f
    return w


def latitude_polynomial(rho_lo: float, rho_hi: float, crs: str = CRS) -> np.ndarray:
    """Fit latitude(polar radius) of the polar stereographic ``crs`` (EPSG:3413 or EPSG:3031)
    with pyproj; returns [rho0, scale, coefs...]."""
    from pyproj import Transformer

    tr = Transformer.from_crs(crs, "EPSG:4326", always_xy=True)
    rho = np.linspace(rho_lo, rho_hi, 801)
    _, lat = tr.transform(np.zeros_like(rho), -rho if crs == CRS else rho)
    rho0, scale = 0.5 * (rho_lo + rho_hi), max(0.5 * (rho_hi - rho_lo), 1.0)
    coef = np.polynomial.polynomial.polyfit((rho - rho0) / scale, lat, 4)
    err = np.abs(np.polynomial.polynomial.polyval((rho - rho0) / scale, coef) - lat).max()
    if err > 1e-9:
        raise MelangeError(f"latitude polynomial misfit {err:.2e} deg")  # pragma: no cover
    return np.concatenate([[rho0, scale], coef])
