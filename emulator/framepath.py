"""Select the bench's frame path: the compiled one (default) or the reference it replaced.

Four switches make the in-process bench's per-frame work cheaper without
changing a byte on the wire or in ``bus.log``, each a module constant read
per frame (or at a ``FrameLog``'s start):

- ``controller.core.COMPILED_FRAMES``: the ECU packs its frames through
  ``Transmitter.compiled`` packers (positional values, E2E Profile 1 inline)
  instead of ``Transmitter.pack`` from a dict;
- ``emulator.fault_injection.COMPILED_FRAMES``: the same for the plant's
  feedback (no dict unless a signal fault needs one) and SimSync;
- ``emulator.bench.BLOCK_LOG``: ``bus.log`` lines formatted by ``FrameLog``
  and written in blocks instead of python-can's writer a line at a time;
- ``emulator.bench.FAST_RECV``: the lockstep virtual bus hands over a
  waiting frame without ``BusABC.recv``'s per-frame filter test and log call.

:func:`use_old_frame_path` turns all off for a block, so that the benchmark
(``benchmarks/bench_bench.py``) and the tests
(``tests/bench/test_bench_framepath.py``) run the old path beside the new in
one process.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager


@contextmanager
def use_old_frame_path(old: bool = True) -> Iterator[None]:
    """Within the block, the reference frame path if *old* (the compiled one otherwise)."""
    from controller import core
    from emulator import bench, fault_injection

    switches = ((core, "COMPILED_FRAMES"), (fault_injection, "COMPILED_FRAMES"),
                (bench, "BLOCK_LOG"), (bench, "FAST_RECV"))
    saved = [getattr(module, name) for module, name in switches]
    for module, name in switches:
        setattr(module, name, not old)
    try:
        yield
    finally:
        for (module, name), value in zip(switches, saved):
            setattr(module, name, value)


__all__ = ["use_old_frame_path"]
