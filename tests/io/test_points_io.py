"""Point readers: kind detection, LAS/LAZ/CSV chunks and CRS, ATL06 on the real granule, bad files."""



import h5py  # noqa: E402
import laspy  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from pyproj import Transformer  # noqa: E402

from melange_cli.errors import MelangeError  # noqa: E402
from melange_cli.io.points import (  # noqa: E402
    ReadStats,
    gps_to_posix,
    iter_points,
    las_bounds_3413,
    points_time,
    posix_to_gps,
    raster_band,
    read_atl06,
    read_calving_periods,
    time_from_name,
)
from melange_cli.sources import detect_kind  # noqa: E402
from tests.conftest import real  # noqa: E402

ATL06 = "icesat2/janmayen/ATL06_20210513184226_07631103_005_01.h5"
TO_UTM = Transformer.from_crs("EPSG:3413", "EPSG:32624", always_xy=True)


def _collect(path, **kw):
    chunks = list(iter_points(path, **kw))
    if not chunks:
        return [np.empty(0)] * 4
    return [np.concatenate([c[k] for c in chunks]) for k in range(4)]


def _small_las(path, n=5000, crs="EPSG:32624", compress=None, seed=0, gps=True):
    rng = np.random.default_rng(seed)
    x0, y0 = TO_UTM.transform(311000.0, -2578000.0)
    hdr = laspy.LasHeader(point_format=6, version="1.4")
    hdr.scales = np.array([0.001, 0.001, 0.001])
    hdr.offsets = np.array([round(x0, -2), round(y0, -2), 0.0])
    if crs:
        from pyproj import CRS

        hdr.add_crs(CRS.from_user_input(crs))
    if gps:
        hdr.global_encoding.gps_time_type = laspy.header.GpsTimeType.STANDARD
    las = laspy.LasData(hdr)
    las.x = x0 + rng.uniform(-3000, 3000, n)
    las.y = y0 + rng.uniform(-3000, 3000, n)
    las.z = 60 + rng.normal(0, 1, n)
    las.gps_time = posix_to_gps(np.full(n, 1575115200.0)) - 1e9  # 2019-11-30T12:00:00Z
    las.write(str(path), do_compress=compress)
    return las


# --------------------------------------------------------------------------- detection
def test_detect_kind(tmp_path):
    las = tmp_path / "a.las"
    _small_las(las, 10)
    assert detect_kind(las) == "las"
    laz = tmp_path / "a.laz"
    _small_las(laz, 10, compress=True)
    assert detect_kind(laz) == "las"
    (tmp_path / "p.csv").write_text("x,y,z\n1,2,3\n")
    assert detect_kind(tmp_path / "p.csv") == "csv"
    (tmp_path / "p.dat").write_text("1.0 2.0 3.0 4.0\n")
    assert detect_kind(tmp_path / "p.dat") == "csv"
    with h5py.File(tmp_path / "g.h5", "w") as f:
        f.create_group("gt1l/land_ice_segments")
    assert detect_kind(tmp_path / "g.h5") == "atl06"
    (tmp_path / "fake.las").write_bytes(b"PK\x03\x04 not a las file")
    with pytest.raises(MelangeError, match="not a LAS/LAZ file"):
        detect_kind(tmp_path / "fake.las")
    with pytest.raises(MelangeError, match="not found"):
        detect_kind(tmp_path / "missing.laz")


def test_detect_kind_real(realdata):
    assert detect_kind(real(realdata, "pointcloud/laspy/autzen_trim.laz")) == "las"
    assert detect_kind(real(realdata, ATL06)) == "atl06"
    assert detect_kind(real(realdata, "geoid/EGM2008_geoid_h_greenland_2.5min.nc")) == "raster"
    assert detect_kind(real(realdata, "geoid/EGM96_geoid_greenland_5min.tif")) == "raster"


