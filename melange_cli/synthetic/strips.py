"""Synthetic ArcticDEM-like scenes of a mélange-filled fjord with known truth (no file I/O).

A scene is placed at Helheim Glacier / Sermilik fjord in EPSG:3413 (``hemisphere="south"``: the
same scene, drawn from the same seed, at a Pine Island-like terminus near 75°S, 100°W in
EPSG:3031, REMA's CRS). Every surface is an analytic
function of (x, y) built in local fjord coordinates: ``u`` (m) along the fjord axis from the glacier
towards the sea and ``v`` (m) across it, rotated by ``fjord_angle_deg`` from the x axis and bent by
``curvature_per_km`` (the centreline is then an arc of radius ``1 / curvature``), so that every
feature is oblique to the raster grid.

Surfaces (heights in metres):

* open water: 0 plus tiny waves (|waves| <= 0.04 m);
* mélange between the terminus and the mélange front: a freeboard wedge
  ``Z(d) = z_far + (z0 - z_far) exp(-d / lambda)``, ``d`` the Euclidean distance (m) to the true
  terminus polyline, plus a symmetric roughness (std ~0.3 m), small bergs (2-15 m bumps covering
  ~12 % of the mélange) and a few tall icebergs (40-60 m freeboard, 50-200 m across);
* glacier upstream of the terminus: a 60-80 m cliff rising to 150-200 m a couple of km upstream;
* bedrock beyond the shores: ~5 m at the shoreline rising to several hundred metres, smooth relief.

Floating surfaces (water, mélange, icebergs) are heights above the instantaneous sea surface, so
their ellipsoidal height is ``h = s + N + tide``; land (rock and glacier) is fixed to the geoid,
``h = topo + N``. The strip is ``h - offset + noise`` and the mosaic ``h`` (tide 0, a different,
thin mélange) so that ``offset = mosaic - strip`` exactly on land.

Only :mod:`melange_cli.synthetic.write_strips` writes files; this module returns arrays, shapely
geometries and the truth dictionary.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime, timedelta

import numpy as np
import shapely
from shapely.geometry import LineString, Point, Polygon

from ..errors import MelangeError

__all__ = [
    "CRS",
    "NODATA",
    "SIZES",
    "FjordFrame",
    "RasterGrid",
    "Scene",
    "SceneSpec",
    "SizeParams",
    "StripStats",
    "make_scene",
]

CRS = "EPSG:3413"
NODATA = -9999.0
HELHEIM_TERMINUS_XY = (311000.0, -2578000.0)  # EPSG:3413 m, centre of the true terminus
PINE_ISLAND_TERMINUS_XY = (-1614000.0, -285000.0)  # EPSG:3031 m, ~75.0°S 100.0°W
HEMISPHERES = {"north": ("EPSG:3413", HELHEIM_TERMINUS_XY),
               "south": ("EPSG:3031", PINE_ISLAND_TERMINUS_XY)}  # CRS, terminus centre (m)

# class codes returned by Scene.classify
WATER, MELANGE, GLACIER, ROCK = 0, 1, 2, 3

ICEBERG_MIN_M = 30.0  # m, freeboards above this are icebergs (docs/design.md)
MAX_WEDGE_DROP_200M = 0.25  # m, the wedge drops less than this in the first 200 m
SEA_LEVEL_BIN_M = 0.25  # m, histogram bin of the sea-level check (paper §3.3)

# tidal constituents: name -> (speed in degrees per hour, relative amplitude)
_TIDE_CONSTITUENTS = {"M2": (28.9841042, 0.50), "S2": (30.0, 0.18), "K1": (15.0410686, 0.08)}


@dataclass(frozen=True)
class SizeParams:
    """Dimensions of a scene size (all in metres unless stated).

    Attributes
    ----------
    fjord_width_m : float
        Nominal shore-to-shore width of the fjord.
    melange_length_m : float
        Along-fjord length of the mélange from the terminus centre to the mélange front.
    open_water_m : float
        Open water between the mélange front and the seaward end of the fjord polygon.
    glacier_reach_m : float
        How far upstream of the terminus centre the fjord polygon reaches over the glacier.
    rock_band_m : float
        How far beyond the (widest) shoreline the strip footprint extends.
    segment_count : int
        Number of rock segments (split over both walls).
    segment_length_m, segment_shore_distance_m : tuple of float
        Ranges of rock-segment length and distance from the shoreline.
    tall_iceberg_count : int
        Number of icebergs with freeboard 40-60 m.
    berg_radius_m : tuple of float
        Range of small-berg semi-major axes.
    hole_radius_m : tuple of float
        Range of nodata-blob (cloud) radii.
    cut_m : tuple of float
        Along- and across-fjord legs of the diagonal cut of one footprint corner.
    mosaic_margin_m : float
        Margin of the mosaic around the strip bounding box (small size).
    mosaic_tile_m : float or None
        Side of the square mosaic tile (large size), None to use the margin.
    strip_block : int
        Tile size (pixels) of the strip GeoTIFF.
    mosaic_block : int
        Tile size (pixels) of the mosaic GeoTIFF.
    """

    fjord_width_m: float
    melange_length_m: float
    open_water_m: float
    glacier_reach_m: float
    rock_band_m: float
    segment_count: int
    segment_length_m: tuple[float, float]
    segment_shore_distance_m: tuple[float, float]
    tall_iceberg_count: int
    berg_radius_m: tuple[float, float]
    hole_radius_m: tuple[float, float]
    cut_m: tuple[float, float]
    mosaic_margin_m: float
    mosaic_tile_m: float | None
    strip_block: int
    mosaic_block: int


SIZES: dict[str, SizeParams] = {
    "small": SizeParams(
        fjord_width_m=1200.0,
        melange_length_m=2600.0,
        open_water_m=300.0,
        glacier_reach_m=800.0,
        rock_band_m=290.0,
        segment_count=5,
        segment_length_m=(450.0, 900.0),
        segment_shore_distance_m=(100.0, 200.0),
        tall_iceberg_count=6,
        berg_radius_m=(6.0, 30.0),
        hole_radius_m=(20.0, 70.0),
        cut_m=(700.0, 180.0),
        mosaic_margin_m=1000.0,
        mosaic_tile_m=None,
        strip_block=256,
        mosaic_block=256,
    ),
    "large": SizeParams(
        fjord_width_m=4000.0,
        melange_length_m=15000.0,
        open_water_m=1500.0,
        glacier_reach_m=1000.0,
        rock_band_m=700.0,
        segment_count=6,
        segment_length_m=(900.0, 1500.0),
        segment_shore_distance_m=(120.0, 380.0),
        tall_iceberg_count=20,
        berg_radius_m=(6.0, 40.0),
        hole_radius_m=(40.0, 180.0),
        cut_m=(3000.0, 450.0),
        mosaic_margin_m=1000.0,
        mosaic_tile_m=50000.0,
        strip_block=256,
        mosaic_block=512,
    ),
}


@dataclass(frozen=True)
class SceneSpec:
    """Everything that defines a synthetic scene; equal specs give byte-identical scenes.

    Attributes
    ----------
    seed : int
        Seed of every random draw (parameters, bergs, holes, noise).
    size : str
        ``"small"`` (committed sample, fjord 1.2 km wide, 2.6 km of mélange, < 3 MB on disk) or
        ``"large"`` (benchmark: mélange 15 km x 4 km, mosaic a 50 km x 50 km tile).
    strip_resolution_m : float
        Strip pixel size (m): 2, 4 or 8.
    mosaic_resolution_m : float or None
        Mosaic pixel size (m); None = 10 m for ``small``, 2 m (the 50 km tile) for ``large``.
    fjord_angle_deg : float
        Angle of the fjord axis (glacier -> sea) from the +x axis, counter-clockwise (degrees).
    curvature_per_km : float
        Curvature of the fjord centreline (1/km); 0 = straight, 0.05 = arc of radius 20 km
        bending towards +v.
    terminus_obliquity_deg : float
        Angle of the terminus line from the fjord cross-section (degrees).
    noise_m : float
        Standard deviation of the Gaussian strip noise (m).
    offset_m : float or None
        True ``mosaic - strip`` vertical offset (m); None = drawn from the seed in [-3, 3].
    z0_m : float or None
        True mélange freeboard at the terminus (m); None = drawn from the seed in [8, 25].
    acquisition : str
        Strip acquisition time, UTC ISO 8601.
    hole_fraction : float
        Fraction of the strip footprint covered by nodata blobs (clouds, shadows).
    berg_fraction : float
        Fraction of the mélange area covered by small bergs.
    tall_iceberg_count : int or None
        Number of icebergs above 30 m; None = the size's default (6 small, 20 large).
    roughness_m : float
        Standard deviation of the symmetric sea-ice/brash roughness on the mélange (m).
    tide_range_m : float
        Max - min of the hourly tide samples (m).
    mosaic_noise_m : float
        Standard deviation of the mosaic noise (m).
    height_quantum_m : float
        Written heights are rounded to multiples of this (m). The default 2**-7 m (~0.008 m) is
        exact in float32, which lets DEFLATE with the floating-point predictor compress well.
    hemisphere : str
        ``"north"`` (Helheim, EPSG:3413) or ``"south"`` (Pine Island-like, EPSG:3031).
    """

    seed: int = 1
    size: str = "small"
    strip_resolution_m: float = 2.0
    mosaic_resolution_m: float | None = None
    fjord_angle_deg: float = 30.0
    curvature_per_km: float = 0.0
    terminus_obliquity_deg: float = 15.0
    noise_m: float = 0.5
    offset_m: float | None = None
    z0_m: float | None = None
    acquisition: str = "2019-06-15T14:10:11Z"
    hole_fraction: float = 0.04
    berg_fraction: float = 0.12
    tall_iceberg_count: int | None = None
    roughness_m: float = 0.3
    tide_range_m: float = 1.5
    mosaic_noise_m: float = 0.05
    height_quantum_m: float = 2.0**-7
    hemisphere: str = "north"

    def __post_init__(self) -> None:
        if self.hemisphere not in HEMISPHERES:
            raise MelangeError(f"hemisphere must be north or south, got {self.hemisphere!r}")
        if self.size not in SIZES:
            raise MelangeError(f"size must be one of {sorted(SIZES)}, got {self.size!r}")
        if self.strip_resolution_m not in (2.0, 4.0, 8.0):
            raise MelangeError(f"strip_resolution_m must be 2, 4 or 8, got {self.strip_resolution_m}")
        if self.mosaic_resolution_m is not None and not self.mosaic_resolution_m > 0:
            raise MelangeError(f"mosaic_resolution_m must be > 0, got {self.mosaic_resolution_m}")
        if not -80.0 <= self.fjord_angle_deg <= 360.0:
            raise MelangeError(f"fjord_angle_deg out of range: {self.fjord_angle_deg}")
        if abs(self.curvature_per_km) > 0.1:
            raise MelangeError(
                f"|curvature_per_km| must be <= 0.1 (radius >= 10 km), got {self.curvature_per_km}"
            )
        if abs(self.terminus_obliquity_deg) > 40.0:
            raise MelangeError(f"|terminus_obliquity_deg| must be <= 40, got {self.terminus_obliquity_deg}")
        for name in ("noise_m", "mosaic_noise_m", "roughness_m", "tide_range_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise MelangeError(f"{name} must be finite and >= 0, got {value}")
        if self.mosaic_noise_m > 0.1:
            raise MelangeError(f"mosaic_noise_m must be <= 0.1, got {self.mosaic_noise_m}")
        if not 0.0 <= self.hole_fraction <= 0.2:
            raise MelangeError(f"hole_fraction must be in [0, 0.2], got {self.hole_fraction}")
        if not 0.0 <= self.berg_fraction <= 0.3:
            raise MelangeError(f"berg_fraction must be in [0, 0.3], got {self.berg_fraction}")
        if self.offset_m is not None and not math.isfinite(self.offset_m):
            raise MelangeError(f"offset_m must be finite, got {self.offset_m}")
        if self.z0_m is not None and not 2.0 <= self.z0_m <= 30.0:
            raise MelangeError(f"z0_m must be in [2, 30], got {self.z0_m}")
        if not 0 < self.height_quantum_m <= 0.1:
            raise MelangeError(f"height_quantum_m must be in (0, 0.1], got {self.height_quantum_m}")
        _parse_time(self.acquisition)

    @property
    def params(self) -> SizeParams:
        """The dimensions of this spec's size."""
        return SIZES[self.size]

    @property
    def mosaic_res(self) -> float:
        """Mosaic pixel size (m), with the size's default filled in."""
        if self.mosaic_resolution_m is not None:
            return float(self.mosaic_resolution_m)
        return 2.0 if self.size == "large" else 10.0

    @property
    def crs(self) -> str:
        """The scene's CRS: EPSG:3413 north, EPSG:3031 south."""
        return HEMISPHERES[self.hemisphere][0]

    def as_dict(self) -> dict:
        """The spec as a JSON-serialisable dictionary (``hemisphere`` only when south, so that a
        northern scene's truth stays as it was)."""
        d = asdict(self)
        if self.hemisphere == "north":
            del d["hemisphere"]
        return d


