"""Synthetic terrestrial-laser-scanner (TLS) scans and ICESat-2 tracks with known truth (no I/O).

A straight fjord at Helheim Glacier in EPSG:3413, built in local coordinates ``u`` (m, along the
fjord axis, seaward positive, 0 at the terminus centre) and ``v`` (m, across it), rotated by
``fjord_angle_deg``. Surfaces (heights above sea level, m):

* mélange seaward of the (oblique, straight) terminus out to ``melange_length_m``: a freeboard
  wedge ``Z(d) = z_far + (z0 - z_far) exp(-d / decay)``, ``d`` the distance (m) to the terminus
  segment inside the fjord, plus a roughness of sines (std ~``roughness_m``);
* icebergs: flat-topped discs, tall ones (32-70 m, above the 30 m cut-off) and small ones
  (2-8 m above the mélange, always below 30 m);
* open water beyond the mélange (few returns: 95 % drop out), the glacier (a 70 m cliff) and
  bedrock walls rising from the shores, with smooth relief.

The scanner stands on the north wall a few hundred metres above the fjord. Each return is a ray
at a random azimuth within the field of view and a range drawn for uniform angular sampling
over a plane ``H`` below the scanner (density per area ∝ H / (r² + H²)^(3/2), so far more points
near the scanner); returns behind icebergs are shadowed (a ray blocked by a berg's flat top).
Height noise grows with range, ``noise_m + noise_per_km_m · r / 1 km``.

What the file holds (ellipsoidal, like a GNSS-referenced scan): floating surfaces
``h = s + N + tide(t)``, land ``h = topo + N``, minus the scan's vertical error ``offset_m``
(so that offset = mosaic − scan on rock). N(x, y) is planar in EPSG:3413 (bilinear geoid grids
reproduce it exactly) and the tide a sum of sines. The truth (:class:`TruthAccumulator`) is what
the paper's TLS rule measures: the mean of the noiseless sea-level heights of the returned
points inside the fjord, seaward, within ``z0_within_m`` of the terminus and at most 30 m.

Only :mod:`melange_cli.synthetic.write_tls` writes files.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

CRS = "EPSG:3413"
SCAN_CRS = "EPSG:32624"  # UTM 24N, what a scanner's GNSS often records at Helheim
HELHEIM_TERMINUS_XY = (311000.0, -2578000.0)  # EPSG:3413 m
ICEBERG_MAX_M = 30.0

ROCK, GLACIER, MELANGE, BERG, WATER, NONE = 0, 1, 2, 3, 4, 5
CLASS_NAMES = {ROCK: "rock", GLACIER: "glacier", MELANGE: "melange", BERG: "iceberg",
               WATER: "water"}

_TIDE = ((28.9841042, 0.50, 0.3), (30.0, 0.18, 1.1), (15.0410686, 0.08, 2.0))  # deg/h, m, rad


@dataclass
class TLSSpec:
    """Parameters of a synthetic scan (lengths m, heights m, angles degrees, times UTC)."""

    seed: int = 0
    n_points: int = 200_000  # rays fired; shadowed rays and water drop-outs return nothing
    time: str = "2019-11-30T12:00:00Z"  # start of the scan
    duration_s: float = 600.0
    z0_m: float = 15.0  # mélange freeboard at the terminus
    z_far_m: float = 4.0
    decay_m: float = 6000.0
    roughness_m: float = 0.3
    noise_m: float = 0.02
    noise_per_km_m: float = 0.03
    max_range_m: float = 6000.0
    min_range_m: float = 80.0
    fov_deg: float = 170.0
    fjord_width_m: float = 4000.0
    fjord_angle_deg: float = 30.0
    obliquity_deg: float = 10.0
    melange_length_m: float = 9000.0
    n_tall_bergs: int = 30
    n_small_bergs: int = 60
    scanner_u_m: float = 1500.0
    scanner_setback_m: float = 350.0  # from the north shore
    water_return: float = 0.05
    offset_m: float = 0.0  # mosaic − scan on rock
    geoid_m: float = 49.6  # N at the terminus centre
    geoid_gradient: tuple[float, float] = (0.25, -0.15)  # dN/dx, dN/dy (m per km)
    tide_scale: float = 1.0
    z0_within_m: float = 1000.0
    origin: tuple[float, float] = HELHEIM_TERMINUS_XY

    def as_dict(self) -> dict:
        return asdict(self)


def parse_time(text: str) -> float:
    t = datetime.fromisoformat(text.replace("Z", "+00:00"))
    if t.tzinfo is None:
        t = t.replace(tzinfo=UTC)
    return t.timestamp()


def iso(ts: float) -> str:
    return datetime.fromtimestamp(ts, UTC).strftime("%Y-%m-%dT%H:%M:%S.%fZ")[:-4] + "Z"


def seasonal_series(start: str, count: int, z0_m: float, step_h: float = 6.0,
                    dip_m: float = 3.0) -> tuple[list[str], list[float]]:
    """Times and freeboards of ``count`` scans, one every ``step_h`` hours from ``start`` (UTC
    ISO 8601): Z0 is ``z0_m`` (m) at both ends and dips by ``dip_m`` (m) half-way, a half sine."""
    t0 = parse_time(start)
    times = [datetime.fromtimestamp(t0 + 3600.0 * step_h * i, UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
             for i in range(count)]
    z0s = [z0_m - dip_m * math.sin(math.pi * i / max(count - 1, 1)) for i in range(count)]
    return times, z0s


def _occlusion_kernel():
    import numba

    from ..jitcache import kernel_cache

    def kernel(pu, pv, r, z, cls, bu, bv, brad, btop, hs, su, sv, out_z, out_cls, shadow):
        # pragma: no cover - compiled
        nb = bu.size
        for i in numba.prange(pu.size):
            zi = z[i]
            ci = cls[i]
            if ci == 2:  # mélange: on a berg's top?
                for k in range(nb):
                    du = pu[i] - bu[k]
                    dv = pv[i] - bv[k]
                    if du * du + dv * dv <= brad[k] * brad[k] and btop[k] > zi:
                        zi = btop[k]
                        ci = 3
            out_z[i] = zi
            out_cls[i] = ci
            ru = (pu[i] - su) / r[i]
            rv = (pv[i] - sv) / r[i]
            blocked = False
            for k in range(nb):
                cu = bu[k] - su
                cv = bv[k] - sv
                along = cu * ru + cv * rv
                if along <= 0.0:
                    continue
                e2 = cu * cu + cv * cv - along * along
                a2 = brad[k] * brad[k]
                if e2 >= a2:
                    continue
                entry = along - math.sqrt(a2 - e2)
                if entry <= 0.0 or entry >= r[i] - 1e-6:
                    continue
                ray = hs + (zi - hs) * entry / r[i]
                if ray < btop[k]:
                    blocked = True
                    break
            shadow[i] = blocked

    with kernel_cache("synthetic_tls", Path(__file__)):
        return numba.njit(parallel=True, cache=True)(kernel)


_KERNEL = None


class TruthAccumulator:
    """Running truth of the TLS Z0 rule over the returned points (sea-level heights, m)."""

    def __init__(self, within_m: float):
        self.within_m = within_m
        self.n = 0
        self.total = 0.0
        self.n_seaward = 0
        self.n_returned = 0
        self.counts = {name: 0 for name in CLASS_NAMES.values()}

    def add(self, chunk: dict) -> None:
        sea = chunk["seaward"]
        w = sea & (chunk["d_true"] < self.within_m) & (chunk["z_sea"] <= ICEBERG_MAX_M)
        self.n += int(w.sum())
        self.total += float(chunk["z_sea"][w].sum())
        self.n_seaward += int(sea.sum())
        self.n_returned += chunk["z_sea"].size
        for code, name in CLASS_NAMES.items():
            self.counts[name] += int(np.count_nonzero(chunk["cls"] == code))

    def result(self) -> dict:
        return {"z0_m": self.total / self.n if self.n else None, "n_within_true": self.n,
                "n_seaward_true": self.n_seaward, "n_returned": self.n_returned,
                "class_counts": dict(self.counts)}


class TLSScene:
    """The analytic fjord, its icebergs and the scanner; draws returns chunk by chunk."""

    def __init__(self, spec: TLSSpec):
        self.spec = s = spec
        a = math.radians(s.fjord_angle_deg)
        self.eu = np.array([math.cos(a), math.sin(a)])
        self.ev = np.array([-math.sin(a), math.cos(a)])
        self.o = np.array(s.origin, float)
        self.hw = s.fjord_width_m / 2
        self.tan_b = math.tan(math.radians(s.obliquity_deg))
        # terminus segment inside the fjord: u = tan(b) v, |v| <= hw
        self.t0 = np.array([-self.tan_b * self.hw, -self.hw])
        self.t1 = np.array([self.tan_b * self.hw, self.hw])
        self.t_start = parse_time(s.time)
        rng = np.random.default_rng([s.seed, 7])
        self.waves = [(rng.uniform(60, 400), rng.uniform(0, 2 * np.pi), rng.uniform(0, 2 * np.pi))
                      for _ in range(6)]
        self.rock_waves = [(rng.uniform(900, 2500), rng.uniform(0, 2 * np.pi), rng.uniform(0, 2 * np.pi))
                           for _ in range(3)]
        self._make_bergs(rng)
        su = s.scanner_u_m
        sv = self.hw + s.scanner_setback_m
        self.scanner_uv = (su, sv)
        self.scanner_h = float(self.rock_height(np.array([su]), np.array([sv]))[0]) + 3.0
        target = np.array([su + 1500.0, 0.0]) - np.array([su, sv])
        self.az0 = math.atan2(target[1], target[0])

    # ----------------------------------------------------------------- frame
    def to_xy(self, u, v):
        u, v = np.asarray(u, float), np.asarray(v, float)
        return (self.o[0] + u * self.eu[0] + v * self.ev[0],
                self.o[1] + u * self.eu[1] + v * self.ev[1])

    def to_uv(self, x, y):
        dx, dy = np.asarray(x, float) - self.o[0], np.asarray(y, float) - self.o[1]
        return dx * self.eu[0] + dy * self.eu[1], dx * self.ev[0] + dy * self.ev[1]

    def terminus_u(self, v):
        return self.tan_b * np.asarray(v, float)

    def distance_to_terminus(self, u, v):
        """Exact distance (m) to the terminus segment inside the fjord (local frame)."""
        u, v = np.asarray(u, float), np.asarray(v, float)
        d = self.t1 - self.t0
        t = np.clip(((u - self.t0[0]) * d[0] + (v - self.t0[1]) * d[1]) / (d @ d), 0.0, 1.0)
        return np.hypot(u - (self.t0[0] + t * d[0]), v - (self.t0[1] + t * d[1]))

    # ----------------------------------------------------------------- surfaces
    def wedge(self, d):
        s = self.spec
        return s.z_far_m + (s.z0_m - s.z_far_m) * np.exp(-np.asarray(d, float) / s.decay_m)

    def roughness(self, u, v):
        out = np.zeros(np.shape(u))
        for lam, ang, ph in self.waves:
            k = 2 * np.pi / lam
            out += np.sin(k * (u * math.cos(ang) + v * math.sin(ang)) + ph)
        return out * (self.spec.roughness_m / math.sqrt(len(self.waves) / 2))

    def rock_height(self, u, v):
        out = 15.0 + 0.9 * (np.abs(v) - self.hw)
        for lam, ang, ph in self.rock_waves:
            k = 2 * np.pi / lam
            out = out + 4.0 * np.sin(k * (u * math.cos(ang) + v * math.sin(ang)) + ph)
        return out

    def base_surface(self, u, v):
        """(height above sea level without icebergs, class) at local (u, v)."""
        u, v = np.asarray(u, float), np.asarray(v, float)
        s = self.spec
        ut = self.terminus_u(v)
        z = np.empty(u.shape)
        cls = np.full(u.shape, WATER, np.int8)
        rock = np.abs(v) > self.hw
        glacier = ~rock & (u < ut)
        mel = ~rock & (u >= ut) & (u < s.melange_length_m)
        z[rock] = self.rock_height(u[rock], v[rock])
        cls[rock] = ROCK
        z[glacier] = 70.0 + 0.02 * (ut[glacier] - u[glacier])
        cls[glacier] = GLACIER
        d = self.distance_to_terminus(u[mel], v[mel])
        z[mel] = self.wedge(d) + self.roughness(u[mel], v[mel])
        cls[mel] = MELANGE
        water = ~rock & ~glacier & ~mel
        z[water] = 0.05 * np.sin(u[water] / 37.0)
        return z, cls

    def _make_bergs(self, rng):
        s = self.spec
        n_t, n_s = s.n_tall_bergs, s.n_small_bergs
        u = rng.uniform(60.0, min(7000.0, s.melange_length_m - 200), n_t + n_s)
        v = rng.uniform(-self.hw + 100, self.hw - 100, n_t + n_s)
        u = np.maximum(u, self.terminus_u(v) + 60.0)
        rad = np.r_[rng.uniform(25, 90, n_t), rng.uniform(10, 40, n_s)]
        d = self.distance_to_terminus(u, v)
        top = np.r_[rng.uniform(32, 70, n_t),
                    np.minimum(self.wedge(d[n_t:]) + s.roughness_m * 3 + rng.uniform(2, 8, n_s), 27.0)]
        self.bergs = {"u": u, "v": v, "radius": rad, "top": top}

    # ----------------------------------------------------------------- geoid and tide
    def geoid(self, x, y):
        """Geoid height N (m) at EPSG:3413 (x, y): a plane (exact under bilinear interpolation)."""
        s = self.spec
        gx, gy = s.geoid_gradient
        return (s.geoid_m + gx * (np.asarray(x, float) - self.o[0]) / 1000.0
                + gy * (np.asarray(y, float) - self.o[1]) / 1000.0)

    def tide(self, t):
        """Ocean tide (m) at POSIX times ``t``."""
        hours = np.asarray(t, float) / 3600.0
        out = np.zeros(np.shape(hours))
        for speed, amp, ph in _TIDE:
            out = out + amp * np.cos(np.radians(speed) * hours + ph)
        return out * self.spec.tide_scale

    @property
    def t_mean(self) -> float:
        return self.t_start + self.spec.duration_s / 2

    # ----------------------------------------------------------------- returns
    def sample(self, n: int, key: int) -> dict:
        """Fire ``n`` rays (random stream ``key``); return the points that came back.

        Returns a dict of arrays: ``x, y`` (EPSG:3413 m), ``z_ell`` (ellipsoidal height as the
        scanner records it, m), ``t`` (POSIX s), ``z_sea`` (noiseless height above sea level),
        ``cls``, ``d_true`` (m to the terminus), ``seaward`` (inside the fjord, seaward side),
        ``range`` (m).
        """
        global _KERNEL
        if _KERNEL is None:
            _KERNEL = _occlusion_kernel()
        s = self.spec
        rng = np.random.default_rng([s.seed, 11, key])
        su, sv = self.scanner_uv
        h = self.scanner_h - 10.0
        half = math.radians(s.fov_deg) / 2
        frac = rng.random(n)
        az = self.az0 - half + 2 * half * frac
        f0 = 1 - h / math.hypot(s.min_range_m, h)
        f1 = 1 - h / math.hypot(s.max_range_m, h)
        q = f0 + (f1 - f0) * rng.random(n)
        r = np.sqrt((h / (1 - q)) ** 2 - h * h)
        pu = su + r * np.cos(az)
        pv = sv + r * np.sin(az)
        inside = (pu > -6000) & (pu < 12000) & (np.abs(pv) < self.hw + 1500)
        pu, pv, r, frac = pu[inside], pv[inside], r[inside], frac[inside]
        z0, cls0 = self.base_surface(pu, pv)
        b = self.bergs
        z = np.empty_like(z0)
        cls = np.empty_like(cls0)
        shadow = np.empty(z0.size, np.bool_)
        _KERNEL(pu, pv, r, z0, cls0, b["u"], b["v"], b["radius"], b["top"], self.scanner_h, su, sv,
                z, cls, shadow)
        keep = ~shadow
        water = cls == WATER
        keep &= ~water | (rng.random(z.size) < s.water_return)
        pu, pv, r, z, cls, frac = pu[keep], pv[keep], r[keep], z[keep], cls[keep], frac[keep]
        t = self.t_start + frac * s.duration_s + rng.normal(0, 0.01, frac.size)
        x, y = self.to_xy(pu, pv)
        noise = rng.normal(0.0, 1.0, z.size) * (s.noise_m + s.noise_per_km_m * r / 1000.0)
        floating = (cls == MELANGE) | (cls == BERG) | (cls == WATER)
        z_ell = z + noise + self.geoid(x, y) + np.where(floating, self.tide(t), 0.0) - s.offset_m
        d_true = self.distance_to_terminus(pu, pv)
        seaward = (np.abs(pv) <= self.hw) & (pu >= self.terminus_u(pv)) & (pu <= 12000)
        return {"x": x, "y": y, "z_ell": z_ell, "t": t, "z_sea": z, "cls": cls, "d_true": d_true,
                "seaward": seaward, "range": r}

    def iter_chunks(self, chunk_size: int = 1_000_000, n_points: int | None = None):
        """Returns for ``n_points`` rays (default the spec's), ``chunk_size`` rays at a time."""
        n = self.spec.n_points if n_points is None else int(n_points)
        for key, start in enumerate(range(0, n, chunk_size)):
            yield self.sample(min(chunk_size, n - start), key)

    # ----------------------------------------------------------------- vectors (EPSG:3413)
    def fjord_polygon(self) -> np.ndarray:
        u = np.array([-6000.0, 12000.0, 12000.0, -6000.0, -6000.0])
        v = np.array([-self.hw, -self.hw, self.hw, self.hw, -self.hw])
        return np.column_stack(self.to_xy(u, v))

    def terminus_line(self, extend_m: float = 300.0) -> np.ndarray:
        v = np.array([-self.hw - extend_m, self.hw + extend_m])
        return np.column_stack(self.to_xy(self.terminus_u(v), v))

    def seaward_point(self) -> tuple[float, float]:
        x, y = self.to_xy(3000.0, 0.0)
        return float(x), float(y)

    def rock_segments(self) -> list[tuple[str, np.ndarray]]:
        """Lines on bedrock the scanner sees: on its own wall below it and on the far wall."""
        su = self.spec.scanner_u_m
        near_v = self.hw + 0.5 * self.spec.scanner_setback_m
        segs = [("north_wall", np.array([su + 300, su + 1500]), np.array([near_v, near_v])),
                ("north_wall_east", np.array([su + 1800, su + 3300]),
                 np.array([self.hw + 60.0, self.hw + 60.0])),
                ("south_wall", np.array([su - 1000, su + 2500]), -np.array([self.hw + 120] * 2))]
        return [(name, np.column_stack(self.to_xy(u, v))) for name, u, v in segs]

    def mosaic_extent(self, margin: float = 600.0) -> tuple[float, float, float, float]:
        """EPSG:3413 box around the rock segments for the reference mosaic."""
        xy = np.vstack([c for _, c in self.rock_segments()])
        return (xy[:, 0].min() - margin, xy[:, 1].min() - margin, xy[:, 0].max() + margin,
                xy[:, 1].max() + margin)

    def mosaic_heights(self, x, y):
        """Reference mosaic (ellipsoidal m, no tide, no scan error) at EPSG:3413 (x, y)."""
        u, v = self.to_uv(x, y)
        z, _ = self.base_surface(u, v)
        return z + self.geoid(x, y)

    def truth_base(self) -> dict:
        s = self.spec
        d = np.linspace(0, s.z0_within_m, 2001)
        return {
            "crs": CRS, "scan_crs": SCAN_CRS,
            "acquisition_time": iso(self.t_mean), "scan_start": iso(self.t_start),
            "z0_surface_m": s.z0_m,
            "z0_wedge_mean_m": float(np.mean(self.wedge(d))),
            "geoid_at_terminus_m": float(self.geoid(*self.o)),
            "tide_m": float(self.tide(self.t_mean)),
            "offset_m": s.offset_m,
            "scanner_xy": [float(v) for v in self.to_xy(*self.scanner_uv)],
            "scanner_height_m": self.scanner_h,
            "z0_rule": f"mean of points within {s.z0_within_m:g} m of the terminus, <= 30 m",
            "spec": s.as_dict(),
        }


# --------------------------------------------------------------------------- ICESat-2 tracks
ATL06_BEAM_ORDER = ("gt1l", "gt1r", "gt2l", "gt2r", "gt3l", "gt3r")


def make_atl06_tracks(scene: TLSScene, angle_deg: float = 25.0, pair_spacing_m: float = 1500.0,
                      pair_offset_m: float = 90.0, spacing_m: float = 20.0, half_length_m: float = 9000.0,
                      bad_fraction: float = 0.08, fill_fraction: float = 0.03, seed: int = 0,
                      time: str | None = None) -> dict:
    """Six ATL06-like beams crossing the scene's terminus, with their truth.

    Beam pairs ``pair_spacing_m`` apart (the real 3.3 km would put the outer pairs outside a
    4 km fjord), left/right ``pair_offset_m`` apart; ``*r`` beams strong (forward orientation).
    Segments every ``spacing_m`` along track; ``bad_fraction`` get quality 1 and a wrong height,
    ``fill_fraction`` a filled h_li. Heights: surface + N + tide (floating) + noise (3 cm strong,
    8 cm weak); the granule's ``geoid_h`` is N and ``tide_ocean`` the tide.

    Returns
    -------
    dict
        ``beams``: {name: dict of arrays (lat, lon, h_li, delta_time, quality, x_atc, geoid_h,
        tide_ocean, strength, truth arrays)}, ``truth``: Z0 of the mean rule per beam selection.
    """
    from pyproj import Transformer

    rng = np.random.default_rng([scene.spec.seed, 23, seed])
    t0 = parse_time(time) if time else scene.t_mean
    g = math.radians(angle_deg)
    eu = np.array([math.cos(g), math.sin(g)])  # along track in (u, v)
    ec = np.array([-math.sin(g), math.cos(g)])
    to_ll = Transformer.from_crs(CRS, "EPSG:4326", always_xy=True)
    s_along = np.arange(-half_length_m, half_length_m, spacing_m)
    epoch_gps = 1198800018.0
    from ..io.points import posix_to_gps

    beams = {}
    for k, name in enumerate(ATL06_BEAM_ORDER):
        pair = k // 2 - 1
        side = -0.5 if name.endswith("l") else 0.5
        c = pair * pair_spacing_m + side * pair_offset_m
        u = 1000.0 * eu[0] + s_along * eu[0] + c * ec[0]
        v = 1000.0 * eu[1] + s_along * eu[1] + c * ec[1]
        z, cls = scene.base_surface(u, v)
        b = scene.bergs
        for j in range(b["u"].size):
            on = ((u - b["u"][j]) ** 2 + (v - b["v"][j]) ** 2 <= b["radius"][j] ** 2) & (cls == MELANGE)
            z[on] = np.maximum(z[on], b["top"][j])
            cls[on] = BERG
        x, y = scene.to_xy(u, v)
        t = t0 + s_along / 7000.0
        strong = name.endswith("r")
        noise = rng.normal(0, 0.03 if strong else 0.08, z.size)
        floating = (cls == MELANGE) | (cls == BERG) | (cls == WATER)
        geoid = scene.geoid(x, y)
        tide = scene.tide(t)
        h = z + noise + geoid + np.where(floating, tide, 0.0)
        q = (rng.random(z.size) < bad_fraction).astype(np.int8)
        h = np.where(q == 1, h + rng.uniform(-20, 50, z.size), h)
        filled = rng.random(z.size) < fill_fraction
        lon, lat = to_ll.transform(x, y)
        # crossing with the terminus segment, in the local frame
        p0 = np.array([u[0], v[0]])
        dvec = np.array([u[-1] - u[0], v[-1] - v[0]])
        tv = scene.t1 - scene.t0
        den = dvec[0] * tv[1] - dvec[1] * tv[0]
        w = scene.t0 - p0
        a = (w[0] * tv[1] - w[1] * tv[0]) / den
        bpar = (w[0] * dvec[1] - w[1] * dvec[0]) / den
        x_atc = 2.7e7 + k * 1e-3 + (s_along - s_along[0])
        crossing = 2.7e7 + k * 1e-3 + a * (s_along[-1] - s_along[0]) if 0 <= bpar <= 1 else None
        seaward = (np.abs(v) <= scene.hw) & (u >= scene.terminus_u(v))
        beams[name] = {
            "lat": lat, "lon": lon, "h_li": np.where(filled, np.float32(3.4028235e38), h),
            "delta_time": posix_to_gps(t) - epoch_gps, "quality": q, "x_atc": x_atc,
            "geoid_h": geoid, "tide_ocean": tide, "strength": "strong" if strong else "weak",
            "z_sea": z, "cls": cls, "seaward": seaward, "crossing_x_atc": crossing,
            "good": (q == 0) & ~filled,
        }

    def z0_of(names, within):
        vals = []
        for n in names:
            bm = beams[n]
            if bm["crossing_x_atc"] is None:
                continue
            d = np.abs(bm["x_atc"] - bm["crossing_x_atc"])
            m = bm["good"] & bm["seaward"] & (d < within) & (bm["z_sea"] <= ICEBERG_MAX_M)
            vals.append(bm["z_sea"][m])
        v = np.concatenate(vals) if vals else np.empty(0)
        return (float(v.mean()) if v.size else None), int(v.size)

    strong = [n for n in ATL06_BEAM_ORDER if n.endswith("r")]
    z_s, n_s = z0_of(strong, scene.spec.z0_within_m)
    z_a, n_a = z0_of(list(ATL06_BEAM_ORDER), scene.spec.z0_within_m)
    truth = {
        "acquisition_time": iso(t0), "z0_strong_m": z_s, "n_within_strong": n_s,
        "z0_all_m": z_a, "n_within_all": n_a,
        "crossing_beams": [n for n in ATL06_BEAM_ORDER if beams[n]["crossing_x_atc"] is not None],
        "good_segments": {n: int(beams[n]["good"].sum()) for n in ATL06_BEAM_ORDER},
        "epoch_gps_s": epoch_gps,
    }
    return {"beams": beams, "truth": truth}
