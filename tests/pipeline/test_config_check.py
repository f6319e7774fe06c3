"""check-config's reading of a terminus config's inputs: every file opened, the fjord's
geometry checked, all problems listed."""

import json

from melange_cli.config import terminus_config_from_dict
from melange_cli.io.configs import read_toml
from melange_cli.pipeline.config_check import check_terminus_inputs
from tests.conftest import ROOT, SAMPLE

CONFIG = ROOT / "config" / "termini" / "sample_helheim.toml"


def checked(**changes) -> dict:
    cfg = terminus_config_from_dict(read_toml(CONFIG), CONFIG.parent)
    return {**cfg.as_dict(), "mosaic": cfg.mosaic, **changes}


def test_the_sample_config_reads_whole():
    assert check_terminus_inputs(checked()) == []


def test_every_problem_is_listed(tmp_path):
    bad_lines = tmp_path / "lines.geojson"
    bad_lines.write_text(json.dumps({"type": "FeatureCollection", "features": []}))
    broken = tmp_path / "mosaic.tif"
    broken.write_bytes(b"II*\x00 not a tiff")
    problems = dict(check_terminus_inputs(checked(
        seaward=(320_000.0, -2_577_000.0), rock=str(bad_lines), mosaic=(str(broken),))))
    assert set(problems) == {"seaward", "rock", "mosaic"}
    assert "outside the fjord polygon" in problems["seaward"] and "km to the" in problems["seaward"]
    assert str(SAMPLE / "fjord.geojson") in problems["seaward"]
