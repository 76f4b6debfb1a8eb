"""``drive-ecu run``: the ECU node on a CAN bus, in lockstep or in real time.

Lockstep (the default, deterministic): frames are collected until the
emulator's ``SimSync`` frame (id 0x7F0, DLC 4, period index uint32 little
endian) closes period k; the core then steps once with every frame received
since the previous step, at ``t = t0 + k Ts``. The answer goes out with the
status frames first and DriveCommand, DriveFrame last, so that DriveFrame
closes the period on the wire (emulator/node.py waits for it).

Realtime: the core steps when the period's feedback is in (the PhaseCurrents
frame, which the plant sends last), so that its command refers to the
measurements of that period, as a drive synchronised to its power stage
does; if no feedback comes for 1.5 periods it steps on its own clock
anyway, so that the watchdog sees the silence. Stepping on a free-running
timer instead was tried and is unstable with this motor: the command's frame
angle then refers to an instant up to one period away from the plant's, an
orientation error of up to omega_e*Ts = 0.33 rad at rated speed, and at
rated load (slip 1.7/Tr, beyond a current-fed machine's pull-out) that is
enough to lose the drive. SimSync frames, if any, are ignored. Late steps
(more than a period after the previous one) are counted as overruns.

A plant that goes silent in lockstep (killed, its host gone) sends no more
SimSync, so no period passes and the feedback watchdog, which counts
periods, would never fire. Once the run has started (first SimSync), the
node therefore also watches the wall clock: after ``--plant-silence``
seconds without a SimSync it steps on without feedback until the watchdog
has put the core in the safe state (its commands, torque off, go out as
usual), writes the trace and exits with status 3.

Both modes send one EcuStatus when they start (the emulator waits for it
before period 0), run until SIGINT/SIGTERM and shut down cleanly: the bus is
closed and the ``--trace`` file (parquet: ``period`` plus every
:class:`controller.core.EcuSignals` field) is written.

Exit status: 0 stopped by a signal or ``--max-periods``; 2 bad input (one
line on stderr); 3 the plant went silent in lockstep (``--plant-silence``).
"""

from __future__ import annotations

import signal
import sys
import time
from pathlib import Path

#: ``SimSync`` identifier (dbc/drive.dbc; checked against the contract in main).
SIMSYNC_ID = 0x7F0
#: the feedback frame the plant sends last in a period (realtime steps on it)
PHASE_CURRENTS_ID = 0x101
#: ``drive-ecu run`` exit status when the plant went silent in lockstep
EXIT_PLANT_SILENT = 3
#: default --plant-silence (s): far above any pause of a live plant, even in
#: an emulated guest on a busy machine (periods there take milliseconds)
PLANT_SILENCE_S = 60.0


def add_arguments(parser) -> None:
    """Register the ``run`` options."""
    parser.add_argument("--bus", required=True, help="bus spec, e.g. virtual:bench or socketcan:vcan0")
    parser.add_argument("--preset", default="default", help="preset name (controller/presets) or TOML file")
    parser.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    parser.add_argument("--period", type=float, default=1e-3, help="control period Ts (s)")
    # A node on a bus spends its period waiting for frames, so the compiled
    # law's saving (about 10 us a period) buys nothing there, while compiling
    # it on a machine without a warm numba cache costs 10-30 s before the
    # first frame (minutes in an emulated guest). The in-process bench and
    # the replays, where the law's time is the run's time, use the kernel.
    parser.add_argument("--law", choices=("python", "kernel"), default="python",
                        help="the control law's implementation: the Python objects (default) or the "
                             "compiled kernel (controller/law_kernel.py); both give the same signals "
                             "to the last bit")
    parser.add_argument("--t0", type=float, default=0.0,
                        help="scenario time of period 0 (s), negative with pre-magnetisation")
    parser.add_argument("--trace", type=Path, default=None, help="write the signals to FILE.parquet at exit")
    parser.add_argument("--max-periods", type=int, default=None,
                        help="stop after this many periods (tests); default: until a signal")
    parser.add_argument("--rerun", default="off",
                        help="off | save:PATH | spawn | connect[=URL]: log the signals to Rerun")
    parser.add_argument("--recording-id", default=None,
                        help="Rerun recording id shared with the plant node (the bench passes it)")
    parser.add_argument("--plant-silence", type=float, default=PLANT_SILENCE_S, metavar="S",
                        help="lockstep: after S seconds without a SimSync once the run has "
                             "started, take the plant as gone: step into the safe state and "
                             f"exit {EXIT_PLANT_SILENT} (default {PLANT_SILENCE_S:g})")
    from dbc.rt_options import add_arguments as add_rt_arguments

    add_rt_arguments(parser, "the ECU's realtime loop", busy_wait=False)


