"""numba's ``njit`` with its on-disk cache, for the simulator's compiled kernels."""

from __future__ import annotations

import warnings
from collections.abc import Callable

import numba

_uncached = False  # numba could not cache: warned once


def compiled(func: Callable) -> Callable:
    """``numba.njit`` with numba's on-disk cache, so that a process loads a kernel in a
    fraction of a second instead of compiling it for seconds. The cache goes to
    ``NUMBA_CACHE_DIR`` if set, else next to the kernel's file (``__pycache__``), else,
    where that is not writable, to the user's (~/.cache/numba). Where none is writable
    numba refuses to cache at all: then every process compiles."""
    global _uncached
    try:
        return numba.njit(cache=True)(func)
    except RuntimeError as exc:  # "cannot cache function ...: no locator available"
        if not _uncached:
            warnings.warn(f"{exc}: compiling in every process", RuntimeWarning, stacklevel=2)
        _uncached = True
        return numba.njit(func)
