"""What defines a synthetic strip scene: its spec, the sizes' dimensions and the constants of the CRS.

No geometry and no draws here, only the definition that :func:`melange_cli.synthetic.strips.make_scene`
turns into a scene, the parsing of its times and the seeding of its random streams.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import asdict, dataclass
from datetime import UTC, datetime

import numpy as np

from ..errors import MelangeError

CRS = "EPSG:3413"
NODATA = -9999.0
HELHEIM_TERMINUS_XY = (311000.0, -2578000.0)  # EPSG:3413 m, centre of the true terminus
PINE_ISLAND_TERMINUS_XY = (-1614000.0, -285000.0)  # EPSG:3031 m, ~75.0°S 100.0°W
HEMISPHERES = {"north": ("EPSG:3413", HELHEIM_TERMINUS_XY),
               "south": ("EPSG:3031", PINE_ISLAND_TERMINUS_XY)}  # CRS, terminus centre (m)

ICEBERG_MIN_M = 30.0  # m, freeboards above this are icebergs (docs/design.md)
MAX_WEDGE_DROP_200M = 0.25  # m, the wedge drops less than this in the first 200 m
SEA_LEVEL_BIN_M = 0.25  # m, histogram bin of the sea-level check (paper §3.3)

# tidal constituents: name -> (speed in degrees per hour, relative amplitude)
TIDE_CONSTITUENTS = {"M2": (28.9841042, 0.50), "S2": (30.0, 0.18), "K1": (15.0410686, 0.08)}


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
        Margin of the mosaic around the strip bounding box (small size; default 1000 m).
    mosaic_tile_m : float or None
        Side of the square mosaic tile (large size), None (default) to use the margin.
    strip_block : int
        Tile size (pixels) of the strip GeoTIFF (default 256).
    mosaic_block : int
        Tile size (pixels) of the mosaic GeoTIFF (default 256).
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
    mosaic_margin_m: float = 1000.0
    mosaic_tile_m: float | None = None
    strip_block: int = 256
    mosaic_block: int = 256


# Each dimension once, with its value for each size: name -> (small, large). The other
# dimensions (mosaic margin, tile blocks) are SizeParams' defaults, the same for both.
_SIZE_DIMENSIONS = {
    "fjord_width_m": (1200.0, 4000.0),
    "melange_length_m": (2600.0, 15000.0),
    "open_water_m": (300.0, 1500.0),
    "glacier_reach_m": (800.0, 1000.0),
    "rock_band_m": (290.0, 700.0),
    "segment_count": (5, 6),
    "segment_length_m": ((450.0, 900.0), (900.0, 1500.0)),
    "segment_shore_distance_m": ((100.0, 200.0), (120.0, 380.0)),
    "tall_iceberg_count": (6, 20),
    "berg_radius_m": ((6.0, 30.0), (6.0, 40.0)),
    "hole_radius_m": ((20.0, 70.0), (40.0, 180.0)),
    "cut_m": ((700.0, 180.0), (3000.0, 450.0)),
    "mosaic_tile_m": (None, 50000.0),
    "mosaic_block": (256, 512),
}
SIZES: dict[str, SizeParams] = {
    size: SizeParams(**{name: values[i] for name, values in _SIZE_DIMENSIONS.items()})
    for i, size in enumerate(("small", "large"))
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
        parse_time(self.acquisition)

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


def parse_time(text: str) -> datetime:
    """Parse a UTC ISO 8601 time (``...Z`` or with an offset) into an aware datetime."""
    try:
        t = datetime.fromisoformat(text.replace("Z", "+00:00"))
    except ValueError as exc:
        raise MelangeError(f"acquisition must be ISO 8601 UTC, got {text!r}") from exc
    if t.tzinfo is None:
        t = t.replace(tzinfo=UTC)
    return t.astimezone(UTC)


def iso_utc(t: datetime) -> str:
    """Format an aware datetime as ``YYYY-MM-DDTHH:MM:SSZ``."""
    return t.astimezone(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def component_rng(seed: int, name: str, *extra: int) -> np.random.Generator:
    """An independent, reproducible random stream for one component of the scene."""
    return np.random.default_rng([int(seed), zlib.crc32(name.encode()), *map(int, extra)])
