"""`melange strips search` over a strip index (GeoParquet): overlaps, filters, outputs, and the
strip lists `catalog` takes."""

import json
from datetime import datetime

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from melange_cli.cli import cli
from melange_cli.errors import MelangeError
from melange_cli.io.strip_index import dem_url, parse_months, read_strip_list
from melange_cli.pipeline.catalog import find_strips
from tests.conftest import real

pa = pytest.importorskip("pyarrow")
pq = pytest.importorskip("pyarrow.parquet")

FJORD = (300_000.0, -2_580_000.0, 301_000.0, -2_579_000.0)  # a 1 km square, EPSG:3413 m
BUCKET = "pgc-opendata-dems.s3.us-west-2.amazonaws.com/arcticdem/strips/s2s041/2m/n66w035"
BROWSER = "https://polargeospatialcenter.github.io/stac-browser/#/external/"


def run(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


def fjord_file(tmp_path, box=FJORD):
    x0, y0, x1, y1 = box
    ring = [[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]]
    doc = {"type": "FeatureCollection",
           "crs": {"type": "name", "properties": {"name": "urn:ogc:def:crs:EPSG::3413"}},
           "features": [{"type": "Feature", "properties": {},
                         "geometry": {"type": "Polygon", "coordinates": [ring]}}]}
    p = tmp_path / "fjord.geojson"
    p.write_text(json.dumps(doc))
    return p


def strip(name, date, box, rmse=0.5, cloud=0.1, hours=0.0):
    t = datetime.fromisoformat(date)
    return {"dem_id": f"SETSM_s2s041_WV01_{t:%Y%m%d}_{name}_2m_lsf_seg1", "box": box,
            "acqdate1": t, "acqdate2": t + pd.Timedelta(hours=hours), "rmse": rmse,
            "cloud_area_percent": cloud}


STRIPS = [  # footprints covering 0, 50 and 100 % of the fjord, and 25 % for the filters
    strip("NONE", "2019-06-15T14:00:00", (305_000, -2_580_000, 306_000, -2_579_000)),
    strip("HALF", "2019-03-01T12:00:00", (299_000, -2_581_000, 300_500, -2_578_000)),
    strip("FULL", "2018-11-20T16:00:00", (299_500, -2_580_500, 301_500, -2_578_500), rmse=-1.0),
    strip("QUARTER", "2020-01-10T10:00:00", (300_750, -2_580_500, 302_000, -2_578_000),
          cloud=0.6, hours=10.0),
]


def write_index(path, strips=STRIPS, crs="OGC:CRS84", drop=(), geo=True):
    """A GeoParquet index like PGC's: WKB footprints in ``crs``, PGC's column names."""
    import shapely
    from pyproj import CRS

    from melange_cli.geo import geometry_to_crs

    geoms = [geometry_to_crs(shapely.box(*s["box"]), CRS.from_user_input(crs).to_wkt())
             for s in strips]
    cols = {
        "dem_id": pa.array([s["dem_id"] for s in strips]),
        "acqdate1": pa.array([s["acqdate1"] for s in strips], pa.timestamp("us")),
        "acqdate2": pa.array([s["acqdate2"] for s in strips], pa.timestamp("us")),
        "sensor1": pa.array(["WV01"] * len(strips)),
        "rmse": pa.array([s["rmse"] for s in strips]),
        "cloud_area_percent": pa.array([s["cloud_area_percent"] for s in strips]),
        "fileurl": pa.array([f"https://data.pgc.umn.edu/x/{s['dem_id']}.tar.gz" for s in strips]),
        "s3url": pa.array([f"{BROWSER}{BUCKET}/{s['dem_id']}.json" for s in strips]),
        "geom": pa.array(shapely.to_wkb(geoms).tolist(), pa.binary()),
    }
    table = pa.table({k: v for k, v in cols.items() if k not in drop})
    if geo:
        meta = {"version": "1.0.0", "primary_column": "geom",
                "columns": {"geom": {"encoding": "WKB", "geometry_types": ["Polygon"],
                                     "crs": CRS.from_user_input(crs).to_json_dict()}}}
        table = table.replace_schema_metadata({b"geo": json.dumps(meta).encode()})
    pq.write_table(table, path)
    return path


@pytest.fixture
def index(tmp_path):
    return write_index(tmp_path / "index.parquet")


def search(tmp_path, index, *extra, out="strips.csv"):
    res = run("strips", "search", "--index", index, "--fjord", fjord_file(tmp_path),
              "-o", tmp_path / out, "--json", *extra)
    return res


def test_overlap_is_the_fraction_of_the_fjord_covered(tmp_path, index):
    res = search(tmp_path, index)
    assert res.exit_code == 0, res.output
    rows = json.loads(res.stdout)["strips"]
    by_id = {r["dem_id"].split("_")[4]: r for r in rows}
    assert set(by_id) == {"HALF", "FULL", "QUARTER"}  # no overlap, no row
    assert by_id["HALF"]["overlap"] == pytest.approx(0.5, abs=1e-6)
    assert by_id["FULL"]["overlap"] == pytest.approx(1.0, abs=1e-6)
    assert by_id["QUARTER"]["overlap"] == pytest.approx(0.25, abs=1e-6)
    csv = pd.read_csv(tmp_path / "strips.csv")
    assert list(csv.columns[:4]) == ["dem_id", "acqdate", "overlap", "fileurl"]
    assert list(csv.acqdate) == sorted(csv.acqdate)  # by date
    assert list(csv.acqdate) == ["2018-11-20T16:00:00Z", "2019-03-01T12:00:00Z", "2020-01-10T15:00:00Z"]
    # the DEM COG beside the STAC item, not the .tar.gz archive
    assert csv.fileurl[0] == f"https://{BUCKET}/{csv.dem_id[0]}_dem.tif"
    assert csv.archive_url[0].endswith(".tar.gz")


def test_index_in_epsg3413_gives_the_same_overlaps(tmp_path):
    idx = write_index(tmp_path / "i3413.parquet", crs="EPSG:3413")
    res = search(tmp_path, idx)
    assert res.exit_code == 0, res.output
    assert [r["overlap"] for r in json.loads(res.stdout)["strips"]] == pytest.approx([1.0, 0.5, 0.25])


def test_filters(tmp_path, index):
    def ids(*extra):
        res = search(tmp_path, index, "--overwrite", *extra)
        assert res.exit_code == 0, res.output
        return [r["dem_id"].split("_")[4] for r in json.loads(res.stdout)["strips"]]

    assert ids("--min-overlap", "0.5") == ["FULL", "HALF"]
    assert ids("--min-overlap", "0.51") == ["FULL"]
    assert ids("--start", "2019-01-01") == ["HALF", "QUARTER"]
    assert ids("--end", "2019-03-01") == ["FULL", "HALF"]  # the end day is included
    assert ids("--end", "2019-02-28") == ["FULL"]
    assert ids("--months", "11-2") == ["FULL", "QUARTER"]  # wraps over the new year
    assert ids("--months", "3") == ["HALF"]
    assert ids("--max-rmse", "1") == ["HALF", "QUARTER"]  # rmse -1 is unknown, not below 1
    assert ids("--max-cloud", "0.5") == ["FULL", "HALF"]
    res = search(tmp_path, index, "--overwrite", "--months", "3-10", "--max-rmse", "1")
    assert json.loads(res.stdout)["counts"] == {"index": 4, "months": 2, "rmse": 2, "overlap": 1}
    assert json.loads(res.stdout)["columns"]["rmse"] == "rmse"


def test_a_filter_whose_column_is_missing_is_refused(tmp_path):
    idx = write_index(tmp_path / "nocloud.parquet", drop=("cloud_area_percent",))
    res = search(tmp_path, idx, "--max-cloud", "0.2")
    assert res.exit_code == 1
    assert res.output.strip().count("\n") == 0
    assert "--max-cloud needs the index column 'cloud_area_percent'" in res.output
    assert not (tmp_path / "strips.csv").exists()
    assert search(tmp_path, idx).exit_code == 0  # without the filter the index is fine


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"geo": False}, "not a GeoParquet file"),
    ({"drop": ("acqdate1", "acqdate2")}, "no acquisition-time column"),
    ({"drop": ("fileurl", "s3url")}, "no URL column"),
])
def test_bad_indexes_are_one_line(tmp_path, kwargs, message):
    idx = write_index(tmp_path / "bad.parquet", **kwargs)
    res = search(tmp_path, idx)
    assert res.exit_code == 1 and message in res.output, res.output
    assert res.output.strip().count("\n") == 0


