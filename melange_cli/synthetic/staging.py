"""Scene directories written whole or not at all: staged in a hidden sibling, then renamed into place."""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from ..errors import MelangeError
from ..io.records import OutputSet


def check_scene_directory(out_dir: str | Path, overwrite: bool = False) -> None:
    """Refuse ``out_dir`` if it is a file, or a non-empty directory without ``overwrite``.

    Raises
    ------
    MelangeError
        Naming ``out_dir``.
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise MelangeError("exists and is not a directory", out)
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise MelangeError("directory exists and is not empty (use --overwrite to replace it)", out)


@contextmanager
def staged_directory(out_dir: str | Path, overwrite: bool = False) -> Iterator[Path]:
    """Yield an empty temporary directory beside ``out_dir`` and rename it onto ``out_dir`` when
    the block succeeds (replacing an existing ``out_dir`` only then, with ``overwrite``).

    When the block raises, or the process gets SIGINT, SIGTERM or SIGHUP, the temporary directory
    is removed and ``out_dir`` is left as it was. The directory gets the permissions the umask
    gives (``0o777 & ~umask``).
    """
    out = Path(out_dir)
    check_scene_directory(out, overwrite)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent))
    try:
        with OutputSet({}):  # no files of its own: SIGTERM and SIGHUP raise KeyboardInterrupt here
            yield tmp
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(tmp, 0o777 & ~umask)
            check_scene_directory(out, overwrite)  # another process may have filled it meanwhile
            _replace_directory(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _replace_directory(new: Path, out: Path) -> None:
    """Rename ``new`` onto ``out``; an existing ``out`` is moved aside first and put back on failure."""
    if not out.exists():
        new.rename(out)
        return
    trash = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".old", dir=out.parent))
    out.rename(trash / "old")
    try:
        new.rename(out)
    except BaseException:
        (trash / "old").rename(out)
        trash.rmdir()
        raise
    shutil.rmtree(trash, ignore_errors=True)
