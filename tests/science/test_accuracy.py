"""Accuracy on generated scenes with known truth: several seeds and geometries (issue #2)."""

import json

import pytest

from melange_cli.pipeline.force import run_force, run_thickness
from melange_cli.pipeline.profile import ProfileOptions
from melange_cli.pipeline.register import RegisterOptions
from melange_cli.pipeline.run import run_profile, run_register
from melange_cli.synthetic.strips import SceneSpec
from melange_cli.synthetic.write_strips import write_scene

GEOMETRIES = {
    "oblique": dict(seed=2, fjord_angle_deg=37.0, terminus_obliquity_deg=25.0),
    "curved": dict(seed=3, fjord_angle_deg=-20.0, curvature_per_km=0.08),
    "along-grid": dict(seed=4, fjord_angle_deg=0.0, terminus_obliquity_deg=0.0),
    "steep-north": dict(seed=5, fjord_angle_deg=75.0, curvature_per_km=-0.05),
}


@pytest.fixture(scope="module", params=list(GEOMETRIES))
def scene(request, tmp_path_factory):
    out = tmp_path_factory.mktemp(request.param) / "scene"
    write_scene(SceneSpec(size="small", noise_m=0.5, **GEOMETRIES[request.param]), out)
    truth = json.loads((out / "truth.json").read_text())
    return out, truth


def _files(d, truth):
    return {k: str(d / v) for k, v in truth["files"].items()}


def test_pipeline_recovers_truth(scene, tmp_path):
    d, truth = scene
    f = _files(d, truth)
    geoid = f["geoid_nc"] if truth["spec"]["seed"] % 2 else f["geoid_tif"]  # both grid kinds
    reg = run_register(f["strip"], RegisterOptions(mosaic=f["mosaic"], rock=f["rock_segments"],
                                                   fjord=f["fjord"], geoid=geoid, tide=f["tide"]),
                       str(tmp_path / "reg.json"))
    assert reg["offset_m"] == pytest.approx(truth["offset_m"], abs=0.05)
    assert reg["tide_m"] == pytest.approx(truth["tide_m"], abs=1e-6)
    assert reg["geoid_m"] == pytest.approx(truth["geoid_m"], abs=0.02)
    assert reg["sea_level_ok"]
    x, y = truth["seaward_xy"]
    for dz in (0.25, 0.5, 1.0):
        prof = run_profile(f["strip"], f["terminus"], f["fjord"], (x, y), None,
                           ProfileOptions(dz=dz), registration=str(tmp_path / "reg.json"))
        assert abs(prof["z0_m"] - truth["z0_m"]) <= dz, (dz, prof["z0_m"], truth["z0_m"])
        assert prof["terminus_properties"]["date"].startswith(truth["terminus_date"])
    th = run_thickness(None, prof["z0_m"], None)
    fo = run_force(None, None, prof["z0_m"], None)
    assert th["h0_low_m"] < th["h0_m"] < th["h0_high_m"]
    assert fo["fw_low_n_per_m"] < fo["fw_n_per_m"] < fo["fw_high_n_per_m"]


def test_median_statistic_and_constant_corrections(scene, tmp_path):
    d, truth = scene
    f = _files(d, truth)
    reg = run_register(f["strip"], RegisterOptions(
        mosaic=f["mosaic"], rock=f["rock_segments"], fjord=f["fjord"], geoid_height=truth["geoid_m"],
        tide_height=truth["tide_m"], stat="median"), None)
    assert reg["offset_m"] == pytest.approx(truth["offset_m"], abs=0.05)
    assert reg["geoid_source"].startswith("constant") and reg["tide_source"] == "constant"
