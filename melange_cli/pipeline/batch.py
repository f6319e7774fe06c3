"""The batch driver: one worker function over many sources, in this process, in worker
processes that die with it, or on a Dask cluster. ``catalog`` and ``timeseries`` are this loop
with different rows and outputs."""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from functools import partial

from ..errors import MelangeError
from ..warn import ignoring


def die_with_parent(parent_pid: int) -> None:
    """Worker initializer: end this worker when the catalog process ends, however it ends.

    On Linux the kernel sends the worker SIGKILL when its parent dies (``PR_SET_PDEATHSIG``;
    the parent is checked once more in case it died before that took effect). Elsewhere a
    daemon thread waits on the parent's multiprocessing sentinel and exits when it fires (it
    runs when the worker's Python code does, so a long native call finishes first).
    """
    if sys.platform.startswith("linux"):
        import ctypes
        import signal

        try:
            libc = ctypes.CDLL(None, use_errno=True)
            armed = libc.prctl(1, int(signal.SIGKILL), 0, 0, 0) == 0  # 1 = PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            armed = False
        if armed:
            if os.getppid() != parent_pid:
                os._exit(1)
            return
    import multiprocessing as mp
    import threading
    from multiprocessing.connection import wait

    parent = mp.parent_process()
    if parent is None:
        return

    def watch() -> None:
        wait([parent.sentinel])
        os._exit(1)

    threading.Thread(target=watch, name="die-with-parent", daemon=True).start()


def process_rows(worker: Callable[..., dict], todo: list, jobs: int,
                 args_for: Callable[[object], dict]) -> Iterator[dict]:
    """``worker(item, **args_for(item))`` for every item in ``jobs`` worker processes, rows in the
    order they finish; the workers die with this process."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    # 'spawn': the workers are children of this process, so PR_SET_PDEATHSIG ends them with it
    # (a forkserver's workers keep the forkserver, and so each other, alive), and they start
    # clean, without inheriting GDAL, numba or OpenMP threads.
    pool = ProcessPoolExecutor(max_workers=min(jobs, len(todo)), mp_context=mp.get_context("spawn"),
                               initializer=die_with_parent, initargs=(os.getpid(),))
    complete = False
    try:
        futures = [pool.submit(worker, s, **args_for(s)) for s in todo]
        for f in as_completed(futures):
            try:
                row = f.result()
            except BrokenProcessPool:
                raise MelangeError("a worker process died (killed, e.g. for lack of memory); the "
                                   "finished rows are kept and --resume continues") from None
            yield row
        complete = True
    finally:
        if not complete:  # interrupted: stop the strips in flight instead of waiting for them
            # (the executor has no public way to; _processes is its pid -> Process map)
            for proc in list((getattr(pool, "_processes", None) or {}).values()):
                proc.kill()
        pool.shutdown(wait=True, cancel_futures=True)


@contextmanager
def connected(scheduler) -> Iterator:
    """A dask.distributed Client for ``scheduler`` (an address or a Client), None for none."""
    if scheduler is None:
        yield None
        return
    try:
        from dask.distributed import Client
    except ImportError:
        raise MelangeError("--scheduler needs dask.distributed (pip install 'distributed')") from None
    if isinstance(scheduler, Client):
        yield scheduler
        return
    try:  # the connect timeout is Dask's distributed.comm.timeouts.connect
        client = Client(scheduler)
    except Exception as exc:  # OSError, TimeoutError, ValueError for a bad address, ...
        raise MelangeError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from None
    try:
        yield client
    finally:
        client.close()


def dask_rows(client, worker: Callable[..., dict], todo: list,
              args_for: Callable[[object], dict]) -> Iterator[dict]:
    """Rows from a Dask cluster; on interruption the strips not yet finished are cancelled
    (tasks already running on a worker finish there, their rows are not kept)."""
    from dask.distributed import as_completed

    futures = [client.submit(worker, s, pure=False, **args_for(s)) for s in todo]
    complete = False
    try:
        for f in as_completed(futures):
            yield f.result()
        complete = True
    finally:
        if not complete:
            client.cancel(futures)


def rows(worker: Callable[..., dict], todo: list, args_for: Callable[[object], dict], jobs: int = 1,
         client=None) -> Iterator[dict]:
    """The rows of ``worker`` over ``todo``: on ``client`` (Dask) if given, else in ``jobs``
    processes (1: in this one)."""
    worker = partial(_quiet_item, worker)
    if client is not None:
        return dask_rows(client, worker, todo, args_for)
    if jobs > 1 and len(todo) > 1:
        return process_rows(worker, todo, jobs, args_for)
    return (worker(s, **args_for(s)) for s in todo)


def _quiet_item(worker: Callable[..., dict], item, **args) -> dict:
    """``worker(item, **args)`` with rasterio's NotGeoreferencedWarning ignored throughout.

    rasterio silences it inside rasterize and reproject with ``warnings.catch_warnings``, which is
    not thread-safe: items in a Dask worker's threads drop each other's filter, and the warning
    escapes (a failed row under ``-W error``). Held for the whole item, the filter is in every list
    those blocks save and restore. Sources are checked for a georeference when opened.
    """
    from rasterio.errors import NotGeoreferencedWarning

    with ignoring(NotGeoreferencedWarning):
        return worker(item, **args)
