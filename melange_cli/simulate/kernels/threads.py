"""Whether a kernel of the step runs its loop on the calling thread rather than numba's pool.

Starting a parallel loop costs 3.6 us even on one thread (numba's OpenMP layer, measured on the
2-core benchmark machine), and a step starts five or six of them: on 1,008 spheres, a tenth of a
one-thread step.  On more threads the loops stay parallel: running the per-body ones on the calling
thread measured no faster even at 1,008 spheres (the pair-force chunks written by the other thread
are read across the caches either way).
"""

from __future__ import annotations

from numba import njit


@njit(cache=True, inline="always")
def serial(threads):
    """True if a kernel should loop on the calling thread; ``threads`` is the thread count numba
    runs on (``numba.set_num_threads``, the pair-force chunks).  The count is an argument because
    ``numba.get_num_threads`` inside a kernel makes it uncacheable."""
    return threads == 1
