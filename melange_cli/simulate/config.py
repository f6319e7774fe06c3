"""Run configuration of ``melange simulate`` (TOML), with the paper's Table 1 as defaults.

Every physical and numerical value of the model is a key here; an unknown key, a wrong type or an
unphysical value is a :class:`~melange_cli.errors.MelangeError` raised before any step runs.

Sections and keys (units in brackets)::

    [run]        name, seed
    [particles]  distribution ("paper" | "half" | "powerlaw" | "custom"), sizes [m], ratios,
                 exponent, a_min [m], n_classes, count, initial_thickness [m], initial_packing,
                 density [kg/m3], shape ("sphere" | "cube" | "box"), clump_per_edge, random_orientation
    [geometry]   width [m], length [m], walls ("straight" | "rugged"), bulge_size [m],
                 bulge_thickness [m], bulge_spacing [m], floor_depth [m], fjord_length [m],
                 bulge_clearance [m]
    [contact]    youngs_modulus [Pa], poisson_ratio, friction_particle, friction_wall, damping_ratio,
                 local_damping, regime ("stiff" | "soft")
    [water]      density [kg/m3], gravity [m/s2], buoyancy ("surrogate" | "exact"),
                 buoyancy_interval [s], drag_coefficient
    [protocol]   batches, deposit ("rise" | "drop"), deposit_height [m], batch_time_max [s],
                 batch_time_min [s],
                 settle_time_max [s], settle_speed [m/s], settle_damping_time [s],
                 deposit_friction, terminus_velocity [m/day], duration_days [d], speedup,
                 speedup_scales_drag
    [numerics]   dt [s], dt_safe_fraction, skin [m], check_every, max_overlap_fraction,
                 overlap_check, max_speed [m/s], hertz_reference_speed [m/s], guard_every, threads
    [output]     sample_days [d], settle_sample_s [s], snapshot_days [d], force_every,
                 steady_window [d, d]
"""

from __future__ import annotations

import copy
import math
import tomllib
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np

from ..errors import MelangeError

PAPER_SIZES = (35.4, 50.0, 70.7, 100.0, 141.4)
PAPER_RATIOS = (8190, 2045, 510, 125, 30)


@dataclass
class RunSection:
    name: str = "melange"
    seed: int = 1


@dataclass
class ParticlesSection:
    distribution: str = "paper"
    sizes: list = field(default_factory=lambda: list(PAPER_SIZES))
    ratios: list = field(default_factory=lambda: list(PAPER_RATIOS))
    exponent: float = 4.0  # counts per class ~ a^-exponent (4: the paper's ratio of ~4 per sqrt2)
    a_min: float = 35.4
    n_classes: int = 5
    count: int = 0  # total number of icebergs; > 0 overrides initial_thickness
    initial_thickness: float = 378.0  # m; sets the count (at initial_packing) when count = 0
    initial_packing: float = 0.89  # paper: 10,900 icebergs <-> H_ini = 378 m in 3 km x 1 km
    density: float = 910.0
    shape: str = "sphere"
    clump_per_edge: int = 2
    random_orientation: bool = True


@dataclass
class GeometrySection:
    width: float = 1000.0
    length: float = 3000.0
    walls: str = "straight"
    bulge_size: float = 60.0
    bulge_thickness: float = 20.0
    bulge_spacing: float = 150.0
    floor_depth: float = 800.0
    fjord_length: float = 0.0  # m; side-wall (bulge) extent in x, 0 = 4 x length
    # m; bulges closer than this to the terminus are dropped; at least the largest contact diameter
    # (the default, 0), so that no iceberg is crushed between the terminus and a bulge face
    bulge_clearance: float = 0.0


@dataclass
class ContactSection:
    youngs_modulus: float = 2.6e6
    poisson_ratio: float = 0.3
    friction_particle: float = 1.0
    friction_wall: float = 0.3
    damping_ratio: float = 0.7
    local_damping: float = 0.0  # PFC-style non-viscous damping of every body's force, 0 = off
    # "stiff": overlaps stay shallow, a pile predicted to overlap beyond numerics.max_overlap_fraction in
    # its force chains is refused; "soft": Table 1's soft contacts, overlaps of up to about a radius
    # expected and reported (protocol.overlap_check)
    regime: str = "stiff"


@dataclass
class WaterSection:
    density: float = 1028.0
    gravity: float = 9.81
    buoyancy: str = "surrogate"
    buoyancy_interval: float = 5.0
    drag_coefficient: float = 0.5


