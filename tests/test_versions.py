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
