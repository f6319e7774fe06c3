"""Physical constants with their plausible ranges (paper §1.6, §3.3; docs/design.md)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

from .errors import MelangeError

G = 9.81  # m s-2


@dataclass(frozen=True)
class Ranged:
    """A central value with a plausible [low, high] range."""

    value: float
    low: float
    high: float

    def as_dict(self) -> dict:
        return asdict(self)


RHO_I = Ranged(910.0, 870.0, 920.0)  # kg m-3, iceberg density
RHO_W = Ranged(1028.0, 1020.0, 1029.0)  # kg m-3, sea-water density
PHI0 = Ranged(0.9, 0.64, 1.0)  # melange packing density at the terminus
Z0_ERROR_M = 1.06  # m, registered ArcticDEM strip vertical accuracy (paper §3.3)
ICEBERG_MAX_M = 30.0  # m, freeboards above this are icebergs, not melange
SEA_LEVEL_BIN_M = 0.25  # m, histogram bin for the sea-level check


def check_finite(name: str, value: float, *, positive: bool = False) -> float:
    """Return ``value`` as float, raising MelangeError if it is NaN/Inf (or not > 0)."""
    value = float(value)
    if not math.isfinite(value):
        raise MelangeError(f"{name} must be a finite number, got {value}")
    if positive and value <= 0:
        raise MelangeError(f"{name} must be positive, got {value}")
    return value


def check_ranged(name: str, r: Ranged, *, positive: bool = True) -> Ranged:
    """Validate that low <= value <= high, all finite (and positive)."""
    v = check_finite(name, r.value, positive=positive)
    lo = check_finite(f"{name} low", r.low, positive=positive)
    hi = check_finite(f"{name} high", r.high, positive=positive)
    if not lo <= v <= hi:
        raise MelangeError(f"{name} range [{lo}, {hi}] does not contain its value {v}")
    return Ranged(v, lo, hi)


# --------------------------------------------------------------------------- terminus configs
@dataclass(frozen=True)
class TerminusConfig:
    """One terminus: where its inputs are and how its strips are processed.

    Paths are absolute (resolved against the config file's folder). See
    ``config/termini/TEMPLATE.toml`` for every key and its meaning.
    """

    id: str
    name: str
    region: str
    fjord: str
    seaward: tuple[float, float]
    rock: str
    mosaic: tuple[str, ...]
    terminus: str
    geoid: str | None = None
    geoid_height: float | None = None
    tide: str | None = None
    tide_height: float | None = None
    terminus_where: str | None = None
    strips: str | None = None  # default folder of strips for `melange catalog`
    positions: str | None = None  # CSV time,position_m (positive = advance)
    positions_lines: str | None = None  # dated terminus lines, converted along ``flowline``
    flowline: str | None = None
    register: dict = field(default_factory=dict)  # stat, min_samples
    profile: dict = field(default_factory=dict)  # dx, dz, iceberg_max, z0_within, z0_stat, min_count
    physics: dict = field(default_factory=dict)  # rho_i, rho_i_range, rho_w, rho_w_range, phi0, …
    classify: dict = field(default_factory=dict)  # window_days, tolerance_m, min_samples
    source: str = ""

    def as_dict(self) -> dict:
        return asdict(self)


_TOP = {"id", "name", "region", "fjord", "seaward", "rock", "mosaic", "terminus", "geoid",
        "geoid_height", "tide", "tide_height", "terminus_where", "positions", "positions_lines",
        "flowline", "strips", "register", "profile", "physics", "classify"}
_SECTIONS = {
    "register": {"stat": str, "min_samples": int},
    "profile": {"dx": float, "dz": float, "iceberg_max": float, "z0_within": float,
                "z0_stat": str, "min_count": int},
    "physics": {"rho_i": float, "rho_i_range": list, "rho_w": float, "rho_w_range": list,
                "phi0": float, "phi0_range": list, "z0_error": float, "method": str},
    "classify": {"window_days": float, "tolerance_m": "nonneg", "min_samples": int,
                 "rule": str},
}
_PATHS = ("fjord", "rock", "terminus", "geoid", "tide", "positions", "positions_lines", "flowline",
          "strips")


def terminus_config_from_dict(doc: dict, base_dir, source: str = "") -> TerminusConfig:
    """Validate a parsed terminus TOML; raise one MelangeError listing every problem."""
    from pathlib import Path

    problems: list[str] = []
    base = Path(base_dir)
    for key in sorted(set(doc) - _TOP):
        problems.append(f"unknown key {key!r}")
    for key in ("id", "fjord", "seaward", "rock", "mosaic", "terminus"):
        if key not in doc:
            problems.append(f"missing required key {key!r}")
    if ("geoid" in doc) == ("geoid_height" in doc):
        problems.append("give exactly one of 'geoid' (grid file) or 'geoid_height' (m)")
    if ("tide" in doc) == ("tide_height" in doc):
        problems.append("give exactly one of 'tide' (CSV) or 'tide_height' (m)")
    if "positions_lines" in doc and "flowline" not in doc:
        problems.append("'positions_lines' needs a 'flowline' to measure positions along")

    def resolve(p):
        q = Path(p)
        return str(q if q.is_absolute() else (base / q).resolve())

    paths = {}
    for key in _PATHS:
        if key in doc:
            if not isinstance(doc[key], str):
                problems.append(f"{key!r} must be a path string")
                continue
            paths[key] = resolve(doc[key])
            if not Path(paths[key]).exists():
                problems.append(f"{key} file not found: {paths[key]}")
    mosaics = doc.get("mosaic", [])
    mosaics = [mosaics] if isinstance(mosaics, str) else mosaics
    if not isinstance(mosaics, list) or not all(isinstance(m, str) for m in mosaics):
        problems.append("'mosaic' must be a path or a list of paths")
        mosaics = []
    mosaics = [resolve(m) for m in mosaics]
    for m in mosaics:
        if not Path(m).exists():
            problems.append(f"mosaic file not found: {m}")
    seaward = doc.get("seaward")
    if seaward is not None and not (
        isinstance(seaward, list) and len(seaward) == 2
        and all(isinstance(v, int | float) and math.isfinite(v) for v in seaward)
    ):
        problems.append("'seaward' must be [X, Y] in EPSG:3413 metres")
        seaward = None
    for key in ("geoid_height", "tide_height"):
        if key in doc and not isinstance(doc[key], int | float):
            problems.append(f"{key!r} must be a number (m)")
    for section, allowed in _SECTIONS.items():
        sec = doc.get(section, {})
        if not isinstance(sec, dict):
            problems.append(f"[{section}] must be a table")
            continue
        for key, value in sec.items():
            if key not in allowed:
                problems.append(f"unknown key {key!r} in [{section}]")
            elif allowed[key] == "nonneg" and not (isinstance(value, int | float) and value >= 0):
                problems.append(f"[{section}] {key} must be a number >= 0, got {value!r}")
            elif allowed[key] is float and not (isinstance(value, int | float) and value > 0):
                problems.append(f"[{section}] {key} must be a positive number, got {value!r}")
            elif allowed[key] is int and not (isinstance(value, int) and value > 0):
                problems.append(f"[{section}] {key} must be a positive integer, got {value!r}")
            elif allowed[key] is list and not (isinstance(value, list) and len(value) == 2):
                problems.append(f"[{section}] {key} must be [LOW, HIGH], got {value!r}")
            elif allowed[key] is str and not isinstance(value, str):
                problems.append(f"[{section}] {key} must be a string, got {value!r}")
    if problems:
        raise MelangeError("; ".join(problems), source or None)
    return TerminusConfig(
        id=str(doc["id"]), name=str(doc.get("name", doc["id"])), region=str(doc.get("region", "")),
        fjord=paths["fjord"], seaward=(float(seaward[0]), float(seaward[1])), rock=paths["rock"],
        mosaic=tuple(mosaics), terminus=paths["terminus"], geoid=paths.get("geoid"),
        geoid_height=doc.get("geoid_height"), tide=paths.get("tide"),
        tide_height=doc.get("tide_height"), terminus_where=doc.get("terminus_where"),
        strips=paths.get("strips"), positions=paths.get("positions"),
        positions_lines=paths.get("positions_lines"),
        flowline=paths.get("flowline"), register=dict(doc.get("register", {})),
        profile=dict(doc.get("profile", {})), physics=dict(doc.get("physics", {})),
        classify=dict(doc.get("classify", {})), source=source)
