"""Refusals that point the way: where a seaward point or a terminus line lies from the fjord.

A seaward point outside the fjord polygon and a terminus file none of whose lines crosses it are
refused everywhere they are met (``profile``, ``run``, ``timeseries``, ``catalog``,
``check-config``) with the one message these functions build: how far the fjord is and in which
compass direction, and which line is nearest (its index in the file, with its id and date
attributes where it has them) and how far. Geometries are in the pipeline CRS (metres,
:func:`melange_cli.geo.pipeline_crs`); distances are planar in it, directions are geodesic
azimuths (true north), so they hold in either polar stereographic projection.
"""

from __future__ import annotations

from collections.abc import Sequence

from ..errors import MelangeError

COMPASS = ("north", "north-east", "east", "south-east", "south", "south-west", "west",
           "north-west")
ID_FIELDS = ("id", "ID", "Id", "fid", "name", "Name", "NAME", "Glacier_ID", "GlacierID",
             "glacier_id", "Image_ID")  # the first one a line has names it
NO_LINE = "no terminus line crosses the fjord polygon"
SEAWARD_OUTSIDE = "the seaward point lies outside the fjord polygon"


def compass(azimuth_deg: float) -> str:
    """The 8-point compass name (``north``, ``north-east``, …) of an azimuth (degrees from
    true north, clockwise)."""
    return COMPASS[int(((azimuth_deg % 360.0) + 22.5) // 45.0) % 8]


def azimuth(x0: float, y0: float, x1: float, y1: float, crs: str | None = None) -> float:
    """Geodesic azimuth (degrees from true north, clockwise) from (x0, y0) to (x1, y1), both in
    ``crs`` (default: the pipeline CRS in force)."""
    import numpy as np
    from pyproj import Geod

    from ..geo import pipeline_crs, to_crs

    lon, lat = to_crs(np.array([x0, x1], float), np.array([y0, y1], float),
                      crs or pipeline_crs(), "EPSG:4326")
    fwd, _, _ = Geod(ellps="WGS84").inv(lon[0], lat[0], lon[1], lat[1])
    return float(fwd)


def how_far(metres: float) -> str:
    """A distance for a message: ``850 m`` under 1 km, else ``1.4 km``."""
    return f"{metres:.0f} m" if metres < 1000.0 else f"{metres / 1000.0:.1f} km"


def seaward_outside_message(fjord, seaward: Sequence[float], crs: str | None = None) -> str:
    """``the seaward point lies outside the fjord polygon (point X,Y): the fjord is 1.4 km to
    the north-east; …`` (to the polygon's nearest edge; a point on the edge says so)."""
    import shapely
    from shapely.ops import nearest_points

    pt = shapely.Point(float(seaward[0]), float(seaward[1]))
    _, near = nearest_points(pt, fjord)
    d = float(pt.distance(fjord))
    where = ("the point is on its edge" if d < 0.5 else
             f"the fjord is {how_far(d)} to the {compass(azimuth(pt.x, pt.y, near.x, near.y, crs))}")
    return (f"{SEAWARD_OUTSIDE} (point {pt.x:.0f},{pt.y:.0f}): {where}; give --seaward (or "
            "seaward in the terminus config) as a point in the melange")


def check_seaward(fjord, seaward: Sequence[float], crs: str | None = None,
                  path: str | None = None) -> None:
    """Raise :class:`MelangeError` (:func:`seaward_outside_message`) unless the fjord polygon
    holds the seaward point."""
    import shapely

    if not fjord.contains(shapely.Point(float(seaward[0]), float(seaward[1]))):
        raise MelangeError(seaward_outside_message(fjord, seaward, crs), path)


def line_label(properties: dict, index: int) -> str:
    """A line named for a message: its index in the file (0-based) and its id and date
    attributes where it has them, e.g. ``line 3 (id T4, date 2019-06-14)``."""
    from .dates import feature_when

    bits = [f"{k} {properties[k]}" for k in ID_FIELDS if properties.get(k) not in (None, "")][:1]
    found = feature_when(properties)
    if found is not None:
        when, date_only = found
        bits.append(f"date {when:%Y-%m-%d}" if date_only else f"time {when:%Y-%m-%dT%H:%M:%SZ}")
    return f"line {index}" + (f" ({', '.join(bits)})" if bits else " (no id or date attribute)")


def nearest_line(features: Sequence, fjord) -> tuple[int, float]:
    """(index, distance m) of the line of ``features`` (objects with ``.geometry``) nearest the
    fjord polygon."""
    ds = [float(f.geometry.distance(fjord)) for f in features]
    i = min(range(len(ds)), key=ds.__getitem__)
    return i, ds[i]


def no_line_message(features: Sequence, fjord, crs: str | None = None,
                    indices: Sequence[int] | None = None) -> str:
    """``no terminus line crosses the fjord polygon: the nearest of N, line 3 (date
    2019-06-14), lies 2345 m from it, to its south-west``.

    ``indices`` are the features' indices in their file when ``features`` is a subset of it.
    """
    from shapely.ops import nearest_points

    if not features:
        return f"{NO_LINE}: the terminus file holds no lines"
    i, d = nearest_line(features, fjord)
    f = features[i]
    on_fjord, on_line = nearest_points(fjord, f.geometry)
    where = compass(azimuth(on_fjord.x, on_fjord.y, on_line.x, on_line.y, crs))
    index = i if indices is None else indices[i]
    n = len(features)
    return (f"{NO_LINE}: the nearest{f' of {n}' if n > 1 else ''}, "
            f"{line_label(dict(f.properties), index)}, lies {d:.0f} m from it, to its {where}")


def line_outside_message(line, fjord, crs: str | None = None) -> str:
    """``the terminus line lies outside the fjord polygon: 2345 m from it, to its south-west``
    (one line, chosen or detected)."""
    from shapely.ops import nearest_points

    on_fjord, on_line = nearest_points(fjord, line)
    where = compass(azimuth(on_fjord.x, on_fjord.y, on_line.x, on_line.y, crs))
    return (f"the terminus line lies outside the fjord polygon: {line.distance(fjord):.0f} m "
            f"from it, to its {where}")


def check_lines_cross(features: Sequence, fjord, crs: str | None = None,
                      path: str | None = None) -> None:
    """Raise :class:`MelangeError` (:func:`no_line_message`) unless a line of ``features``
    crosses (intersects) the fjord polygon."""
    if not any(f.geometry.intersects(fjord) for f in features):
        raise MelangeError(no_line_message(features, fjord, crs), path)


def check_terminus_geometry(fjord, seaward: Sequence[float], lines: Sequence | None = None,
                            detect: str | None = None, fjord_path: str | None = None,
                            terminus_path: str | None = None) -> None:
    """Before a batch reads any source: the seaward point inside the fjord, and one of the
    terminus ``lines`` (None: ``auto``) crossing it unless ``detect`` is ``use`` (the profile
    then takes the detected line)."""
    check_seaward(fjord, seaward, path=fjord_path)
    if lines is not None and detect != "use":
        check_lines_cross(lines, fjord, path=terminus_path)
