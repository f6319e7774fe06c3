"""Tests of the strip scene generator (melange_cli.synthetic.strips) and its writer (write_strips)."""

from __future__ import annotations

import csv
import hashlib
import json
import math
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pytest

from melange_cli.errors import MelangeError
from melange_cli.synthetic.frames import FjordFrame
from melange_cli.synthetic.strip_spec import NODATA
from melange_cli.synthetic.strips import GLACIER, MELANGE, ROCK, WATER, SceneSpec, make_scene
from melange_cli.synthetic.write_strips import write_scene

rasterio = pytest.importorskip("rasterio")

TRUTH_KEYS = {
    "offset_m",
    "tide_m",
    "acquisition_time",
    "geoid_m",
    "geoid_min_m",
    "geoid_max_m",
    "geoid_bilinear_max_error_m",
    "z0_m",
    "z_at_200m_m",
    "wedge",
    "noise_m",
    "seaward_xy",
    "terminus_date",
    "strip_file",
    "mosaic_file",
    "strip_resolution_m",
    "mosaic_resolution_m",
    "spec",
    "crs",
    "iceberg_count_above_30m",
    "sea_level_peak_m",
}
FILES = {
    "mosaic_10m.tif",
    "geoid_egm_like.tif",
    "geoid_3413.nc",
    "tide.csv",
    "rock_segments.geojson",
    "fjord.geojson",
    "terminus.geojson",
    "seaward.txt",
    "truth.json",
}


# ------------------------------------------------------------------ fixtures


@pytest.fixture(scope="module")
def scene_dir(tmp_path_factory) -> Path:
    """The small scene (seed 1) written once for the module."""
    return write_scene(SceneSpec(seed=1), tmp_path_factory.mktemp("synth") / "scene")


@pytest.fixture(scope="module")
def truth(scene_dir) -> dict:
    return json.loads((scene_dir / "truth.json").read_text())


@pytest.fixture(scope="module")
def scene():
    return make_scene(SceneSpec(seed=1))


@pytest.fixture(scope="module")
def strip(scene_dir, truth):
    """Strip values (NaN for nodata), pixel-centre coordinates and the dataset profile."""
    with rasterio.open(scene_dir / truth["strip_file"]) as ds:
        a = ds.read(1)
        prof = ds.profile
        xs = ds.transform.c + (np.arange(ds.width) + 0.5) * ds.transform.a
        ys = ds.transform.f + (np.arange(ds.height) + 0.5) * ds.transform.e
        nodata = ds.nodata
    return np.where(a == nodata, np.nan, a.astype(float)), xs, ys, prof


@pytest.fixture(scope="module")
def corrected(scene, strip, truth):
    """strip + offset - N - tide on the strip grid, and the class of each pixel."""
    a, xs, ys, _ = strip
    n = scene.geoid(xs[None, :], ys[:, None])
    cls = scene.classify(xs[None, :], ys[:, None])
    return a + truth["offset_m"] - n - truth["tide_m"], cls


def _read_vectors(path: Path):
    import pyogrio.raw
    import shapely

    meta, _, wkb, fields = pyogrio.raw.read(path)
    return meta, shapely.from_wkb(wkb), fields


