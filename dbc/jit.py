"""Compiled numerical kernels for both nodes: numba with a cache that heals itself.

``compiled(fn)`` is ``numba.njit(cache=True)(fn)``, or *fn* itself where
numba cannot be imported (the Python source is the reference the tests hold
the compiled code to). It lives here, beside the wire contract, because the
plant's exact period (emulator/exact_period.py) and the ECU's candump scanner
(controller/frame_table.py) both compile kernels, and the two nodes share
only this package.
"""

from __future__ import annotations

import sys

__all__ = ["compiled"]

try:
    from numba import njit as _njit
except ImportError:  # pragma: no cover - exercised only without numba
    _njit = None


def compiled(fn):
    """*fn* compiled by numba (machine code cached in ``__pycache__``), or *fn* without numba.

    ``cache=True`` keeps the machine code next to *fn*'s module, so only the
    first process on a machine pays the compilation.
    """
    if _njit is None:  # pragma: no cover - exercised only without numba
        return fn
    return _rebuild_damaged_entries(_njit(cache=True)(fn))


def _rebuild_damaged_entries(dispatcher):
    """Make an unreadable cache entry of *dispatcher* a cache miss instead of an error.

    numba writes a cache file to a temporary name and renames it, so
    concurrent processes (campaign workers) never see half a file; but a
    machine stopped before the data reached the disk (a guest killed mid-run)
    can leave the renamed files empty, and numba then raises ``EOFError`` at
    every first call. Here such a load writes an empty index instead (numba's
    own ``Cache.flush``, atomic like any of its writes) and returns no entry:
    numba compiles and saves a fresh one. ``load_overload`` is numba's
    internal hook (numba 0.6x); without it the dispatcher is left as it is.
    """
    cache = getattr(dispatcher, "_cache", None)
    load = getattr(cache, "load_overload", None)
    if load is None:  # pragma: no cover - another numba layout
        return dispatcher

    def load_or_rebuild(sig, target_context):
        try:
            return load(sig, target_context)
        except Exception as exc:  # pickle's EOFError/UnpicklingError, or worse, on junk
            print(f"numba cache of {dispatcher.py_func.__qualname__} unreadable "
                  f"({type(exc).__name__}: {exc}); rebuilt in {cache.cache_path}",
                  file=sys.stderr)
            cache.flush()
            return None

    cache.load_overload = load_or_rebuild
    return dispatcher