# --------------------------------------------------------------------------- LAS / LAZ
@pytest.mark.parametrize("compress", [False, True])
def test_las_chunks_transform_and_bbox(tmp_path, compress):
    path = tmp_path / ("s.laz" if compress else "s.las")
    las = _small_las(path, 20000, compress=compress)
    tr = Transformer.from_crs("EPSG:32624", "EPSG:3413", always_xy=True)
    ex, ey = tr.transform(np.asarray(las.x), np.asarray(las.y))
    stats = ReadStats()
    chunks = list(iter_points(path, chunk_size=3000, stats=stats))
    assert len(chunks) == 7 and max(c.x.size for c in chunks) <= 3000
    x, y, z, t = (np.concatenate([c[k] for c in chunks]) for k in range(4))
    np.testing.assert_allclose(x, ex, atol=1e-6)
    np.testing.assert_allclose(y, ey, atol=1e-6)
    np.testing.assert_allclose(z, np.asarray(las.z), atol=1e-9)
    np.testing.assert_allclose(t, 1575115200.0, atol=1e-3)
    assert stats.crs == "EPSG:32624" and stats.n_read == 20000
    box = (310000.0, -2579000.0, 312000.0, -2577000.0)
    bx, by, _, _ = _collect(path, bbox_3413=box, chunk_size=4096)
    inside = (ex >= box[0]) & (ex <= box[2]) & (ey >= box[1]) & (ey <= box[3])
    assert bx.size == inside.sum() > 0
    assert np.all((bx >= box[0]) & (bx <= box[2]) & (by >= box[1]) & (by <= box[3]))
    assert las_bounds_3413(path)[0] == pytest.approx(ex.min(), abs=50)


def test_las_subsample_and_noise_classes(tmp_path):
    path = tmp_path / "s.las"
    las = _small_las(path, 1000)
    las.classification = np.where(np.arange(1000) < 100, 7, 1).astype(np.uint8)
    las.write(str(path))
    s = ReadStats()
    x, *_ = _collect(path, stats=s)
    assert x.size == 900 and s.n_dropped == 100
    x, *_ = _collect(path, subsample=10, chunk_size=333)
    assert x.size == 90  # every 10th of 1000 across chunk boundaries, minus the noise class


def test_las_without_crs(tmp_path):
    path = tmp_path / "nocrs.las"
    _small_las(path, 100, crs=None)
    with pytest.raises(MelangeError, match="no CRS.*--src-crs") as exc:
        list(iter_points(path))
    assert str(path) in str(exc.value)
    x, *_ = _collect(path, src_crs="EPSG:32624")
    assert x.size == 100 and x.mean() > 0
    with pytest.raises(MelangeError, match="not a CRS"):
        list(iter_points(path, src_crs="EPSG:99999999"))


def test_real_las_without_crs(realdata):
    p = real(realdata, "pointcloud/laspy/simple.las")
    with pytest.raises(MelangeError, match="no CRS"):
        next(iter_points(p))


def test_real_laz_feet(realdata):
    """autzen_trim.laz: Oregon Lambert in feet; heights come out in metres, 110000 points."""
    p = real(realdata, "pointcloud/laspy/autzen_trim.laz")
    s = ReadStats()
    x, y, z, t = _collect(p, stats=s, chunk_size=40000)
    assert x.size == 110000
    assert s.z_factor == pytest.approx(0.3048)
    assert 406 * 0.3048 - 0.01 <= z.min() and z.max() <= 521 * 0.3048 + 0.01
    assert np.isnan(t).all()  # GPS week time: unknown
    when, src = points_time(p)
    assert "creation date" in src


def test_corrupt_laz(tmp_path):
    path = tmp_path / "s.laz"
    _small_las(path, 5000, compress=True)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(MelangeError, match=r"s\.laz"):
        list(iter_points(path))


