"""io: vector reading and reprojection, raster checks and bilinear sampling, atomic records."""

import json
from pathlib import Path

import numpy as np
import pytest
import rasterio
from rasterio.transform import from_origin

from melange_cli.errors import MelangeError
from melange_cli.io import records
from melange_cli.io.rasters import Grid, open_raster, read_window
from melange_cli.io.strips import parse_strip_name
from melange_cli.io.vectors import parse_point, read_lines, read_polygon
from tests.conftest import real


def _geojson(path, features, crs=None):
    doc = {"type": "FeatureCollection", "features": features}
    if crs:
        doc["crs"] = {"type": "name", "properties": {"name": crs}}
    path.write_text(json.dumps(doc))
    return path


def _line(coords, **props):
    return {"type": "Feature", "properties": props,
            "geometry": {"type": "LineString", "coordinates": coords}}


def test_geojson_rfc7946_lonlat_is_reprojected(tmp_path):
    p = _geojson(tmp_path / "l.geojson", [_line([[-38.2, 66.35], [-38.1, 66.36]], id="a")])
    (f,) = read_lines(p)
    x, y = f.geometry.coords[0]
    assert x == pytest.approx(307551.6, abs=0.5) and y == pytest.approx(-2579205.1, abs=0.5)
    assert f.properties["id"] == "a"


def test_geojson_named_crs_is_kept(tmp_path):
    p = _geojson(tmp_path / "l.geojson", [_line([[311000, -2578000], [312000, -2578000]])],
                 crs="urn:ogc:def:crs:EPSG::3413")
    (f,) = read_lines(p)
    assert f.geometry.coords[0] == pytest.approx((311000, -2578000))


def test_geopackage_and_shapefile(tmp_path):
    import pyogrio.raw
    import shapely

    geom = shapely.to_wkb(np.array([shapely.Polygon([(0, 0), (1000, 0), (1000, 500)])]))
    for name, driver in (("f.gpkg", "GPKG"), ("f.shp", "ESRI Shapefile")):
        pyogrio.raw.write(tmp_path / name, geom, field_data=[np.array([1])], fields=["k"],
                          geometry_type="Polygon", crs="EPSG:3413", driver=driver)
        poly = read_polygon(tmp_path / name)
        assert poly.area == pytest.approx(250_000)


@pytest.mark.parametrize("content, msg", [(None, "not found"), ("not json at all", "cannot read")])
def test_vector_errors(tmp_path, content, msg):
    p = tmp_path / "bad.geojson"
    if content:
        p.write_text(content)
    with pytest.raises(MelangeError, match=msg) as e:
        read_lines(p)
    assert str(p) in str(e.value)


def test_no_polygon(tmp_path):
    p = _geojson(tmp_path / "l.geojson", [_line([[0, 0], [1, 1]])])
    with pytest.raises(MelangeError, match="no polygon"):
        read_polygon(p)


def test_parse_point():
    assert parse_point("311000.5,-2578000") == (311000.5, -2578000.0)
    for bad in ("1,2,3", "a,b", "nan,1"):
        with pytest.raises(MelangeError):
            parse_point(bad)


def _tif(path, arr, x0=300000.0, y0=-2570000.0, res=10.0, crs="EPSG:3413", nodata=-9999.0):
    with rasterio.open(path, "w", driver="GTiff", width=arr.shape[1], height=arr.shape[0], count=1,
                       dtype="float32", crs=crs, transform=from_origin(x0, y0, res, res),
                       nodata=nodata) as dst:
        dst.write(arr.astype("float32"), 1)
    return path


def test_bilinear_exact_on_plane_and_nan_near_nodata(tmp_path):
    yy, xx = np.mgrid[0:50, 0:60]
    x0, y0, res = 300000.0, -2570000.0, 10.0
    cx = x0 + (xx + 0.5) * res
    cy = y0 - (yy + 0.5) * res
    plane = 0.01 * (cx - x0) - 0.02 * (cy - y0) + 5
    plane[10, 10] = -9999
    with open_raster(_tif(tmp_path / "p.tif", plane)) as src:
        g = read_window(src, (x0 + 100, y0 - 400, x0 + 500, y0 - 200))
    px = np.array([x0 + 333.3, x0 + 105.0])
    py = np.array([y0 - 251.7, y0 - 105.0])
    v = g.bilinear(px, py)
    assert v[0] == pytest.approx(0.01 * 333.3 + 0.02 * 251.7 + 5, abs=1e-4)
    assert np.isnan(v[1])
    assert np.isnan(g.bilinear(np.array([x0 - 50.0]), np.array([y0 - 50.0])))[0]


def test_read_window_outside_returns_none(tmp_path):
    with open_raster(_tif(tmp_path / "p.tif", np.ones((10, 10)))) as src:
        assert read_window(src, (0, 0, 10, 10)) is None