@dataclass
class ProtocolSection:
    batches: int = 3
    deposit: str = "rise"  # "rise": from a depth below the pile; "drop": from a height above it
    deposit_height: float = 10.0  # m; gap between the pile (or sea level) and the batch
    batch_time_min: float = 60.0
    batch_time_max: float = 600.0
    settle_time_max: float = 3000.0
    settle_speed: float = 0.02
    settle_damping_time: float = 2.0  # s; extra damping m v / tau while depositing
    # iceberg-iceberg friction while depositing and settling (a denser initial pile, as DEM deposits
    # are compacted); contact.friction_particle is restored for the push. < 0: friction_particle
    deposit_friction: float = -1.0
    terminus_velocity: float = 43.2
    duration_days: float = 16.0
    speedup: float = 1.0
    # true: the horizontal drag is divided by speedup while pushing (the pushed plug feels the drag of
    # the real, slower flow, but so does the heap's free spreading); false: the real drag at every speed
    speedup_scales_drag: bool = False


@dataclass
class NumericsSection:
    dt: float = 0.1
    dt_safe_fraction: float = 0.2
    skin: float = 0.0  # m; 0 = 0.25 x smallest contact radius
    check_every: int = 1
    max_overlap_fraction: float = 0.8
    overlap_check: bool = True  # refuse a pile whose predicted force-chain overlap exceeds the guard
    max_speed: float = 50.0
    hertz_reference_speed: float = 1.0
    guard_every: int = 50
    threads: int = 0  # 0 = every core the process may use; 1 for runs that share the cores


@dataclass
class OutputSection:
    sample_days: float = 0.1
    settle_sample_s: float = 60.0
    snapshot_days: float = 1.0
    force_every: int = 10
    steady_window: list = field(default_factory=lambda: [5.0, 15.0])


@dataclass
class SimConfig:
    """The whole run configuration; ``SimConfig()`` is the paper's thick-melange straight-wall run."""

    run: RunSection = field(default_factory=RunSection)
    particles: ParticlesSection = field(default_factory=ParticlesSection)
    geometry: GeometrySection = field(default_factory=GeometrySection)
    contact: ContactSection = field(default_factory=ContactSection)
    water: WaterSection = field(default_factory=WaterSection)
    protocol: ProtocolSection = field(default_factory=ProtocolSection)
    numerics: NumericsSection = field(default_factory=NumericsSection)
    output: OutputSection = field(default_factory=OutputSection)

    def to_dict(self) -> dict:
        """Plain nested dict (TOML/JSON-serialisable)."""
        return asdict(self)

    def to_toml(self) -> str:
        """The full configuration as TOML text (every key, defaults included)."""
        lines = []
        for sec, vals in self.to_dict().items():
            lines.append(f"[{sec}]")
            for k, v in vals.items():
                lines.append(f"{k} = {_toml_value(v)}")
            lines.append("")
        return "\n".join(lines)

    # ----------------------------------------------------------------- derived quantities
    def size_classes(self) -> tuple[np.ndarray, np.ndarray]:
        """Side lengths (m) and relative class frequencies of the size distribution."""
        p = self.particles
        if p.distribution == "paper":
            return np.array(PAPER_SIZES), np.array(PAPER_RATIOS, float)
        if p.distribution == "half":
            return np.array(PAPER_SIZES) / 2.0, np.array(PAPER_RATIOS, float)
        if p.distribution == "powerlaw":
            a = p.a_min * np.sqrt(2.0) ** np.arange(p.n_classes)
            return a, a ** (-p.exponent) / np.sum(a ** (-p.exponent))
        return np.asarray(p.sizes, float), np.asarray(p.ratios, float)

    def class_counts(self) -> np.ndarray:
        """Number of icebergs in each size class (largest-remainder rounding of the ratios)."""
        a, w = self.size_classes()
        w = w / w.sum()
        n = self.particles.count
        if n <= 0:
            mean_vol = float(np.sum(w * a**3))
            g = self.geometry
            n = int(
                round(
                    self.particles.initial_packing
                    * self.particles.initial_thickness
                    * g.length
                    * g.width
                    / mean_vol
                )
            )
        raw = w * n
        cnt = np.floor(raw).astype(int)
        rest = n - cnt.sum()
        if rest > 0:
            cnt[np.argsort(-(raw - cnt))[:rest]] += 1
        return cnt

    @property
    def n_particles(self) -> int:
        return int(self.class_counts().sum())

    @property
    def clear_width(self) -> float:
        """Fjord width between the walls, less the rugged bulges on both sides (m)."""
        g = self.geometry
        return g.width - (2 * g.bulge_thickness if g.walls == "rugged" else 0.0)

    @property
    def smallest_size(self) -> float:
        """Side (m) of the smallest iceberg class that has icebergs."""
        a, cnt = self.size_classes()[0], self.class_counts()
        return float(a[cnt > 0].min()) if np.any(cnt > 0) else float(a.min())

    @property
    def terminus_speed(self) -> float:
        """Imposed terminus speed including the speed-up (m/s)."""
        return self.protocol.terminus_velocity * self.protocol.speedup / 86400.0

    def nominal_inertial_number(self) -> float:
        """I = (V/L) d / sqrt(P/rho_i) with P the mean glaciostatic pressure of the initial melange."""
        a, w = self.size_classes()
        cnt = self.class_counts()
        if cnt.sum() == 0:
            return float("nan")
        d = float(np.sum(cnt * a) / cnt.sum())
        g = self.geometry
        vol = float(np.sum(cnt * a**3))
        h = vol / (self.particles.initial_packing * g.length * g.width)
        rho_i, rho_w = self.particles.density, self.water.density
        phi = self.particles.initial_packing
        p = 0.5 * rho_i * (1 - rho_i / rho_w) * self.water.gravity * phi * max(h, d)
        return self.terminus_speed / g.length * d / math.sqrt(p / rho_i)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, float):
        return repr(v)
    return str(v)


