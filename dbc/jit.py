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
import time

__all__ = ["compiled", "jit_time"]

#: seconds this process spent in numba's first calls (compiling, or loading
#: from the cache) and how many of them compiled / loaded (see jit_time)
_JIT = {"seconds": 0.0, "compiled": 0, "loaded": 0, "depth": 0}


def jit_time() -> tuple[float, int, int]:
    """Seconds spent so far in this process making compiled code ready, and how it was made.

    Returns
    -------
    seconds : float
        Wall time (s) of the dispatchers' compile steps (a kernel called
        inside another is counted once, in the outer one).
    compiled, loaded : int
        Of those steps, how many compiled machine code and how many loaded it
        from numba's cache (a warm cache: all loaded).
    """
    return _JIT["seconds"], _JIT["compiled"], _JIT["loaded"]

def _import_njit():
    """numba's ``njit`` (None without numba), imported without the scipy numba imports to check its version.

    ``import numba`` imports scipy only to refuse a scipy older than 1.0
    (``numba._ensure_critical_deps``); that is 20-30 ms here, seconds in a
    slow guest, and ``drive-ecu run`` must start without scipy
    (tests/controller/test_speed_control.py). While numba is imported,
    ``import scipy`` fails as if scipy were absent (numba then skips the
    check); nothing else numba imports at import time needs scipy, and
    ``np.dot``/``np.linalg`` in a kernel import it themselves when compiled.
    """
    hide = "scipy" not in sys.modules and "numba" not in sys.modules
    if hide:
        sys.modules["scipy"] = None  # import scipy -> ImportError
    try:
        from numba import njit
    except ImportError:  # pragma: no cover - exercised only without numba
        return None
    finally:
        if hide and "scipy" in sys.modules and sys.modules["scipy"] is None:
            del sys.modules["scipy"]
    return njit


_njit = _import_njit()


def _register_numpy_without_blas_probe() -> bool:
    """Import numba's NumPy implementations without its probe for scipy's BLAS; True if skipped.

    The first call of any compiled function, a load from the cache too,
    makes numba import its NumPy implementations (``numba.np.arraymath``),
    and that module imports ``scipy.linalg`` at import only to decide
    whether ``np.correlate``/``np.convolve`` may call BLAS
    (``arraymath._HAVE_BLAS``). scipy.linalg costs more than everything
    else a warm ``drive-ecu replay`` starts with (numba's own start-up
    included), and none of the kernels here calls those two functions.
    So the probe answers "no BLAS" (they would loop in compiled code) while
    the module is imported, and numba's own probe is put back for everything
    else: ``np.dot`` and ``np.linalg`` in a kernel check for scipy
    themselves when they are compiled and still work. Nothing is changed
    where scipy.linalg is imported already (the probe then costs nothing)
    or numba's layout is not the one this was written for (numba 0.6x).
    """
    if _njit is None or "numba.np.arraymath" in sys.modules or "scipy.linalg" in sys.modules:
        return False
    try:
        from numba.core.compiler_lock import global_compiler_lock
        from numba.np import linalg as nb_linalg
    except ImportError:  # pragma: no cover - another numba layout
        return False
    probe = getattr(nb_linalg, "ensure_blas", None)
    if probe is None:  # pragma: no cover - another numba layout
        return False

    def no_blas():
        raise ImportError("numba's BLAS probe skipped at start-up (dbc.jit)")

    # numba imports this module under its compiler lock (arraymath says so)
    with global_compiler_lock:
        nb_linalg.ensure_blas = no_blas
        try:
            from numba.np import arraymath
        finally:
            nb_linalg.ensure_blas = probe
        if getattr(arraymath, "ensure_blas", None) is no_blas:
            arraymath.ensure_blas = probe
    return True


#: whether numba's BLAS probe was skipped in this process (see the function above)
BLAS_PROBE_SKIPPED = _register_numpy_without_blas_probe()


def compiled(fn):
    """*fn* compiled by numba (machine code cached in ``__pycache__``), or *fn* without numba.

    ``cache=True`` keeps the machine code next to *fn*'s module, so only the
    first process on a machine pays the compilation.
    """
    if _njit is None:  # pragma: no cover - exercised only without numba
        return fn
    return _timed_compiles(_rebuild_damaged_entries(_njit(cache=True)(fn)))


def _timed_compiles(dispatcher):
    """Count the time of *dispatcher*'s compile steps (cache loads included) in :func:`jit_time`.

    numba makes a signature ready in ``Dispatcher.compile`` (it looks in the
    cache first); the outermost of nested calls is timed, and its cache
    statistics say whether it compiled.
    """
    compile_ = getattr(dispatcher, "compile", None)
    stats = getattr(dispatcher, "stats", None)
    if compile_ is None or stats is None:  # pragma: no cover - another numba layout
        return dispatcher

    def timed(sig):
        if sig in dispatcher.overloads or _JIT["depth"]:
            return compile_(sig)
        misses = sum(dispatcher.stats.cache_misses.values())
        _JIT["depth"] += 1
        t0 = time.perf_counter()
        try:
            return compile_(sig)
        finally:
            _JIT["depth"] -= 1
            _JIT["seconds"] += time.perf_counter() - t0
            compiled = sum(dispatcher.stats.cache_misses.values()) > misses
            _JIT["compiled" if compiled else "loaded"] += 1

    dispatcher.compile = timed
    return dispatcher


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
