"""ArcticDEM/SETSM strip names: sensor, acquisition date and strip id."""

from __future__ import annotations

import re
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

_SETSM = re.compile(
    r"^SETSM_(?:(?P<ver>s2s\d{3})_)?(?P<sensor>[A-Z]{2}\d{2})_(?P<date>\d{8})_"
    r"(?P<cat1>[0-9A-Fa-f]+)_(?P<cat2>[0-9A-Fa-f]+)_(?P<rest>.*?)_?(?P<kind>dem|bitmask|matchtag"
    r"|ortho|dem_browse|dem_10m)?$"
)


@dataclass(frozen=True)
class StripName:
    """What a SETSM file name says about a strip."""

    strip_id: str
    sensor: str
    date: str  # YYYY-MM-DD


def parse_strip_name(path: str | Path) -> StripName | None:
    """Parse a SETSM strip file name; None if it does not follow the convention."""
    stem = Path(path).name
    for suffix in (".tif", ".tiff", ".TIF"):
        if stem.endswith(suffix):
            stem = stem[: -len(suffix)]
    m = _SETSM.match(stem)
    if not m:
        return None
    try:
        date = datetime.strptime(m["date"], "%Y%m%d").strftime("%Y-%m-%d")
    except ValueError:
        return None
    strip_id = stem[: -len(m["kind"]) - 1] if m["kind"] else stem
    return StripName(strip_id=strip_id, sensor=m["sensor"], date=date)
