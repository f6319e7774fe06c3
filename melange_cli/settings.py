"""One declaration per setting: name, section, type, unit, bounds, default, choices and help.

Everything else is derived from :data:`SETTINGS`: the click options (``cli/options.py``), the
validation of a terminus config's tables and ``melange check-config`` (``config.py``), the
defaults of the options dataclasses (``pipeline/``) and ``docs/settings.md``
(:func:`settings_markdown`). A message names a setting by its config key and its flag
(:attr:`Setting.label`), so a catalog configured in TOML and a command typed by hand read the
same words. This module imports nothing from the package but :mod:`melange_cli.errors`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from .errors import MelangeError


@dataclass(frozen=True)
class Bound:
    """The interval an input must lie in where it enters (an option, a config key, a file).

    Wider than the plausible ranges of the physical constants: it refuses nonsense (a wrong
    unit, a typo, 1e308), not unusual values. ``warn_above`` marks values that are accepted
    but worth a warning.
    """

    what: str
    low: float
    high: float
    unit: str = ""
    low_open: bool = False
    warn_above: float | None = None
    why: str = ""

    def interval(self) -> str:
        """The interval as text, e.g. ``[0, 100] m`` or ``(0, 1]``."""
        text = f"{'(' if self.low_open else '['}{self.low:g}, {self.high:g}]"
        return f"{text} {self.unit}" if self.unit else text

    def help(self) -> str:
        """The accepted range for an option's --help."""
        warn = f", warning above {self.warn_above:g}" if self.warn_above is not None else ""
        return f"accepted: {self.interval()}{warn}"

    def check(self, name: str, value) -> float:
        """``value`` as float; MelangeError naming ``name`` if not finite or outside the bound."""
        subject = f"{name} must" if name else "must"
        if isinstance(value, bool):
            raise MelangeError(f"{subject} be a number ({self.what}), got {value!r}")
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise MelangeError(f"{subject} be a number ({self.what}), got {value!r}") from None
        if not math.isfinite(v):
            raise MelangeError(f"{subject} be a finite number ({self.what}), got {v}")
        unit = f" {self.unit}" if self.unit else ""
        why = f"; {self.why}" if self.why else ""
        too_low = v <= self.low if self.low_open else v < self.low
        if too_low or v > self.high:
            op, limit = (">" if self.low_open else ">=", self.low) if too_low else ("<=", self.high)
            raise MelangeError(f"{subject} be {op} {limit:g}{unit} ({self.what}, accepted: "
                               f"{self.interval()}{why}), got {v:g}")
        return v

    def warning(self, name: str, value: float) -> str | None:
        """A warning text when ``value`` is accepted but above ``warn_above``."""
        if self.warn_above is not None and value > self.warn_above:
            return (f"{name} {value:g} {self.unit} is above {self.warn_above:g} {self.unit}: "
                    f"{self.why or 'unusual'}").replace("  ", " ")
        return None


KINDS = ("float", "int", "choice", "bool", "range", "crs", "bits")


