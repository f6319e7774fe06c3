"""The one schema of settings: the doc, the click options, the config checks and the dataclass
defaults all come from melange_cli.settings."""

from dataclasses import fields
from pathlib import Path

import pytest
from click.testing import CliRunner

from melange_cli.cli import cli
from melange_cli.errors import MelangeError
from melange_cli.pipeline.force import PhysicsOptions
from melange_cli.pipeline.profile import ProfileOptions
from melange_cli.pipeline.register import RegisterOptions
from melange_cli.settings import SETTINGS, settings_markdown

ROOT = Path(__file__).resolve().parents[1]


def test_settings_doc_is_current():
    doc = (ROOT / "docs" / "settings.md").read_text()
    assert doc == settings_markdown(), "docs/settings.md is stale: python -m melange_cli.settings"


@pytest.mark.parametrize("cls,section", [(ProfileOptions, "profile"),
                                         (RegisterOptions, "register")])
def test_options_dataclass_defaults_are_the_schema(cls, section):
    names = {f.name: f.default for f in fields(cls)}
    checked = 0
    for s in SETTINGS.values():
        if s.section == section and s.name in names:
            assert names[s.name] == s.default, s.key
            checked += 1
    assert checked >= 5


def test_physics_defaults_are_the_schema():
    p = PhysicsOptions()
    assert p.rho_i.value == SETTINGS["physics.rho_i"].default
    assert (p.rho_i.low, p.rho_i.high) == SETTINGS["physics.rho_i_range"].default
    assert p.phi0.value == SETTINGS["physics.phi0"].default
    assert p.z0_error == SETTINGS["physics.z0_error"].default
    assert p.method == SETTINGS["physics.method"].default


def _params(command: str) -> dict:
    cmd = cli.get_command(None, command)
    return {p.opts[0]: p for p in cmd.params if getattr(p, "opts", None)}


@pytest.mark.parametrize("command", ["profile", "register", "timeseries"])
def test_click_options_follow_the_schema(command):
    params = _params(command)
    seen = 0
    for s in SETTINGS.values():
        if s.flag in params and s.default is not None:
            given = params[s.flag].default
            assert (s.check(given) if s.kind == "bits" else given) == s.default, (command, s.key)
            assert s.key in params[s.flag].help or not s.in_config, (command, s.key)
            seen += 1
    assert seen >= 3


def test_every_default_passes_its_own_check():
    for s in SETTINGS.values():
        if s.default is not None:
            assert s.check(s.default) == s.default or s.kind == "range"


def test_message_names_the_config_key_and_the_flag():
    with pytest.raises(MelangeError) as exc:
        SETTINGS["profile.dx"].check(0.0)
    assert "--dx (profile.dx)" in str(exc.value) and "[1, 1000] m" in str(exc.value)
    with pytest.raises(MelangeError, match="must be a number"):
        SETTINGS["profile.dx"].check("50")
    with pytest.raises(MelangeError, match="one of kde, parabola, binned"):
        SETTINGS["profile.mode"].check("mean")


def test_cli_refusal_names_key_and_flag(tmp_path):
    r = CliRunner().invoke(cli, ["profile", "x.tif", "--terminus", "auto", "--fjord", "f.geojson",
                                  "--seaward", "312000,-2579000", "--dx", "0", "--json"])
    assert r.exit_code != 0
    assert "--dx (profile.dx)" in r.output, r.output


def test_config_table_checked_by_the_schema(tmp_path):
    from melange_cli.config import ConfigError, terminus_config_from_dict

    doc = {"id": "t", "fjord": "f", "seaward": [312000, -2579000], "rock": "auto",
           "mosaic": "m", "terminus": "auto", "geoid_height": 0.0, "tide_height": 0.0,
           "profile": {"dx": "50", "mode": "nope", "min_count": 0},
           "classify": {"window_days": 0.5}, "register": {"rock_band": [900, 100]}}
    with pytest.raises(ConfigError) as exc:
        terminus_config_from_dict(doc, tmp_path)
    keys = dict(exc.value.problems)
    assert "must be a number" in keys["profile.dx"]
    assert "one of kde" in keys["profile.mode"]
    assert "integer >= 1" in keys["profile.min_count"]
    assert ">= 1 days" in keys["classify.window_days"]
    assert "above high" in keys["register.rock_band"]