def test_raster_errors(tmp_path):
    with pytest.raises(MelangeError, match="not found"):
        with open_raster(tmp_path / "missing.tif"):
            pass
    bad = tmp_path / "bad.tif"
    bad.write_bytes(b"this is no tiff")
    with pytest.raises(MelangeError, match="cannot read"):
        with open_raster(bad):
            pass
    nocrs = _tif(tmp_path / "nocrs.tif", np.ones((4, 4)), crs=None)
    with pytest.raises(MelangeError, match="no CRS"):
        with open_raster(nocrs):
            pass


def test_broken_geotransform(realdata):
    p = real(realdata, "dem/pgc_workshop2024/coregistered_nearest.tif")
    with pytest.raises(MelangeError, match="broken georeferencing") as e:
        with open_raster(p):
            pass
    assert str(p) in str(e.value)


def test_grid_bounds_and_centres():
    g = Grid(np.zeros((2, 3)), 10.0, 20.0, 2.0, 4.0, "EPSG:3413")
    assert g.bounds == (10.0, 12.0, 16.0, 20.0)
    xs, ys = g.centres()
    np.testing.assert_allclose(xs, [11, 13, 15])
    np.testing.assert_allclose(ys, [18, 14])


def test_atomic_write_leaves_nothing_on_failure(tmp_path):
    out = tmp_path / "r.json"
    with pytest.raises(RuntimeError):
        with records.atomic_path(out) as tmp:
            Path(tmp).write_text("half")
            raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []
    records.write_json(out, {"a": float("nan"), "b": np.float32(1.5)})
    assert json.loads(out.read_text()) == {"a": None, "b": 1.5}
    with pytest.raises(MelangeError, match="--overwrite"):
        records.write_json(out, {})
    records.write_json(out, {"c": 1}, overwrite=True)
    assert json.loads(out.read_text()) == {"c": 1}


_THREADED_RECORDS = """
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
import numpy as np
from melange_cli.io import records

def one(i):
    p = Path(sys.argv[1]) / f"r{i}.nc"
    records.write_netcdf_arrays(p, {"x": (np.arange(500.0), {})},
                                {"z": (("x",), np.full(500, float(i)), {})}, {"i": i})
    return int(records.read_netcdf_attrs(p, ("i",))["i"])

with ThreadPoolExecutor(2) as ex:
    assert list(ex.map(one, range(400))) == list(range(400))
"""


def test_netcdf_records_from_two_threads_at_once(tmp_path):
    # what Dask's threaded workers do; without io's netCDF lock this crashes the interpreter
    # (segmentation fault in 5 of 5 runs of this script), so it runs in a child process
    import subprocess
    import sys

    res = subprocess.run([sys.executable, "-c", _THREADED_RECORDS, str(tmp_path)],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    assert len(list(tmp_path.glob("r*.nc"))) == 400


def test_read_json_checks(tmp_path):
    p = tmp_path / "x.json"
    p.write_text("{bad")
    with pytest.raises(MelangeError, match="not a readable JSON"):
        records.read_json(p)
    p.write_text('{"a": 1}')
    with pytest.raises(MelangeError, match="lacks b"):
        records.read_json(p, ("b",))


def test_strip_names():
    s = parse_strip_name("SETSM_s2s041_WV01_20190615_102001008A3B4C00_102001008D5E6F00_2m_lsf_seg1_dem.tif")
    assert (s.sensor, s.date) == ("WV01", "2019-06-15")
    assert s.strip_id.endswith("seg1")
    assert parse_strip_name("dem.tif") is None


def test_meta_and_mdf_acquisition_times(tmp_path):
    from melange_cli.io.strips import meta_acquisition_time, meta_path

    strip = tmp_path / "SETSM_s2s041_WV01_20190615_1020010A_1020010B_2m_lsf_seg1_dem.tif"
    strip.write_bytes(b"")
    assert meta_path(strip) is None
    mdf = tmp_path / "SETSM_s2s041_WV01_20190615_1020010A_1020010B_2m_lsf_seg1_mdf.txt"
    mdf.write_text('  IMAGE_1\n    acqTime = "2019-06-15T14:10:01.5Z";\n  IMAGE_2\n'
                   '    acqTime = "2019-06-15T14:11:01.5Z";\n')
    assert meta_path(strip) == mdf
    assert meta_acquisition_time(mdf).isoformat() == "2019-06-15T14:10:31.500000+00:00"
    meta = tmp_path / strip.name.replace("_dem.tif", "_meta.txt")
    meta.write_text("Image_1_Acquisition_time=2019-06-15T14:09:41.000000Z\n"
                    "Image_2_Acquisition_time=2019-06-15T14:10:41.000000Z\nImage 1=x.tif\n")
    assert meta_path(strip) == meta  # meta.txt first
    assert meta_acquisition_time(meta).isoformat() == "2019-06-15T14:10:11+00:00"
