"""Start-up of ``drive-ecu replay``, cold and warm numba cache, beside Python's and numpy's own.

Run: ``python benchmarks/bench_startup.py [--log FILE] [--repeat 3] [--root DIR]``.
Without ``--log`` the script first runs the bench on ``paper-test2`` (18.3 s
of lockstep traffic) into a temporary folder and replays its ``bus.log``.
Each repetition runs, one after the other, in fresh processes:

* ``python -c pass`` and ``python -c "import numpy"``: the floor any
  command of this project starts from;
* ``python -m controller replay LOG --json FILE`` with an empty temporary
  ``NUMBA_CACHE_DIR`` (cold: numba compiles the candump scanner and writes
  its cache), then again with the same folder (warm: numba loads it);
* the same replay of the log's first 100 periods (warm): its process does
  the whole start-up and almost no replay, so its CPU time is the start-up's.

Printed, best of ``--repeat``: the process's wall time and CPU time (user +
system, from the children's resource usage), the replay proper (the
``run.wall_time`` of the replay's JSON: reading, stepping, comparing), and
the start-up = process wall time - replay proper (interpreter, imports,
preset, contract, numba's compile or cache load, the ECU core, the report at
the end); "(in replay)" is the part the replay itself reports (``run.startup_time``:
preset, contract, numba, after the imports of the command). ``--root``
runs another checkout of the project (e.g. the parent commit in a second
worktree) with the same interpreter, for an old/new comparison in the same
session: ``python -m`` puts the working folder first on ``sys.path``, and
the script prints which ``controller`` package was imported.

CPU time is the steadier number on a shared machine; the wall times of one
run are comparable with each other because they are measured side by side.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _run(cmd: list[str], cwd: Path, env: dict[str, str]) -> tuple[float, float]:
    """Wall and CPU seconds (user + system) of *cmd* run to its end in a child process."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=cwd, env=env, stdout=subprocess.DEVNULL,
                          stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise SystemExit(f"bench_startup: {' '.join(cmd[1:])} failed "
                         f"(exit {proc.returncode}): {proc.stderr.strip()[-400:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def _bench_log(folder: Path) -> Path:
    cmd = [sys.executable, "-m", "emulator", "bench", "--scenario", "paper-test2",
           "--out", str(folder), "--rerun", "off", "--quiet"]
    print(f"bench_startup: making the log: {' '.join(cmd[1:])}", file=sys.stderr)
    _run(cmd, ROOT, dict(os.environ))
    return folder / "bus.log"


#: periods of the short log (its replay takes a few ms)
SHORT_PERIODS = 100


def _head(log: Path, dest: Path, periods: int) -> Path:
    """The first *periods* periods of the candump *log*: every line before its SimSync number
    ``periods + 1`` (0x7F0), so that the last period is complete with the ECU's answer."""
    lines, syncs = [], 0
    with open(log, encoding="ascii", errors="replace") as f:
        for line in f:
            if " 7F0#" in line:
                syncs += 1
                if syncs > periods:
                    break
            lines.append(line)
    dest.write_text("".join(lines))
    return dest


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--log", type=Path, default=None,
                        help="candump log to replay (default: a fresh paper-test2 bench log)")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--root", type=Path, default=ROOT,
                        help="checkout of the project whose replay is timed (default: this one)")
    args = parser.parse_args()

    tmp = tempfile.TemporaryDirectory()
    work = Path(tmp.name)
    log = (args.log or _bench_log(work / "bench")).resolve()
    root = args.root.resolve()
    # one BLAS thread, as the other benchmarks: idle worker threads would count as CPU
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    where = subprocess.run([sys.executable, "-c", "import controller; print(controller.__file__)"],
                           cwd=root, env=env, capture_output=True, text=True).stdout.strip()
    short = _head(log, work / "short.log", SHORT_PERIODS)
    py = sys.executable
    best: dict[str, list[float]] = {}

    def keep(name: str, *values: float) -> None:
        old = best.get(name)
        best[name] = list(values) if old is None else [min(a, b) for a, b in zip(old, values)]

    for i in range(args.repeat):
        print(f"bench_startup: run {i + 1} of {args.repeat}", file=sys.stderr)
        keep("python -c pass", *_run([py, "-c", "pass"], root, env))
        keep("python -c 'import numpy'", *_run([py, "-c", "import numpy"], root, env))
        cache = work / f"numba-cache-{i}"
        cache.mkdir()
        for label in ("replay, cold numba cache", "replay, warm numba cache"):
            out = work / "replay.json"
            wall, cpu = _run([py, "-m", "controller", "replay", str(log), "--json", str(out)],
                             root, dict(env, NUMBA_CACHE_DIR=str(cache)))
            run = json.loads(out.read_text())["run"]
            keep(label, wall, cpu, run["wall_time"], wall - run["wall_time"],
                 run["startup_time"])
        label = f"replay {SHORT_PERIODS} periods, warm"
        wall, cpu = _run([py, "-m", "controller", "replay", str(short), "--json", str(out)],
                         root, dict(env, NUMBA_CACHE_DIR=str(cache)))
        run = json.loads(out.read_text())["run"]
        keep(label, wall, cpu, run["wall_time"], wall - run["wall_time"], run["startup_time"])

    print(f"bench_startup: {log.name} replayed by {where}, best of {args.repeat}")
    print(f"  {'':28s} {'wall s':>8s} {'CPU s':>8s} {'replay s':>9s} {'start-up s':>11s} "
          f"{'(in replay)':>12s}")
    for name in ("python -c pass", "python -c 'import numpy'"):
        wall, cpu = best[name]
        print(f"  {name:28s} {wall:8.3f} {cpu:8.3f}")
    for name in ("replay, cold numba cache", "replay, warm numba cache",
                 f"replay {SHORT_PERIODS} periods, warm"):
        wall, cpu, replay, startup, inside = best[name]
        print(f"  {name:28s} {wall:8.3f} {cpu:8.3f} {replay:9.3f} {startup:11.3f} {inside:12.3f}")
    numpy_wall = best["python -c 'import numpy'"][0]
    warm = best["replay, warm numba cache"]
    cold = best["replay, cold numba cache"]
    short_cpu = best[f"replay {SHORT_PERIODS} periods, warm"][1]
    print(f"  warm start-up = {warm[3] / numpy_wall:.1f}x `import numpy` (wall), "
          f"{short_cpu:.2f} s CPU; cold - warm (numba compile) = {cold[3] - warm[3]:.2f} s wall")
    tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
