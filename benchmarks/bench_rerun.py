"""Cost of the batched Rerun logging: 18000 rows (one paper Test 2 run) of the full trace.

Run: ``python benchmarks/bench_rerun.py [OUT_DIR]``. Prints the wall time of
``log_row`` over 18000 periods with every trace column, for the ``off`` sink
and the ``save`` sink, and the time per row.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from emulator.rerun_log import ENTITIES, TraceLogger

ROWS = 18000


def run(sink: str) -> float:
    """Wall time, s, of logging ROWS rows of every trace column into *sink*."""
    rng = np.random.default_rng(0)
    data = rng.normal(size=(ROWS, len(ENTITIES)))
    names = list(ENTITIES)
    t0 = time.perf_counter()
    log = TraceLogger(sink, "bench", "ecu")
    for k in range(ROWS):
        log.log_row(k * 1e-3, dict(zip(names, data[k])), period=k)
        if k % 1000 == 0:
            log.event(k * 1e-3, f"tick {k}")
    log.close()
    return time.perf_counter() - t0


def main() -> None:
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tempfile.mkdtemp())
    for sink in ("off", f"save:{out / 'bench.rrd'}"):
        dt = run(sink)
        print(f"{sink.split(':')[0]:>5}: {dt:.3f} s for {ROWS} rows ({1e6 * dt / ROWS:.1f} us/row)")


if __name__ == "__main__":
    main()
