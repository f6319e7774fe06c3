"""Features of a strip scene: plane-wave textures, elliptical bergs, irregular nodata holes, and where
the bergs and holes are placed (rejection sampling in fjord coordinates, seeded per feature kind).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import shapely
from shapely.geometry import LineString, Point, Polygon

from ..errors import MelangeError
from .frames import FjordFrame
from .strip_spec import SceneSpec, component_rng

# area of a hole of base radius r is pi r^2 times this (its radius is r (1 + 0.25 cos 2t + 0.15 cos 3t))
HOLE_AREA_FACTOR = 1.0 + 0.25**2 / 2 + 0.15**2 / 2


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
    """Elliptical (bergs) or irregular (holes) features, in metres of the scene's CRS.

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
            return np.pi * self.a**2 * HOLE_AREA_FACTOR
        return np.pi * self.a * self.b


def sample_in_melange(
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


def blobs_at_uv(frame: FjordFrame, kind: str, u, v, a, b, angle, height, p2=None) -> Blobs:
    """Blobs of ``kind`` centred at fjord coordinates (u, v) (m); sizes in m, angles in radians."""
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


def place_tall_icebergs(spec: SceneSpec, frame: FjordFrame, region: dict) -> Blobs:
    """The tall icebergs (40-60 m freeboard): non-overlapping, >= 400 m from the terminus.

    ``region`` is the mélange as :func:`sample_in_melange` takes it.
    """
    sp = spec.params
    n_tall = spec.tall_iceberg_count if spec.tall_iceberg_count is not None else sp.tall_iceberg_count
    r_tall = component_rng(spec.seed, "tall-icebergs")
    ta = r_tall.uniform(25.0, 100.0, 200)
    tu_, tv_ = sample_in_melange(r_tall, ta, region, 400.0, 30.0)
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
    return blobs_at_uv(
        frame,
        "tall",
        tu_[kk],
        tv_[kk],
        ta[kk],
        ta[kk] / r_tall.uniform(1.0, 1.5, kk.size),
        r_tall.uniform(0, np.pi, kk.size),
        r_tall.uniform(40.0, 60.0, kk.size),
    )


def place_small_bergs(spec: SceneSpec, frame: FjordFrame, region: dict, melange_length_m: float) -> Blobs:
    """Small bergs (2-15 m): enough area that their union covers ``berg_fraction`` of the mélange.

    ``melange_length_m`` (m) is the along-fjord length of the mélange at the centreline.
    """
    sp = spec.params
    r_berg = component_rng(spec.seed, "bergs")
    melange_area = sp.fjord_width_m * melange_length_m
    target = -melange_area * math.log(1.0 - spec.berg_fraction) if spec.berg_fraction > 0 else 0
    lo_r, hi_r = sp.berg_radius_m
    mean_area = math.pi * (hi_r**2 - lo_r**2) / (2.0 * math.log(hi_r / lo_r)) / 1.3
    n_berg = int(target / mean_area * 1.15) + 1 if target > 0 else 0
    ba = np.exp(r_berg.uniform(math.log(lo_r), math.log(hi_r), n_berg))
    bb = ba / r_berg.uniform(1.0, 1.6, n_berg)
    b_u, b_v = sample_in_melange(r_berg, ba, region, 0.0, 0.0)
    ang = r_berg.uniform(0, np.pi, n_berg)
    bh = r_berg.uniform(2.0, 15.0, n_berg)
    cum = np.cumsum(np.pi * ba * bb)
    m = int(np.searchsorted(cum, target)) + 1 if n_berg else 0
    return blobs_at_uv(
        frame, "berg", np.asarray(b_u)[:m], np.asarray(b_v)[:m], ba[:m], bb[:m], ang[:m], bh[:m]
    )


def place_holes(
    spec: SceneSpec,
    frame: FjordFrame,
    footprint: Polygon,
    footprint_params: dict,
    rock_segments: list[tuple[str, LineString]],
    terminus_line: LineString,
    tall: Blobs,
) -> Blobs:
    """Nodata holes: irregular blobs inside the footprint covering ``hole_fraction`` of it, clear
    of the rock segments, the tall icebergs and the first 250 m of mélange.

    ``footprint_params`` is ``Scene.pars["footprint"]`` (its u and v extents, m).
    """
    sp = spec.params
    fp = footprint_params
    seg_union = shapely.union_all([s for _, s in rock_segments])
    r_hole = component_rng(spec.seed, "holes")
    target_h = spec.hole_fraction * footprint.area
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
        if not footprint.contains(pt) or footprint.exterior.distance(pt) < reach:
            continue
        if seg_union.distance(pt) < reach + 40.0 or terminus_line.distance(pt) < reach + 250.0:
            continue
        if np.any(np.hypot(tall.x - px, tall.y - py) < reach + tall.a + 20.0):
            continue
        if hx and np.any(np.hypot(np.array(hx) - px, np.array(hy) - py) < reach + 1.4 * np.array(hr)):
            continue
        hx.append(px)
        hy.append(py)
        hr.append(rad)
        area_h += math.pi * rad**2 * HOLE_AREA_FACTOR
    nh = len(hx)
    return Blobs(
        "hole",
        np.array(hx),
        np.array(hy),
        np.array(hr),
        np.array(hr),
        r_hole.uniform(0, np.pi, nh),
        np.zeros(nh),
        r_hole.uniform(0, 2 * np.pi, nh),
    )
