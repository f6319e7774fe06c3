"""Whether a kernel of the step runs its loop on the calling thread rather than numba's pool, and
the kernels that choose.

Starting a parallel loop costs 3.6 us even on one thread (numba's OpenMP layer, measured on the
2-core benchmark machine), and a step starts five or six of them: on 1,008 spheres, a tenth of a
one-thread step.  On more threads the loops stay parallel: running the per-body ones on the calling
thread measured no faster even at 1,008 spheres (the pair-force chunks written by the other thread
are read across the caches either way).

Each kernel's loops are written once, with ``prange``; :func:`threaded` compiles them twice, with
and without ``parallel=True`` (``prange`` is a plain ``range`` then), and picks one per call.
"""

from __future__ import annotations

import inspect

from numba import njit

from .specialise import specialise


@njit(cache=True, inline="always")
def serial(threads):
    """True if a kernel should loop on the calling thread; ``threads`` is the thread count numba
    runs on (``numba.set_num_threads``, the pair-force chunks).  The count is an argument because
    ``numba.get_num_threads`` inside a kernel makes it uncacheable."""
    return threads == 1


# the kernel that picks: generated with the template's own parameters (numba caches a function of
# ``*args`` once per calling convention, and a cache holding both can load the wrong one)
_CHOOSE = """def {name}({args}):
    if serial({threads}):
        return ON_CALLER({args})
    return ON_POOL({args})
"""


def threaded(template, name: str, constants: dict | None = None, **options):
    """The kernel ``name``: ``template`` (a Python function whose last argument is the thread count)
    compiled on the calling thread (``name_serial``) and on numba's pool (``name_parallel``), with
    its globals ``constants`` bound (:func:`.specialise.specialise`) and numba's ``options``
    (``fastmath``, ``error_model``), and called as the count says (:func:`serial`).  Call it between
    a kernel module's ``_cache.begin`` and ``end``: the three kernels cache in that module's folder."""
    constants = constants or {}
    on_caller = njit(cache=True, **options)(specialise(template, f"{name}_serial", **constants))
    on_pool = njit(cache=True, parallel=True, **options)(
        specialise(template, f"{name}_parallel", **constants)
    )
    args = list(inspect.signature(template).parameters)
    scope = {"serial": serial, "ON_CALLER": on_caller, "ON_POOL": on_pool}
    source = _CHOOSE.format(name=name, args=", ".join(args), threads=args[-1])
    exec(compile(source, __file__, "exec"), scope)  # this file: numba's cache checks it for changes
    choose = scope[name]
    choose.__module__ = __name__
    choose.__doc__ = template.__doc__
    return njit(cache=True)(choose)
