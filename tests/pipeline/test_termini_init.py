"""`melange termini init`: a terminus config from one point, the fjord found from the mosaic.

Acceptance (issue: from a glacier to its Z0 series with nothing drawn by hand): on generated
scenes of each geometry (straight, oblique, curved) and strip resolution (2, 4, 8 m), from one
point on the mélange, the fjord found covers >= 90 % of the true water and mélange within the
radius and puts <= 10 % of its own area on rock or glacier; `melange run` with the written
config gives Z0 within 0.1 m and the offset within 0.02 m of the hand-made config's.
"""

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from melange_cli.cli import cli
from melange_cli.geo import to_crs
from melange_cli.synthetic.strips import GLACIER, ROCK, SceneSpec, make_scene

SCENES = {  # name: (synth options)
    "straight_2m": ["--seed", "2", "--angle", "0", "--obliquity", "0", "--strip-resolution", "2"],
    "oblique_4m": ["--seed", "3", "--angle", "50", "--obliquity", "30", "--strip-resolution", "4"],
    "curved_8m": ["--seed", "4", "--angle", "120", "--curvature", "0.05", "--obliquity", "-10",
                  "--strip-resolution", "8"],
    "antarctic_2m": ["--hemisphere", "south", "--seed", "2"],  # EPSG:3031, about 75°S 100°W
}


def invoke(*args):
    return CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)


def scene_crs(scene: Path) -> str:
    return json.loads((scene / "truth.json").read_text())["crs"]


def lonlat(x: float, y: float, crs: str = "EPSG:3413") -> str:
    lon, lat = to_crs(x, y, crs, "EPSG:4326")
    return f"{float(lon):.6f},{float(lat):.6f}"


def hand_config(scene: Path, out: Path, rock: str | None = None) -> Path:
    """The scene's own files as a terminus config (the hand-drawn fjord, seaward point, rock
    segments and terminus lines; ``rock`` replaces the segments, e.g. with "auto")."""
    seaward = [float(v) for v in (scene / "seaward.txt").read_text().split(",")]
    text = "\n".join([
        'id = "hand"', f'fjord = "{scene / "fjord.geojson"}"', f"seaward = {seaward}",
        f'rock = "{rock or scene / "rock_segments.geojson"}"',
        f'mosaic = ["{scene / "mosaic_10m.tif"}"]',
        f'terminus = "{scene / "terminus.geojson"}"', f'geoid = "{scene / "geoid_egm_like.tif"}"',
        f'tide = "{scene / "tide.csv"}"', f'crs = "{scene_crs(scene)}"'])
    out.write_text(text + "\n")
    return out


def init_args(scene: Path, at: str, out: Path, *more):
    return ["termini", "init", "--at", at, "--mosaic", scene / "mosaic_10m.tif",
            "--geoid", scene / "geoid_egm_like.tif", "--tide", scene / "tide.csv", *more,
            "-o", out]


def overlap_with_truth(scene: Path, fjord_file: Path, point_xy, radius_m: float) -> dict:
    from shapely.geometry import shape

    from melange_cli.geo import geometry_to_crs
    from melange_cli.synthetic.fjord_truth import fjord_overlap

    doc = json.loads(fjord_file.read_text())
    poly = geometry_to_crs(shape(doc["features"][0]["geometry"]), scene_crs(scene), "EPSG:4326")
    return fjord_overlap(scene, poly, point_xy, radius_m)