#: periods per Rerun batch (1 s at 1 ms)
RERUN_BLOCK = 1000


class _Rows(list):
    """The node's ``(period, signals)`` rows; hands each full block to a sink as it fills."""

    def __init__(self, sink=None) -> None:
        super().__init__()
        self.sink = sink
        self.sent = 0

    def append(self, row) -> None:
        super().append(row)
        if self.sink is not None and len(self) - self.sent >= RERUN_BLOCK:
            self.flush()

    def flush(self) -> None:
        if self.sink is not None and len(self) > self.sent:
            self.sink(self[self.sent:])
            self.sent = len(self)


class _Stop:
    """Set by SIGINT/SIGTERM; polled by the loops (no exception through the bus code)."""

    def __init__(self) -> None:
        self.flag = False

    def __call__(self, *_args) -> None:
        self.flag = True


class PlantSilent(Exception):
    """Lockstep: no SimSync for the plant-silence time once the run had started."""


def run_lockstep(core, bus, t0: float, Ts: float, stop, rows: list, max_periods: int | None,
                 plant_silence: float = PLANT_SILENCE_S, clock=time.monotonic) -> None:
    """Step on every SimSync; ``rows`` receives ``(period, signals)``.

    Raises
    ------
    PlantSilent
        No SimSync for *plant_silence* seconds (of *clock*) after the first
        one. The core has then been stepped without feedback into the safe
        state (see :func:`step_into_safe_state`); its answers were sent.
    """
    pending = []
    n = 0
    k = None
    last_sync = None
    while not stop.flag:
        msg = bus.recv(timeout=0.1)
        if last_sync is not None and clock() - last_sync > plant_silence:
            periods = step_into_safe_state(core, bus, t0, Ts, k + 1, rows)
            raise PlantSilent(f"no SimSync for {plant_silence:g} s after period {k}: the plant "
                              f"is gone; stepped {periods} periods without feedback into "
                              f"{core.state.name}")
        if msg is None:
            continue
        if msg.arbitration_id != SIMSYNC_ID or msg.is_extended_id:
            _collect(core, pending, msg)
            continue
        if len(msg.data) < 4:
            continue  # a malformed marker cannot close a period
        k = int.from_bytes(bytes(msg.data[:4]), "little")
        last_sync = clock()
        _step(core, bus, t0 + k * Ts, k, pending, rows)
        pending = []
        n += 1
        if max_periods is not None and n >= max_periods:
            return


def step_into_safe_state(core, bus, t0: float, Ts: float, k: int, rows: list) -> int:
    """Step from period *k* on without frames until the core has stopped the drive; the count.

    Each step is the period the silent plant would have closed: the feedback
    watchdog counts them, as it would count lost frames, so the core reaches
    its safe state the way it does for any loss of feedback; the safe state
    then ramps the torque down and only then switches the pulses off
    (Enable 0), so the steps go on until a command with Enable 0 has been
    sent. Bounded by the watchdog's length plus the longest stop a preset
    may have (``controller.preset.SAFE_STOP_TIME``).
    """
    import math

    from controller.preset import SAFE_STOP_TIME
    from controller.safety import EcuState

    limit = (core.preset.safety.feedback_timeout_periods + math.ceil(SAFE_STOP_TIME / Ts) + 10)
    for j in range(limit):
        if core.state is EcuState.SAFE_STATE and rows and rows[-1][1].enable == 0.0:
            return j
        _step(core, bus, t0 + (k + j) * Ts, k + j, [], rows)
    return limit