# --------------------------------------------------------------------------- CSV / XYZ
def test_csv_variants(tmp_path):
    xs = np.array([311000.0, 311010.0, 311020.0])
    ys = np.array([-2578000.0, -2578010.0, -2578020.0])
    ux, uy = TO_UTM.transform(xs, ys)
    rows = list(zip(ux, uy, [10.0, 11.0, 12.0], [1575115200.0] * 3, strict=True))
    (tmp_path / "a.csv").write_text("# crs: EPSG:32624\nx,y,z,time\n"
                                    + "".join(f"{a},{b},{c},{d}\n" for a, b, c, d in rows))
    (tmp_path / "b.xyz").write_text("".join(f"{a} {b} {c}\n" for a, b, c, _ in rows))
    (tmp_path / "c.csv").write_text("Easting;Northing;H;Time\n"
                                    + "".join(f"{a};{b};{c};2019-11-30T12:00:00Z\n" for a, b, c, _ in rows))
    for name, kw in (("a.csv", {}), ("b.xyz", {"src_crs": "EPSG:32624"}),
                     ("c.csv", {"src_crs": "EPSG:32624"})):
        x, y, z, t = _collect(tmp_path / name, chunk_size=2, **kw)
        np.testing.assert_allclose(x, xs, atol=1e-6)
        np.testing.assert_allclose(y, ys, atol=1e-6)
        np.testing.assert_allclose(z, [10, 11, 12])
        if name != "b.xyz":
            np.testing.assert_allclose(t, 1575115200.0)
    (tmp_path / "b.prj").write_text("EPSG:32624")
    x, *_ = _collect(tmp_path / "b.xyz")
    np.testing.assert_allclose(x, xs, atol=1e-6)
    assert points_time(tmp_path / "a.csv")[0] == pytest.approx(1575115200.0)


def test_csv_bad(tmp_path):
    (tmp_path / "n.csv").write_text("x,y,z\n1,2,3\n")
    with pytest.raises(MelangeError, match="no CRS"):
        list(iter_points(tmp_path / "n.csv"))
    (tmp_path / "h.csv").write_text("a,b,c\n1,2,3\n")
    with pytest.raises(MelangeError, match="x, y, z columns"):
        list(iter_points(tmp_path / "h.csv", src_crs="EPSG:3413"))
    (tmp_path / "v.csv").write_text("x,y,z\n1,2,3\n4,five,6\n")
    with pytest.raises(MelangeError, match=r"v\.csv: cannot read"):
        list(iter_points(tmp_path / "v.csv", src_crs="EPSG:3413"))


# --------------------------------------------------------------------------- ATL06
def test_atl06_real_granule(realdata):
    p = real(realdata, ATL06)
    every = read_atl06(p, beams="all")
    good = {b.name: b.n_good for b in every}
    assert sum(good.values()) == 4277
    assert sum(b.n_segments for b in every) == 7726
    assert good == {"gt1l": 701, "gt1r": 1254, "gt2l": 386, "gt2r": 974, "gt3l": 265, "gt3r": 697}
    strong = read_atl06(p)
    assert [b.name for b in strong] == ["gt1r", "gt2r", "gt3r"]
    assert all(b.strength == "strong" for b in strong)
    for b in strong:
        assert np.all(np.diff(b.x_atc) > 0)
        assert 28.0 < np.median(b.z) < 33.0  # sea ice / ocean at ~31 m above WGS84
        assert np.all((b.z > 25) & (b.z < 60))
        assert 31.3 < np.nanmedian(b.geoid) < 31.7 and abs(np.nanmedian(b.tide)) < 1.0
        assert np.all((b.t > 1620931500) & (b.t < 1620931700))  # 2021-05-13 18:45-18:48 UTC
        # height above the geoid, ocean tide removed: near sea level
        assert abs(np.median(b.z - b.geoid - b.tide)) < 1.5
    corrected = read_atl06(p, beams="gt2r", use_granule_geoid=True, use_granule_tide=True)
    b = corrected[0]
    raw = next(x for x in strong if x.name == "gt2r")
    np.testing.assert_allclose(b.z, raw.z - raw.geoid - raw.tide)
    when, src = points_time(p)
    assert "delta_time" in src and abs(when - 1620931668.0) < 120
    chunks = list(iter_points(p))
    assert sum(c.x.size for c in chunks) == 1254 + 974 + 697


