"""Geoids by name: EGM2008 and EGM96 as the PROJ grids that hold them, found where installed."""

from __future__ import annotations

from .errors import MelangeError

# geoid models by name -> the PROJ grid that holds them (PROJ-data, as projsync installs them)
GEOID_GRIDS = {"EGM2008": "us_nga_egm08_25.tif", "EGM96": "us_nga_egm96_15.tif"}


def geoid_name(geoid: str | None) -> str | None:
    """The :data:`GEOID_GRIDS` name ``geoid`` spells (any case, ``EGM08`` for EGM2008), else None."""
    if geoid is None:
        return None
    key = str(geoid).strip().upper()
    key = {"EGM08": "EGM2008"}.get(key, key)
    return key if key in GEOID_GRIDS else None


def proj_grid_dirs() -> list[str]:
    """Where PROJ's grids are looked for: ``$PROJ_DATA`` (or ``$PROJ_LIB``), pyproj's data
    directory, then the user's PROJ folder (where ``projsync`` puts downloaded grids)."""
    import os

    import pyproj.datadir
    from pyproj.exceptions import DataDirError

    dirs = os.environ.get("PROJ_DATA", os.environ.get("PROJ_LIB", "")).split(os.pathsep)
    try:
        dirs += pyproj.datadir.get_data_dir().split(os.pathsep)
    except DataDirError:
        pass
    dirs.append(str(pyproj.datadir.get_user_data_dir()))
    return list(dict.fromkeys(d for d in dirs if d))


def resolve_geoid(geoid: str | None) -> str | None:
    """The grid file of ``geoid``: a name (``EGM2008``, ``EGM96``) becomes the path of its PROJ
    grid where one is installed; anything else is returned as given (a grid file's path).

    Raises MelangeError naming the grid file to install, or to give as a path, when a named
    geoid has no grid in :func:`proj_grid_dirs` (pyproj's network is not used).
    """
    from pathlib import Path

    name = geoid_name(geoid)
    if name is None:
        return geoid
    grid = GEOID_GRIDS[name]
    dirs = proj_grid_dirs()
    for d in dirs:
        if (Path(d) / grid).is_file():
            return str(Path(d) / grid)
    raise MelangeError(f"geoid {name}: PROJ grid {grid} is not installed (looked in "
                       f"{', '.join(dirs)}); install it (projsync --file {grid}, into one of "
                       f"those folders) or give the grid file: --geoid PATH/{grid}")
