"""A geoid by name (EGM2008, EGM96) through PROJ's grids where they are installed."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
from click.testing import CliRunner

from melange_cli.cli import cli
from melange_cli.errors import MelangeError
from melange_cli.geoids import geoid_name, resolve_geoid
from tests.conftest import ROOT, SAMPLE, real

STRIP = next(SAMPLE.glob("SETSM_*_dem.tif"), None)
pytestmark = pytest.mark.skipif(STRIP is None, reason="no sample scene")


@pytest.fixture
def proj_dir(tmp_path, realdata):
    """A PROJ data folder holding ``us_nga_egm96_15.tif``: the real EGM96 (5') cropped to SE
    Greenland and resampled to PROJ's 15' spacing."""
    import rasterio
    from rasterio.enums import Resampling
    from rasterio.windows import from_bounds

    src_path = real(realdata, "geoid/EGM96_geoid_greenland_5min.tif")
    folder = tmp_path / "proj"
    folder.mkdir()
    with rasterio.open(src_path) as src:
        window = from_bounds(-45.0, 62.0, -30.0, 70.0, src.transform).round_offsets().round_lengths()
        shape = (int(window.height) // 3, int(window.width) // 3)
        values = src.read(1, window=window, out_shape=shape, resampling=Resampling.average)
        transform = src.window_transform(window) * src.window_transform(window).scale(
            window.width / shape[1], window.height / shape[0])
        profile = {"driver": "GTiff", "dtype": "float32", "width": shape[1], "height": shape[0],
                   "count": 1, "crs": "EPSG:4326", "transform": transform}
    with rasterio.open(folder / "us_nga_egm96_15.tif", "w", **profile) as dst:
        dst.write(values, 1)
    return folder


def register(*geoid):
    args = ["register", str(STRIP), "--mosaic", str(SAMPLE / "mosaic_10m.tif"), "--rock",
            str(SAMPLE / "rock_segments.geojson"), "--fjord", str(SAMPLE / "fjord.geojson"),
            "--tide", str(SAMPLE / "tide.csv"), "-o", "-", *map(str, geoid)]
    res = CliRunner().invoke(cli, args)
    return res.exit_code, res.output


def no_proj_grids(monkeypatch, empty):
    """Every place PROJ's grids are looked for is ``empty``."""
    import pyproj.datadir

    monkeypatch.setenv("PROJ_DATA", str(empty))
    monkeypatch.setattr(pyproj.datadir, "get_data_dir", lambda: str(empty))
    monkeypatch.setattr(pyproj.datadir, "get_user_data_dir", lambda *a, **k: str(empty))


def test_names():
    assert [geoid_name(n) for n in ("EGM2008", "egm2008", "EGM08", "EGM96", " egm96 ")] == [
        "EGM2008", "EGM2008", "EGM2008", "EGM96", "EGM96"]
    assert [geoid_name(n) for n in ("EGM2008.tif", "geoid.tif", None)] == [None, None, None]
    assert resolve_geoid("some/grid.tif") == "some/grid.tif"  # a path stays a path


def test_a_named_geoid_reads_the_proj_grid(proj_dir, monkeypatch):
    import pyproj.datadir

    # PROJ_DATA may list several folders; the real one keeps PROJ's own files in reach
    monkeypatch.setenv("PROJ_DATA", f"{proj_dir}{os.pathsep}{pyproj.datadir.get_data_dir()}")
    assert resolve_geoid("EGM96") == str(proj_dir / "us_nga_egm96_15.tif")
    code, out = register("--geoid", "EGM96")
    assert code == 0, out
    by_name = json.loads(out)
    code, out = register("--geoid", proj_dir / "us_nga_egm96_15.tif")
    assert code == 0, out
    by_path = json.loads(out)
    assert by_name["geoid_source"] == f"EGM96 (PROJ grid {proj_dir / 'us_nga_egm96_15.tif'})"
    assert by_name["geoid_grid"] == by_path["geoid_grid"]
    assert by_name["geoid_m"] == by_path["geoid_m"]
    assert 45.0 < by_name["geoid_m"] < 55.0  # EGM96 at Helheim, ~49.5 m
    assert np.ptp(np.asarray(by_name["geoid_grid"]["values"])) > 0.01  # sampled, not a constant


def test_a_named_geoid_without_its_grid_says_which_file_to_install(tmp_path, monkeypatch):
    no_proj_grids(monkeypatch, tmp_path)
    code, out = register("--geoid", "EGM2008")
    assert code == 1 and len(out.strip().splitlines()) == 1, out
    assert out.startswith("Error: geoid EGM2008: PROJ grid us_nga_egm08_25.tif is not installed")
    assert "projsync --file us_nga_egm08_25.tif" in out and "--geoid PATH/us_nga_egm08_25.tif" in out
    with pytest.raises(MelangeError, match="us_nga_egm96_15.tif"):
        resolve_geoid("egm96")


def test_a_terminus_config_takes_a_geoid_by_name(proj_dir, tmp_path, monkeypatch):
    import pyproj.datadir

    from melange_cli.config import ConfigError
    from melange_cli.io.configs import read_terminus_config

    text = (ROOT / "config" / "termini" / "sample_helheim.toml").read_text().replace(
        "../../", f"{ROOT}/")
    text = "\n".join('geoid = "EGM96"' if line.startswith("geoid =") else line
                     for line in text.splitlines())
    (tmp_path / "t.toml").write_text(text + "\n")
    monkeypatch.setenv("PROJ_DATA", f"{proj_dir}{os.pathsep}{pyproj.datadir.get_data_dir()}")
    assert read_terminus_config(tmp_path / "t.toml").geoid == str(proj_dir / "us_nga_egm96_15.tif")
    no_proj_grids(monkeypatch, tmp_path / "empty")
    with pytest.raises(ConfigError) as err:
        read_terminus_config(tmp_path / "t.toml")
    assert [k for k, _ in err.value.problems] == ["geoid"]
    assert "us_nga_egm96_15.tif is not installed" in err.value.problems[0][1]
