"""Positions along a flowline: points at distances along it, its normals, lines across it.

Pure geometry on arrays (EPSG:3413 m in, shapely geometries out). A value ``v`` given along a
flowline (a profile table's distance, a terminus position) lies at the flowline distance

    s = origin + sign · v      (m from the flowline's first vertex, 0 ≤ s ≤ length)

``sign`` = +1 when the values grow in the flowline's own direction (first vertex to last),
−1 when they grow against it; ``origin`` (m along the flowline) is where ``v`` = 0, by default
the first vertex for +1 and the last for −1. Terminus lines are drawn perpendicular to the
flowline at ``s``, optionally clipped to the fjord polygon.
"""

from __future__ import annotations

import numpy as np

from ..errors import MelangeError


def single_line(geometries: list):
    """The one LineString of a flowline file's geometries (a MultiLineString is merged).

    Raises MelangeError when there are several lines or the parts do not join into one.
    """
    from shapely.ops import linemerge

    if len(geometries) != 1:
        raise MelangeError(f"a flowline file must hold one line, this one holds {len(geometries)}")
    line = geometries[0]
    if line.geom_type == "MultiLineString":
        line = linemerge(line)
    if line.geom_type != "LineString":
        raise MelangeError("the flowline's parts do not join into one line")
    if line.length <= 0:
        raise MelangeError("the flowline has zero length")
    return line


def flowline_distance(values_m: np.ndarray, length_m: float, sign: int = 1,
                      origin_m: float | None = None) -> np.ndarray:
    """Flowline distance s (m from the first vertex) of values given along it (see the module).

    Parameters
    ----------
    values_m : ndarray
        Distances or positions along the flowline as a file gives them (m).
    length_m : float
        The flowline's length (m).
    sign : {+1, -1}
        +1: the values grow in the flowline's direction; −1: against it.
    origin_m : float, optional
        Flowline distance (m) where the value is 0 [default: 0 for +1, ``length_m`` for −1].
    """
    if sign not in (1, -1):
        raise MelangeError(f"the sign must be +1 or -1, got {sign}")
    if origin_m is None:
        origin_m = 0.0 if sign == 1 else float(length_m)
    return origin_m + sign * np.asarray(values_m, float)


def points_at(flowline, s_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """x, y (m) of the points at flowline distances ``s_m`` (m; clamped to the ends)."""
    import shapely

    pts = shapely.line_interpolate_point(flowline, np.asarray(s_m, float))
    xy = shapely.get_coordinates(pts)
    return xy[:, 0], xy[:, 1]


def unit_normals(flowline, s_m: np.ndarray, step_m: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Unit normals (to the left of the flowline's direction) at flowline distances ``s_m``.

    The tangent is the chord between the points ``step_m`` before and after (held inside the
    line), so at a vertex it bisects the two segments' directions.
    """
    s = np.asarray(s_m, float)
    length = flowline.length
    x0, y0 = points_at(flowline, np.clip(s - step_m, 0.0, length))
    x1, y1 = points_at(flowline, np.clip(s + step_m, 0.0, length))
    tx, ty = x1 - x0, y1 - y0
    norm = np.hypot(tx, ty)
    if np.any(norm == 0):
        raise MelangeError("the flowline has a repeated point where a normal is needed")
    return -ty / norm, tx / norm


def cross_lines(flowline, s_m: np.ndarray, half_width_m: float, fjord=None) -> list:
    """Lines perpendicular to the flowline at distances ``s_m``, ``half_width_m`` either side.

    With ``fjord`` (a polygon) each line is clipped to it, keeping the piece that holds the
    flowline point; a point outside the fjord gives None for that line.
    """
    import shapely

    if not half_width_m > 0:
        raise MelangeError(f"the half-width must be > 0 m, got {half_width_m:g}")
    s = np.asarray(s_m, float)
    x, y = points_at(flowline, s)
    nx, ny = unit_normals(flowline, s)
    h = float(half_width_m)
    coords = np.stack([np.column_stack([x - h * nx, y - h * ny]),
                       np.column_stack([x + h * nx, y + h * ny])], axis=1)
    lines = shapely.linestrings(coords)
    if fjord is None:
        return list(lines)
    out = []
    points = shapely.points(x, y)
    for line, pt in zip(shapely.intersection(lines, fjord), points, strict=True):
        parts = [g for g in shapely.get_parts(line) if g.geom_type == "LineString" and g.length > 0]
        near = [g for g in parts if g.distance(pt) < 1e-6]
        out.append(near[0] if near else None)
    return out


def advance_positions(lines: list, flowline, seaward_xy: tuple[float, float]) -> np.ndarray:
    """Terminus positions (m, positive = advance) of terminus lines along a flowline.

    Each line's position is the flowline distance of its first crossing
    (:func:`melange_cli.science.classify.positions_from_lines`; NaN if it does not cross),
    turned so that a terminus moving toward the seaward point grows: the flowline may be
    digitised either way.
    """
    from shapely.geometry import Point

    from .classify import positions_from_lines

    s = positions_from_lines(lines, flowline)
    if not np.isfinite(s).any():
        raise MelangeError("no terminus line crosses the flowline")
    toward_first = flowline.project(Point(seaward_xy)) < np.nanmedian(s)
    return -s if toward_first else s
