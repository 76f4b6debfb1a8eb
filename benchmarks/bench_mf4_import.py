"""What asammdf costs ``import can``, and what ``dbc.logformats.defer_asammdf`` saves.

Run: ``python benchmarks/bench_mf4_import.py [--repeat 5]``.

python-can imports asammdf (and with it pandas) when ``can`` is imported, if
asammdf is installed (the ``mf4`` extra; ``requirements.lock`` has it). Each
repetition runs, in fresh processes, one after the other:

* ``import can`` as python-can does it (asammdf loaded);
* ``defer_asammdf()`` then ``import can``, as the command-line entry points do;
* the same, then ``asammdf_missing()``: what the first ``.mf4`` file costs.

Printed, best of ``--repeat``: each process's CPU time (user + system, from
the children's resource usage) and wall time, and the ratio to the deferred
import.
"""

from __future__ import annotations

import argparse
import resource
import subprocess
import sys
import time

CASES = {
    "import can (asammdf loaded)": "import can",
    "defer_asammdf(); import can": "from dbc.logformats import defer_asammdf; defer_asammdf(); import can",
    "... then the first .mf4": ("from dbc.logformats import defer_asammdf, asammdf_missing; "
                                "defer_asammdf(); import can; assert not asammdf_missing()"),
}


def measure(code: str) -> tuple[float, float]:
    """(CPU s, wall s) of ``python -c code`` in a fresh process."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", code], check=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime), wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    try:
        import asammdf  # noqa: F401
    except ImportError:
        sys.exit("asammdf is not installed: nothing to measure (pip install '.[mf4]')")
    best = {name: (float("inf"), float("inf")) for name in CASES}
    for _ in range(args.repeat):
        for name, code in CASES.items():
            cpu, wall = measure(code)
            best[name] = (min(best[name][0], cpu), min(best[name][1], wall))
    ref = best["defer_asammdf(); import can"][0]
    print(f"{'':32s} {'CPU s':>7s} {'wall s':>7s} {'CPU / deferred':>15s}")
    for name, (cpu, wall) in best.items():
        print(f"{name:32s} {cpu:7.3f} {wall:7.3f} {cpu / ref:14.1f}x")


if __name__ == "__main__":
    main()