@dataclass(frozen=True)
class Setting:
    """One setting of the strip pipeline.

    ``name`` is the field of the options dataclass and the click parameter; ``section`` the
    terminus config's table (``""``: a top-level key, or an option only where ``in_config`` is
    false). ``kind`` is one of :data:`KINDS`; ``range`` is a ``[LOW, HIGH]`` pair checked
    against ``bound``; ``crs`` a coordinate reference system (``EPSG:3031``) that pyproj
    knows. ``flag`` is the command-line spelling (None: config only).
    """

    name: str
    section: str
    kind: str
    default: Any
    help: str
    unit: str = ""
    bound: Bound | None = None
    choices: tuple[str, ...] = ()
    minimum: int | None = None
    flag: str | None = ""
    in_config: bool = True
    default_text: str = ""

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"{self.name}: unknown kind {self.kind!r}")
        if self.flag == "":
            object.__setattr__(self, "flag", "--" + self.name.replace("_", "-"))

    @property
    def key(self) -> str:
        """The config key: ``section.name`` (or ``name`` at the top level)."""
        return f"{self.section}.{self.name}" if self.section else self.name

    @property
    def label(self) -> str:
        """How messages name it: flag and config key, e.g. ``--dx (profile.dx)``."""
        if not self.in_config:
            return self.flag or self.name
        return f"{self.flag} ({self.key})" if self.flag else self.key

    def accepted(self) -> str:
        """What values are accepted, as text."""
        if self.kind == "choice":
            return "one of " + ", ".join(self.choices)
        if self.kind == "bool":
            return "true or false"
        if self.kind == "int":
            return f"an integer >= {self.minimum}"
        if self.kind == "crs":
            return "a CRS pyproj knows (EPSG:xxxx)"
        if self.kind == "bits":
            return "a list of bit numbers 0-7 (empty: none)"
        text = self.bound.help() if self.bound else ""
        return f"[LOW, HIGH], each {text}" if self.kind == "range" else text

    def default_repr(self) -> str:
        """The default as the docs and --help show it."""
        if self.default_text:
            return self.default_text
        if self.default is None:
            return "none"
        if isinstance(self.default, tuple):
            return ",".join(str(v) for v in self.default) if self.kind == "bits" else " ".join(
                f"{v:g}" for v in self.default)
        if isinstance(self.default, bool):
            return str(self.default).lower()
        return f"{self.default:g}" if isinstance(self.default, float) else str(self.default)

    def check(self, value, name: str | None = None):
        """``value`` checked (a number, choice, flag or pair), as the setting's type.

        Raises MelangeError naming the setting (``name``, default :attr:`label`). Values above
        the bound's ``warn_above`` are accepted with a logged warning.
        """
        name = self.label if name is None else name
        subject = f"{name} must" if name else "must"
        if self.kind == "bool":
            if not isinstance(value, bool):
                raise MelangeError(f"{subject} be true or false, got {value!r}")
            return value
        if self.kind == "choice":
            if value not in self.choices:
                raise MelangeError(f"{subject} be one of {', '.join(self.choices)}, got {value!r}")
            return value
        if self.kind == "int":
            if not (isinstance(value, int) and not isinstance(value, bool)
                    and value >= self.minimum):
                raise MelangeError(f"{subject} be an integer >= {self.minimum}, got {value!r}")
            return value
        if self.kind == "crs":
            return parse_crs(subject, value)
        if self.kind == "bits":
            return _bits(subject, value)
        if self.kind == "range":
            if not (isinstance(value, list | tuple) and len(value) == 2):
                raise MelangeError(f"{subject} be [LOW, HIGH], got {value!r}")
            lo, hi = (self._number(f"{name} {which}".strip(), v)
                      for which, v in zip(("low", "high"), value, strict=True))
            if lo > hi:
                raise MelangeError(f"{name + ': ' if name else ''}low {lo:g} is above high {hi:g}")
            return (lo, hi)
        return self._number(name, value)

    def _number(self, name: str, value) -> float:
        if not (isinstance(value, int | float) and not isinstance(value, bool)):
            raise MelangeError(f"{name + ' ' if name else ''}must be a number"
                               f"{' (' + self.unit + ')' if self.unit else ''}, got {value!r}")
        v = self.bound.check(name, value)
        note = self.bound.warning(name or self.label, v)
        if note:
            import logging

            logging.getLogger("melange_cli").warning("%s", note)
        return v


def _bits(subject: str, value) -> tuple[int, ...]:
    """Bit numbers 0-7 from a list or a comma-separated text (``"0,2"``; ``""`` none)."""
    if isinstance(value, str):
        parts = [p.strip() for p in value.split(",") if p.strip()]
        if not all(p.isdigit() for p in parts):
            raise MelangeError(f"{subject} be bit numbers 0-7 separated by commas, got {value!r}")
        value = [int(p) for p in parts]
    if not (isinstance(value, list | tuple) and all(
            isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= 7 for v in value)):
        raise MelangeError(f"{subject} be a list of bit numbers 0-7, got {value!r}")
    return tuple(sorted(set(value)))


