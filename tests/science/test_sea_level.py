"""Sea level as a check and a fallback: the open-water mode of the corrected fjord heights."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from click.testing import CliRunner

from melange_cli.cli import cli
from melange_cli.science.register import estimate_sea_level
from tests.conftest import ROOT, SAMPLE

STRIP = next(SAMPLE.glob("SETSM_*_dem.tif"), None)
TRUTH = json.loads((SAMPLE / "truth.json").read_text()) if (SAMPLE / "truth.json").exists() else {}
needs_scene = pytest.mark.skipif(STRIP is None, reason="no sample scene")
OFFSET_TOLERANCE_M = 0.05  # the sea-level offset against the truth offset on the sample scene


def histogram(values, fine_m=0.01):
    """(bin centres, counts) at 1 cm, as the registration's ShiftableHistogram holds them."""
    edges = np.arange(-80.0, 140.0 + fine_m / 2, fine_m)
    counts, _ = np.histogram(values, bins=edges)
    return edges[:-1] + fine_m / 2, counts


def scene(rng, water=20_000, water_at=0.0, melange=200_000, melange_at=8.0, melange_std=3.0):
    return np.concatenate([rng.normal(water_at, 0.3, water),
                           rng.normal(melange_at, melange_std, melange), rng.uniform(60, 150, 50_000)])


# --------------------------------------------------------------------------- the estimator
def test_the_lowest_well_populated_mode_is_the_sea_level():
    rng = np.random.default_rng(1)
    centres, counts = histogram(scene(rng))
    est = estimate_sea_level(centres, counts)
    assert est.level_m == pytest.approx(0.0, abs=0.02)
    assert est.ok and est.width_m == pytest.approx(2.3548 * 0.3, rel=0.15)
    assert 0.7 * 20_000 < est.n_points < 20_000
    assert est.fraction == pytest.approx(est.n_points / counts.sum(), abs=1e-4)
    low = estimate_sea_level(*histogram(scene(rng, water_at=-4.0)))
    assert low.level_m == pytest.approx(-4.0, abs=0.02) and low.ok is False


def test_water_beside_a_thin_summer_melange_is_still_found():
    """Mélange at 2 m crowds the water mode: its high side never drops to half maximum, and
    the mélange's tail pulls the mode up by a few centimetres."""
    rng = np.random.default_rng(2)
    values = scene(rng, water=30_000, melange=300_000, melange_at=2.0, melange_std=0.8)
    est = estimate_sea_level(*histogram(values))
    assert est.level_m == pytest.approx(0.0, abs=0.15) and est.ok


def test_no_open_water():
    rng = np.random.default_rng(3)
    # a broad mélange only: no flat mode
    est = estimate_sea_level(*histogram(rng.normal(4.0, 4.0, 200_000)))
    assert est.level_m is None and est.ok is None and "broad" in est.reason
    # too few water points to count (blunders, a few leads)
    est = estimate_sea_level(*histogram(scene(rng, water=500)))
    assert est.level_m is None and "holds" in est.reason
    # a thin mélange without water is a mode above 0 m: reported, not taken for water below
    est = estimate_sea_level(*histogram(rng.normal(2.5, 0.4, 100_000)))
    assert est.level_m == pytest.approx(2.5, abs=0.05) and est.ok is False
    assert estimate_sea_level(*histogram(np.array([]))).level_m is None


# --------------------------------------------------------------------------- in the registration
def register(strip, *extra, mosaic=True):
    args = ["register", str(strip), "--fjord", str(SAMPLE / "fjord.geojson"), "--geoid",
            str(SAMPLE / "geoid_egm_like.tif"), "--json", *map(str, extra)]
    if mosaic:
        args += ["--mosaic", str(SAMPLE / "mosaic_10m.tif"), "--rock",
                 str(SAMPLE / "rock_segments.geojson")]
    if "--tide-height" not in extra:
        args += ["--tide", str(SAMPLE / "tide.csv")]
    res = CliRunner().invoke(cli, args)
    assert res.exit_code == 0, res.output
    return json.loads(res.output)