def _collect(core, pending: list, msg) -> None:
    """Keep *msg* for the next step; at most MAX_FRAMES_PER_PERIOD, the oldest dropped and counted.

    The core would drop them too (it checks the newest MAX_FRAMES_PER_PERIOD
    of a step); dropping here bounds the memory a flood (or a lost SimSync)
    can take between two steps.
    """
    from controller.core import MAX_FRAMES_PER_PERIOD

    pending.append(msg)
    if len(pending) > MAX_FRAMES_PER_PERIOD:
        del pending[0]
        core.rejects.overflow += 1


def _step(core, bus, t: float, k: int, frames: list, rows: list) -> None:
    """One core step of period *k* at *t*: answer on the bus, keep the signals."""
    result = core.step(t, frames)
    for f in result.frames:
        bus.send(f)
    rows.append((k, result.signals))


def run_realtime(core, bus, t0: float, Ts: float, stop, rows: list, max_periods: int | None,
                 trigger_id: int = PHASE_CURRENTS_ID) -> int:
    """Step on each feedback frame *trigger_id* (or 1.5 Ts of silence); returns the overruns.

    When the node is already late (its last step ended more than 1.5 Ts
    ago, as every step is on a machine too slow for the period), it still
    takes the frames that have arrived, without waiting and at most
    MAX_FRAMES_PER_PERIOD of them, before it steps on its own clock: an ECU
    that stepped without reading would never see its feedback (it stayed in
    INIT for a whole run in an emulated guest), and a stream of frames
    cannot hold it here.
    """
    from controller.core import MAX_FRAMES_PER_PERIOD

    pending = []
    k = 0
    overruns = 0
    late_reads = 0
    last = time.monotonic()
    while not stop.flag:
        remaining = last + 1.5 * Ts - time.monotonic()
        if remaining > 0.0:
            msg = bus.recv(timeout=remaining)
        elif late_reads < MAX_FRAMES_PER_PERIOD:
            late_reads += 1
            msg = bus.recv(timeout=0.0)
        else:
            msg = None
        if msg is not None:
            if msg.arbitration_id == SIMSYNC_ID:
                continue
            _collect(core, pending, msg)
            if msg.arbitration_id != trigger_id:
                continue
        now = time.monotonic()
        if now - last > 2.0 * Ts:
            overruns += 1
        last = now
        _step(core, bus, t0 + k * Ts, k, pending, rows)
        pending = []
        late_reads = 0
        k += 1
        if max_periods is not None and k >= max_periods:
            break
    return overruns


#: parquet schema metadata key of the trace's frame counts (see write_trace)
TRACE_COUNTS_KEY = b"drive_ecu.counts"


def write_trace(rows: list, path: Path, counts: dict | None = None) -> None:
    """Signals as parquet: ``period`` (int64) and one float64 column per signal.

    *counts* (JSON-able: the core's dropped frames by class and its
    plausibility counts) goes into the schema metadata under
    :data:`TRACE_COUNTS_KEY`, so that the bench's report of a child ECU
    counts what the ECU dropped, as it does for an in-process one.
    """
    import json

    import pyarrow as pa
    import pyarrow.parquet as pq

    from controller.core import EcuSignals

    cols = {"period": pa.array([k for k, _ in rows], type=pa.int64())}
    for j, name in enumerate(EcuSignals._fields):
        cols[name] = pa.array([float(s[j]) for _, s in rows], type=pa.float64())
    table = pa.table(cols)
    if counts is not None:
        table = table.replace_schema_metadata({TRACE_COUNTS_KEY: json.dumps(counts)})
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, path)


def core_counts(core) -> dict:
    """The core's dropped frames by class and its plausibility counts, as plain dicts."""
    import dataclasses

    return {"rejects": dataclasses.asdict(core.rejects),
            "plausibility": dataclasses.asdict(core.plausibility)}


def trace_path_problem(path: Path) -> str | None:
    """Why the trace cannot be written to *path* at exit, in a few words; None when it can.

    Checked at start, so that a run is not lost to a path found wrong at its end:
    the folder is made now (as :func:`write_trace` would) and must be writable.
    """
    import os

    if path.is_dir():
        return "is a folder"
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        return "a part of the path is a file, not a folder"
    except OSError as exc:
        return f"cannot make its folder: {exc.strerror}"
    if not os.access(path.parent, os.W_OK):
        return "its folder is not writable"
    return None


