"""The command line as a shell sees it: completion of commands and options."""

from __future__ import annotations

import os
import subprocess
import sys

from tests.conftest import ROOT


def _complete(words: str) -> list[str]:
    env = dict(os.environ, COMP_WORDS=words, COMP_CWORD=str(len(words.split()) - 1),
               _MELANGE_COMPLETE="bash_complete")  # fmt: skip
    code = "from melange_cli.cli import main; main()"
    out = subprocess.run([sys.executable, "-c", code], env=env, cwd=ROOT, capture_output=True, text=True)
    return [ln.split(",", 1)[1] for ln in out.stdout.splitlines() if "," in ln]


def test_bash_completes_commands_and_options():
    assert "catalog" in _complete("melange cat")
    assert "--terminus" in _complete("melange catalog --term")


def _melange(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "melange_cli.cli", *args], cwd=ROOT, capture_output=True,
                          text=True)  # fmt: skip


def test_verbosity_options_work_after_the_subcommand_too(tmp_path):
    """-v after the subcommand says what each step does, as before it; -q silences warnings."""
    from tests.conftest import SAMPLE

    strip = next(SAMPLE.glob("SETSM_*_dem.tif"))
    reg = tmp_path / "r.json"
    register = ["register", str(strip), "--mosaic", str(SAMPLE / "mosaic_10m.tif"), "--rock",
                str(SAMPLE / "rock_segments.geojson"), "--fjord", str(SAMPLE / "fjord.geojson"),
                "--geoid", str(SAMPLE / "geoid_egm_like.tif"), "--tide", str(SAMPLE / "tide.csv"),
                "-o", str(reg)]  # fmt: skip
    res = _melange(*register, "-v")
    assert res.returncode == 0, res.stderr
    assert "register: offset mosaic - strip =" in res.stderr
    profile = ["profile", str(strip), "--registration", str(reg), "--terminus",
               str(SAMPLE / "terminus.geojson"), "--fjord", str(SAMPLE / "fjord.geojson"),
               "--seaward", (SAMPLE / "seaward.txt").read_text().strip()]  # fmt: skip
    for i, args in enumerate(([*profile, "-v"], ["-v", *profile])):
        res = _melange(*args, "-o", str(tmp_path / f"p{i}.nc"))
        assert res.returncode == 0, res.stderr
        assert "profile: terminus line by nearest date" in res.stderr and "Z0 window; Z0 =" in res.stderr
    res = _melange(*profile, "-o", str(tmp_path / "p2.nc"), "-q")
    assert res.returncode == 0 and "INFO" not in res.stderr


def test_dash_output_prints_a_text_record_and_refuses_a_binary_one(tmp_path):
    import json

    from click.testing import CliRunner

    from melange_cli.cli import cli

    runner = CliRunner()
    res = runner.invoke(cli, ["force", "--h0", "60", "-o", "-"])
    assert res.exit_code == 0, res.output
    rec = json.loads(res.output)
    assert rec["fw_n_per_m"] > 1.6e6 and "provenance" in rec  # the whole record, as the file holds it
    thick = tmp_path / "t.json"
    assert runner.invoke(cli, ["thickness", "--z0", "6.9", "-o", str(thick)]).exit_code == 0
    res = runner.invoke(cli, ["thickness", "--z0", "6.9", "-o", "-"])
    printed, written = json.loads(res.output), json.loads(thick.read_text())
    assert printed.keys() == written.keys() and printed["h0_m"] == written["h0_m"]
    assert not (tmp_path / "-").exists() and not list(tmp_path.glob(".*"))
    res = runner.invoke(cli, ["profile", "x.tif", "-o", "-", "--terminus", "a", "--fjord", "b",
                              "--seaward", "312165,-2577327"])  # fmt: skip
    assert res.exit_code == 2 and "cannot go to stdout" in res.output


def test_a_command_loads_only_its_own_module():
    """``melange thickness`` imports the step commands' module, not the batch or simulator ones;
    the group still lists and finds every command."""
    code = ("import sys; from melange_cli.cli import cli, COMMAND_MODULES; "
            "cli.get_command(None, 'thickness'); "
            "print(sorted(m for m in sys.modules if m.startswith('melange_cli.cli.'))); "
            "print(all(cli.get_command(None, n).name == n for n in COMMAND_MODULES))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    loaded, found = out.stdout.splitlines()
    assert "melange_cli.cli.steps" in loaded
    assert "melange_cli.cli.batch" not in loaded and "melange_cli.cli.simulate" not in loaded
    assert found == "True"
