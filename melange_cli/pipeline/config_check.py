"""`check-config`: every input a terminus config names, read and checked (files, geometry)."""

from __future__ import annotations

from ..config import AUTO_ROCK, AUTO_TERMINUS
from ..errors import MelangeError


def check_terminus_inputs(checked: dict) -> list[tuple[str, str]]:
    """Read every input a terminus config names; return (key, problem) pairs, all of them.

    ``checked`` maps config keys to resolved paths (``mosaic`` to a tuple of them) and
    ``seaward`` to the point, as in :attr:`ConfigError.checked` or
    :meth:`TerminusConfig.as_dict`. The fjord must be a valid polygon holding the seaward point,
    line files must hold lines, rasters must open georeferenced, series must read. Vectors are
    read in the config's ``crs`` when it has one, else in the polar CRS of the fjord polygon.
    """
    from ..geo import use_pipeline_crs

    crs = checked.get("crs")
    if crs is None and checked.get("fjord"):
        from ..io.vectors import polar_crs_of

        try:
            crs = polar_crs_of(checked["fjord"])
        except MelangeError:  # reported by the fjord's own check below
            crs = None
    with use_pipeline_crs(crs):
        return _check_terminus_inputs(checked)


def _check_terminus_inputs(checked: dict) -> list[tuple[str, str]]:
    from ..io.rasters import open_raster
    from ..io.tables import read_tide_csv, read_time_series
    from ..io.vectors import read_lines, read_polygon

    def read_raster(path: str, what: str) -> None:
        with open_raster(path, what):
            pass

    readers = {
        "fjord": lambda p: read_polygon(p),
        "rock": lambda p: read_lines(p, "rock segments file"),
        "terminus": lambda p: read_lines(p, "terminus file"),
        "positions_lines": lambda p: read_lines(p, "terminus lines file"),
        "flowline": lambda p: read_lines(p, "flowline file"),
        "geoid": lambda p: read_raster(p, "geoid grid"),
        "tide": read_tide_csv,
        "positions": lambda p: read_time_series(p, "position_m", "terminus-position"),
    }
    problems: list[tuple[str, str]] = []
    fjord = terminus_lines = None
    for key, read in readers.items():
        if not checked.get(key) or (key == "terminus" and checked[key] == AUTO_TERMINUS):
            continue
        if key == "rock" and checked[key] == AUTO_ROCK:
            continue
        try:
            result = read(checked[key])
        except MelangeError as exc:
            problems.append((key, str(exc)))
            continue
        if key == "fjord":
            fjord = result
        if key == "terminus":
            terminus_lines = result
    for path in checked.get("mosaic") or ():
        try:
            read_raster(path, "mosaic")
        except MelangeError as exc:
            problems.append(("mosaic", str(exc)))
    seaward = checked.get("seaward")
    if fjord is not None:
        problems += _fjord_problems(fjord, seaward, terminus_lines, checked)
    return problems


def _fjord_problems(fjord, seaward, lines, checked: dict) -> list[tuple[str, str]]:
    """The seaward point outside the fjord, and terminus lines none of which crosses it (unless
    the profile uses the detected line), said as the steps say them
    (:mod:`melange_cli.science.refusals`)."""
    import shapely

    from ..science.refusals import no_line_message, seaward_outside_message

    problems = []
    if seaward is not None and not fjord.contains(shapely.Point(*seaward)):
        problems.append(("seaward", f"{seaward_outside_message(fjord, seaward)} (fjord polygon "
                                    f"{checked['fjord']})"))
    detect = (checked.get("profile") or {}).get("detect_terminus")
    if lines and detect != "use" and not any(f.geometry.intersects(fjord) for f in lines):
        problems.append(("terminus", f"{checked['terminus']}: {no_line_message(lines, fjord)}"))
    return problems