def parse_crs(subject: str, value) -> str:
    """``value`` as ``EPSG:xxxx`` (as given where it has no EPSG code); MelangeError if pyproj
    does not know it."""
    if not (isinstance(value, str) and value.strip()):
        raise MelangeError(f"{subject} be a CRS such as \"EPSG:3031\", got {value!r}")
    from pyproj import CRS
    from pyproj.exceptions import CRSError

    text = value.strip()
    try:
        crs = CRS.from_user_input(int(text) if text.isdigit() else text)
    except CRSError:
        raise MelangeError(f"{subject} be a CRS pyproj knows (EPSG:xxxx), got {value!r}") from None
    epsg = crs.to_epsg()
    return f"EPSG:{epsg}" if epsg is not None else text


_ICEBERG = 30.0  # m, freeboards above this are icebergs, not melange (paper §1.1, §1.6)


def _physics(name: str, what: str, unit: str, default, bound: Bound, help: str) -> list[Setting]:
    """A central value and its plausible range."""
    value, low, high = default
    return [Setting(name, "physics", "float", value, f"{what.capitalize()} ({unit}). {help}",
                    unit, bound),
            Setting(f"{name}_range", "physics", "range", (low, high),
                    f"Plausible range of {what} ({unit}); a central value outside the default "
                    "range widens it.", unit, bound, flag=f"--{name.replace('_', '-')}-range")]


_RHO_I = Bound("ice density", 800.0, 1000.0, "kg/m3",
               why="ice must also stay below sea-water density")
_RHO_W = Bound("sea-water density", 1000.0, 1100.0, "kg/m3")
_PHI0 = Bound("packing density", 0.0, 1.0, low_open=True)

