"""Any polar region (issue 26 item 2): the pipeline CRS follows the source (EPSG:3413 north of
60°N, EPSG:3031 south of 60°S, or --crs / a config's crs), typed points carry their CRS, a
REMA-like southern scene goes end to end, and `strips search` works over a REMA index."""

import json
import threading

import numpy as np
import pytest
from click.testing import CliRunner
from pyproj import Transformer

from melange_cli.cli import cli
from melange_cli.config import ConfigError, check_pipeline_point, pipeline_point, terminus_config_from_dict
from melange_cli.errors import MelangeError
from melange_cli.geo import choose_crs, crs_for_latitude, pipeline_crs, use_pipeline_crs
from melange_cli.pipeline.profile import ProfileOptions
from melange_cli.pipeline.register import RegisterOptions
from melange_cli.pipeline.run import run_profile, run_register
from melange_cli.synthetic.strips import SceneSpec, make_scene
from tests.conftest import SAMPLE

Z0_TOL_M = 0.5  # |Z0 - truth| at the default dz (tests/science/test_accuracy.py: within dz)
OFFSET_TOL_M = 0.05


def invoke(*args, ok=True):
    res = CliRunner().invoke(cli, [str(a) for a in args])
    if ok:
        assert res.exit_code == 0, res.output
    return res


# --------------------------------------------------------------------------- the CRS in force
def test_crs_for_latitude_and_the_default():
    assert crs_for_latitude(66.4) == "EPSG:3413" and crs_for_latitude(60.0) == "EPSG:3413"
    assert crs_for_latitude(-75.0) == "EPSG:3031" and crs_for_latitude(-60.0) == "EPSG:3031"
    with pytest.raises(MelangeError, match=r"latitude 12\.5° .*--crs"):
        crs_for_latitude(12.5)
    assert pipeline_crs() == "EPSG:3413"


def test_use_pipeline_crs_nests_and_restores():
    with use_pipeline_crs("epsg:3031") as crs:
        assert crs == pipeline_crs() == "EPSG:3031"
        with use_pipeline_crs(None):  # None keeps the CRS in force
            assert pipeline_crs() == "EPSG:3031"
        with use_pipeline_crs("3413"):
            assert pipeline_crs() == "EPSG:3413"
        assert pipeline_crs() == "EPSG:3031"
    assert pipeline_crs() == "EPSG:3413"
    with pytest.raises(MelangeError, match="CRS pyproj knows"), use_pipeline_crs("EPSG:99999"):
        pass


def test_a_new_thread_starts_in_the_default_crs():
    """Why the catalog and timeseries pass the CRS to their workers instead of inheriting it."""
    seen = []
    with use_pipeline_crs("EPSG:3031"):
        t = threading.Thread(target=lambda: seen.append(pipeline_crs()))
        t.start()
        t.join()
    assert seen == ["EPSG:3413"]


@pytest.mark.skipif(not (SAMPLE / "truth.json").exists(), reason="no sample scene")
def test_greenland_sources_stay_in_epsg3413():
    from melange_cli.sources import open_source

    truth = json.loads((SAMPLE / "truth.json").read_text())
    with open_source(SAMPLE / truth["files"]["strip"]) as src:
        lon, lat = src.centre_lonlat()
        assert 66 < lat < 67 and -39 < lon < -37
        assert choose_crs(None, src) == "EPSG:3413"
        assert choose_crs("EPSG:3031", src) == "EPSG:3031"  # --crs wins


def test_a_source_between_60s_and_60n_asks_for_crs(tmp_path):
    import rasterio
    from rasterio.transform import from_origin

    path = tmp_path / "equator_dem.tif"
    with rasterio.open(path, "w", driver="GTiff", width=8, height=8, count=1, dtype="float32",
                       crs="EPSG:32633", transform=from_origin(500_000, 1_000_000, 2, 2)) as dst:
        dst.write(np.zeros((1, 8, 8), np.float32))
    res = invoke("register", path, "--geoid-height", "0", "--tide-height", "0", "--json", ok=False)
    assert res.exit_code == 1
    assert "lies at 9." in res.output and "--crs" in res.output, res.output


