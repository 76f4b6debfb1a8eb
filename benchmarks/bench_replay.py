"""Replay speed for 1 kHz traffic, as a multiple of real time: both replay engines, side by side.

Run: ``python benchmarks/bench_replay.py [--scenario NAME | --log FILE] [--repeat 3]``.
Without ``--log`` the script first runs the bench on ``--scenario`` (default
``paper-test2``: 18.3 s of lockstep traffic at Ts = 1 ms, about 97 000
frames) into a temporary folder and replays its ``bus.log``. Printed, best
of ``--repeat`` runs, wall and CPU time and the real-time factor (simulated
seconds per wall or CPU second) of:

* ``drive-ecu replay`` as a user runs it, in this process after its
  start-up (preset, contract, imports and the scanner's numba code are
  timed apart): the columnar engine (the default for candump logs with
  SimSync, :mod:`controller.replay_columns`) and the frame-by-frame one
  (``--stream``), each without and with ``--out`` (``replay.log``);
* the pieces: reading the log with python-can's candump reader (the
  frame-by-frame engine's) and with the compiled scanner (the columnar
  engine's); ``EcuCore.step`` over the pre-split periods (the frame-by-frame
  engine's floor: frame checks, control law, packing); and
  ``EcuCore.step_checked`` on each period's checked encoder values and currents (the
  control law alone, the columnar engine's floor).

The last line is the ratio of the two engines, measured in the same run.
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


def _bench_log(folder: Path, scenario: str) -> Path:
    """A fresh bench log, made in a child process so that the bench's imports and
    threads do not count in this process's CPU time."""
    import subprocess

    cmd = [sys.executable, "-m", "emulator", "bench", "--scenario", scenario,
           "--out", str(folder), "--rerun", "off", "--quiet"]
    print(f"bench_replay: making the log: {' '.join(cmd[1:])}", file=sys.stderr)
    if subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL).returncode != 0:
        raise SystemExit("bench_replay: the bench run failed: " + " ".join(cmd[1:]))
    return folder / "bus.log"


def _timed(fn):
    w0, c0 = time.perf_counter(), time.process_time()
    value = fn()
    return value, time.perf_counter() - w0, time.process_time() - c0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--log", type=Path, default=None, help="candump log to replay "
                        "(default: a fresh bench log of --scenario)")
    parser.add_argument("--scenario", default="paper-test2")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--preset", default="default")
    args = parser.parse_args()

    tmp = tempfile.TemporaryDirectory()
    log_path = args.log or _bench_log(Path(tmp.name), args.scenario)

    import can

    from controller import frame_table, replay
    from controller.core import EcuCore
    from controller.preset import load_preset
    from dbc import load_contract

    preset = load_preset(args.preset)
    contract = load_contract()
    frame_table.warm_up()
    sync_id = contract.frame_id("SimSync")
    ecu_ids = {contract.frame_id(n) for n in contract.sent_by("ECU")}

    best: dict[str, tuple[float, float]] = {}

    def keep(name: str, wall: float, cpu: float) -> None:
        old = best.get(name)
        if old is None or cpu < old[1]:
            best[name] = (wall, cpu)

    frames = replay.read_log(log_path).frames
    epoch, _ = replay._epoch("auto", frames[0].timestamp, True)
    Ts = replay._infer_period(frames, sync_id) or 1e-3
    batches, pending = [], []
    for msg in frames:
        if msg.arbitration_id == sync_id:
            batches.append((round(msg.timestamp - epoch, 6), pending))
            pending = []
        elif msg.arbitration_id not in ecu_ids:
            pending.append(msg)
    periods = len(batches)
    # the checked inputs of each period, as the ECU held them (for the control-law floor)
    core = EcuCore(preset, contract, Ts)
    held = []
    for k, (t, batch) in enumerate(batches):
        core.step(t, batch)
        # with the period's alive counter and freshness (k mod 15, k mod 16): fresh
        age = (k % 15, k % 16)
        held.append((t, (core.speed_meas, core.position, *age), (*core.i_abc, *age)))

    from controller import core as core_mod

    law_default = core_mod.DEFAULT_LAW
    for i in range(args.repeat):
        print(f"bench_replay: run {i + 1} of {args.repeat}", file=sys.stderr)
        for label, extra in (("columnar", []), ("  with --out", ["--out"]),
                             ("frame-by-frame", ["--stream"]),
                             ("  with --out ", ["--stream", "--out"]),
                             ("columnar, Python law", []), ("frame-by-frame, Python law", ["--stream"])):
            # the old path beside the new: the control law on its objects
            core_mod.DEFAULT_LAW = "python" if "Python law" in label else law_default
            argv = [str(log_path), "--preset", args.preset] + extra
            if "--out" in extra:
                argv.append(str(Path(tmp.name) / "replay"))
            p = argparse.ArgumentParser()
            replay.add_arguments(p)
            c0 = time.process_time()
            result = replay.run_replay(p.parse_args(argv))
            c = time.process_time() - c0 - result["run"]["startup_time"]
            if result["status"] != "pass":
                print(f"bench_replay: warning: {label.strip()}: the replay does not match the "
                      f"log ({result['comparison']['first_divergence']})", file=sys.stderr)
            keep(label, result["run"]["wall_time"], c)
        core_mod.DEFAULT_LAW = law_default

        def read_python_can():
            with can.CanutilsLogReader(str(log_path)) as reader:
                return sum(1 for _ in reader)

        _, w, c = _timed(read_python_can)
        keep("python-can", w, c)

        def read_scanner():
            return sum(len(frame_table.scan_candump(chunk)[0])
                       for chunk in frame_table.iter_candump_chunks(log_path))

        _, w, c = _timed(read_scanner)
        keep("scanner", w, c)

        core = EcuCore(preset, contract, Ts)

        def step_all():
            step = core.step
            for t, batch in batches:
                step(t, batch)

        _, w, c = _timed(step_all)
        keep("EcuCore.step", w, c)
        core = EcuCore(preset, contract, Ts)

        def control_law():
            step = core.step_checked
            for t, encoder, currents in held:
                step(t, encoder, currents)

        _, w, c = _timed(control_law)
        keep("step_checked", w, c)

    sim = periods * Ts
    print(f"bench_replay: {log_path.name}, {periods} periods ({sim:.2f} s of 1 kHz traffic, "
          f"{len(frames)} frames), preset {args.preset}, best of {args.repeat}")
    print(f"  {'':30s} {'wall s':>8s} {'CPU s':>8s} {'x real time (wall)':>19s} "
          f"{'(CPU)':>8s} {'us/period (CPU)':>16s}")
    rows = [("drive-ecu replay, columnar", "columnar"), ("  with --out", "  with --out"),
            ("drive-ecu replay --stream", "frame-by-frame"), ("  with --out", "  with --out "),
            ("columnar, Python law (old)", "columnar, Python law"),
            ("--stream, Python law (old)", "frame-by-frame, Python law"),
            ("read: python-can reader", "python-can"), ("read: compiled scanner", "scanner"),
            ("EcuCore.step alone", "EcuCore.step"), ("EcuCore.step_checked alone", "step_checked")]
    for title, key in rows:
        w, c = best[key]
        print(f"  {title:30s} {w:8.3f} {c:8.3f} {sim / w:19.1f} {sim / c:8.1f} "
              f"{c / periods * 1e6:16.1f}")
    (wc, cc), (ws, cs) = best["columnar"], best["frame-by-frame"]
    print(f"  columnar / frame-by-frame speed: {ws / wc:.1f}x (wall), {cs / cc:.1f}x (CPU)")
    tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
