"""Optional dependencies: the core pipeline runs without them, and a command that needs one says so."""

from __future__ import annotations

import subprocess
import sys

import pytest

from melange_cli.errors import MelangeError
from melange_cli.extras import EXTRA_OF, require
from tests.conftest import ROOT, SAMPLE

OPTIONAL = ("laspy", "lazrs", "h5py", "distributed", "dask", "xarray")


@pytest.mark.parametrize("module", ["laspy", "h5py", "distributed", "xarray"])
def test_a_missing_module_names_the_extra_that_installs_it(monkeypatch, module):
    monkeypatch.setitem(sys.modules, module, None)  # `import module` now fails
    with pytest.raises(MelangeError) as err:
        require(module, "this step")
    assert str(err.value) == f"this step needs {module}: pip install 'melange_cli[{EXTRA_OF[module]}]'"


def test_the_strip_pipeline_runs_without_the_optional_packages(tmp_path):
    """register, profile, thickness and force on the sample scene with every optional package
    unimportable, as in a core-only install."""
    block = "; ".join(f"sys.modules[{m!r}] = None" for m in OPTIONAL)
    strip = next(SAMPLE.glob("SETSM_*_dem.tif"))
    seaward = (SAMPLE / "seaward.txt").read_text().strip()
    steps = [
        ["register", str(strip), "--mosaic", str(SAMPLE / "mosaic_10m.tif"), "--rock",
         str(SAMPLE / "rock_segments.geojson"), "--fjord", str(SAMPLE / "fjord.geojson"), "--geoid",
         str(SAMPLE / "geoid_egm_like.tif"), "--tide", str(SAMPLE / "tide.csv"),
         "-o", str(tmp_path / "r.json")],
        ["profile", str(strip), "--registration", str(tmp_path / "r.json"), "--terminus",
         str(SAMPLE / "terminus.geojson"), "--fjord", str(SAMPLE / "fjord.geojson"), "--seaward", seaward,
         "-o", str(tmp_path / "p.nc")],
        ["thickness", str(tmp_path / "p.nc"), "-o", str(tmp_path / "t.json")],
        ["force", str(tmp_path / "t.json"), "-o", str(tmp_path / "f.json")],
    ]  # fmt: skip
    for args in steps:
        code = f"import sys; {block}; from melange_cli.cli import main; sys.argv = ['melange', *{args!r}]"
        code += "; main()"
        out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
        assert out.returncode == 0, (args[0], out.stderr[-2000:])
    assert (tmp_path / "f.json").stat().st_size > 100
