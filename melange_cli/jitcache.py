"""Where numba keeps the compiled kernels: the user's cache folder, one subfolder per kernel module.

numba's default cache sits beside the source (``__pycache__``), which a read-only site-packages
does not allow, and it checks only a kernel's own file for changes.  Each kernel module therefore
defines its kernels inside :func:`kernel_cache`, which points numba at
``<cache root>/<name>-<digest of the module's sources>``.  The root is ``$MELANGE_CACHE_DIR``, else
``$NUMBA_CACHE_DIR``, else ``$XDG_CACHE_HOME/melange_cli/numba`` (``~/.cache/melange_cli/numba``).
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


def cache_root() -> Path:
    """The folder under which every kernel module keeps its compiled kernels."""
    for var in ("MELANGE_CACHE_DIR", "NUMBA_CACHE_DIR"):
        if os.environ.get(var):
            return Path(os.environ[var])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "melange_cli" / "numba"


def _writable(path: Path) -> bool:
    try:
        path.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=path).close()
        return True
    except OSError:
        return False


def module_cache_dir(name: str, *sources: Path) -> Path | None:
    """``<root>/<name>-<digest>`` for kernels defined in ``sources``; a per-user temporary folder
    when the root is not writable, None (numba's own default) when neither is."""
    digest = hashlib.sha1(b"".join(Path(s).read_bytes() for s in sources)).hexdigest()[:12]
    fallback = Path(tempfile.gettempdir()) / f"melange_cli-{os.getuid()}" / "numba"
    for root in (cache_root(), fallback):
        if _writable(root / f"{name}-{digest}"):
            return root / f"{name}-{digest}"
    return None


def begin(name: str, *sources: Path) -> str:
    """Point numba's cache at :func:`module_cache_dir` for the kernels defined from now on (a
    module's kernels sit between ``begin`` and :func:`end`); returns the setting to restore."""
    import numba

    before = numba.config.CACHE_DIR
    where = module_cache_dir(name, *sources)
    if where is not None:
        numba.config.CACHE_DIR = str(where)
    return before


def end(before: str) -> None:
    """Restore numba's cache setting that :func:`begin` returned."""
    import numba

    numba.config.CACHE_DIR = before


@contextmanager
def kernel_cache(name: str, *sources: Path) -> Iterator[None]:
    """:func:`begin` and :func:`end` around the kernels defined (decorated) in the block."""
    before = begin(name, *sources)
    try:
        yield
    finally:
        end(before)
