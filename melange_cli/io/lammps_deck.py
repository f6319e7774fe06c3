"""Writing a LAMMPS deck (:mod:`melange_cli.simulate.lammps_export`) into its folder, whole or not at all."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from ..errors import MelangeError
from .records import OutputSet, output_mode


def check_deck_dir(folder: str | Path, overwrite: bool) -> None:
    """Fail early if ``folder`` cannot take a deck: a file, a non-empty folder without ``overwrite``,
    or a parent that does not exist or may not be written in."""
    d = Path(folder)
    if d.exists() and not d.is_dir():
        raise MelangeError("--export-lammps must be a folder; this is a file", d)
    if d.is_dir() and any(d.iterdir()) and not overwrite:
        raise MelangeError("folder exists and is not empty; pass --overwrite to replace its deck", d)
    parent = d.parent if not d.exists() else d
    if not parent.exists():
        raise MelangeError("output directory does not exist", parent)
    if not os.access(parent, os.W_OK | os.X_OK):
        raise MelangeError("cannot write in this directory (permission denied)", parent)


def write_deck(folder: str | Path, files: dict[str, str], overwrite: bool = False) -> list[Path]:
    """Write ``files`` ({name: text}) into ``folder`` together: a new folder is filled under a
    temporary name beside it and renamed into place; into an existing one (empty, or with
    ``overwrite``) the files are renamed together (:class:`.records.OutputSet`), other files in it
    left alone.  An error or a signal leaves nothing behind.  Returns the paths written."""
    d = Path(folder)
    check_deck_dir(d, overwrite)
    if d.is_dir():
        with OutputSet({name: d / name for name in files}, overwrite=True) as tmp:
            for name, text in files.items():
                Path(tmp[name]).write_text(text)
        return [d / name for name in files]
    tmp_dir = tempfile.mkdtemp(prefix=f".{d.name}.", suffix=".partial", dir=d.parent)
    try:
        mode = output_mode()
        os.chmod(tmp_dir, mode | (mode & 0o444) >> 2)  # mkdtemp's 0o700 -> what mkdir would give
        for name, text in files.items():
            p = Path(tmp_dir) / name
            p.write_text(text)
            os.chmod(p, output_mode())
        if d.exists():
            raise MelangeError("folder appeared while this command ran; pass --overwrite to replace its "
                               "deck", d)
        os.rename(tmp_dir, d)
    except BaseException:
        shutil.rmtree(tmp_dir, ignore_errors=True)
        raise
    return [d / name for name in files]