def _fjord_mask(scene_dir: Path, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    import shapely

    _, geoms, _ = _read_vectors(scene_dir / "fjord.geojson")
    return shapely.contains_xy(geoms[0], xs[None, :], ys[:, None])


def _mode(values: np.ndarray, width: float = 0.25) -> float:
    edges = np.arange(np.floor(values.min()), np.ceil(values.max()) + width, width)
    counts, edges = np.histogram(values, edges)
    k = int(np.argmax(counts))
    return 0.5 * (edges[k] + edges[k + 1])


def _bilinear_sample(path: Path, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    with rasterio.open(path) as ds:
        inv = ~ds.transform
        col, row = inv * (x, y)
        col, row = np.asarray(col) - 0.5, np.asarray(row) - 0.5
        c0, r0 = np.floor(col).astype(int), np.floor(row).astype(int)
        win = rasterio.windows.Window(c0.min(), r0.min(), c0.max() - c0.min() + 2, r0.max() - r0.min() + 2)
        a = ds.read(1, window=win).astype(float)
        a[a == ds.nodata] = np.nan
    c0, r0 = c0 - int(win.col_off), r0 - int(win.row_off)
    fc, fr = col - np.floor(col), row - np.floor(row)
    top = a[r0, c0] * (1 - fc) + a[r0, c0 + 1] * fc
    bot = a[r0 + 1, c0] * (1 - fc) + a[r0 + 1, c0 + 1] * fc
    return top * (1 - fr) + bot * fr


def _segment_samples(scene_dir: Path, step: float = 2.0):
    """EPSG:3413 sample points every ``step`` m along each rock segment: {id: (x, y)}."""
    from pyproj import Transformer

    meta, geoms, fields = _read_vectors(scene_dir / "rock_segments.geojson")
    to_xy = Transformer.from_crs("EPSG:4326", "EPSG:3413", always_xy=True)
    out = {}
    for sid, g in zip(fields[list(meta["fields"]).index("id")], geoms, strict=True):
        ll = np.asarray(g.coords)
        x, y = to_xy.transform(ll[:, 0], ll[:, 1])
        import shapely

        line = shapely.LineString(np.column_stack([x, y]))
        d = np.arange(0.0, line.length, step)
        pts = shapely.line_interpolate_point(line, d)
        out[sid] = (shapely.get_x(pts), shapely.get_y(pts))
    return out


# ------------------------------------------------------------------ spec and model


def test_spec_rejects_bad_values():
    with pytest.raises(MelangeError):
        SceneSpec(size="huge")
    with pytest.raises(MelangeError):
        SceneSpec(strip_resolution_m=3.0)
    with pytest.raises(MelangeError):
        SceneSpec(acquisition="yesterday")
    with pytest.raises(MelangeError):
        SceneSpec(mosaic_noise_m=0.5)


def test_make_scene_is_deterministic_and_seeded():
    a, b, c = make_scene(SceneSpec(seed=1)), make_scene(SceneSpec(seed=1)), make_scene(SceneSpec(seed=2))
    assert json.dumps(a.truth) == json.dumps(b.truth)
    assert a.truth["offset_m"] != c.truth["offset_m"]
    assert -3.0 <= c.truth["offset_m"] <= 3.0 and 8.0 <= c.truth["z0_m"] <= 25.0
    g = a.strip_grid
    win = (g.xs(700, 760), g.ys(500, 560))
    va, _ = a.render_strip(*win, (500, 700))
    vb, _ = b.render_strip(*win, (500, 700))
    vc, _ = c.render_strip(*win, (500, 700))
    assert np.array_equal(va, vb)
    assert not np.array_equal(va, vc)
    fixed = make_scene(SceneSpec(seed=3, offset_m=1.25, z0_m=20.0))
    assert fixed.truth["offset_m"] == 1.25 and fixed.truth["z0_m"] == 20.0
    # fixing one value leaves every other draw unchanged
    free = make_scene(SceneSpec(seed=3))
    assert fixed.truth["tide_m"] == free.truth["tide_m"]
    assert fixed.truth["wedge"]["z_far_m"] == free.truth["wedge"]["z_far_m"]
    assert np.array_equal(fixed.holes.x, free.holes.x)


@pytest.mark.parametrize("curvature", [0.0, 0.05, -0.08])
def test_frame_round_trip(curvature):
    frame = FjordFrame(311000.0, -2578000.0, math.radians(30.0), curvature / 1000.0)
    u = np.linspace(-2000.0, 15000.0, 50)
    v = np.linspace(-2500.0, 2500.0, 50)
    x, y = frame.to_xy(u, v)
    u2, v2 = frame.to_uv(x, y)
    np.testing.assert_allclose(u2, u, atol=1e-6)
    np.testing.assert_allclose(v2, v, atol=1e-6)
    # the axis leaves the origin at fjord_angle_deg from +x
    x1, y1 = frame.to_xy(np.array([10.0]), np.array([0.0]))
    assert math.degrees(math.atan2(y1[0] + 2578000.0, x1[0] - 311000.0)) == pytest.approx(30, abs=0.1)


def test_lonlat_matches_pyproj(scene):
    from pyproj import Transformer

    mb = scene.mosaic_grid.bounds
    rng = np.random.default_rng(0)
    x, y = rng.uniform(mb[0], mb[2], 1000), rng.uniform(mb[1], mb[3], 1000)
    lon, lat = Transformer.from_crs("EPSG:3413", "EPSG:4326", always_xy=True).transform(x, y)
    lon2, lat2 = scene.lonlat(x, y)
    assert np.abs(lon2 - lon).max() < 1e-9 and np.abs(lat2 - lat).max() < 1e-9
    n = scene.geoid(x, y)
    assert 30.0 <= n.min() and n.max() <= 50.0


@pytest.mark.parametrize("z0", [8.0, 16.0, 25.0])
def test_wedge_drops_little_in_first_200m(z0):
    s = make_scene(SceneSpec(seed=5, z0_m=z0))
    assert s.truth["z0_m"] == pytest.approx(z0)
    assert 0.0 < s.truth["z0_m"] - s.truth["z_at_200m_m"] < 0.3
    assert s.wedge(np.array([0.0]))[0] == pytest.approx(z0)
    w = s.truth["wedge"]
    assert 0.5 <= w["z_far_m"] <= 1.0 and w["lambda_m"] >= 3000.0


def test_terminus_splits_glacier_and_melange(scene):
    line = scene.terminus_xy
    mid = 0.5 * (line[2] + line[3])
    along = np.array([math.cos(scene.frame.angle_rad), math.sin(scene.frame.angle_rad)])
    up = mid - 10.0 * along
    down = mid + 10.0 * along
    assert scene.classify(up[0], up[1]) == GLACIER
    assert scene.classify(down[0], down[1]) == MELANGE
    assert scene.distance_to_terminus(mid[0], mid[1]) < 1e-6
    # the fjord polygon reaches ~1 km over the glacier and is split by every terminus line
    for _, t in scene.termini:
        assert t.crosses(scene.fjord)
        assert len(scene.fjord.difference(t.buffer(0.1)).geoms) == 2
    assert scene.footprint.contains(scene.fjord)
    for _, seg in scene.rock_segments:
        assert scene.footprint.contains(seg.buffer(10.0))
        assert 400.0 <= seg.length <= 1500.0
        assert np.all(scene.classify(*np.asarray(seg.coords).T) == ROCK)


def test_curved_fjord_scene_builds_and_renders():
    s = make_scene(SceneSpec(seed=2, curvature_per_km=0.05, fjord_angle_deg=-20.0, strip_resolution_m=8.0))
    g = s.strip_grid
    vals, aux = s.render_strip(g.xs(), g.ys(), (0, 0))
    assert vals.dtype == np.float32
    valid = vals != NODATA
    assert {WATER, MELANGE, GLACIER, ROCK} <= set(np.unique(aux["cls"][valid]).tolist())
    assert s.footprint.contains(s.fjord)


def test_large_spec_dimensions():
    s = make_scene(SceneSpec(size="large"))
    assert (s.mosaic_grid.width, s.mosaic_grid.height, s.mosaic_grid.res) == (25000, 25000, 2.0)
    assert s.mosaic_file == "mosaic_tile_2m.tif"
    assert s.truth["fjord"]["width_m"] == 4000.0
    assert s.truth["fjord"]["melange_length_m"] == pytest.approx(15000.0)
    assert s.truth["iceberg_count_above_30m"] >= 5
    mb, sb = s.mosaic_grid.bounds, s.strip_grid.bounds
    assert mb[0] < sb[0] and mb[1] < sb[1] and mb[2] > sb[2] and mb[3] > sb[3]


def test_rock_slopes_are_realistic(scene):
    g = scene.mosaic_grid
    z, cls, _ = scene.surfaces(g.xs(), g.ys(), "mosaic")
    gy, gx = np.gradient(z, g.res)
    slope = np.degrees(np.arctan(np.hypot(gx, gy)))
    rock = cls == ROCK
    inner = rock.copy()  # ignore pixels touching another class (shoreline, glacier cliff)
    inner[1:-1, 1:-1] &= rock[:-2, 1:-1] & rock[2:, 1:-1] & rock[1:-1, :-2] & rock[1:-1, 2:]
    inner[[0, -1], :] = False
    inner[:, [0, -1]] = False
    assert slope[inner].max() <= 31.0
    assert z[rock].max() > 200.0 and z[rock].min() > 0.0


# ------------------------------------------------------------------ the written scene


def test_written_files_and_size(scene_dir, truth):
    names = {p.name for p in scene_dir.iterdir()}
    assert FILES | {truth["strip_file"], truth["files"]["meta"]} == names
    assert truth["strip_file"].startswith("SETSM_s2s041_WV01_20190615_")
    assert truth["strip_file"].endswith("_2m_lsf_seg1_dem.tif")
    size = sum(p.stat().st_size for p in scene_dir.iterdir())
    assert size < 4 * 1024 * 1024
    assert TRUTH_KEYS <= set(truth)
    assert truth["crs"] == "EPSG:3413" and truth["spec"]["seed"] == 1


def test_strip_format(strip, truth):
    a, xs, ys, prof = strip
    assert prof["dtype"] == "float32" and prof["nodata"] == NODATA
    assert prof["blockxsize"] == 256 and prof["blockysize"] == 256 and prof["tiled"]
    assert prof["compress"] == "deflate"
    assert prof["crs"].to_epsg() == 3413
    assert prof["transform"].a == 2.0
    assert 0.3 < np.isfinite(a).mean() < 0.7  # swath footprint inside the bounding box


def test_offset_recovered_on_rock(scene_dir, truth):
    a_path = scene_dir / truth["strip_file"]
    m_path = scene_dir / truth["mosaic_file"]
    diffs = []
    for x, y in _segment_samples(scene_dir).values():
        s = _bilinear_sample(a_path, x, y)
        m = _bilinear_sample(m_path, x, y)
        assert np.isfinite(m).all()
        d = s + truth["offset_m"] - m
        diffs.append(d[np.isfinite(d)])
    d = np.concatenate(diffs)
    assert abs(d.mean()) < 0.1
    assert np.std(d) < 1.5 * truth["noise_m"]


def test_rock_segments_mostly_valid_and_holes_present(scene_dir, truth, strip):
    a = strip[0]
    for sid, (x, y) in _segment_samples(scene_dir).items():
        valid = np.isfinite(_bilinear_sample(scene_dir / truth["strip_file"], x, y))
        assert valid.mean() >= 0.8, sid
    assert 0.03 <= truth["hole_fraction"] <= 0.05
    assert truth["hole_count"] > 5
    assert np.isnan(a).any()


def test_wedge_is_the_mode_near_the_terminus_and_at_every_distance(scene, strip, corrected, scene_dir, truth):
    _, xs, ys, _ = strip
    c, cls = corrected
    d = scene.distance_to_terminus(xs[None, :], ys[:, None])
    mel = (cls == MELANGE) & np.isfinite(c) & _fjord_mask(scene_dir, xs, ys)
    near = mel & (d < 200.0)
    assert abs(_mode(c[near]) - truth["z0_m"]) < 0.5
    # the paper's Z0 (max of the mode profile within 200 m, 50 m bins) is within 0.5 m of z0
    z0_est = max(_mode(c[mel & (d >= lo) & (d < lo + 50.0)]) for lo in (0.0, 50.0, 100.0, 150.0))
    assert abs(z0_est - truth["z0_m"]) < 0.5
    for lo in np.arange(0.0, 2200.0, 250.0):
        sel = mel & (d >= lo) & (d < lo + 250.0)
        assert abs(_mode(c[sel]) - scene.wedge(lo + 125.0)) < 0.5, lo


def test_tall_icebergs_and_small_bergs(scene, strip, corrected, truth):
    _, xs, ys, _ = strip
    c, cls = corrected
    assert truth["iceberg_count_above_30m"] >= 5
    for berg in truth["tall_icebergs"]:
        near = (np.abs(xs[None, :] - berg["x"]) < 6) & (np.abs(ys[:, None] - berg["y"]) < 6)
        assert np.nanmax(np.where(near, c, np.nan)) > 30.0
    mel = (cls == MELANGE) & np.isfinite(c)
    above = c[mel] - scene.wedge(
        scene.distance_to_terminus(
            np.broadcast_to(xs[None, :], c.shape)[mel], np.broadcast_to(ys[:, None], c.shape)[mel]
        )
    )
    assert 0.08 <= np.mean(above > 2.0) <= 0.2
    assert 0.10 <= truth["berg_area_fraction"] <= 0.15


def test_strip_is_truth_plus_gaussian_noise(scene, strip, truth):
    a, xs, ys, _ = strip
    sub = (slice(300, 700), slice(600, 1400))
    resid = a[sub] + truth["offset_m"] - scene.geoid(xs[sub[1]][None, :], ys[sub[0]][:, None])
    resid -= truth["tide_m"] + scene.corrected_truth(xs[sub[1]], ys[sub[0]])
    resid = resid[np.isfinite(resid)]
    assert resid.size > 100_000
    assert abs(resid.mean()) < 0.01
    assert resid.std() == pytest.approx(truth["noise_m"], abs=0.01)
    # the rasters' N (exact on a 32-pixel lattice, bilinear between) is exact to < 1e-5 m
    err = scene.geoid_grid(xs[sub[1]], ys[sub[0]]) - scene.geoid(xs[sub[1]][None, :], ys[sub[0]][:, None])
    assert np.abs(err).max() < 1e-5


def test_open_water_near_zero_and_sea_level_check(corrected, truth, strip, scene_dir):
    _, xs, ys, _ = strip
    c, cls = corrected
    water = (cls == WATER) & np.isfinite(c) & _fjord_mask(scene_dir, xs, ys)
    assert water.sum() > 1000
    assert abs(np.mean(c[water])) < 0.05
    assert abs(np.std(c[water]) - truth["noise_m"]) < 0.05
    assert truth["sea_level_peak_m"] >= 0.0
    # the recorded mean geoid is the mean over valid strip pixels in the fjord polygon
    assert truth["geoid_min_m"] <= truth["geoid_m"] <= truth["geoid_max_m"]
    assert 30.0 <= truth["geoid_min_m"] and truth["geoid_max_m"] <= 50.0


def test_vectors_crs_and_content(scene_dir, truth, scene):
    meta, geoms, fields = _read_vectors(scene_dir / "rock_segments.geojson")
    assert meta["crs"] == "EPSG:4326" and 4 <= len(geoms) <= 6
    assert list(fields[0]) == [f"seg{i + 1}" for i in range(len(geoms))]
    raw = json.loads((scene_dir / "rock_segments.geojson").read_text())
    assert "crs" not in raw
    for name, kind, count in (("fjord", "Polygon", 1), ("terminus", "LineString", 3)):
        meta, geoms, fields = _read_vectors(scene_dir / f"{name}.geojson")
        assert meta["crs"] == "EPSG:3413"
        assert len(geoms) == count and all(g.geom_type == kind for g in geoms)
        raw = json.loads((scene_dir / f"{name}.geojson").read_text())
        assert raw["crs"]["properties"]["name"] == "urn:ogc:def:crs:EPSG::3413"
    meta, geoms, fields = _read_vectors(scene_dir / "terminus.geojson")
    dates = [str(np.datetime64(d, "D")) for d in fields[0]]  # GDAL parses the dates
    assert dates[0] == truth["terminus_date"] == "2019-06-15" and len(set(dates)) == 3
    true_line = geoms[0]
    for g in geoms[1:]:
        assert 300.0 <= g.distance(true_line) + g.hausdorff_distance(true_line) / 2 <= 1200.0
    text = (scene_dir / "seaward.txt").read_text()
    assert " " not in text and text.count("\n") == 1
    x, y = map(float, text.split(","))
    assert [x, y] == truth["seaward_xy"]
    assert scene.classify(x, y) == MELANGE and scene.distance_to_terminus(x, y) > 500.0


def test_geoid_grids(scene_dir, truth, scene):
    with rasterio.open(scene_dir / "geoid_egm_like.tif") as ds:
        assert ds.crs.to_epsg() == 4326 and ds.dtypes[0] == "float32"
        assert ds.res[0] == pytest.approx(0.02)
        lon0, lat0 = ds.xy(3, 5)
        np.testing.assert_allclose(ds.read(1)[3, 5], scene.geoid_lonlat(lon0, lat0), atol=1e-4)
        left, bottom, right, top = ds.bounds
    lon, lat = scene.lonlat(np.array(scene.mosaic_grid.bounds[::2]), np.array(scene.mosaic_grid.bounds[1::2]))
    assert left < lon.min() - 0.06 and right > lon.max() + 0.06
    assert bottom < lat.min() - 0.06 and top > lat.max() + 0.06
    import netCDF4

    with netCDF4.Dataset(scene_dir / "geoid_3413.nc") as ds:
        x, y, g = ds["x"][:], ds["y"][:], ds["geoid"][:]
        assert np.allclose(np.diff(x), 500.0) and np.allclose(np.diff(y), -500.0)
        mapping = ds[ds["geoid"].grid_mapping]
        assert "3413" in mapping.spatial_ref and mapping.crs_wkt == mapping.spatial_ref
    np.testing.assert_allclose(g[7, 9], scene.geoid(x[9], y[7]), atol=1e-4)
    assert truth["geoid_bilinear_max_error_m"] < 1e-3


def test_tide_csv(scene_dir, truth):
    with open(scene_dir / "tide.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == ["time", "tide_m"]
    t = np.array(
        [datetime.strptime(r["time"], "%Y-%m-%dT%H:%M:%SZ").replace(tzinfo=UTC).timestamp() for r in rows]
    )
    v = np.array([float(r["tide_m"]) for r in rows])
    assert np.all(np.diff(t) == 3600.0)
    acq = datetime.strptime(truth["acquisition_time"], "%Y-%m-%dT%H:%M:%SZ").replace(tzinfo=UTC)
    assert t[0] <= acq.timestamp() - 3 * 86400 and t[-1] >= acq.timestamp() + 3 * 86400
    assert 1.3 <= v.max() - v.min() <= 1.7
    assert truth["tide_m"] == pytest.approx(np.interp(acq.timestamp(), t, v), abs=1e-12)


def test_same_seed_same_bytes_and_overwrite_refused(tmp_path, scene_dir):
    spec = SceneSpec(seed=1)
    again = write_scene(spec, tmp_path / "again")

    def digest(p: Path) -> str:
        return hashlib.sha256(p.read_bytes()).hexdigest()

    for p in scene_dir.iterdir():
        assert digest(p) == digest(again / p.name), p.name

    with pytest.raises(MelangeError, match="not empty"):
        write_scene(spec, again)
    small = SceneSpec(seed=4, strip_resolution_m=8.0)
    write_scene(small, again, overwrite=True)
    t = json.loads((again / "truth.json").read_text())
    assert t["spec"]["seed"] == 4 and t["strip_file"].endswith("_8m_lsf_seg1_dem.tif")
    assert not any(p.name.startswith(".again") for p in tmp_path.iterdir())
    (tmp_path / "afile").write_text("x")
    with pytest.raises(MelangeError):
        write_scene(small, tmp_path / "afile")
    empty = tmp_path / "empty"
    empty.mkdir()
    assert write_scene(small, empty) == empty


# What each committed file's numbers must hold to, across installs (numpy, pyproj and GDAL releases
# move computed floats in their last digits; a real change of the generator moves them far more).
HEIGHT_QUANTUM_M = 2.0**-7  # strips are rounded to this; a last-digit drift can flip one rounding
TOLERANCES = {
    "truth.json": 1e-6,  # m (or the key's own unit): a geoid, an offset, a Z0 to a micrometre
    "geojson_m": 1e-6,  # m, vertices in EPSG:3413
    "geojson_deg": 1e-9,  # degrees, RFC 7946 lon/lat vertices (0.1 mm)
    "tif": HEIGHT_QUANTUM_M,  # m, one height quantum
    "nc": 1e-6,  # m, geoid grid
    "tide.csv": 1.1e-3,  # m, written with 3 decimals
    "seaward.txt": 0.11,  # m, written with 1 decimal
}


def _number_drifts(a, b, tol: float, where: str) -> list[str]:
    """Where two parsed JSON values differ: numbers by more than ``tol`` (absolute, or 1e-12
    relative for large coordinates), anything else at all."""
    if isinstance(a, dict) and isinstance(b, dict):
        if a.keys() != b.keys():
            return [f"{where}: keys {sorted(a.keys() ^ b.keys())} only on one side"]
        return [d for k in a for d in _number_drifts(a[k], b[k], tol, f"{where}.{k}" if where else k)]
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{where}: length {len(a)} vs {len(b)}"]
        pairs = enumerate(zip(a, b, strict=True))
        return [d for i, (x, y) in pairs for d in _number_drifts(x, y, tol, f"{where}[{i}]")]
    num = (int, float)
    if isinstance(a, num) and isinstance(b, num) and not isinstance(a, bool) and not isinstance(b, bool):
        if math.isclose(a, b, rel_tol=1e-12, abs_tol=tol):
            return []
        return [f"{where} drifted by {a - b:+.3g} ({b!r} committed, {a!r} generated; tolerance {tol:g})"]
    return [] if a == b else [f"{where}: {b!r} committed, {a!r} generated"]


def _array_drift(name: str, a: np.ndarray, b: np.ndarray, tol: float) -> list[str]:
    if a.shape != b.shape:
        return [f"{name}: shape {a.shape} vs {b.shape}"]
    fa, fb = np.isfinite(a), np.isfinite(b)
    if not np.array_equal(fa, fb):
        return [f"{name}: {int((fa != fb).sum())} cells valid on one side only"]
    d = np.abs(a[fa].astype(float) - b[fb].astype(float))
    worst = float(d.max()) if d.size else 0.0
    return [f"{name}: values drifted by up to {worst:.3g} (tolerance {tol:g})"] if worst > tol else []


def _raster_drift(gen: Path, com: Path) -> list[str]:
    with rasterio.open(gen) as a, rasterio.open(com) as b:
        keys = ("crs", "dtypes", "nodatavals", "count", "shape")
        out = [f"{gen.name}: {k} {getattr(a, k)} vs {getattr(b, k)}" for k in keys
               if getattr(a, k) != getattr(b, k)]  # fmt: skip
        if not a.transform.almost_equals(b.transform, precision=1e-9):
            out.append(f"{gen.name}: transform {a.transform} vs {b.transform}")
        if out:
            return out
        va, vb = (ds.read(1, masked=True).astype(float).filled(np.nan) for ds in (a, b))
        return _array_drift(gen.name, va, vb, TOLERANCES["tif"])


def _file_drifts(gen: Path, com: Path) -> list[str]:
    """Every difference between a generated file and its committed copy beyond the file's tolerance."""
    name = gen.name
    if gen.read_bytes() == com.read_bytes():
        return []
    if name == "truth.json":
        a, b = json.loads(gen.read_text()), json.loads(com.read_text())
        a.pop("generator"), b.pop("generator")  # the generator's version differs between commits
        return [f"truth.json: {d}" for d in _number_drifts(a, b, TOLERANCES[name], "")]
    if name.endswith(".geojson"):
        a, b = json.loads(gen.read_text()), json.loads(com.read_text())
        tol = TOLERANCES["geojson_m" if "crs" in b else "geojson_deg"]
        return [f"{name}: {d}" for d in _number_drifts(a, b, tol, "")]
    if name.endswith(".tif"):
        return _raster_drift(gen, com)
    if name.endswith(".nc"):
        import xarray as xr

        with xr.open_dataset(gen) as a, xr.open_dataset(com) as b:
            if set(a.variables) != set(b.variables):
                return [f"{name}: variables {sorted(set(a.variables) ^ set(b.variables))} on one side only"]
            floats = [v for v in a.variables if a[v].dtype.kind == "f"]
            tol = TOLERANCES["nc"]
            return [d for v in floats for d in _array_drift(f"{name}:{v}", a[v].values, b[v].values, tol)]
    if name in ("tide.csv", "seaward.txt"):
        ra = [r.split(",") for r in gen.read_text().split()]
        rb = [r.split(",") for r in com.read_text().split()]
        if len(ra) != len(rb):
            return [f"{name}: {len(ra)} lines vs {len(rb)}"]
        out = []
        for i, (x, y) in enumerate(zip(ra, rb, strict=True)):
            for u, v in zip(x, y, strict=True):
                try:
                    off = abs(float(u) - float(v)) > TOLERANCES[name]
                except ValueError:
                    off = u != v
                if off:
                    out.append(f"{name} line {i + 1}: {v!r} committed, {u!r} generated")
        return out[:5]
    return [f"{name}: the bytes differ"]


def test_committed_sample_matches_the_generator(scene_dir):
    """The committed sample is what the generator makes, within what each number must hold to."""
    committed = Path(__file__).resolve().parents[2] / "sample_data" / "scene_small"
    if not committed.is_dir():
        pytest.skip("sample_data/scene_small is absent")
    assert {p.name for p in committed.iterdir()} == {p.name for p in scene_dir.iterdir()}
    drifts = [d for p in sorted(scene_dir.iterdir()) for d in _file_drifts(p, committed / p.name)]
    assert not drifts, "regenerate sample_data/scene_small (sample_data/README.md):\n" + "\n".join(drifts)


def test_drift_report_names_the_key_and_the_amount():
    a = {"geoid_m": 38.58896038634316, "wedge": {"profile_m": [[0.0, 16.49]]}, "crs": "EPSG:3413"}
    b = {"geoid_m": 38.58896038634282, "wedge": {"profile_m": [[0.0, 16.49]]}, "crs": "EPSG:3413"}
    assert _number_drifts(a, b, 1e-6, "") == []
    b["wedge"]["profile_m"][0][1] = 16.5
    (msg,) = _number_drifts(a, b, 1e-6, "")
    assert msg.startswith("wedge.profile_m[0][1] drifted by -0.01 (16.5 committed, 16.49 generated")