@pytest.fixture(scope="module")
def shifted(tmp_path_factory):
    """The sample strip 4 m lower (its SETSM name and metadata kept)."""
    import rasterio

    d = tmp_path_factory.mktemp("shifted")
    out = d / STRIP.name
    shutil.copy(STRIP.with_name(STRIP.name.replace("_dem.tif", "_meta.txt")), d)
    with rasterio.open(STRIP) as src:
        profile, z = src.profile, src.read(1)
    z = np.where(z == profile["nodata"], z, z - 4.0).astype(z.dtype)
    with rasterio.open(out, "w", **profile) as dst:
        dst.write(z, 1)
    return out


@needs_scene
def test_the_record_reports_the_sea_level_next_to_the_corrected_0_m():
    rec = register(STRIP)
    assert rec["registration_method"] == "mosaic on rock" and rec["status"] == "ok"
    assert abs(rec["sea_level_estimate_m"]) < 0.05 and rec["sea_level_estimate_ok"] is True
    assert rec["sea_level_estimate_n"] > 10_000 and rec["sea_level_tolerance_m"] == 1.0
    assert rec["sea_level_window_m"] == 5.0 and 0 < rec["sea_level_estimate_width_m"] < 2.5


@needs_scene
def test_sea_level_registration_recovers_the_truth_offset():
    rec = register(STRIP, "--sea-level-offset", mosaic=False)
    assert rec["offset_m"] == pytest.approx(TRUTH["offset_m"], abs=OFFSET_TOLERANCE_M)
    assert rec["offset_source"] == "sea level (open water mode)"
    assert rec["registered"] is True and rec["registration_method"] == "sea level"
    assert rec["stat"] == "open-water mode" and rec["segments"] == [] and rec["status"] == "ok"
    assert abs(rec["sea_level_estimate_m"]) < 0.01  # the offset put the mode at 0 m
    # the geoid and tide drop out: the water defines the sea surface
    rec2 = register(STRIP, "--sea-level-offset", "--tide-height", 0.0, mosaic=False)
    assert rec2["offset_m"] == pytest.approx(rec["offset_m"] - TRUTH["tide_m"], abs=0.01)
    # so without a tide the open water at acquisition stands for it (Z0 unchanged)
    res = CliRunner().invoke(cli, ["register", str(STRIP), "--fjord", str(SAMPLE / "fjord.geojson"),
                                   "--geoid", str(SAMPLE / "geoid_egm_like.tif"),
                                   "--sea-level-offset", "--json"])
    assert res.exit_code == 0, res.output
    rec3 = json.loads(res.output)
    assert rec3["tide_m"] == 0.0 and "sea-level offset" in rec3["tide_source"]
    assert rec3["offset_m"] == pytest.approx(rec2["offset_m"], abs=1e-9)


@needs_scene
def test_a_strip_4_m_low_is_flagged_and_sea_level_registration_fixes_it(shifted):
    low = register(shifted, mosaic=False)
    expected = -4.0 - TRUTH["offset_m"]  # the water where the unregistered strip puts it
    assert low["sea_level_estimate_m"] == pytest.approx(expected, abs=0.1)
    assert low["sea_level_estimate_ok"] is False and low["status"] == "flagged"
    assert "below sea level" in low["reason"]
    fixed = register(shifted, "--sea-level-offset", mosaic=False)
    assert fixed["offset_m"] == pytest.approx(TRUTH["offset_m"] + 4.0, abs=OFFSET_TOLERANCE_M)
    assert fixed["status"] == "ok"
    on_rock = register(shifted)  # the mosaic registration removes the shift too
    assert on_rock["status"] == "ok" and abs(on_rock["sea_level_estimate_m"]) < 0.05


@needs_scene
def test_a_wrong_tide_shows_in_the_open_water():
    rec = register(STRIP, "--tide-height", TRUTH["tide_m"] + 4.0)
    assert rec["sea_level_estimate_m"] == pytest.approx(-4.0, abs=0.1)
    assert rec["status"] == "flagged" and rec["sea_level_ok"] is True  # the paper's check passes


@needs_scene
def test_sea_level_cannot_write_a_corrected_dem_in_the_same_pass(tmp_path):
    res = CliRunner().invoke(cli, [
        "register", str(STRIP), "--fjord", str(SAMPLE / "fjord.geojson"), "--geoid",
        str(SAMPLE / "geoid_egm_like.tif"), "--tide", str(SAMPLE / "tide.csv"),
        "--sea-level-offset", "-o", str(tmp_path / "r.json"), "--write-dem", str(tmp_path / "d.tif")])
    assert res.exit_code == 1 and "--write-dem needs the offset before the pass" in res.output
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # nothing half-written


