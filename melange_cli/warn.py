"""Warnings silenced for a block of code, also when several threads run such blocks at once."""

from __future__ import annotations

import re
import threading
import warnings
from collections.abc import Iterator
from contextlib import contextmanager

_lock = threading.Lock()
_holders: dict[tuple[str, type[Warning]], int] = {}


@contextmanager
def ignoring(category: type[Warning], message: str = "") -> Iterator[None]:
    """Ignore warnings of ``category`` (whose text starts with ``message``, if given) in the block.

    :class:`warnings.catch_warnings` saves the process-wide filter list on entry and puts it back
    on exit, so when two threads' blocks overlap (strips in a Dask worker's threads) the first to
    leave drops the other's filter and its warning escapes, an error under ``-W error``. Here the
    filter goes in with the first block and out with the last, counted under a lock.
    """
    key = (message, category)
    with _lock:
        if key not in _holders:
            warnings.filterwarnings("ignore", message, category)
        _holders[key] = _holders.get(key, 0) + 1
    try:
        yield
    finally:
        with _lock:
            _holders[key] -= 1
            if not _holders[key]:
                del _holders[key]
                _remove_ignore(message, category)


def _remove_ignore(message: str, category: type[Warning]) -> None:
    entry = ("ignore", re.compile(message, re.I) if message else None, category, None, 0)
    try:
        warnings.filters.remove(entry)
    except ValueError:  # someone reset the filters meanwhile (a test's catch_warnings)
        return
    # what catch_warnings does on exit: the modules' registries of warnings already seen are
    # rebuilt, so a warning ignored in the block is not taken for one already shown
    mutated = getattr(warnings, "_filters_mutated", None)
    if mutated is not None:
        mutated()