# --------------------------------------------------------------------------- typed points
def test_points_are_checked_against_the_crs_in_force():
    x, y = Transformer.from_crs("EPSG:4326", "EPSG:3031", always_xy=True).transform(-100.0, -75.0)
    with use_pipeline_crs("EPSG:3031"):
        assert check_pipeline_point(x, y, "--seaward") == (x, y)
        with pytest.raises(MelangeError, match=r"outside the area of use of EPSG:3031 \(south of 60°S\)"):
            check_pipeline_point(1e8, 1e8, "--seaward")
        with pytest.raises(MelangeError, match="looks like degrees.*--seaward-crs EPSG:4326"):
            check_pipeline_point(-100.0, -75.0, "--seaward")
        px, py = pipeline_point((-100.0, -75.0), "EPSG:4326", "--seaward")
        assert (px, py) == pytest.approx((x, y), abs=1e-6)
    with pytest.raises(MelangeError, match=r"EPSG:3413 \(north of 60°N\)"):
        check_pipeline_point(1e9, 1e9, "--seaward")
    with pytest.raises(MelangeError, match="outside the area of use of the pipeline CRS EPSG:3413"):
        pipeline_point((-100.0, -75.0), "EPSG:4326", "--seaward")  # Antarctica, Arctic CRS
    with pytest.raises(MelangeError, match="not LON,LAT"):
        pipeline_point((-2e6, 1e6), "EPSG:4326", "--seaward")


def _config(tmp_path, **keys) -> dict:
    for name in ("fjord.geojson", "rock.geojson", "mosaic.tif", "terminus.geojson"):
        (tmp_path / name).write_text("x")
    doc = {"id": "t", "fjord": "fjord.geojson", "rock": "rock.geojson", "mosaic": "mosaic.tif",
           "terminus": "terminus.geojson", "geoid_height": 0.0, "tide_height": 0.0}
    doc.update(keys)
    return doc


def test_config_crs_and_a_lon_lat_seaward(tmp_path):
    cfg = terminus_config_from_dict(_config(tmp_path, seaward={"lon": -100.0, "lat": -75.0}),
                                    tmp_path)
    assert cfg.crs == "EPSG:3031"  # implied by the point
    x, y = Transformer.from_crs("EPSG:4326", "EPSG:3031", always_xy=True).transform(-100.0, -75.0)
    assert cfg.seaward == pytest.approx((x, y), abs=1e-6)
    cfg = terminus_config_from_dict(_config(tmp_path, crs="epsg:3031", seaward=[x, y]), tmp_path)
    assert cfg.crs == "EPSG:3031" and cfg.seaward == (x, y)
    north = terminus_config_from_dict(_config(tmp_path, seaward=[312165.7, -2577327.0]), tmp_path)
    assert north.crs is None and north.seaward == (312165.7, -2577327.0)
    with pytest.raises(ConfigError) as exc:
        terminus_config_from_dict(_config(tmp_path, crs="EPSG:nope", seaward={"x": 1}), tmp_path)
    problems = dict(exc.value.problems)
    assert "CRS pyproj knows" in problems["crs"]
    with pytest.raises(ConfigError) as exc:
        terminus_config_from_dict(_config(tmp_path, seaward={"lon": -38.2, "lat": 6.35}), tmp_path)
    assert 'crs = "EPSG:xxxx"' in dict(exc.value.problems)["seaward"]
    with pytest.raises(ConfigError) as exc:
        terminus_config_from_dict(_config(tmp_path, crs="EPSG:3031", seaward=[-100.0, -75.0]),
                                  tmp_path)
    assert "seaward = {lon = LON, lat = LAT}" in dict(exc.value.problems)["seaward"]


# --------------------------------------------------------------------------- a REMA-like scene
@pytest.fixture(scope="module")
def south(tmp_path_factory):
    out = tmp_path_factory.mktemp("south") / "scene"
    res = invoke("synth", "strips", out, "--hemisphere", "south")
    assert "scene written" in res.output
    truth = json.loads((out / "truth.json").read_text())
    files = {k: out / v for k, v in truth["files"].items()}
    lon, lat = Transformer.from_crs("EPSG:3031", "EPSG:4326", always_xy=True).transform(
        *truth["seaward_xy"])
    return out, truth, files, (lon, lat)


def test_southern_scene_is_in_epsg3031(south):
    import netCDF4
    import rasterio

    d, truth, f, (lon, lat) = south
    assert truth["crs"] == "EPSG:3031" and truth["spec"]["hemisphere"] == "south"
    assert -76 < lat < -74 and -101 < lon < -99
    for key in ("strip", "mosaic"):
        with rasterio.open(f[key]) as src:
            assert src.crs.to_epsg() == 3031
    assert f["geoid_nc"].name == "geoid_3031.nc"
    with netCDF4.Dataset(f["geoid_nc"]) as ds:
        assert ds["mapping"].getncattr("epsg_code") == "EPSG:3031"
        assert ds["mapping"].getncattr("latitude_of_projection_origin") == -90.0
    fjord = json.loads(f["fjord"].read_text())
    assert fjord["crs"]["properties"]["name"].endswith("EPSG::3031")
    rock = json.loads(f["rock_segments"].read_text())  # RFC 7946 lon/lat
    lon0, lat0 = rock["features"][0]["geometry"]["coordinates"][0]
    assert -76 < lat0 < -74 and -101 < lon0 < -99
    assert truth["geoid_bilinear_max_error_m"] < 1e-3
    assert "+lat_0=-90" in f["meta"].read_text()
    north = make_scene(SceneSpec()).truth  # the same draws: the same scene, elsewhere
    assert (truth["z0_m"], truth["offset_m"]) == (north["z0_m"], north["offset_m"])


