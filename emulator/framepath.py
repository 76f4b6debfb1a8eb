"""Select the bench's frame path: the compiled one (default) or the reference it replaced.

Three switches make the in-process bench's per-frame work cheaper without
changing a byte on the wire or in ``bus.log``:
``controller.core.COMPILED_FRAMES`` (the ECU packs its frames through
``Transmitter.compiled`` packers instead of ``Transmitter.pack`` from a
dict) and ``emulator.bench.BLOCK_LOG`` (``bus.log`` lines formatted by
``FrameLog`` and written in blocks instead of python-can's writer a line at
a time) and ``emulator.bench.FAST_RECV`` (the virtual bus hands over a
waiting frame without ``BusABC.recv``'s per-frame filter test and log
call). :func:`use_old_frame_path` turns both off for a block, so that the
benchmark (``benchmarks/bench_bench.py``) and the tests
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
    from emulator import bench

    saved = core.COMPILED_FRAMES, bench.BLOCK_LOG, bench.FAST_RECV
    core.COMPILED_FRAMES = bench.BLOCK_LOG = bench.FAST_RECV = not old
    try:
        yield
    finally:
        core.COMPILED_FRAMES, bench.BLOCK_LOG, bench.FAST_RECV = saved


__all__ = ["use_old_frame_path"]