_SECTIONS = {f.name: f.type for f in fields(SimConfig)}


def from_dict(data: dict, path: str | Path | None = None) -> SimConfig:
    """Build and validate a :class:`SimConfig` from nested dicts (unknown keys are errors)."""
    cfg = SimConfig()
    for sec, vals in data.items():
        if sec not in _SECTIONS:
            raise MelangeError(f"unknown section [{sec}] (known: {', '.join(_SECTIONS)})", path)
        if not isinstance(vals, dict):
            raise MelangeError(f"[{sec}] must be a table", path)
        obj = getattr(cfg, sec)
        known = {f.name: f for f in fields(obj)}
        for k, v in vals.items():
            if k not in known:
                raise MelangeError(f"unknown key '{k}' in [{sec}] (known: {', '.join(known)})", path)
            default = getattr(obj, k)
            setattr(obj, k, _coerce(v, default, f"{sec}.{k}", path))
    validate(cfg, path)
    return cfg


def _coerce(v, default, name: str, path):
    if isinstance(default, bool):
        if not isinstance(v, bool):
            raise MelangeError(f"{name} must be true or false, got {v!r}", path)
        return v
    if isinstance(default, int):
        if (
            isinstance(v, bool)
            or not isinstance(v, int | float)
            or (isinstance(v, float) and not v.is_integer())
        ):
            raise MelangeError(f"{name} must be an integer, got {v!r}", path)
        return int(v)
    if isinstance(default, float):
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise MelangeError(f"{name} must be a number, got {v!r}", path)
        if not math.isfinite(float(v)):
            raise MelangeError(f"{name} must be finite, got {v!r}", path)
        return float(v)
    if isinstance(default, str):
        if not isinstance(v, str):
            raise MelangeError(f"{name} must be a string, got {v!r}", path)
        return v
    if isinstance(default, list):
        if not isinstance(v, list) or not all(
            isinstance(x, int | float) and not isinstance(x, bool) for x in v
        ):
            raise MelangeError(f"{name} must be a list of numbers, got {v!r}", path)
        return [float(x) for x in v]
    return v


# sections that fix the pile itself: a resumed run cannot change them
RESUME_FIXED = ("run", "particles", "geometry")