def test_atl06_bad(tmp_path, realdata):
    with h5py.File(tmp_path / "empty.h5", "w") as f:
        f.create_group("METADATA")
    with pytest.raises(MelangeError, match="not an ATL06 granule"):
        read_atl06(tmp_path / "empty.h5")
    with h5py.File(tmp_path / "partial.h5", "w") as f:
        g = f.create_group("gt1r/land_ice_segments")
        g["h_li"] = np.zeros(3, np.float32)
        f["gt1r"].attrs["atlas_beam_type"] = "strong"
    with pytest.raises(MelangeError, match="lacks /gt1r/land_ice_segments/latitude"):
        read_atl06(tmp_path / "partial.h5")
    p = real(realdata, ATL06)
    with pytest.raises(MelangeError, match="unknown ATL06 beam"):
        read_atl06(p, beams="gt9x")
    (tmp_path / "x.h5").write_text("not hdf5")
    with pytest.raises(MelangeError, match="not an HDF5 file"):
        detect_kind(tmp_path / "x.h5")


# --------------------------------------------------------------------------- times, bands, calving
def test_gps_time_roundtrip_and_leap_seconds():
    t = np.array([1575115200.0, 1483228800.0, 1483228799.0, 1620931668.0])
    np.testing.assert_allclose(gps_to_posix(posix_to_gps(t)), t)
    assert posix_to_gps(1575115200.0) - (1575115200.0 - 315964800.0) == 18.0
    assert posix_to_gps(1483228799.0) - (1483228799.0 - 315964800.0) == 17.0


def test_time_from_name():
    assert time_from_name("scan_20191130T061500.laz")[0] == 1575094500.0
    assert time_from_name("230705_070216_160609_180213_idw.tif")[0] == 1688540536.0
    t, note = time_from_name("helheim_2019-11-30.csv")
    assert t == 1575115200.0 and "12:00" in note
    assert time_from_name("scan.las") is None


class _Src:
    def __init__(self, count, descriptions):
        self.count, self.descriptions = count, descriptions


def test_raster_band():
    src = _Src(3, ("min", "max", "mean"))
    assert raster_band(src, "mean") == 3 and raster_band(src, "MAX") == 2 and raster_band(src, 1) == 1
    assert raster_band(_Src(1, (None,)), None) == 1
    with pytest.raises(MelangeError, match="3 bands.*--band"):
        raster_band(src, None)
    with pytest.raises(MelangeError, match="bands 1..3"):
        raster_band(src, "4")
    with pytest.raises(MelangeError, match="no band"):
        raster_band(src, "median")


def test_calving_periods(tmp_path):
    (tmp_path / "c.csv").write_text("start,end,type\n2020-01-01,2020-01-05,major\n"
                                    "2019-11-10,2019-11-12,minor\n")
    p = read_calving_periods(tmp_path / "c.csv")
    assert [k for *_, k in p] == ["minor", "major"] and p[1][1] - p[1][0] == 4 * 86400
    (tmp_path / "b.csv").write_text("from,to\n2020-01-01,2020-01-05\n")
    with pytest.raises(MelangeError, match="start, end"):
        read_calving_periods(tmp_path / "b.csv")


def test_lattice_transform_matches_pyproj():
    """Large chunks go through bilinear interpolation on 100 m nodes, checked to 1 mm."""
    from melange_cli.io.point_crs import parse_crs_option, to_pipeline

    rng = np.random.default_rng(2)
    x0, y0 = TO_UTM.transform(311000.0, -2578000.0)
    x = x0 + rng.uniform(-7000, 7000, 60_000)
    y = y0 + rng.uniform(-7000, 7000, 60_000)
    s = ReadStats()
    fx, fy = to_pipeline(x, y, parse_crs_option("EPSG:32624"), s)
    ex, ey = Transformer.from_crs("EPSG:32624", "EPSG:3413", always_xy=True).transform(x, y)
    assert s.n_exact == 0 and 0 < s.lattice_max_error_m < 1e-3
    assert np.abs(fx - ex).max() < 1e-3 and np.abs(fy - ey).max() < 1e-3
    # a chunk spanning half the globe is transformed exactly (too many nodes)
    lon, lat = rng.uniform(-170, 170, 30_000), rng.uniform(0, 85, 30_000)
    s = ReadStats()
    to_pipeline(lon, lat, parse_crs_option("EPSG:4326"), s)
    assert s.n_exact == 30_000
