"""Cost of the batched Rerun logging: 18000 rows (one paper Test 2 run) of the full trace.

Run: ``python benchmarks/bench_rerun.py [OUT_DIR]``. Prints the wall and CPU
time of ``log_row`` over 18000 periods with every trace column (including the
import of rerun and the file sink's threads), for the ``off`` and ``save``
sinks. CPU time is the steadier number on a shared machine.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from emulator.rerun_log import ENTITIES, TraceLogger

ROWS = 18000


def run(sink: str) -> tuple[float, float]:
    """Wall and process CPU time (all threads), s, of logging ROWS rows of every trace column."""
    rng = np.random.default_rng(0)
    data = rng.normal(size=(ROWS, len(ENTITIES)))
    names = list(ENTITIES)
    t0 = time.perf_counter()
    c0 = time.process_time()
    log = TraceLogger(sink, "bench", "ecu")
    for k in range(ROWS):
        log.log_row(k * 1e-3, dict(zip(names, data[k])), period=k)
        if k % 1000 == 0:
            log.event(k * 1e-3, f"tick {k}")
    log.close()
    return time.perf_counter() - t0, time.process_time() - c0


def main() -> None:
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tempfile.mkdtemp())
    t0 = time.perf_counter()
    import rerun  # noqa: F401 - timed apart: a one-off cost per process, not per row

    print(f"import rerun: {time.perf_counter() - t0:.3f} s")
    for sink in ("off", f"save:{out / 'bench.rrd'}"):
        wall, cpu = run(sink)
        print(f"{sink.split(':')[0]:>5}: {ROWS} rows, wall {wall:.3f} s ({1e6 * wall / ROWS:.1f} us/row), "
              f"cpu {cpu:.3f} s ({1e6 * cpu / ROWS:.1f} us/row)")


if __name__ == "__main__":
    main()
