"""Where compiled kernels are cached, and the compile-time specialisation of the step kernels."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from numba import njit

from melange_cli import jitcache
from melange_cli.simulate import kernels as K


def test_cache_root_follows_the_environment(monkeypatch, tmp_path):
    for var in ("MELANGE_CACHE_DIR", "NUMBA_CACHE_DIR", "XDG_CACHE_HOME"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert jitcache.cache_root() == tmp_path / "home" / ".cache" / "melange_cli" / "numba"
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert jitcache.cache_root() == tmp_path / "xdg" / "melange_cli" / "numba"
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "nb"))
    assert jitcache.cache_root() == tmp_path / "nb"
    monkeypatch.setenv("MELANGE_CACHE_DIR", str(tmp_path / "mc"))
    assert jitcache.cache_root() == tmp_path / "mc"


def test_an_unwritable_root_falls_back_to_a_temporary_folder(monkeypatch, tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("MELANGE_CACHE_DIR", str(blocker / "cache"))  # cannot be created
    where = jitcache.module_cache_dir("test", Path(__file__))
    assert where is not None and not str(where).startswith(str(blocker))
    assert where.name.startswith("test-") and where.is_dir()


def test_the_digest_names_the_sources(tmp_path, monkeypatch):
    monkeypatch.setenv("MELANGE_CACHE_DIR", str(tmp_path))
    src = tmp_path / "src.py"
    src.write_text("a = 1\n")
    before = jitcache.module_cache_dir("m", src)
    src.write_text("a = 2\n")
    assert jitcache.module_cache_dir("m", src) != before


def test_kernel_modules_cache_under_the_root_and_restore_the_setting():
    import numba

    from melange_cli.simulate.kernels import _cache

    assert Path(K.advance_spheres._cache._cache_path).is_relative_to(jitcache.module_cache_dir(
        "kernels.integrate", *_cache.sources("integrate")))  # fmt: skip
    assert Path(K.pair_forces._cache._cache_path).is_relative_to(jitcache.module_cache_dir(
        "kernels.pair_sphere", *_cache.sources("pair_sphere")))  # fmt: skip
    assert "kernels." not in str(numba.config.CACHE_DIR)


@njit(cache=False)
def _untypable(x):
    return x.no_such_attribute


@njit(cache=False)
def _plain(x):
    return x.sum()


def _template(x):
    if BOX:  # noqa: F821 - bound by specialise
        return _untypable(x)
    return _plain(x)


def test_a_specialisation_compiles_only_its_branch():
    """The sphere copy never types the box branch (here one that cannot be typed at all), which is
    what keeps a sphere run from compiling the true-cube kernels."""
    spheres = njit(K.specialise(_template, "spheres_only", BOX=False))
    assert spheres(np.ones(3)) == 3.0
    with pytest.raises(Exception, match="no_such_attribute"):
        njit(K.specialise(_template, "boxes_only", BOX=True))(np.ones(3))


def test_the_step_kernels_of_each_mode():
    assert K.step_kernels(False) == (K.advance_spheres, K.body_forces_spheres)
    assert K.step_kernels(True) == (K.advance_boxes, K.body_forces_boxes)
    assert K.advance_spheres.py_func.__globals__["BOX"] is False
    assert K.advance_boxes.py_func.__globals__["BOX"] is True