def test_register_and_profile_recover_the_truth(south, tmp_path):
    d, truth, f, (lon, lat) = south
    for geoid in (f["geoid_nc"], f["geoid_tif"]):  # both grid kinds
        reg = run_register(str(f["strip"]), RegisterOptions(
            mosaic=str(f["mosaic"]), rock=str(f["rock_segments"]), fjord=str(f["fjord"]),
            geoid=str(geoid), tide=str(f["tide"])), str(tmp_path / "reg.json"), overwrite=True)
        assert reg["offset_m"] == pytest.approx(truth["offset_m"], abs=OFFSET_TOL_M)
        assert reg["tide_m"] == pytest.approx(truth["tide_m"], abs=1e-6)
        assert reg["geoid_m"] == pytest.approx(truth["geoid_m"], abs=0.02)
        assert reg["sea_level_ok"] and reg["status"] == "ok"
        assert reg["geoid_grid"]["crs"] == "EPSG:3031"
    for dz in (0.25, 0.5, 1.0):
        prof = run_profile(str(f["strip"]), str(f["terminus"]), str(f["fjord"]),
                           tuple(truth["seaward_xy"]), None, ProfileOptions(dz=dz),
                           registration=str(tmp_path / "reg.json"))
        assert abs(prof["z0_m"] - truth["z0_m"]) <= dz, (dz, prof["z0_m"], truth["z0_m"])
        assert prof["terminus_properties"]["date"].startswith(truth["terminus_date"])


def test_cli_steps_with_a_lon_lat_seaward(south, tmp_path):
    d, truth, f, (lon, lat) = south
    invoke("register", f["strip"], "--mosaic", f["mosaic"], "--rock", f["rock_segments"],
           "--fjord", f["fjord"], "--geoid", f["geoid_nc"], "--tide", f["tide"],
           "-o", tmp_path / "reg.json")
    common = ["profile", f["strip"], "--registration", tmp_path / "reg.json", "--terminus",
              f["terminus"], "--fjord", f["fjord"], "--json"]
    metres = json.loads(invoke(*common, "--seaward", ",".join(map(str, truth["seaward_xy"])),
                               "--write-terminus", tmp_path / "front.geojson").stdout)
    degrees = json.loads(invoke(*common, "--seaward", f"{lon},{lat}",
                                "--seaward-crs", "EPSG:4326").stdout)
    assert abs(metres["z0_m"] - truth["z0_m"]) <= Z0_TOL_M
    assert degrees["z0_m"] == metres["z0_m"]
    front = json.loads((tmp_path / "front.geojson").read_text())  # lon/lat, from EPSG:3031
    flon, flat = np.array(front["features"][0]["geometry"]["coordinates"]).mean(0)
    assert -76 < flat < -74 and -101 < flon < -99
    # degrees without --seaward-crs, and an Antarctic point in the Arctic CRS, are refused
    res = invoke(*common, "--seaward", f"{lon},{lat}", ok=False)
    assert res.exit_code == 1 and "--seaward-crs EPSG:4326" in res.output
    res = invoke(*common, "--seaward", f"{lon},{lat}", "--seaward-crs", "EPSG:4326",
                 "--crs", "EPSG:3413", ok=False)
    assert res.exit_code == 1 and "EPSG:3413" in res.output


def _south_config(tmp_path, south, seaward: str, crs: str | None = None):
    d, truth, f, _ = south
    lines = ['id = "pine_island_synthetic"', 'name = "Pine Island-like (synthetic)"',
             'region = "ASE"', f'fjord = "{f["fjord"]}"', f"seaward = {seaward}",
             f'rock = "{f["rock_segments"]}"', f'mosaic = ["{f["mosaic"]}"]',
             f'terminus = "{f["terminus"]}"', f'geoid = "{f["geoid_nc"]}"',
             f'tide = "{f["tide"]}"', f'strips = "{d}"']
    if crs:
        lines.insert(3, f'crs = "{crs}"')
    path = tmp_path / "south.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_run_and_check_config(south, tmp_path):
    d, truth, f, (lon, lat) = south
    by_lonlat = _south_config(tmp_path, south, f"{{lon = {lon}, lat = {lat}}}")
    res = invoke("check-config", by_lonlat)
    assert "ok" in res.output
    a = json.loads(invoke("run", f["strip"], "--terminus-config", by_lonlat, "-o",
                          tmp_path / "a", "--json", "--no-plot").stdout)
    assert abs(a["z0_m"] - truth["z0_m"]) <= Z0_TOL_M
    assert a["offset_m"] == pytest.approx(truth["offset_m"], abs=OFFSET_TOL_M)
    assert a["status"] == "ok"
    x, y = truth["seaward_xy"]
    by_metres = _south_config(tmp_path, south, f"[{x}, {y}]", crs="EPSG:3031")
    b = json.loads(invoke("run", f["strip"], "--terminus-config", by_metres, "-o",
                          tmp_path / "b", "--json", "--no-plot").stdout)
    assert b["z0_m"] == pytest.approx(a["z0_m"], abs=1e-9)
    reg = json.loads((tmp_path / "b" / "registration.json").read_text())
    assert reg["geoid_grid"]["crs"] == "EPSG:3031"