@needs_scene
def test_a_terminus_config_falls_back_to_sea_level_where_the_rock_is_out_of_view(tmp_path):
    """register.sea_level = true: rock segments the strip does not see hand the offset to the
    open water; without it the same config stops with the rock's message."""
    import shapely.affinity

    from melange_cli.io.tables import write_lines_geojson
    from melange_cli.io.vectors import read_lines

    far = [shapely.affinity.translate(f.geometry, 50_000.0, 0.0)
           for f in read_lines(SAMPLE / "rock_segments.geojson")]
    write_lines_geojson(tmp_path / "far_rock.geojson", far,
                        {"id": [f"far{i}" for i in range(len(far))]}, layer="rock")
    text = (ROOT / "config" / "termini" / "sample_helheim.toml").read_text().replace(
        "../../", f"{ROOT}/")
    text = "\n".join(f'rock = "{tmp_path / "far_rock.geojson"}"' if line.startswith("rock =")
                     else line for line in text.splitlines())
    (tmp_path / "strict.toml").write_text(text + "\n")
    (tmp_path / "fallback.toml").write_text(text + "\n[register]\nsea_level = true\n")
    res = CliRunner().invoke(cli, ["run", str(STRIP), "--terminus-config",
                                   str(tmp_path / "strict.toml"), "-o", str(tmp_path / "a")])
    assert res.exit_code == 1 and "does not overlap any rock segment" in res.output
    res = CliRunner().invoke(cli, ["run", str(STRIP), "--terminus-config",
                                   str(tmp_path / "fallback.toml"), "-o", str(tmp_path / "b"),
                                   "--no-plot", "--json"])
    assert res.exit_code == 0, res.output
    rec = json.loads((tmp_path / "b" / "registration.json").read_text())
    assert rec["registration_method"] == "sea level"
    assert "does not overlap any rock segment" in rec["rock_registration_failure"]
    assert rec["offset_m"] == pytest.approx(TRUTH["offset_m"], abs=OFFSET_TOLERANCE_M)
    assert json.loads(res.output)["z0_m"] == pytest.approx(TRUTH["z0_m"], abs=1.06)
    bad = tmp_path / "bad.toml"
    bad.write_text(text + "\n[register]\nsea_level = 1\n")
    res = CliRunner().invoke(cli, ["check-config", str(bad)])
    assert res.exit_code != 0 and "register.sea_level: must be true or false" in res.output



def test_a_geoid_11_m_too_high_is_flagged_not_ok(tmp_path):
    """The sample strip with a geoid 11 m above the scene's own (as EGM2008 is): the fjord's
    lowest mode sits at +3.9 m, so the strip is flagged with the reason, and --strict counts it."""
    truth = json.loads((SAMPLE / "truth.json").read_text())
    high = f"{truth['geoid_m'] + 11.0:.2f}"
    res = CliRunner().invoke(cli, ["register", str(STRIP), "--fjord", str(SAMPLE / "fjord.geojson"),
                                   "--geoid-height", high, "--mosaic",
                                   str(SAMPLE / "mosaic_10m.tif"), "--rock",
                                   str(SAMPLE / "rock_segments.geojson"), "--tide",
                                   str(SAMPLE / "tide.csv"), "--json"])
    assert res.exit_code == 0, res.output
    rec = json.loads(res.output[res.output.index("{"):])
    assert rec["status"] == "flagged" and rec["sea_level_estimate_ok"] is False
    assert "more than 1 m above sea level" in rec["reason"]
    text = (ROOT / "config" / "termini" / "sample_helheim.toml").read_text().replace(
        "../../", f"{ROOT}/")
    text = "\n".join(f"geoid_height = {high}" if line.startswith("geoid =")
                     else line for line in text.splitlines())
    (tmp_path / "high.toml").write_text(text + "\n")
    res = CliRunner().invoke(cli, ["catalog", "--terminus", str(tmp_path / "high.toml"), "-o",
                                   str(tmp_path / "c.csv"), "--strict"])
    assert res.exit_code == 3 and "1 flagged row(s) (--strict)" in res.output
