"""Replay speed for 1 kHz traffic, as a multiple of real time.

Run: ``python benchmarks/bench_replay.py [--log FILE] [--repeat 3]``. Without
``--log`` the script first runs the bench on ``short-noise`` (3.8 s of
lockstep traffic at Ts = 1 ms, about 20 000 frames) into a temporary folder
and replays its ``bus.log``. Printed, best of ``--repeat`` runs, wall and CPU
time of each phase and the real-time factor (simulated seconds per wall or
CPU second):

* read: python-can's candump reader over the file;
* step: the stepping loop (``EcuCore.step`` per period plus the routing);
* compare: recorded against replayed ECU frames;
* replay total: read + step + compare (what ``drive-ecu replay`` costs
  after its start-up: preset, contract and imports are timed apart);
* drive-ecu replay: the command's streamed read, step and compare, without
  and with ``--out`` (``replay.log``), start-up excluded (its CPU figure
  subtracts the start-up's wall time, so it is approximate);
* core alone: ``EcuCore.step`` over the same pre-split periods, the floor
  the replay cannot go below (the core's cost is the core's, not the replay's).

CPU time is the steadier number on a shared machine.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

# One BLAS thread: the preset's discretisation calls LAPACK once, and idle
# OpenBLAS worker threads spinning afterwards would count in this process's
# CPU time although the replay itself is single-threaded.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")


def _bench_log(folder: Path) -> Path:
    """A fresh short-noise bench log, made in a child process so that the bench's
    imports and threads do not count in this process's CPU time."""
    import subprocess

    cmd = [sys.executable, "-m", "emulator", "bench", "--scenario", "short-noise",
           "--out", str(folder), "--rerun", "off", "--quiet"]
    if subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL).returncode != 0:
        raise SystemExit("bench_replay: the bench run failed: " + " ".join(cmd[1:]))
    return folder / "bus.log"


def _timed(fn):
    w0, c0 = time.perf_counter(), time.process_time()
    value = fn()
    return value, time.perf_counter() - w0, time.process_time() - c0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--log", type=Path, default=None, help="log to replay (default: a fresh "
                        "short-noise bench log)")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--preset", default="default")
    args = parser.parse_args()

    tmp = tempfile.TemporaryDirectory()
    log_path = args.log or _bench_log(Path(tmp.name))

    w0, c0 = time.perf_counter(), time.process_time()
    from controller import replay
    from controller.core import EcuCore
    from controller.preset import load_preset
    from dbc import load_contract

    preset = load_preset(args.preset)
    contract = load_contract()
    startup = (time.perf_counter() - w0, time.process_time() - c0)

    best: dict[str, tuple[float, float]] = {}

    def keep(name: str, wall: float, cpu: float) -> None:
        old = best.get(name)
        if old is None or cpu < old[1]:
            best[name] = (wall, cpu)

    periods = 0
    Ts = 1e-3
    for _ in range(args.repeat):
        log, w, c = _timed(lambda: replay.read_log(log_path))
        keep("read", w, c)
        sync_id = contract.frame_id("SimSync")
        has_sync = any(m.arbitration_id == sync_id for m in log.frames)
        epoch, _ = replay._epoch("auto", log.frames, has_sync)
        Ts = replay._infer_period(log.frames, sync_id) or 1e-3
        core = EcuCore(preset, contract, Ts)
        run, w, c = _timed(lambda: replay.step_log(core, contract, log.frames, epoch, Ts))
        keep("step", w, c)
        periods = run.periods
        tol = replay.Tolerances()
        cmp_, w, c = _timed(lambda: replay.compare(run, contract, tol, epoch))
        keep("compare", w, c)
        if not cmp_["ok"]:
            print("bench_replay: warning: the replay does not match the log "
                  f"(first divergence {cmp_['first_divergence']})", file=sys.stderr)

        # the floor: the core alone over the same periods, frames already split
        ecu_ids = {contract.frame_id(n) for n in contract.sent_by("ECU")}
        batches, pending = [], []
        for msg in log.frames:
            if msg.arbitration_id == sync_id:
                batches.append((round(msg.timestamp - epoch, 6), pending))
                pending = []
            elif msg.arbitration_id not in ecu_ids:
                pending.append(msg)
        core = EcuCore(preset, contract, Ts)

        def core_only():
            step = core.step
            for t, frames in batches:
                step(t, frames)

        _, w, c = _timed(core_only)
        keep("core alone", w, c)

        # the command as a user runs it: streamed read, step, compare (and replay.log)
        for label, extra in (("drive-ecu replay", []),
                             ("  with --out", ["--out", str(Path(tmp.name) / "replay")])):
            parser = argparse.ArgumentParser()
            replay.add_arguments(parser)
            cli_args = parser.parse_args([str(log_path), "--preset", args.preset] + extra)
            c0 = time.process_time()
            result = replay.run_replay(cli_args)
            c = time.process_time() - c0 - result["run"]["startup_time"]
            keep(label, result["run"]["wall_time"], c)

    total = tuple(sum(best[k][i] for k in ("read", "step", "compare")) for i in (0, 1))
    best["replay total"] = total
    sim = periods * Ts
    print(f"bench_replay: {log_path.name}, {periods} periods ({sim:.2f} s of 1 kHz traffic), "
          f"best of {args.repeat}")
    print(f"  start-up (imports, preset, contract)  {startup[0]:6.3f} s wall  "
          f"{startup[1]:6.3f} s CPU")
    print(f"  {'phase':14s} {'wall s':>8s} {'CPU s':>8s} {'x real time (wall)':>19s} "
          f"{'(CPU)':>8s} {'us/period (CPU)':>16s}")
    for name in ("read", "step", "compare", "replay total", "drive-ecu replay", "  with --out",
                 "core alone"):
        w, c = best[name]
        print(f"  {name:14s} {w:8.3f} {c:8.3f} {sim / w:19.1f} {sim / c:8.1f} "
              f"{c / periods * 1e6:16.1f}")
    tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
