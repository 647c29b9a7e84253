"""numba's ``njit`` with its on-disk cache, for the simulator's and the agents' kernels."""

from __future__ import annotations

import hashlib
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from types import ModuleType
from typing import Any

import numba

_uncached = False  # numba could not cache: warned once


def compiled(func: Callable, depends_on: Sequence[ModuleType] = ()) -> Any:
    """``numba.njit`` with numba's on-disk cache, so that a process loads a kernel in a
    fraction of a second instead of compiling it for seconds. The cache goes to
    ``NUMBA_CACHE_DIR`` if set, else next to the kernel's file (``__pycache__``), else,
    where that is not writable, to the user's (~/.cache/numba). Where none is writable
    numba refuses to cache at all: then every process compiles.

    ``depends_on``: the modules of other kernels that ``func`` calls. numba's cache only
    sees a change to ``func``'s own file, and would go on running the callees as they were
    compiled; so the cache of ``func`` is emptied when one of their sources changes."""
    global _uncached
    try:
        kernel = numba.njit(cache=True)(func)
    except RuntimeError as exc:  # "cannot cache function ...: no locator available"
        if not _uncached:
            warnings.warn(f"{exc}: compiling in every process", RuntimeWarning, stacklevel=2)
        _uncached = True
        return numba.njit(func)
    if depends_on and not _forget_if_changed(kernel, func, depends_on):
        return numba.njit(func)  # numba's internals moved: this one compiles every time
    return kernel


def _forget_if_changed(kernel: Any, func: Callable, depends_on: Sequence[ModuleType]) -> bool:
    """Empty ``kernel``'s cache index unless it was filled with these sources of
    ``depends_on`` (a stamp file beside the index says which); False if the cache cannot
    be reached."""
    digest = hashlib.sha256()
    for module in depends_on:
        digest.update(Path(str(module.__file__)).read_bytes())
    cache = getattr(kernel, "_cache", None)
    folder = getattr(cache, "_cache_path", None)
    if cache is None or folder is None or not hasattr(cache, "flush"):
        return False
    stamp = Path(folder) / f"{func.__module__}.{func.__qualname__}.depends"
    try:
        if stamp.read_text() == digest.hexdigest():
            return True
    except OSError:
        pass
    cache.flush()
    try:
        stamp.write_text(digest.hexdigest())
    except OSError as exc:
        warnings.warn(f"{stamp}: {exc}", RuntimeWarning, stacklevel=3)
    return True


def entry_point(kernel: Any, args: Sequence[Any]) -> Callable[..., Any]:
    """The compiled function that ``kernel`` runs for arguments of the types of ``args``
    (compiled, or loaded from the cache, first if need be), to be called directly.

    numba's dispatcher types every argument again at every call to find it: about 25 ns
    an argument, 0.8 us for the frames' 34. A caller that calls a kernel again and again
    with arguments of the same types (its own arrays, the same objects from call to
    call, and scalars it makes itself) may skip that; it must, as the compiled function
    does not check them. ``kernel`` itself where numba gives no such function."""
    try:
        return kernel.compile(tuple(numba.typeof(arg) for arg in args))
    except Exception as exc:  # numba's internals moved: the dispatcher, at its cost
        warnings.warn(f"{kernel}: no compiled entry point ({exc})", RuntimeWarning, stacklevel=2)
        return kernel