def test_outputs_are_checked_first_and_gpkg_holds_the_footprints(tmp_path, index):
    import pyogrio
    import shapely

    (tmp_path / "strips.csv").write_text("keep me\n")
    res = search(tmp_path, index)
    assert res.exit_code == 1 and "exists" in res.output
    assert (tmp_path / "strips.csv").read_text() == "keep me\n"
    res = search(tmp_path, index, out="strips.gpkg")
    assert res.exit_code == 0, res.output
    info = pyogrio.read_info(tmp_path / "strips.gpkg", layer="strips")
    assert info["features"] == 3 and info["crs"] == "EPSG:3413"
    meta, _, wkb, fields = pyogrio.raw.read(tmp_path / "strips.gpkg")
    cols = dict(zip(meta["fields"], fields, strict=True))
    fjord = shapely.box(*FJORD)
    geoms = shapely.from_wkb(wkb)
    np.testing.assert_allclose(shapely.area(shapely.intersection(geoms, fjord)) / fjord.area,
                               cols["overlap"], atol=1e-6)
    assert list(read_strip_list(tmp_path / "strips.gpkg")) == list(cols["fileurl"])


def test_parse_months_and_dem_url():
    assert parse_months("3-10") == frozenset(range(3, 11))
    assert parse_months("11-2") == frozenset({11, 12, 1, 2})
    assert parse_months("1,6-7") == frozenset({1, 6, 7})
    for bad in ("0-3", "13", "summer", "3-"):
        with pytest.raises(MelangeError, match="--months"):
            parse_months(bad)
    assert dem_url("https://x/a.tar.gz", f"{BROWSER}{BUCKET}/a.json") == f"https://{BUCKET}/a_dem.tif"
    assert dem_url("https://x/a_dem.tif", None) == "https://x/a_dem.tif"
    assert dem_url("https://x/a.tar.gz", None) == "https://x/a.tar.gz"