def _parse_time(text: str) -> datetime:
    """Parse a UTC ISO 8601 time (``...Z`` or with an offset) into an aware datetime."""
    try:
        t = datetime.fromisoformat(text.replace("Z", "+00:00"))
    except ValueError as exc:
        raise MelangeError(f"acquisition must be ISO 8601 UTC, got {text!r}") from exc
    if t.tzinfo is None:
        t = t.replace(tzinfo=UTC)
    return t.astimezone(UTC)


def _iso(t: datetime) -> str:
    """Format an aware datetime as ``YYYY-MM-DDTHH:MM:SSZ``."""
    return t.astimezone(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def _rng(seed: int, name: str, *extra: int) -> np.random.Generator:
    """An independent, reproducible random stream for one component of the scene."""
    return np.random.default_rng([int(seed), zlib.crc32(name.encode()), *map(int, extra)])


def _fmt_res(res: float) -> str:
    return f"{int(res)}" if float(res).is_integer() else f"{res:g}".replace(".", "p")


# --------------------------------------------------------------------------------------------
# geometry helpers
# --------------------------------------------------------------------------------------------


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
        """(u, v) in metres of EPSG:3413 points (metres)."""
        return self.to_uv_local(np.asarray(x, float) - self.x0, np.asarray(y, float) - self.y0)

    def to_xy(self, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """EPSG:3413 (x, y) in metres of fjord coordinates (u, v) in metres."""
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
    """A north-up raster grid in EPSG:3413.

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


@dataclass(frozen=True)
class Waves:
    """A sum of plane waves ``sum_k amp_k sin(kx_k dx + ky_k dy + phase_k)`` (metres)."""

    kx: np.ndarray
    ky: np.ndarray
    amp: np.ndarray
    phase: np.ndarray

    @staticmethod
    def random(rng: np.random.Generator, wavelengths_m: np.ndarray, amps_m: np.ndarray) -> Waves:
        """Waves of the given wavelengths (m) and amplitudes (m) in random directions."""
        n = len(wavelengths_m)
        theta = rng.uniform(0.0, 2.0 * np.pi, n)
        k = 2.0 * np.pi / np.asarray(wavelengths_m, float)
        return Waves(
            k * np.cos(theta), k * np.sin(theta), np.asarray(amps_m, float), rng.uniform(0.0, 2.0 * np.pi, n)
        )

    def points(self, dx: np.ndarray, dy: np.ndarray) -> np.ndarray:
        """The sum at arbitrary points (local offsets in metres)."""
        out = np.zeros(np.broadcast(dx, dy).shape)
        for kx, ky, a, p in zip(self.kx, self.ky, self.amp, self.phase, strict=True):
            out += a * np.sin(kx * dx + ky * dy + p)
        return out

    def grid(self, dxs: np.ndarray, dys: np.ndarray, dtype: type = np.float64) -> np.ndarray:
        """The sum on the grid ``dys (rows) x dxs (cols)`` via a separable matrix product.

        ``sin(kx x + ky y + p) = sin(kx x + p) cos(ky y) + cos(kx x + p) sin(ky y)``.
        """
        ax = np.outer(dxs, self.kx) + self.phase  # (nx, K)
        ay = np.outer(dys, self.ky)  # (ny, K)
        left = np.concatenate([np.cos(ay), np.sin(ay)], axis=1).astype(dtype)  # (ny, 2K)
        right = np.concatenate([(self.amp * np.sin(ax)).T, (self.amp * np.cos(ax)).T], axis=0)
        return left @ right.astype(dtype)


def _segments_distance(px: np.ndarray, py: np.ndarray, vx: np.ndarray, vy: np.ndarray) -> np.ndarray:
    """Euclidean distance (m) from points to the polyline with vertices (vx, vy)."""
    best = np.full(np.broadcast(px, py).shape, np.inf)
    for i in range(len(vx) - 1):
        ax, ay = vx[i], vy[i]
        ex, ey = vx[i + 1] - ax, vy[i + 1] - ay
        t = np.clip(((px - ax) * ex + (py - ay) * ey) / (ex * ex + ey * ey), 0.0, 1.0)
        d2 = (px - ax - t * ex) ** 2 + (py - ay - t * ey) ** 2
        np.minimum(best, d2, out=best)
    return np.sqrt(best)


def _ellipse_q(dx, dy, cos_t, sin_t, a, b):
    """Squared normalised elliptical radius of offsets (dx, dy) for an ellipse (a, b, angle)."""
    p = (dx * cos_t + dy * sin_t) / a
    q = (dy * cos_t - dx * sin_t) / b
    return p * p + q * q


def _slice(coords: np.ndarray, lo: float, hi: float, descending: bool) -> tuple[int, int]:
    """Index range of sorted pixel-centre coordinates falling in [lo, hi]."""
    if descending:
        neg = -coords
        return int(np.searchsorted(neg, -hi, "left")), int(np.searchsorted(neg, -lo, "right"))
    return int(np.searchsorted(coords, lo, "left")), int(np.searchsorted(coords, hi, "right"))


@dataclass
class Blobs:
    """Elliptical (bergs) or irregular (holes) features, in EPSG:3413 metres.

    ``kind`` is "berg" (flat-topped bump ``height (1 - q^3)``), "tall" (rounded dome
    ``height sqrt(1 - q^2)``) or "hole" (irregular blob radius ``r (1 + 0.25 cos 2(t-p2) +
    0.15 cos 3(t-p3))``).
    """

    kind: str
    x: np.ndarray
    y: np.ndarray
    a: np.ndarray  # semi-major axis or base radius (m)
    b: np.ndarray  # semi-minor axis (m)
    angle: np.ndarray  # radians
    height: np.ndarray  # m (bergs), or second phase (holes)
    p2: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def reach(self) -> np.ndarray:
        """Radius (m) of a circle containing each feature."""
        return self.a * (1.4 if self.kind == "hole" else 1.0)

    def __len__(self) -> int:
        return len(self.x)

    def paint(self, xs: np.ndarray, ys: np.ndarray, out: np.ndarray) -> None:
        """Combine the features into ``out`` (rows = ys descending, cols = xs) in place.

        Bumps are combined with ``max``; holes set ``True`` in a boolean ``out``.
        """
        if len(self) == 0:
            return
        r = self.reach
        hit = np.nonzero(
            (self.x + r >= xs[0]) & (self.x - r <= xs[-1]) & (self.y + r >= ys[-1]) & (self.y - r <= ys[0])
        )[0]
        for i in hit:
            c0, c1 = _slice(xs, self.x[i] - r[i], self.x[i] + r[i], False)
            r0, r1 = _slice(ys, self.y[i] - r[i], self.y[i] + r[i], True)
            if c0 >= c1 or r0 >= r1:
                continue
            dx = (xs[c0:c1] - self.x[i])[None, :]
            dy = (ys[r0:r1] - self.y[i])[:, None]
            sub = out[r0:r1, c0:c1]
            if self.kind == "hole":
                t = np.arctan2(dy, dx)
                rad = self.a[i] * (
                    1.0 + 0.25 * np.cos(2.0 * (t - self.angle[i])) + 0.15 * np.cos(3.0 * (t - self.p2[i]))
                )
                sub |= dx * dx + dy * dy < rad * rad
                continue
            q = _ellipse_q(dx, dy, math.cos(self.angle[i]), math.sin(self.angle[i]), self.a[i], self.b[i])
            if self.kind == "berg":
                bump = self.height[i] * np.clip(1.0 - q**3, 0.0, None)
            else:
                bump = self.height[i] * np.sqrt(np.clip(1.0 - q * q, 0.0, None))
            np.maximum(sub, bump, out=sub)

    def area(self) -> np.ndarray:
        """Area (m²) of each feature."""
        if self.kind == "hole":
            return np.pi * self.a**2 * (1.0 + 0.25**2 / 2 + 0.15**2 / 2)
        return np.pi * self.a * self.b


# --------------------------------------------------------------------------------------------
# the scene
# --------------------------------------------------------------------------------------------


@dataclass
class Scene:
    """A synthetic scene: geometries, analytic surfaces and the truth they were built from.

    Build with :func:`make_scene`. Methods taking ``xs, ys`` work on a grid of pixel centres
    (``xs`` ascending columns, ``ys`` descending rows, EPSG:3413 metres) and return arrays of
    shape ``(len(ys), len(xs))``; methods taking ``x, y`` accept arrays of any shape.
    """

    spec: SceneSpec
    frame: FjordFrame
    pars: dict
    terminus_uv: np.ndarray  # (n, 2) u, v vertices of the true terminus
    terminus_xy: np.ndarray  # (n, 2) EPSG:3413 vertices (rounded to 0.01 m)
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
    _waves: dict = field(default_factory=dict, repr=False)
    _lat_poly: np.ndarray = field(default=None, repr=False)  # type: ignore[assignment]

    # ---------------------------------------------------------------- names
    @property
    def strip_file(self) -> str:
        """File name of the strip DEM (SETSM convention, date and resolution from the spec)."""
        date = _parse_time(self.spec.acquisition).strftime("%Y%m%d")
        res = _fmt_res(self.spec.strip_resolution_m)
        return f"SETSM_s2s041_WV01_{date}_102001008A3B4C00_102001008D5E6F00_{res}m_lsf_seg1_dem.tif"

    @property
    def mosaic_file(self) -> str:
        """File name of the reference mosaic."""
        res = _fmt_res(self.spec.mosaic_res)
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
        rho0, scale, coef = self._lat_poly[0], self._lat_poly[1], self._lat_poly[2:]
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
        return _interp_matrix(len(ys), iy) @ coarse @ _interp_matrix(len(xs), ix).T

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
        return [_iso(datetime.fromtimestamp(int(t), UTC)) for t in self.tide_epoch_s]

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
        return np.interp(v, self.terminus_uv[:, 1], self.terminus_uv[:, 0])

    def _front_u(self, v: np.ndarray, which: str) -> np.ndarray:
        p = self.pars["front"]
        if which == "mosaic":
            return self._terminus_u(v) + p["mosaic_length_m"]
        return p["u_m"] + p["amp_m"] * np.sin(2 * np.pi * v / p["wavelength_m"] + p["phase"])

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
        return _segments_distance(
            np.asarray(x, float), np.asarray(y, float), self.terminus_xy[:, 0], self.terminus_xy[:, 1]
        )

    def wedge(self, d: np.ndarray) -> np.ndarray:
        """Mélange freeboard wedge Z(d) (m) at distance d (m) from the terminus."""
        w = self.pars["wedge"]
        return w["z_far_m"] + (w["z0_m"] - w["z_far_m"]) * np.exp(-np.asarray(d, float) / w["lambda_m"])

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
        z = self._rock(beyond, self._waves["rock"].grid(dxs, dys, np.float32)).astype(np.float64)
        bump = np.zeros(shape)
        if (cls == ROCK).all():
            return z, cls, bump
        glac = cls == GLACIER
        if glac.any():
            z[glac] = self._glacier(u[glac], v[glac], self._waves["glacier"].grid(dxs, dys)[glac])
        wat = cls == WATER
        if wat.any():
            z[wat] = self._waves["water"].grid(dxs, dys)[wat]
        mel = cls == MELANGE
        if mel.any():
            rows, cols = np.nonzero(mel)
            d = _segments_distance(xs[cols], ys[rows], self.terminus_xy[:, 0], self.terminus_xy[:, 1])
            if which == "strip":
                zm = self.wedge(d) + self._waves["rough"].grid(dxs, dys)[mel]
                if bergs:
                    self.bergs.paint(xs, ys, bump)
                    tall = np.zeros(shape)
                    self.tall.paint(xs, ys, tall)
                    zm = np.maximum(zm + bump[mel], tall[mel])
                    bump = np.where(mel, np.maximum(bump, tall), 0.0)
            else:
                p = self.pars["mosaic_melange"]
                zm = (
                    p["z_far_m"]
                    + (p["z0_m"] - p["z_far_m"]) * np.exp(-d / p["lambda_m"])
                    + self._waves["rough_mosaic"].grid(dxs, dys)[mel]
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
        noise = _rng(self.spec.seed, "strip-noise", *key).standard_normal(shape, np.float32)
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
        uni = _rng(self.spec.seed, "mosaic-noise", *key).random((2, *z.shape), np.float32)
        tri = uni[0]
        tri += uni[1]
        tri -= 1.0
        tri *= self.spec.mosaic_noise_m * math.sqrt(6.0)
        z += tri
        return self._quantize(z)


def _interp_matrix(n: int, knots: np.ndarray) -> np.ndarray:
    """(n, len(knots)) matrix of linear-interpolation weights from ``knots`` to ``0..n-1``."""
    t = np.arange(n, dtype=float)
    k = np.clip(np.searchsorted(knots, t, "right") - 1, 0, len(knots) - 2)
    f = (t - knots[k]) / (knots[k + 1] - knots[k])
    w = np.zeros((n, len(knots)))
    w[np.arange(n), k] = 1.0 - f
    w[np.arange(n), k + 1] = f
    return w


# --------------------------------------------------------------------------------------------
# statistics accumulated while the strip is written (truth that depends on valid pixels)
# --------------------------------------------------------------------------------------------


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


# --------------------------------------------------------------------------------------------
# construction
# --------------------------------------------------------------------------------------------


def _lat_polynomial(rho_lo: float, rho_hi: float, crs: str = CRS) -> np.ndarray:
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


def _sample_in_melange(
    rng: np.random.Generator, radii: np.ndarray, region: dict, margin_u: float, margin_v: float
) -> tuple[np.ndarray, np.ndarray]:
    """Rejection-sample one (u, v) position (m) per radius, keeping the feature in the mélange.

    ``margin_u`` (m) is kept clear seaward of the terminus, ``margin_v`` (m) from the shores.
    """
    radii = np.asarray(radii, float)
    out_u = np.full(radii.size, np.nan)
    out_v = np.full(radii.size, np.nan)
    todo = np.arange(radii.size)
    for _ in range(200):
        if todo.size == 0:
            return out_u, out_v
        rr = radii[todo]
        u = rng.uniform(region["u_lo"], region["u_hi"], todo.size)
        v = rng.uniform(-region["half"], region["half"], todo.size)
        ok = (
            (u - rr - margin_u >= region["ut"](v))
            & (u + rr < region["front"](v))
            & (np.abs(v) + rr + margin_v < region["w"](u))
        )
        out_u[todo[ok]] = u[ok]
        out_v[todo[ok]] = v[ok]
        todo = todo[~ok]
    raise MelangeError("could not place features in the mélange")  # pragma: no cover


def make_scene(spec: SceneSpec) -> Scene:
    """Build a scene (geometries, analytic surfaces, truth) from its spec; cheap (< 1 s).

    Parameters
    ----------
    spec : SceneSpec
        The scene definition.

    Returns
    -------
    Scene
        Everything :func:`melange_cli.synthetic.write_strips.write_scene` needs to write the files.
    """
    sp = spec.params
    seed = spec.seed
    frame = FjordFrame(
        *HEMISPHERES[spec.hemisphere][1], math.radians(spec.fjord_angle_deg),
        spec.curvature_per_km / 1000.0
    )
    r_par = _rng(seed, "parameters")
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
    half = 0.5 * sp.fjord_width_m
    shore = {
        "half_width_m": half,
        "mod": 0.03,
        "wavelength_m": 0.9 * sp.melange_length_m + 700,
        "phase": float(r_par.uniform(0, 2 * np.pi)),
    }
    w_max = half * (1 + shore["mod"])
    tan_obl = math.tan(math.radians(spec.terminus_obliquity_deg))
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

    # ---- terminus (true + two other dates), 7 vertices spanning beyond the shores
    v_t = np.linspace(-(w_max + 40.0), w_max + 40.0, 7)

    def terminus_u(shift: float, bow_m: float) -> np.ndarray:
        return shift + tan_obl * v_t + bow_m * (1.0 - (v_t / v_t[-1]) ** 2)

    def to_line(uu: np.ndarray) -> np.ndarray:
        x, y = frame.to_xy(uu, v_t)
        return np.round(np.column_stack([x, y]), 2)

    tu = terminus_u(0.0, bow)
    terminus_xy = to_line(tu)
    terminus_uv = np.column_stack(frame.to_uv(terminus_xy[:, 0], terminus_xy[:, 1]))
    acq = _parse_time(spec.acquisition)
    date = acq.strftime("%Y-%m-%d")
    termini = [
        (date, LineString(terminus_xy)),
        (
            (acq - timedelta(days=61)).strftime("%Y-%m-%d"),
            LineString(to_line(terminus_u(disp_before, 0.7 * bow))),
        ),
        (
            (acq + timedelta(days=61)).strftime("%Y-%m-%d"),
            LineString(to_line(terminus_u(-disp_after, 1.3 * bow))),
        ),
    ]

    # ---- fjord polygon and strip footprint (fjord coordinates)
    u_poly_lo = -sp.glacier_reach_m
    u_poly_hi = front["u_m"] + sp.open_water_m
    inset = 25.0
    uu = np.linspace(u_poly_lo, u_poly_hi, int((u_poly_hi - u_poly_lo) / 50.0) + 1)
    wpar = shore

    def half_width(u):
        return wpar["half_width_m"] * (
            1 + wpar["mod"] * np.sin(2 * np.pi * u / wpar["wavelength_m"] + wpar["phase"])
        )

    wv = half_width(uu) - inset
    ring_u = np.concatenate([uu, uu[::-1]])
    ring_v = np.concatenate([wv, -wv[::-1]])
    fx, fy = frame.to_xy(ring_u, ring_v)
    fjord = Polygon(np.round(np.column_stack([fx, fy]), 2))
    fp = {
        "u_min_m": u_poly_lo - 100.0,
        "u_max_m": u_poly_hi + 60.0,
        "v_max_m": w_max + sp.rock_band_m,
        "cut_m": list(sp.cut_m),
    }
    lc, hc = sp.cut_m
    if hc > sp.rock_band_m - 60.0:
        raise MelangeError("footprint cut reaches the fjord")  # pragma: no cover
    # footprint boundary (counter-clockwise in u, v), densified for curved fjords
    n_side = 200
    side_u = np.linspace(fp["u_min_m"], fp["u_max_m"] - lc, n_side)
    top_u = np.linspace(fp["u_max_m"], fp["u_min_m"], n_side)
    bu = np.concatenate([side_u, [fp["u_max_m"]], top_u, [fp["u_min_m"]]])
    bv = np.concatenate(
        [
            np.full(n_side, -fp["v_max_m"]),
            [-fp["v_max_m"] + hc],
            np.full(n_side, fp["v_max_m"]),
            [-fp["v_max_m"]],
        ]
    )
    bx, by = frame.to_xy(bu, bv)
    footprint = Polygon(np.column_stack([bx, by]))

    # ---- rock segments on both walls
    r_seg = _rng(seed, "rock-segments")
    n_pos = (sp.segment_count + 1) // 2
    segs: list[tuple[str, LineString]] = []
    seg_ranges = {
        +1: (fp["u_min_m"] + 150.0, fp["u_max_m"] - 150.0),
        -1: (fp["u_min_m"] + 150.0, fp["u_max_m"] - lc - 150.0),
    }
    k = 0
    for side, count in ((+1, n_pos), (-1, sp.segment_count - n_pos)):
        lo, hi = seg_ranges[side]
        slot = (hi - lo) / count
        for j in range(count):
            length = min(float(r_seg.uniform(*sp.segment_length_m)), slot - 60.0)
            start = lo + j * slot + float(r_seg.uniform(0.0, slot - length))
            su = np.linspace(start, start + length, 3)
            dist = float(r_seg.uniform(*sp.segment_shore_distance_m))
            sv = side * (half_width(su) + dist + r_seg.uniform(-10.0, 10.0, 3))
            sx, sy = frame.to_xy(su, sv)
            k += 1
            segs.append((f"seg{k}", LineString(np.column_stack([sx, sy]))))
    seg_union = shapely.union_all([s for _, s in segs])

    # ---- helpers for mélange sampling
    u_ut = terminus_uv[:, 0]
    v_ut = terminus_uv[:, 1]

    def ut_fn(v):
        return np.interp(v, v_ut, u_ut)

    def front_fn(v):
        return front["u_m"] + front["amp_m"] * np.sin(2 * np.pi * v / front["wavelength_m"] + front["phase"])

    region = {
        "u_lo": float(u_ut.min()),
        "u_hi": front["u_m"] + front["amp_m"],
        "half": w_max,
        "ut": ut_fn,
        "front": front_fn,
        "w": half_width,
    }

    def blobs_from_uv(kind, u, v, a, b, angle, height, p2=None):
        x, y = frame.to_xy(u, v)
        return Blobs(
            kind,
            np.asarray(x),
            np.asarray(y),
            np.asarray(a, float),
            np.asarray(b, float),
            np.asarray(angle, float),
            np.asarray(height, float),
            np.zeros(len(u)) if p2 is None else np.asarray(p2, float),
        )

    # ---- tall icebergs (non-overlapping, >= 400 m from the terminus)
    n_tall = spec.tall_iceberg_count if spec.tall_iceberg_count is not None else sp.tall_iceberg_count
    r_tall = _rng(seed, "tall-icebergs")
    ta = r_tall.uniform(25.0, 100.0, 200)
    tu_, tv_ = _sample_in_melange(r_tall, ta, region, 400.0, 30.0)
    keep: list[int] = []
    txy = np.column_stack(frame.to_xy(tu_, tv_))
    for i in range(200):
        if len(keep) == n_tall:
            break
        if all(np.hypot(*(txy[i] - txy[j])) > ta[i] + ta[j] + 60.0 for j in keep):
            keep.append(i)
    if len(keep) < n_tall:
        raise MelangeError("could not place the tall icebergs")  # pragma: no cover
    kk = np.array(keep, int)
    tall = blobs_from_uv(
        "tall",
        tu_[kk],
        tv_[kk],
        ta[kk],
        ta[kk] / r_tall.uniform(1.0, 1.5, kk.size),
        r_tall.uniform(0, np.pi, kk.size),
        r_tall.uniform(40.0, 60.0, kk.size),
    )

    # ---- small bergs: enough area that their union covers berg_fraction of the mélange
    r_berg = _rng(seed, "bergs")
    melange_area = sp.fjord_width_m * (front["u_m"] - bow)
    target = -melange_area * math.log(1.0 - spec.berg_fraction) if spec.berg_fraction > 0 else 0
    lo_r, hi_r = sp.berg_radius_m
    mean_area = math.pi * (hi_r**2 - lo_r**2) / (2.0 * math.log(hi_r / lo_r)) / 1.3
    n_berg = int(target / mean_area * 1.15) + 1 if target > 0 else 0
    ba = np.exp(r_berg.uniform(math.log(lo_r), math.log(hi_r), n_berg))
    bb = ba / r_berg.uniform(1.0, 1.6, n_berg)
    b_u, b_v = _sample_in_melange(r_berg, ba, region, 0.0, 0.0)
    ang = r_berg.uniform(0, np.pi, n_berg)
    bh = r_berg.uniform(2.0, 15.0, n_berg)
    cum = np.cumsum(np.pi * ba * bb)
    m = int(np.searchsorted(cum, target)) + 1 if n_berg else 0
    bergs = blobs_from_uv("berg", np.asarray(b_u)[:m], np.asarray(b_v)[:m], ba[:m], bb[:m], ang[:m], bh[:m])

    # ---- nodata holes: irregular blobs inside the footprint, clear of the rock segments,
    #      the tall icebergs and the first 250 m of mélange
    r_hole = _rng(seed, "holes")
    foot_area = footprint.area
    target_h = spec.hole_fraction * foot_area
    term_line = termini[0][1]
    shrunk = footprint
    hx, hy, hr = [], [], []
    area_h = 0.0
    tries = 0
    while area_h < target_h and tries < 20000:
        tries += 1
        rad = float(r_hole.uniform(*sp.hole_radius_m))
        reach = 1.4 * rad
        hu = float(r_hole.uniform(fp["u_min_m"], fp["u_max_m"]))
        hv = float(r_hole.uniform(-fp["v_max_m"], fp["v_max_m"]))
        px, py = (float(c) for c in frame.to_xy(hu, hv))
        pt = Point(px, py)
        if not shrunk.contains(pt) or shrunk.exterior.distance(pt) < reach:
            continue
        if seg_union.distance(pt) < reach + 40.0 or term_line.distance(pt) < reach + 250.0:
            continue
        if np.any(np.hypot(tall.x - px, tall.y - py) < reach + tall.a + 20.0):
            continue
        if hx and np.any(np.hypot(np.array(hx) - px, np.array(hy) - py) < reach + 1.4 * np.array(hr)):
            continue
        hx.append(px)
        hy.append(py)
        hr.append(rad)
        area_h += math.pi * rad**2 * (1.0 + 0.25**2 / 2 + 0.15**2 / 2)
    nh = len(hx)
    holes = Blobs(
        "hole",
        np.array(hx),
        np.array(hy),
        np.array(hr),
        np.array(hr),
        r_hole.uniform(0, np.pi, nh),
        np.zeros(nh),
        r_hole.uniform(0, 2 * np.pi, nh),
    )

    # ---- rasters: strip grid (footprint bbox), mosaic grid, geoid grids
    res = spec.strip_resolution_m
    strip_grid = RasterGrid.around(footprint.bounds, res)
    mres = spec.mosaic_res
    sb = strip_grid.bounds
    if sp.mosaic_tile_m:
        cx, cy = 0.5 * (sb[0] + sb[2]), 0.5 * (sb[1] + sb[3])
        half_t = 0.5 * sp.mosaic_tile_m
        left = round((cx - half_t) / 1000.0) * 1000.0
        bottom = round((cy - half_t) / 1000.0) * 1000.0
        n_px = int(round(sp.mosaic_tile_m / mres))
        mosaic_grid = RasterGrid(left, bottom + sp.mosaic_tile_m, mres, n_px, n_px)
    else:
        mm = sp.mosaic_margin_m
        mosaic_grid = RasterGrid.around((sb[0] - mm, sb[1] - mm, sb[2] + mm, sb[3] + mm), mres)
    mb = mosaic_grid.bounds
    if not (
        mb[0] <= sb[0] - 1000 and mb[1] <= sb[1] - 1000 and mb[2] >= sb[2] + 1000 and mb[3] >= sb[3] + 1000
    ):
        raise MelangeError("the mosaic does not cover the strip with a 1 km margin")
    # the lat(rho) polynomial over the mosaic (and geoid grids) with a margin
    corners = np.array([[mb[0], mb[1]], [mb[0], mb[3]], [mb[2], mb[1]], [mb[2], mb[3]]])
    rho_c = np.hypot(corners[:, 0], corners[:, 1])
    lat_poly = _lat_polynomial(rho_c.min() - 10000.0, rho_c.max() + 10000.0, spec.crs)
    geoid_xy_grid = RasterGrid.around((mb[0] - 1000, mb[1] - 1000, mb[2] + 1000, mb[3] + 1000), 500.0)

    # ---- tide: hourly samples over +-3 days, M2 + S2 + K1 scaled to the wanted range
    r_tide = _rng(seed, "tide")
    t_start = (acq - timedelta(days=3)).replace(minute=0, second=0, microsecond=0)
    t_end = acq + timedelta(days=3)
    if t_end.minute or t_end.second or t_end.microsecond:
        t_end = t_end.replace(minute=0, second=0, microsecond=0) + timedelta(hours=1)
    n_hours = int(round((t_end - t_start).total_seconds() / 3600.0)) + 1
    epochs = t_start.timestamp() + 3600.0 * np.arange(n_hours)
    hours = (epochs - acq.timestamp()) / 3600.0
    # phases are redrawn until the tide at the acquisition is >= 20 % of the range from 0
    for _ in range(1000):
        phases = {name: float(r_tide.uniform(0.0, 360.0)) for name in _TIDE_CONSTITUENTS}
        raw = sum(
            a * np.cos(np.radians(s * hours + phases[name])) for name, (s, a) in _TIDE_CONSTITUENTS.items()
        )
        at_acq = sum(a * math.cos(math.radians(phases[name])) for name, (_, a) in _TIDE_CONSTITUENTS.items())
        if abs(at_acq) >= 0.2 * float(raw.max() - raw.min()):
            break
    scale = spec.tide_range_m / float(raw.max() - raw.min()) if raw.max() > raw.min() else 0.0
    tide_m = np.round(raw * scale, 3) + 0.0
    tide_truth = float(np.interp(acq.timestamp(), epochs, tide_m))

    # ---- plane waves: rock relief, glacier texture, roughness, water waves
    r_w = _rng(seed, "waves")
    n_rough = 12
    waves = {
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

    # ---- seaward point (mélange midpoint on the centreline)
    sx, sy = frame.to_xy(float(ut_fn(0.0)) + 0.5 * (front["u_m"] - bow), 0.0)
    seaward = (round(float(sx), 1), round(float(sy), 1))

    # u range of the fjord / glacier in the plane (beyond it: rock); avoid the ring of arcs
    u_lim = [-30000.0, 60000.0]
    if frame.curvature != 0.0:
        ring = 0.9 * math.pi / abs(frame.curvature)
        u_lim = [max(u_lim[0], -ring), min(u_lim[1], ring)]

    pars = {
        "offset_m": offset,
        "wedge": {"z0_m": z0, "z_far_m": z_far, "lambda_m": lam, "lambda_drawn_m": lam_drawn},
        "shore": shore,
        "front": front,
        "glacier": glacier,
        "rock": rock,
        "geoid": geoid,
        "footprint": fp,
        "mosaic_melange": mosaic_melange,
        "u_limits_m": u_lim,
        "terminus": {
            "bow_m": bow,
            "obliquity_deg": spec.terminus_obliquity_deg,
            "displacement_before_m": disp_before,
            "displacement_after_m": -disp_after,
        },
    }
    scene = Scene(
        spec=spec,
        frame=frame,
        pars=pars,
        terminus_uv=terminus_uv,
        terminus_xy=terminus_xy,
        termini=termini,
        fjord=fjord,
        footprint=footprint,
        rock_segments=segs,
        seaward_xy=seaward,
        bergs=bergs,
        tall=tall,
        holes=holes,
        strip_grid=strip_grid,
        mosaic_grid=mosaic_grid,
        geoid_lonlat_grid=LonLatGrid(0, 0, 0.02, 0, 0),
        geoid_xy_grid=geoid_xy_grid,
        tide_epoch_s=epochs,
        tide_m=tide_m,
        truth={},
        _waves=waves,
        _lat_poly=lat_poly,
    )
    # geoid reference at the terminus (rounded) and its lon/lat grid over the mosaic
    lon_t, lat_t = scene.lonlat(np.array(frame.x0), np.array(frame.y0))
    geoid["lon_ref"] = round(float(lon_t), 2)
    geoid["lat_ref"] = round(float(lat_t), 2)
    ex = np.linspace(mb[0], mb[2], 65)
    ey = np.linspace(mb[1], mb[3], 65)
    edge_x = np.concatenate([ex, ex, np.full(65, mb[0]), np.full(65, mb[2])])
    edge_y = np.concatenate([np.full(65, mb[1]), np.full(65, mb[3]), ey, ey])
    elon, elat = scene.lonlat(edge_x, edge_y)
    cell, margin = 0.02, 4
    lon_min = math.floor(elon.min() / cell) * cell - margin * cell
    lat_max = math.ceil(elat.max() / cell) * cell + margin * cell
    nlon = int(round((math.ceil(elon.max() / cell) * cell + margin * cell - lon_min) / cell))
    nlat = int(round((lat_max - (math.floor(elat.min() / cell) * cell - margin * cell)) / cell))
    scene.geoid_lonlat_grid = LonLatGrid(round(lon_min, 6), round(lat_max, 6), cell, nlon, nlat)
    gvals = scene.geoid_xy_values()
    if gvals.min() < 30.0 or gvals.max() > 50.0:
        raise MelangeError("geoid outside 30-50 m")  # pragma: no cover

    scene.truth = _truth(scene, acq, tide_truth, phases, scale)
    return scene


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


def _truth(scene: Scene, acq: datetime, tide_truth: float, phases: dict, scale: float) -> dict:
    """The analytic part of truth.json (write_scene adds the pixel statistics)."""
    spec = scene.spec
    w = scene.pars["wedge"]
    d_prof = np.array([0.0, 25.0, 50.0, 100.0, 200.0, 500.0, 1000.0, 2000.0])
    errs = geoid_bilinear_errors(scene)
    tall = scene.tall
    return {
        "crs": scene.crs,
        "acquisition_time": _iso(acq),
        "terminus_date": scene.termini[0][0],
        "strip_file": scene.strip_file,
        "mosaic_file": scene.mosaic_file,
        "strip_resolution_m": spec.strip_resolution_m,
        "mosaic_resolution_m": spec.mosaic_res,
        "offset_m": scene.pars["offset_m"],
        "tide_m": tide_truth,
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
                    "amplitude_m": a * scale,
                    "phase_deg_at_acquisition": phases[name],
                }
                for name, (s, a) in _TIDE_CONSTITUENTS.items()
            },
            "truth_rule": "np.interp(acquisition epoch s, sample epoch s, tide_m) of tide.csv",
        },
        "fjord": {
            "width_m": spec.params.fjord_width_m,
            "angle_deg": spec.fjord_angle_deg,
            "curvature_per_km": spec.curvature_per_km,
            "melange_length_m": scene.pars["front"]["u_m"] - scene.pars["terminus"]["bow_m"],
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
