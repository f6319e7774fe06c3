"""The versions every record carries."""

from melange_cli.versions import library_versions, package_version


def test_versions():
    import pyproj  # noqa: F401  (GDAL's and PROJ's versions are those of the loaded libraries)
    import rasterio  # noqa: F401

    v = package_version()
    assert v and v[0].isdigit()
    libs = library_versions()
    for name in ("numpy", "rasterio", "pyproj", "gdal", "proj"):
        assert libs.get(name), name


def test_package_version_is_kept_per_checkout_state(tmp_path, monkeypatch):
    """The version setuptools-scm gives is cached under what it depends on (``git describe``,
    the date of a dirty tree, pyproject.toml) and served from there while that holds."""
    from melange_cli import versions

    monkeypatch.setenv("MELANGE_CACHE_DIR", str(tmp_path))
    key = versions._checkout_state()
    if key is None:
        import pytest

        pytest.skip("not a git checkout")
    found = versions._package_version.__wrapped__()
    assert versions._read_cache() == {key: found}
    versions._write_cache({key: "9.9.9"})
    assert versions._package_version.__wrapped__() == "9.9.9"
    monkeypatch.setattr(versions, "_checkout_state", lambda: key + "-other")
    assert versions._package_version.__wrapped__() == found