_ALL: list[Setting] = [
    # ------------------------------------------------------------------ inputs given as numbers
    Setting("z0", "", "float", None, "Freeboard Z0 (m) instead of a record.", "m",
            Bound("freeboard Z0", 0.0, 100.0, "m", warn_above=_ICEBERG,
                  why="thicker than any melange measured (freeboards above 30 m are icebergs)"),
            in_config=False),
    Setting("h0", "", "float", None, "Thickness H0 (m) instead of a record.", "m",
            Bound("thickness H0", 0.0, 1000.0, "m", warn_above=300.0,
                  why="thicker than any melange measured"), in_config=False),
    Setting("geoid_height", "", "float", None, "Constant geoid height N (m).", "m",
            Bound("geoid height", -120.0, 120.0, "m")),
    Setting("tide_height", "", "float", None, "Constant tide (m).", "m",
            Bound("tide", -10.0, 10.0, "m")),
    Setting("crs", "", "crs", None,
            "The pipeline CRS: the one fjord, terminus, rock and seaward point are measured in "
            "(metres).", default_text="EPSG:3413 for a source north of 60°N, EPSG:3031 south "
            "of 60°S (from its footprint)"),
    Setting("seaward_crs", "", "crs", None,
            "CRS of the --seaward point: EPSG:4326 takes LON,LAT in degrees (in a config: "
            "seaward = {lon = LON, lat = LAT}).", default_text="metres of the pipeline CRS",
            in_config=False),
    Setting("bitmask_bits", "", "bits", (0, 2),
            "Bits of a SETSM strip's *_bitmask.tif that mark bad data and are dropped (PGC: "
            "bit 0 edge, bit 1 water, bit 2 cloud); water is kept by default, the fjord's water "
            "and mélange being the measurement."),
    Setting("http_retries", "", "int", 4,
            "Retries of a remote read (one HTTP range request of a strip, bitmask, mosaic or "
            "geoid given as a URL) after a 429/5xx answer, a reset connection, a short body or "
            "a stall; waits double from 0.5 s (with jitter, at most 20 s) or follow the "
            "server's Retry-After (at most 120 s).", minimum=0),
    Setting("http_timeout", "", "float", 30.0,
            "Seconds without a byte after which a remote read is stalled and tried again (an "
            "attempt also ends below 16 KiB/s on average).", "s",
            Bound("HTTP stall timeout", 0.0, 600.0, "s", low_open=True)),
    Setting("radius", "", "float", 10_000.0,
            "termini init: how far along the water from the point the fjord is followed (m).",
            "m", Bound("fjord search radius", 500.0, 200_000.0, "m"), in_config=False),
    Setting("cell", "", "float", None,
            "termini init: cell size the fjord is found on (m).", "m",
            Bound("fjord search cell", 1.0, 500.0, "m"), in_config=False,
            default_text="the mosaic's pixel, at least 10 m"),
    # ------------------------------------------------------------------ register
    Setting("stat", "register", "choice", "mean",
            "Statistic of mosaic − strip along the rock segments.", choices=("mean", "median")),
    Setting("min_samples", "register", "int", 30,
            "Fewest valid samples a rock segment needs to count.", minimum=1),
    Setting("sea_level", "register", "bool", False,
            "Register on sea level: the offset puts the fjord's open-water mode at 0 m (for a "
            "source without a mosaic; with one only where the rock registration fails).",
            flag="--sea-level-offset"),
    Setting("coregister", "register", "choice", None,
            "Also co-register horizontally on the rock (Nuth & Kääb 2011, iterated).",
            choices=("nuth-kaab",)),
    Setting("rock_max_slope", "register", "float", 20.0,
            "With rock auto: steepest mosaic slope counted as stable terrain (degrees).",
            "degrees", Bound("stable-terrain slope limit", 0.0, 90.0, "degrees", low_open=True)),
    Setting("rock_band", "register", "range", (100.0, 1000.0),
            "With rock auto: the band outside the fjord polygon searched for stable terrain "
            "(m from the polygon).", "m",
            Bound("distance of the stable-terrain band from the fjord", 0.0, 20_000.0, "m"),
            flag=None),
    Setting("wall_tolerance", "register", "float", 1.0,
            "Flag the strip when the rock offsets on the fjord's two walls differ by more than "
            "this (m; horizontal misregistration).", "m",
            Bound("wall disagreement tolerance", 0.0, 100.0, "m")),
    Setting("shift_tolerance", "register", "float", 2.0,
            "Flag the strip when the fitted horizontal shift exceeds this (m; one ArcticDEM "
            "pixel).", "m", Bound("horizontal shift tolerance", 0.0, 1000.0, "m"), flag=None),
    # ------------------------------------------------------------------ profile
    Setting("dx", "profile", "float", 50.0, "Distance bin width (m).", "m",
            Bound("distance bin width", 1.0, 1000.0, "m")),
    Setting("dz", "profile", "float", 1.0, "Elevation bin width (m).", "m",
            Bound("elevation bin width", 0.01, 5.0, "m")),
    Setting("iceberg_max", "profile", "float", _ICEBERG,
            "Elevations above this (m) are icebergs and dropped.", "m",
            Bound("iceberg cut-off", 1.0, 100.0, "m")),
    Setting("z0_within", "profile", "float", None,
            "Z0 window: distance from the terminus (m).", "m",
            Bound("Z0 window", 1.0, 20_000.0, "m"),
            default_text="200 for rasters and profile tables, 1000 for point clouds"),
    Setting("z0_stat", "profile", "choice", None,
            "max: max of Z(x) within the Z0 window (DEM strips, paper §3.3); mean: mean of all "
            "points within it (TLS, §1.1).", choices=("max", "mean"),
            default_text="max for rasters and profile tables, mean for point clouds"),
    Setting("min_count", "profile", "int", 5, "Fewest points a distance bin needs to have a mode.",
            minimum=1),
    Setting("mode", "profile", "choice", "kde",
            "Most common elevation of each distance bin: kde (a parabola through the peak of the "
            "Gaussian-smoothed column, sub-bin), parabola (through the fullest bin and its "
            "neighbours) or binned (the fullest bin's centre, the paper's rule; off by up to "
            "dz/2).", choices=("kde", "parabola", "binned")),
    Setting("detect_terminus", "profile", "choice", None,
            "Also find the terminus from the ice cliff and compare it with the line chosen from "
            "the terminus lines: check keeps the chosen line, use profiles from the detected one.",
            choices=("check", "use")),
    Setting("terminus_tolerance", "profile", "float", 200.0,
            "Flag (terminus_flag) where the detected and chosen lines lie further apart than "
            "this on average (m).", "m",
            Bound("terminus disagreement tolerance", 0.0, 20_000.0, "m")),
    # ------------------------------------------------------------------ physics
    *_physics("rho_i", "ice density", "kg/m3", (910.0, 870.0, 920.0), _RHO_I,
              "Paper §1.3, §1.6; ice stays below sea water."),
    *_physics("rho_w", "sea-water density", "kg/m3", (1028.0, 1020.0, 1029.0), _RHO_W,
              "Paper §1.3, §1.6."),
    *_physics("phi0", "packing density at the terminus", "1", (0.9, 0.64, 1.0), _PHI0,
              "Paper §1.6, in (0, 1]."),
    Setting("z0_error", "physics", "float", 1.06,
            "Vertical accuracy of Z0 (m; registered ArcticDEM, paper §3.3).", "m",
            Bound("Z0 error", 0.0, 10.0, "m")),
    Setting("method", "physics", "choice", "interval",
            "interval: worst case at the input extremes (the paper's); montecarlo: 2.5–97.5 "
            "percentiles with triangular input distributions.", choices=("interval", "montecarlo")),
    # ------------------------------------------------------------------ classify
    Setting("window_days", "classify", "float", 60.0,
            "Full window (days) centred on each acquisition for the terminus state (paper §3.3: "
            "two months).", "days", Bound("classification window", 1.0, 3650.0, "days"),
            flag="--state-window"),
    Setting("tolerance_m", "classify", "float", 0.0,
            "Steps at or below this (m) count as no motion.", "m",
            Bound("position tolerance", 0.0, 10_000.0, "m"), flag="--state-tolerance"),
    Setting("min_samples", "classify", "int", 3,
            "Fewest terminus positions in the window for a state.", minimum=2, flag=None),
    Setting("rule", "classify", "choice", "monotonic",
            "Terminus state: monotonic (every step in the window one way, the paper's) or net "
            "(the sign of the last minus the first position).", choices=("monotonic", "net"),
            flag="--state-rule"),
]