def main(args) -> int:
    """Run the node until SIGINT/SIGTERM (or ``--max-periods``); 0 on a clean stop."""
    from controller.core import EcuCore
    from controller.preset import PresetError, load_preset
    from dbc import BusSpecError, load_contract
    from dbc.busspec import open_bus

    try:
        preset = load_preset(args.preset)
    except PresetError as exc:
        print(f"drive-ecu: {exc}", file=sys.stderr)
        return 2
    if not args.period > 0:
        print(f"drive-ecu: --period must be > 0, got {args.period}", file=sys.stderr)
        return 2
    if not 0 < args.plant_silence < float("inf"):
        print(f"drive-ecu: --plant-silence must be a finite number of seconds > 0, "
              f"got {args.plant_silence}", file=sys.stderr)
        return 2
    problem = trace_path_problem(args.trace) if args.trace is not None else None
    if problem:
        print(f"drive-ecu: --trace {args.trace}: {problem}", file=sys.stderr)
        return 2
    contract = load_contract()
    if (contract.frame_id("SimSync"), contract.frame_id("PhaseCurrents")) != (SIMSYNC_ID,
                                                                              PHASE_CURRENTS_ID):
        print("drive-ecu: dbc SimSync or PhaseCurrents identifier differs from the node's", file=sys.stderr)
        return 2
    # Lockstep steps on the plant's SimSync, so the feedback's period index
    # must match the ECU's count exactly; realtime allows the preset's window.
    core = EcuCore(preset, contract, args.period,
                   freshness_window=(preset.safety.freshness_window_periods
                                     if args.mode == "realtime" else 0), law=args.law)
    from dbc import rt_options

    rt, refused = rt_options.checked_or_message(args, "drive-ecu")
    if refused:
        print(refused, file=sys.stderr)
        return 2
    try:
        bus = open_bus(args.bus)
    except BusSpecError as exc:
        print(f"drive-ecu: {exc}", file=sys.stderr)
        return 2
    rerun = None
    if args.rerun != "off":
        from controller.rerun_trace import EcuRerun

        try:
            rerun = EcuRerun(args.rerun, args.recording_id or f"ecu-{int(time.time())}")
        except ValueError as exc:
            print(f"drive-ecu: {exc}", file=sys.stderr)
            return 2
    stop = _Stop()
    if args.trace is not None:
        # imported now, not at exit: on a slow machine the import alone takes
        # seconds, and the parent waits for the start-up frame but gives a
        # stopping node a deadline
        import pyarrow.parquet  # noqa: F401
    previous = {sig: signal.signal(sig, stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    rows = _Rows(rerun.log_rows if rerun is not None else None)
    overruns = 0
    status = 0
    print(f"drive-ecu: running preset {preset.name} on {args.bus}, {args.mode}, "
          f"Ts = {args.period * 1e3:g} ms", file=sys.stderr, flush=True)
    try:
        bus.send(core.hello(args.t0))
        if args.mode == "lockstep":
            try:
                run_lockstep(core, bus, args.t0, args.period, stop, rows, args.max_periods,
                             plant_silence=args.plant_silence)
            except PlantSilent as exc:
                print(f"drive-ecu: {exc}", file=sys.stderr, flush=True)
                status = EXIT_PLANT_SILENT
        else:
            with rt_options.applied(rt):
                overruns = run_realtime(core, bus, args.t0, args.period, stop, rows,
                                        args.max_periods)
    finally:
        bus.shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if args.trace is not None:
            write_trace(rows, args.trace, core_counts(core))
        if rerun is not None:
            rows.flush()
            rerun.close()
    r = core.rejects
    print(f"drive-ecu: {len(rows)} periods, state {core.state.name}, fault {core.fault_code.name}, "
          f"dropped frames {r.e2e_errors} (+{r.unknown_id} unknown ids, {r.overflow} over the "
          f"per-period limit), plausibility {vars(core.plausibility)}"
          + (f", {overruns} overruns" if args.mode == "realtime" else ""), file=sys.stderr)
    return status