def test_catalog_in_a_worker_thread(south, tmp_path):
    """process_strip gets the catalog's CRS, so it works where the context is not inherited."""
    from melange_cli.io.configs import read_terminus_config
    from melange_cli.pipeline.catalog import process_strip

    d, truth, f, (lon, lat) = south
    cfg = read_terminus_config(_south_config(tmp_path, south, f"{{lon = {lon}, lat = {lat}}}"))
    rows = []
    t = threading.Thread(target=lambda: rows.append(process_strip(f["strip"], cfg, tmp_path / "r",
                                                                  crs="EPSG:3031")))
    t.start()
    t.join()
    assert rows[0]["status"] == "ok", rows[0]["reason"]
    assert abs(rows[0]["z0_m"] - truth["z0_m"]) <= Z0_TOL_M


def test_catalog_and_timeseries(south, tmp_path):
    import pandas as pd

    d, truth, f, (lon, lat) = south
    x, y = truth["seaward_xy"]
    cfg = _south_config(tmp_path, south, f"[{x}, {y}]")  # no crs: the fjord's polar CRS
    invoke("catalog", d, "--terminus", cfg, "-o", tmp_path / "cat.csv")
    cat = pd.read_csv(tmp_path / "cat.csv")
    assert len(cat) == 1 and cat.status[0] == "ok", cat.reason[0]
    assert abs(cat.z0_m[0] - truth["z0_m"]) <= Z0_TOL_M
    assert cat.offset_m[0] == pytest.approx(truth["offset_m"], abs=OFFSET_TOL_M)
    invoke("timeseries", d, "--pattern", "*_dem.tif", "--terminus", f["terminus"], "--fjord",
           f["fjord"], "--seaward", f"{lon},{lat}", "--seaward-crs", "EPSG:4326", "--geoid",
           f["geoid_nc"], "--tide", f["tide"], "--mosaic", f["mosaic"], "--rock",
           f["rock_segments"], "--z0-stat", "max", "--z0-within", "200", "-o",
           tmp_path / "series.csv", "--no-progress")
    series = pd.read_csv(tmp_path / "series.csv")
    assert len(series) == 1 and series.status[0] == "ok", series.reason[0]
    assert series.z0_m[0] == pytest.approx(cat.z0_m[0], abs=1e-6)


# --------------------------------------------------------------------------- REMA strip index
def test_strips_search_over_a_rema_index(south, tmp_path):
    from tests.io.test_strip_index import strip, write_index

    pytest.importorskip("pyarrow")
    d, truth, f, _ = south
    x0, y0, x1, y1 = _fjord_box(f["fjord"])
    w = x1 - x0
    rema = [strip("FULL", "2019-12-15T14:00:00", (x0 - 100, y0 - 100, x1 + 100, y1 + 100)),
            strip("HALF", "2020-01-10T10:00:00", (x0 - 100, y0 - 100, x0 + w / 2, y1 + 100)),
            strip("AWAY", "2020-02-01T10:00:00", (x1 + 5000, y0, x1 + 5000 + w, y1))]
    for crs in ("EPSG:3031", "OGC:CRS84"):
        with use_pipeline_crs("EPSG:3031"):  # the boxes are EPSG:3031 metres
            index = write_index(tmp_path / f"rema_{crs[-4:]}.parquet", rema, crs=crs)
        out = tmp_path / f"found_{crs[-4:]}.gpkg"
        res = invoke("strips", "search", "--index", index, "--fjord", f["fjord"], "-o", out,
                     "--json")
        rows = {r["dem_id"].split("_")[4]: r for r in json.loads(res.stdout)["strips"]}
        assert set(rows) == {"FULL", "HALF"}, (crs, rows)
        assert rows["FULL"]["overlap"] == pytest.approx(1.0, abs=1e-6)
        assert 0.3 < rows["HALF"]["overlap"] < 0.7
        import pyogrio

        assert pyogrio.read_info(out)["crs"] == "EPSG:3031"


def _fjord_box(path):
    from melange_cli.io.vectors import read_polygon

    with use_pipeline_crs("EPSG:3031"):
        return read_polygon(path).bounds