SETTINGS: dict[str, Setting] = {s.key: s for s in _ALL}
SECTIONS: tuple[str, ...] = ("register", "profile", "physics", "classify")
# The accepted interval of every bounded setting, by name (a range shares its value's bound).
BOUNDS: dict[str, Bound] = {s.name: s.bound for s in _ALL if s.bound and s.kind != "range"}


def setting(key: str) -> Setting:
    """The setting of config key ``key`` (``profile.dx``, ``tide_height``)."""
    return SETTINGS[key]


def default(key: str):
    """The default of config key ``key``."""
    return SETTINGS[key].default


def section_settings(section: str) -> dict[str, Setting]:
    """The settings of a config table, by name."""
    return {s.name: s for s in _ALL if s.section == section}


def settings_markdown() -> str:
    """``docs/settings.md``: every setting with its key, flag, type, unit, default and range."""
    lines = ["# Settings", "",
             "Generated from `melange_cli/settings.py` by `python -m melange_cli.settings` "
             "(a test fails when this file is stale). Each setting is a key of a terminus config "
             "(`config/termini/TEMPLATE.toml.example`; a key in a table is `table.key`) and, "
             "where it has one, a flag of the commands that take it; a message names both.", ""]
    for section in ("", *SECTIONS):
        rows = [s for s in _ALL if s.section == section]
        title = f"[{section}]" if section else "Top-level keys, and numbers given on the command line"
        lines += [f"## {title}",
                  "", "| key | flag | type | unit | default | accepted | meaning |",
                  "|---|---|---|---|---|---|---|"]
        for s in rows:
            key = f"`{s.key}`" if s.in_config else "(option only)"
            flag = f"`{s.flag}`" if s.flag else "(config only)"
            lines.append(f"| {key} | {flag} | {s.kind} | {s.unit or '—'} | {s.default_repr()} | "
                         f"{s.accepted().replace('|', '/')} | {s.help} |")
        lines.append("")
    return "\n".join(lines)


if __name__ == "__main__":
    print(settings_markdown(), end="")
