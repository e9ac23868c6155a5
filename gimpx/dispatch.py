"""The one dispatch policy of gimpx's kernel pairs: a compiled (numba) twin or its numpy
reference, chosen by problem size (every compiled kernel keeps a numpy reference that the tests
compare it with)."""

from __future__ import annotations

from contextlib import contextmanager

try:
    import numba
except ImportError:  # pragma: no cover - numba is a dependency; the fallback stays tested
    numba = None

SMALL = 2000  # below this many points numpy beats the compiled kernels' call overhead
# below this many points the compiled kernels run on one thread: a parallel region costs
# 10-100 us on an idle machine and 5-30 ms when other work keeps the cores busy
PARALLEL = 100_000


def use_compiled(n: int, compiled: bool | None, small: int | None = None) -> bool:
    """The dispatch policy of every kernel pair (compiled twin vs numpy reference).

    Args:
        n: the size of the problem (points, or groups).
        compiled: True / False to force a path; None to choose.
        small: below this size the numpy reference runs (it beats the compiled kernel's call
            overhead); 0 for kernels that are faster compiled at any size; None: ``SMALL``
            as it is at the call (:func:`compiled_at_every_size` lowers it).

    Returns:
        Whether to run the compiled kernel (always False without numba).
    """
    if compiled is None:
        return numba is not None and n >= (SMALL if small is None else small)
    if compiled and numba is None:  # pragma: no cover
        raise ImportError("the compiled kernels need numba (pip install numba)")
    return compiled


@contextmanager
def compiled_at_every_size():
    """Within the block every kernel pair left to choose (``compiled`` None) takes its compiled
    twin whatever the size: small scenes then call, and so compile, the kernels a large one
    calls (:mod:`gimpx.precompile`).

    Yields:
        None.
    """
    global SMALL
    saved, SMALL = SMALL, 0
    try:
        yield
    finally:
        SMALL = saved


@contextmanager
def threads_for(n: int, parallel: int = PARALLEL):
    """numba's threads for a kernel over ``n`` points: one below ``parallel``.

    Args:
        n: the number of points.
        parallel: the size from which the kernel runs on all of numba's threads (callers
            pass their module's ``PARALLEL``, which tests may lower).

    Yields:
        The number of threads the kernel runs on.
    """
    threads = numba.get_num_threads()
    if n >= parallel or threads == 1:
        yield threads
        return
    numba.set_num_threads(1)
    try:
        yield 1
    finally:
        numba.set_num_threads(threads)