def test_find_strips_reads_strip_lists(tmp_path):
    (tmp_path / "data").mkdir()
    local = tmp_path / "data" / "SETSM_s2s041_WV01_20190615_A_B_2m_lsf_seg1_dem.tif"
    local.write_bytes(b"II*\x00")
    url = "https://example.org/strips/SETSM_s2s041_WV01_20190616_A_B_2m_lsf_seg1_dem.tif"
    (tmp_path / "list.csv").write_text(f"dem_id,path\na,data/{local.name}\nb,{url}\n")
    assert find_strips([tmp_path / "list.csv"]) == [local.resolve(), url]
    assert find_strips([url, url]) == [url]
    (tmp_path / "catalog.csv").write_text("strip,status\nx,ok\n")
    with pytest.raises(MelangeError, match="no fileurl or path column"):
        find_strips([tmp_path / "catalog.csv"])
    (tmp_path / "holes.csv").write_text("fileurl\nhttps://a/b_dem.tif\n\"\"\n")
    with pytest.raises(MelangeError, match="empty in 1 row"):
        find_strips([tmp_path / "holes.csv"])


# ----------------------------------------------------------------------------- real index
PDEMTOOLS_BOX = (459_000, -2_539_000, 473_000, -2_528_000)  # pdemtools' tests/test_search.py


def test_real_index_subset(realdata, tmp_path):
    """PGC's index around K.I.V. Steenstrup Nordre Bræ (63 strips, footprints in CRS84): the
    search pdemtools' own test makes finds its 6 strips."""
    idx = real(realdata, "misc/test_arcticdem_index_kiv_steenstrup.parquet")
    fjord = fjord_file(tmp_path, PDEMTOOLS_BOX)
    res = run("strips", "search", "--index", idx, "--fjord", fjord, "-o", tmp_path / "all.csv",
              "--json")
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert out["counts"] == {"index": 63, "overlap": 63}
    assert out["columns"]["time"] == ["acqdate1", "acqdate2"]
    res = run("strips", "search", "--index", idx, "--fjord", fjord, "--start", "2017-01-01",
              "--end", "2022-12-31", "--months", "6-9", "--min-overlap", "0.7",
              "-o", tmp_path / "summer.csv")
    assert res.exit_code == 0, res.output
    rows = pd.read_csv(tmp_path / "summer.csv")
    assert len(rows) == 16 and (rows.overlap >= 0.7).all()
    t1, t2 = pd.to_datetime(rows.acqdate1), pd.to_datetime(rows.acqdate2)
    # pdemtools' remaining filters: years 2017 and 2021, a baseline within 24 h, WorldView only
    keep = (pd.to_datetime(rows.acqdate).dt.year.isin([2017, 2021])
            & ((t2 - t1).abs() <= pd.Timedelta(hours=24))
            & rows.sensor1.isin(["WV01", "WV02", "WV03"]) & rows.sensor2.isin(["WV01", "WV02", "WV03"]))
    assert keep.sum() == 6
    assert rows.fileurl.str.match(r"https://pgc-opendata-dems\.s3\.us-west-2\.amazonaws\.com/"
                                  r"arcticdem/strips/s2s041/2m/n66w035/SETSM_.*_dem\.tif$").all()
    res = run("strips", "search", "--index", idx, "--fjord", fjord, "--max-rmse", "1",
              "--max-cloud", "0.2", "-o", tmp_path / "good.csv", "--json")
    counts = json.loads(res.stdout)["counts"]
    assert counts == {"index": 63, "rmse": 43, "cloud": 28, "overlap": 28}
