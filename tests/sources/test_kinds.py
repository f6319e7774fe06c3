"""Each source kind's capabilities are attributes of its class, and detection picks the kind."""

import pytest

from melange_cli.errors import MelangeError
from melange_cli.sources import KINDS, SOURCES, detect_kind
from melange_cli.sources.atl06 import Atl06Source
from melange_cli.sources.base import Source
from melange_cli.sources.cloud import CloudSource
from melange_cli.sources.las import LasSource
from melange_cli.sources.profile_table import ProfileTableSource
from melange_cli.sources.raster import RasterSource
from melange_cli.sources.text import TextSource
from tests.conftest import SAMPLE


def test_capabilities_are_class_attributes():
    assert set(KINDS) == {"las", "atl06", "raster", "profile_table", "csv"}
    assert all(issubclass(cls, Source) for cls in SOURCES)
    assert RasterSource.dem_like and ProfileTableSource.dem_like and not LasSource.dem_like
    assert Atl06Source.along_track and Atl06Source.granule_corrections
    assert not any(c.along_track or c.granule_corrections for c in (LasSource, TextSource,
                                                                     RasterSource))
    # vertical accuracy of Z0 by kind: registered ArcticDEM, TLS (paper §3.1), ATL06 (§3.2)
    assert RasterSource.z0_error_m == 1.06 and ProfileTableSource.z0_error_m == 1.06
    assert LasSource.z0_error_m == TextSource.z0_error_m == CloudSource.z0_error_m == 0.10
    assert Atl06Source.z0_error_m == 0.52
    assert Atl06Source.noun == "granule" and LasSource.noun == TextSource.noun == "point cloud"


def test_detection(tmp_path):
    assert detect_kind(next(SAMPLE.glob("*_dem.tif"))) == "raster"
    pts = tmp_path / "pts.csv"
    pts.write_text("x,y,z\n1,2,3\n4,5,6\n")
    assert detect_kind(pts) == "csv"
    fake = tmp_path / "scan.laz"
    fake.write_bytes(b"not a laz file at all")
    with pytest.raises(MelangeError, match="no LASF signature"):
        detect_kind(fake)
    assert detect_kind("https://example.org/strip_dem.tif") == "raster"  # GDAL reads URLs