def parse_settings(items: Sequence[str], resuming: bool = False) -> dict:
    """``["protocol.duration_days=20", ...]`` -> ``{"protocol.duration_days": 20.0}``.

    A value is read as TOML (number, boolean, quoted string, array), else taken as a plain string.
    Unknown keys are left to :func:`from_dict`; ``resuming`` refuses the sections that fix the pile.
    """
    out = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        sec, dot, name = key.partition(".")
        if not sep or not dot or not sec or not name:
            raise MelangeError(f"--set {item!r}: expected SECTION.KEY=VALUE")
        if resuming and sec in RESUME_FIXED:
            raise MelangeError(f"--set {key}: [{sec}] cannot change in a resumed run (it fixes the pile)")
        try:
            out[key] = tomllib.loads(f"v = {text.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            out[key] = text.strip()
    return out


def load(path: str | Path, overrides: dict | None = None) -> SimConfig:
    """Read a run configuration TOML file (``overrides``: {"section.key": value})."""
    p = Path(path)
    if not p.exists():
        raise MelangeError("run configuration not found", p)
    try:
        data = tomllib.loads(p.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise MelangeError(f"not valid TOML: {exc}", p) from None
    return from_dict(apply_overrides(data, overrides), p)


def apply_overrides(data: dict, overrides: dict | None) -> dict:
    """A copy of the nested configuration ``data`` with ``overrides`` ({"section.key": value}) set."""
    data = copy.deepcopy(data)
    for key, val in (overrides or {}).items():
        sec, k = key.split(".")
        data.setdefault(sec, {})[k] = val
    return data


def validate(cfg: SimConfig, path=None) -> None:
    """Physical and geometric sanity checks; raises MelangeError with the numbers of the first
    problem found."""
    for problems in (_particle_problems, _geometry_problems, _contact_problems, _protocol_problems,
                     _numerics_problems, _fit_problems):  # fmt: skip
        for problem in problems(cfg):
            raise MelangeError(problem, path)


def _particle_problems(cfg: SimConfig) -> Iterator[str]:
    """[particles]: the size distribution, the contact shape, the count, the packing, the densities."""
    p, w = cfg.particles, cfg.water
    if p.distribution not in ("paper", "half", "powerlaw", "custom"):
        yield f"particles.distribution must be paper, half, powerlaw or custom, got {p.distribution!r}"
    if p.shape not in ("sphere", "cube", "box"):
        yield f"particles.shape must be 'sphere', 'cube' or 'box', got {p.shape!r}"
    if p.clump_per_edge < 2 or p.clump_per_edge > 4:
        yield f"particles.clump_per_edge must be 2, 3 or 4, got {p.clump_per_edge}"
    if p.distribution == "custom":
        if len(p.sizes) == 0 or len(p.sizes) != len(p.ratios):
            yield "particles.sizes and particles.ratios must be non-empty lists of equal length"
        if any(r < 0 for r in p.ratios) or sum(p.ratios) <= 0:
            yield "particles.ratios must be non-negative with a positive sum"
    if p.distribution == "powerlaw" and p.n_classes < 1:
        yield "particles.n_classes must be >= 1"
    a, _ = cfg.size_classes()
    if np.any(a <= 0) or p.a_min <= 0:
        yield f"iceberg sizes must be positive, got {', '.join(f'{x:g}' for x in a)} m"
    if p.count < 0 or p.initial_thickness < 0:
        yield "particles.count and particles.initial_thickness must be >= 0"
    if p.count == 0 and p.initial_thickness == 0:
        yield "set particles.count or particles.initial_thickness"
    if not 0 < p.initial_packing <= 1:
        yield f"particles.initial_packing must be in (0, 1], got {p.initial_packing}"
    if p.density <= 0 or w.density <= 0:
        yield "densities must be positive"
    if p.density >= w.density:
        yield (
            f"ice density {p.density:g} kg/m3 must be below sea-water density {w.density:g} kg/m3 "
            "(icebergs would sink)"
        )


def _geometry_problems(cfg: SimConfig) -> Iterator[str]:
    """[geometry]: positive extents, the walls, the bulges, room for the largest iceberg."""
    g = cfg.geometry
    a, _ = cfg.size_classes()
    for name in ("width", "length", "floor_depth", "bulge_size", "bulge_thickness", "bulge_spacing"):
        if getattr(g, name) <= 0:
            yield f"geometry.{name} must be positive, got {getattr(g, name)}"
    if g.walls not in ("straight", "rugged"):
        yield f"geometry.walls must be 'straight' or 'rugged', got {g.walls!r}"
    if g.bulge_clearance < 0:
        yield f"geometry.bulge_clearance must be >= 0, got {g.bulge_clearance:g}"
    if g.bulge_size >= g.bulge_spacing:
        yield f"geometry.bulge_size {g.bulge_size:g} m must be below bulge_spacing {g.bulge_spacing:g} m"
    amax = float(a.max())
    clear = cfg.clear_width
    if clear <= amax * math.sqrt(3):
        yield (
            f"fjord width {g.width:g} m (clear width {clear:g} m) is narrower than the largest iceberg "
            f"({amax:g} m, diagonal {amax * math.sqrt(3):.1f} m)"
        )
    if g.length <= 2 * amax:
        yield f"geometry.length {g.length:g} m is too short for icebergs of {amax:g} m"


def _contact_problems(cfg: SimConfig) -> Iterator[str]:
    """[contact] and [water]: the contact law's and the water's values."""
    c, w = cfg.contact, cfg.water
    if c.youngs_modulus <= 0:
        yield "contact.youngs_modulus must be positive"
    if not 0 <= c.poisson_ratio < 0.5:
        yield f"contact.poisson_ratio must be in [0, 0.5), got {c.poisson_ratio}"
    if c.friction_particle < 0 or c.friction_wall < 0:
        yield "friction coefficients must be >= 0"
    if c.regime not in ("stiff", "soft"):
        yield f"contact.regime must be 'stiff' or 'soft', got {c.regime!r}"
    if not 0 <= c.damping_ratio < 1:
        yield f"contact.damping_ratio must be in [0, 1), got {c.damping_ratio}"
    if w.gravity <= 0:
        yield "water.gravity must be positive"
    if w.buoyancy not in ("surrogate", "exact"):
        yield f"water.buoyancy must be 'surrogate' or 'exact', got {w.buoyancy!r}"
    if w.buoyancy_interval <= 0:
        yield "water.buoyancy_interval must be positive"
    if w.drag_coefficient < 0:
        yield "water.drag_coefficient must be >= 0"


def _protocol_problems(cfg: SimConfig) -> Iterator[str]:
    """[protocol]: batches, the deposit, the push, the settling."""
    pr = cfg.protocol
    if pr.batches < 1:
        yield "protocol.batches must be >= 1"
    if pr.deposit not in ("rise", "drop"):
        yield f"protocol.deposit must be 'rise' or 'drop', got {pr.deposit!r}"
    if pr.terminus_velocity < 0 or pr.duration_days < 0:
        yield "protocol.terminus_velocity and duration_days must be >= 0"
    if pr.speedup <= 0:
        yield f"protocol.speedup must be positive, got {pr.speedup}"
    if pr.deposit_friction < 0 and pr.deposit_friction != -1.0:
        yield (f"protocol.deposit_friction must be >= 0 (or -1: contact.friction_particle), got "
               f"{pr.deposit_friction}")
    if pr.settle_speed <= 0 or pr.batch_time_max <= 0 or pr.settle_time_max < 0:
        yield "protocol settle times and speed must be positive"


def _numerics_problems(cfg: SimConfig) -> Iterator[str]:
    """[numerics] and [output]: the time step, the neighbour list, the guards, the cadences."""
    nu, o = cfg.numerics, cfg.output
    if nu.dt <= 0:
        yield f"numerics.dt must be positive, got {nu.dt}"
    if not 0 < nu.dt_safe_fraction <= 1:
        yield "numerics.dt_safe_fraction must be in (0, 1]"
    if nu.skin < 0 or nu.check_every < 1 or nu.guard_every < 1:
        yield "numerics.skin >= 0, check_every >= 1 and guard_every >= 1 are required"
    if not 0 <= cfg.contact.local_damping < 1:
        yield "contact.local_damping must be in [0, 1)"
    if not 0 < nu.max_overlap_fraction <= 2:
        yield "numerics.max_overlap_fraction must be in (0, 2]"
    if o.sample_days <= 0 or o.snapshot_days <= 0 or o.force_every < 1 or o.settle_sample_s <= 0:
        yield "output cadences must be positive"
    if len(o.steady_window) != 2 or o.steady_window[0] >= o.steady_window[1]:
        yield "output.steady_window must be [start, end] in days with start < end"


def _fit_problems(cfg: SimConfig) -> Iterator[str]:
    """Whether the icebergs fit: the settled thickness at the initial packing against the depth
    available above the floor."""
    p, g, w = cfg.particles, cfg.geometry, cfg.water
    a, _ = cfg.size_classes()
    clear = cfg.clear_width
    cnt = cfg.class_counts()
    n = int(cnt.sum())
    if n < 1:
        yield "the configuration gives no icebergs"
    vol = float(np.sum(cnt * a**3))
    h = vol / (p.initial_packing * g.length * clear)
    draft = h * p.density / w.density
    if draft >= g.floor_depth:
        yield (
            f"{n} icebergs do not fit: they need a melange {h:.0f} m thick (draft {draft:.0f} m) in "
            f"{g.length:g} m x {clear:g} m at packing {p.initial_packing:g}, but the floor is "
            f"{g.floor_depth:g} m deep"
        )