@pytest.fixture(scope="module", params=sorted(SCENES))
def scene(request, tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp(request.param) / "scene"
    r = invoke("synth", "strips", d, *SCENES[request.param])
    assert r.exit_code == 0, r.output
    return d


def test_found_fjord_and_run_match_the_hand_made_config(scene, tmp_path):
    truth = json.loads((scene / "truth.json").read_text())
    sx, sy = truth["seaward_xy"]
    r = invoke(*init_args(scene, lonlat(sx, sy, truth["crs"]), tmp_path / "cfg", "--id", "found",
                          "--json"))
    assert r.exit_code == 0, r.output
    found = json.loads(r.output)
    assert found["confidence"] >= 0.5 and found["distance_to_ice_cliff_m"] > 0
    assert found["crs"] == truth["crs"]
    ov = overlap_with_truth(scene, tmp_path / "cfg" / "found_fjord.geojson", (sx, sy), 10_000)
    assert ov["coverage"] >= 0.90, ov
    assert ov["on_land"] <= 0.10, ov

    strip = next(scene.glob("*_dem.tif"))
    runs = {}
    for name, cfg in (("found", tmp_path / "cfg" / "found.toml"),
                      ("hand", hand_config(scene, tmp_path / "hand.toml")),
                      ("hand_rock_auto", hand_config(scene, tmp_path / "hra.toml", "auto"))):
        r = invoke("run", strip, "--terminus-config", cfg, "-o", tmp_path / name, "--no-plot",
                   "--json")
        assert r.exit_code == 0, r.output
        runs[name] = json.loads(r.output)
    assert runs["found"]["status"] == "ok"
    assert abs(runs["found"]["z0_m"] - runs["hand"]["z0_m"]) <= 0.1, runs
    # the written config proposes its rock (rock = "auto"): its offset is compared with the
    # hand-drawn fjord's under the same rule, and with the truth (drawn segments are off by up
    # to 0.024 m on these scenes, the proposed rock by under 0.005 m)
    assert abs(runs["found"]["offset_m"] - runs["hand_rock_auto"]["offset_m"]) <= 0.02, runs
    assert abs(runs["found"]["offset_m"] - truth["offset_m"]) <= 0.02, runs


def test_the_written_config_passes_check_config(tmp_path):
    scene = Path(__file__).resolve().parents[2] / "sample_data" / "scene_small"
    truth = json.loads((scene / "truth.json").read_text())
    r = invoke(*init_args(scene, lonlat(*truth["seaward_xy"]), tmp_path, "--name",
                          "Sample Helheim", "--plot", tmp_path / "found.png"))
    assert r.exit_code == 0, r.output
    assert "sample_helheim: fjord" in r.output and "confidence" in r.output
    cfg = tmp_path / "sample_helheim.toml"
    assert invoke("check-config", cfg).exit_code == 0
    assert (tmp_path / "found.png").stat().st_size > 10_000
    doc = json.loads((tmp_path / "sample_helheim_fjord.geojson").read_text())
    lon, lat = doc["features"][0]["geometry"]["coordinates"][0][0]
    assert -40 < lon < -37 and 66 < lat < 67  # RFC 7946 lon/lat
    again = invoke(*init_args(scene, lonlat(*truth["seaward_xy"]), tmp_path, "--name",
                              "Sample Helheim"))
    assert again.exit_code != 0 and "exists" in again.output  # never overwritten silently


@pytest.mark.parametrize("where,message", [
    ("glacier", "on land or on the glacier"),
    ("rock", "on land or on the glacier"),
    ("sea", "no glacier front"),
])
def test_refusals(tmp_path, where, message):
    scene = Path(__file__).resolve().parents[2] / "sample_data" / "scene_small"
    truth = json.loads((scene / "truth.json").read_text())
    sc = make_scene(SceneSpec(**truth["spec"]))
    sx, sy = truth["seaward_xy"]
    if where == "sea":  # the point in the fjord, too small a radius to reach the glacier
        r = invoke(*init_args(scene, lonlat(sx, sy), tmp_path, "--radius", 600))
    else:
        from scipy import ndimage

        code = GLACIER if where == "glacier" else ROCK
        xs, ys = np.meshgrid(np.arange(sx - 3000, sx + 3000, 50.0),
                             np.arange(sy - 3000, sy + 3000, 50.0))
        hit = (sc.classify(xs.ravel(), ys.ravel(), "mosaic") == code).reshape(xs.shape)
        hit = ndimage.binary_erosion(hit, iterations=4)  # 200 m inside: not the low shore
        d = np.where(hit, np.hypot(xs - sx, ys - sy), np.inf).ravel()
        k = int(np.argmin(d))
        r = invoke(*init_args(scene, lonlat(xs.ravel()[k], ys.ravel()[k]), tmp_path))
    assert r.exit_code == 1, r.output
    assert message in r.output and "Traceback" not in r.output
    assert not list(tmp_path.glob("*.toml"))


def test_points_csv_makes_one_config_per_row_and_goes_on(tmp_path):
    scene = Path(__file__).resolve().parents[2] / "sample_data" / "scene_small"
    truth = json.loads((scene / "truth.json").read_text())
    good = lonlat(*truth["seaward_xy"]).split(",")
    csv = tmp_path / "termini.csv"
    csv.write_text(f"id,name,lon,lat\nhel,Helheim,{good[0]},{good[1]}\n"
                   f"bad,Nowhere,{float(good[0]) + 0.5},{good[1]}\n")
    r = CliRunner().invoke(cli, ["termini", "init", "--points", str(csv), "--mosaic",
                                 str(scene / "mosaic_10m.tif"), "--geoid",
                                 str(scene / "geoid_egm_like.tif"), "--tide-height", "0",
                                 "-o", str(tmp_path / "cfg")])
    assert r.exit_code == 3, r.output
    assert (tmp_path / "cfg" / "hel.toml").is_file()
    assert not (tmp_path / "cfg" / "bad.toml").exists()
    assert "bad: failed" in r.output and "1 of 2 termini failed" in r.output


def test_measures_trace_gives_the_point(tmp_path):
    """A MEaSUREs-like trace file (GlacierID field, several glaciers and dates): the point is
    found just seaward of the glacier's newest trace."""
    scene = Path(__file__).resolve().parents[2] / "sample_data" / "scene_small"
    term = json.loads((scene / "terminus.geojson").read_text())
    feats = []
    for k, f in enumerate(term["features"]):
        f["properties"] = {"GlacierID": 7, "Date": f["properties"].get("date", f"2019-0{k + 1}")}
        feats.append(f)
    other = json.loads(json.dumps(feats[0]))
    other["properties"]["GlacierID"] = 8
    term["features"] = [*feats, other]
    traces = tmp_path / "traces.geojson"
    traces.write_text(json.dumps(term))
    r = invoke("termini", "init", "--measures", traces, "--glacier-id", "7", "--mosaic",
               scene / "mosaic_10m.tif", "--geoid", scene / "geoid_egm_like.tif",
               "--tide-height", "0", "--id", "g7", "--json", "-o", tmp_path / "cfg")
    assert r.exit_code == 0, r.output
    assert json.loads(r.output)["distance_to_ice_cliff_m"] < 600
    r = invoke("termini", "init", "--measures", traces, "--glacier-id", "99", "--mosaic",
               scene / "mosaic_10m.tif", "--geoid", scene / "geoid_egm_like.tif",
               "-o", tmp_path / "cfg2")
    assert r.exit_code == 1 and "no trace with GlacierID = 99" in r.output


def test_mosaic_given_as_a_url(tmp_path, monkeypatch):
    """The mosaic read over HTTP (a loopback server with byte ranges) gives the same fjord, and
    the config written keeps the URL (check-config reads it remotely)."""
    import shutil

    from tests.io.test_remote import Server

    for var in ("NO_PROXY", "no_proxy"):
        monkeypatch.setenv(var, "127.0.0.1,localhost")
    scene = Path(__file__).resolve().parents[2] / "sample_data" / "scene_small"
    truth = json.loads((scene / "truth.json").read_text())
    (tmp_path / "www").mkdir()
    shutil.copy(scene / "mosaic_10m.tif", tmp_path / "www" / "mosaic.tif")
    server = Server(tmp_path / "www")
    try:
        url = f"{server.url}/mosaic.tif"
        at = lonlat(*truth["seaward_xy"])
        out = {}
        for name, mosaic in (("local", scene / "mosaic_10m.tif"), ("url", url)):
            r = invoke("termini", "init", "--at", at, "--mosaic", mosaic, "--geoid",
                       scene / "geoid_egm_like.tif", "--tide-height", "0", "--id", name,
                       "--json", "-o", tmp_path / "cfg")
            assert r.exit_code == 0, r.output
            out[name] = json.loads(r.output)
        assert out["url"]["area_km2"] == out["local"]["area_km2"]
        assert out["url"]["seaward_xy"] == out["local"]["seaward_xy"]
        assert url in (tmp_path / "cfg" / "url.toml").read_text()
        assert invoke("check-config", tmp_path / "cfg" / "url.toml").exit_code == 0
    finally:
        server.close()


def test_the_config_text_is_valid_toml_with_its_tables(tmp_path):
    """config_text writes TOML that reads back: top-level keys, `crs` outside EPSG:3413, the
    [profile] table of a non-default cut-off."""
    import tomllib

    from shapely.geometry import box

    from melange_cli.pipeline.termini_init import FoundTerminus, InitOptions, config_text

    summary = {"crs": "EPSG:3031", "cell_m": 10.0, "area_km2": 5.0, "mean_width_m": 1000.0,
               "distance_to_ice_cliff_m": 1200.0, "confidence": 0.9}
    found = FoundTerminus("EPSG:3031", box(0, 0, 1, 1), (-1610063.54, -282089.46), (0.0, 0.0),
                          summary, None, None)
    opts = InitOptions(mosaic="https://example.org/mosaic.tif", geoid="EGM2008",
                       tide_height=0.25, extra={"profile": {"iceberg_max": 25.0}})
    doc = tomllib.loads(config_text("pig", 'Pine "Island"', found, opts, "pig_fjord.geojson"))
    assert doc["id"] == "pig" and doc["name"] == 'Pine "Island"'
    assert doc["seaward"] == [-1610063.5, -282089.5] and doc["crs"] == "EPSG:3031"
    assert doc["mosaic"] == ["https://example.org/mosaic.tif"] and doc["geoid"] == "EGM2008"
    assert doc["terminus"] == doc["rock"] == "auto" and doc["tide_height"] == 0.25
    assert doc["profile"] == {"iceberg_max": 25.0}
