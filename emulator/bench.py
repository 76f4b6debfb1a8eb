"""``drive-emulator bench``: a scenario end to end, with its report, bus log and Rerun recording.

The bench plays the BENCH node (set-points from the scenario), runs the plant
node and drives an ECU:

* SocketCAN ``vcan0`` when it exists: the ECU is a ``drive-ecu run`` child
  process, started, watched and stopped by the bench;
* otherwise (the embedded default) both nodes in this process on python-can's
  ``virtual`` interface, in lockstep;
* any other python-can bus named with ``--bus`` (the ECU as a child process,
  unless the bus is ``virtual``).

Outputs (``--out``, default ``runs/<scenario>-<time>/``): ``bus.log`` (every
frame, candump format, written as the run goes), ``trace.parquet`` (one row per
control period), ``report.json`` / ``report.md`` with PNG plots, ``report.html``
(all of it in one self-contained page; ``--open`` opens it), ``run.rrd``
when Rerun saves to a file, ``verdicts.json`` with the scenario's
``[[expect]]`` requirements checked (``--junit FILE``: also as JUnit XML).
Whatever happens (the child exits, a node times out, Ctrl-C) the bench
writes what it has and says what happened. Exit status (:data:`EXIT_CODES`):
0 when the run completed and every requirement passed, 1 when it stopped
early (the ECU stopped answering, the plant state stopped being finite,
SIGTERM) or a requirement failed, 2 for bad input (refused before the run
starts, one line on stderr: scenario, preset, bus, ``--out``, ``--rerun``,
``--record``), 3 when the run was invalid (foreign frames on the drive's
identifiers), 4 when the ECU died during the run, 5 when the run ended before
period 0, 6 when the run completed but an output was lost (the Rerun sink
failed when it was closed; the report says which), 130 on Ctrl-C. Whenever
the run started, the report, its plots and the KPI table are written from
what the run got to, marked incomplete with the cause.

The last line gives the run loop's wall time and real-time factor (simulated
time / that wall time), then the start-up apart: from the command's start to
the first period, numba's share (compiling the plant's kernel, or loading it
from numba's cache on a second run) in brackets, e.g. ``... in 9.0 s wall,
real-time factor 2.0x; start-up 1.9 s (numba compile 1.2 s), run 9.0 s``.
"""

from __future__ import annotations

import argparse
import functools
import math
import signal
import subprocess
import sys
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import numpy as np
from can.interfaces.virtual import VirtualBus

from emulator.trace import ECU_COLUMNS, ECU_SIGNAL_NAMES, LOG_EPOCH, join_columns, write_parquet

#: columns each node sends to Rerun (the report's plots): the plant's truth ...
RERUN_TRUTH_COLUMNS = ("speed_true", "torque_true", "load_torque", "isd_true", "isq_true", "flux_true")
#: ... and the ECU's view and decisions
RERUN_ECU_COLUMNS = (
    "speed_ref", "speed_meas", "torque_ref", "isd_ref", "isq_ref", "flux_est", "residual",
    "residual_level", "threshold", "alarm", "active_controller",
)

SETTLE_RERUN_EVERY = 1000  # periods per Rerun batch and progress line (1 s at 1 ms)
#: lockstep: the ECU child's --plant-silence is this or 3x --timeout, the larger (s)
ECU_PLANT_SILENCE_S = 30.0

#: exit status of ``drive-emulator bench`` by outcome (README, "Exit codes"); the
#: report's ``run.status`` is ``completed``, ``invalid`` or ``incomplete``
EXIT_CODES = {
    "completed": 0,
    "incomplete": 1,     # stopped early: the plant timed out waiting, the plant diverged, SIGTERM
    "requirement_failed": 1,  # completed, but a scenario [[expect]] requirement failed
    "bad_input": 2,      # refused before the run, one line on stderr
    "invalid": 3,        # ran to the end, but someone else was on the drive's identifiers
    "ecu_exited": 4,     # incomplete: the ECU process exited (or was killed) during the run
    "no_period": 5,      # incomplete: the run ended before period 0 completed
    "output_lost": 6,    # ran, but an output could not be written (the Rerun sink, a full disk)
    "interrupted": 130,  # incomplete: Ctrl-C
}


def run_outcome(error: str | None, done: bool, corrupted: bool, periods: int,
                ecu_exited: bool = False, interrupted: bool = False) -> tuple[str, int]:
    """The run's status and the bench's exit status.

    ``completed`` (0) only when the run went to the end on a clean bus.

    Parameters
    ----------
    error : str or None
        Why the run stopped early, if it did.
    done : bool
        The plant ran every period of the scenario.
    corrupted : bool
        The plant saw frames that were not the ECU's commands on the drive's
        identifiers (:attr:`emulator.node.CommandStats.corrupted`): the result
        may be someone else's, so the run is ``invalid``, never ``completed``.
    periods : int
        Periods simulated.
    ecu_exited : bool
        The ECU child process exited before the bench stopped it.
    interrupted : bool
        Ctrl-C stopped the run.

    Returns
    -------
    status : str
        ``completed``, ``invalid`` or ``incomplete``.
    exit_code : int
        From :data:`EXIT_CODES`.
    """
    if error is None and done:
        return ("invalid", EXIT_CODES["invalid"]) if corrupted else ("completed", 0)
    if interrupted:
        return "incomplete", EXIT_CODES["interrupted"]
    if periods == 0:
        return "incomplete", EXIT_CODES["no_period"]
    if ecu_exited:
        return "incomplete", EXIT_CODES["ecu_exited"]
    return "incomplete", EXIT_CODES["incomplete"]


@dataclass
class BusChoice:
    """Which bus the bench runs on, and why."""

    spec: str
    in_process: bool
    why: str


def choose_bus(requested: str | None) -> BusChoice:
    """Pick the bus: the one asked for, else vcan0 when it exists, else the virtual bus."""
    from dbc.busspec import check_bus_spec, socketcan_available

    if requested:
        # checked here, so that a bad or missing bus is refused before the run starts
        spec = check_bus_spec(requested)
        in_process = spec.interface == "virtual"
        how = "both nodes in this process" if in_process else "ECU as a drive-ecu child process"
        return BusChoice(requested, in_process, f"--bus {requested} given; {how}")
    if socketcan_available("vcan0"):
        return BusChoice("socketcan:vcan0", False,
                         "SocketCAN vcan0 exists; ECU as a drive-ecu child process")
    return virtual_bus()


class LockstepVirtualBus(VirtualBus):
    """python-can's virtual bus, minus the deep copy of every frame per receiver.

    ``VirtualBus.send`` deep-copies the message for each listener (about
    20 us a frame, the largest single cost of an in-process lockstep run).
    Neither node mutates a frame after sending it, so a constructor copy with
    the receiver-side fields set does the same job. The receive queue is a
    ``queue.SimpleQueue`` (C, no condition variables) instead of a
    ``queue.Queue``: the same put/get/Empty contract at a third of the cost,
    without the bounded size the bench never uses.
    """

    def __init__(self, channel: str, **kwargs: Any) -> None:
        super().__init__(channel=channel, **kwargs)
        import queue

        fast = queue.SimpleQueue()
        self.channel[self.channel.index(self.queue)] = fast
        self.queue = fast
        self._empty = queue.Empty

    def drain(self) -> list[can.Message]:
        """Every frame waiting now, oldest first, without blocking.

        The in-process ECU takes its whole period's input at once; one
        ``recv(0)`` per frame costs the receive-path bookkeeping of
        ``BusABC.recv`` each time (no filters are set on these buses).
        """
        self._check_if_open()
        get = self.queue.get_nowait
        out = []
        try:
            while True:
                out.append(get())
        except self._empty:
            return out

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """``BusABC.recv``, without its bookkeeping when a frame is waiting and no filter is set.

        In lockstep the in-process ECU has answered before the plant reads,
        so the frame is there: taken at once (python-can's path, a filter
        test and a log call a frame, stays for an empty queue, a timeout
        and filtered buses; :data:`FAST_RECV` False uses it always).
        """
        if FAST_RECV and self._filters is None:
            self._check_if_open()
            try:
                return self.queue.get_nowait()
            except self._empty:
                pass
        return super().recv(timeout)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._check_if_open()
        timestamp = msg.timestamp if self.preserve_timestamps else time.time()
        for bus_queue in self.channel:
            if bus_queue is self.queue and not self.receive_own_messages:
                continue
            # positional (python-can's order up to is_rx): half the cost of keywords
            bus_queue.put(can.Message(
                timestamp, msg.arbitration_id, msg.is_extended_id, msg.is_remote_frame,
                msg.is_error_frame, self.channel_id, msg.dlc, msg.data, msg.is_fd,
                bus_queue is not self.queue,
            ), block=True, timeout=timeout)


class EcuFailure(RuntimeError):
    """The in-process ECU raised: the in-process counterpart of the ECU process dying."""


class InProcessEcu:
    """The ECU core behind its own bus end, serviced by the bench between periods.

    It does what ``drive-ecu run --mode lockstep`` does in its own process:
    collect frames, step on SimSync, send the answer (the core puts the
    command pair last, so that DriveFrame closes the period on the wire).
    An exception from the core is raised as :class:`EcuFailure`, so that the
    bench reports it like an ECU process that died.
    """

    def __init__(self, core: Any, bus: can.BusABC, contract: Any) -> None:
        self.core = core
        self.bus = bus
        self._sync_id = contract.frame_id("SimSync")
        self._pending: list[can.Message] = []
        self.signals: list[tuple] = []

    def service(self) -> None:
        for msg in self.bus.drain():
            if msg.arbitration_id != self._sync_id:
                self._pending.append(msg)
                continue
            try:
                result = self.core.step(msg.timestamp, self._pending)
            except Exception as exc:
                raise EcuFailure(f"the ECU core raised {type(exc).__name__}: {exc} in period "
                                 f"{len(self.signals)}") from exc
            self._pending = []
            for f in result.frames:
                self.bus.send(f)
            self.signals.append(result.signals)


@dataclass
class RunState:
    """What the bench has collected so far (kept whatever stops the run)."""

    truth: list[tuple] = field(default_factory=list)
    status: str = "running"
    error: str | None = None
    interrupted: bool = False


#: Write bus.log in blocks of LOG_BLOCK lines formatted by FrameLog itself
#: (False: python-can's CanutilsLogWriter a line at a time, the reference
#: path; the file's bytes are the same, tests/bench/test_bench_framepath.py)
BLOCK_LOG = True
LOG_BLOCK = 1000
#: LockstepVirtualBus.recv takes a waiting frame without BusABC.recv's
#: per-frame filter test and log call (False: python-can's recv, the reference)
FAST_RECV = True


class FrameLog:
    """``bus.log`` (candump) plus an optional ``--record`` file, written as the run goes.

    In lockstep every frame is stamped with the simulated time of its period
    plus :data:`emulator.trace.LOG_EPOCH` (the trace's time base, shifted so
    that pre-magnetisation is not negative); in realtime with the wall-clock
    time the bus gave it. Frames the plant node sent are marked ``T``, frames
    it received ``R``.
    """

    def __init__(self, paths: list[Path], channel: str, lockstep: bool) -> None:
        self.writers = []
        try:
            for p in paths:
                self.writers.append(_recorder(p, lockstep))
        except BaseException:
            for w in self.writers:
                w.stop()
            raise
        self.channel = channel
        self.lockstep = lockstep
        self.count = 0
        # bus.log in blocks (BLOCK_LOG): lines formatted here, written
        # LOG_BLOCK at a time and at close; the first writer then takes only
        # the frames the fast line does not cover (written after the block)
        first = self.writers[0] if self.writers else None
        self._block: list[str] | None = None
        if BLOCK_LOG and type(first) is can.CanutilsLogWriter and not str(channel).isdigit():
            self._block = []
            self._log = first
            self._others = self.writers[1:]
            # python-can stamps a frame older than the log's first with that
            # first time (CanutilsLogWriter.last_timestamp, set once)
            self._first_ts: float | None = None
            self._line_parts = f" {channel} ", " R\n", " T\n"
        # frame kinds a --record format loses (dbc.logformats.LOSES), counted
        # so that the run says so instead of leaving a copy silently short
        from dbc.logformats import LOSES, log_format

        self.loses = {str(p): LOSES[log_format(p)[0]] for p in paths[1:]
                      if log_format(p)[0] in LOSES}
        self.lost = {"remote": 0, "fd": 0}

    def __call__(self, msg: can.Message, t: float, is_rx: bool) -> None:
        # Re-stamped in place: every frame handed here is the bench's own object
        # (sent frames were copied into the receivers' queues on send, received
        # ones are the copies), and a constructor copy per frame costs as much
        # as the log line itself.
        ts = msg.timestamp = t + LOG_EPOCH if self.lockstep else t
        msg.is_rx = is_rx
        msg.channel = self.channel
        block = self._block
        if block is None:
            for w in self.writers:
                w.on_message_received(msg)
        else:
            first = self._first_ts
            if first is None:
                first = self._first_ts = ts or 0.0
            if (msg.is_error_frame or msg.is_extended_id or msg.is_remote_frame or msg.is_fd
                    or ts is None):
                # the rare kinds: python-can's own line, after the block in hand
                self._write_block()
                self._log.last_timestamp = first
                self._log.on_message_received(msg)
            else:
                # CanutilsLogWriter.on_message_received's line of a classic data frame
                chan, rx, tx = self._line_parts
                block.append(f"({first if ts < first else ts:f}){chan}{msg.arbitration_id:03X}#"
                             f"{msg.data.hex().upper()}{rx if is_rx else tx}")
                if len(block) >= LOG_BLOCK:
                    self._write_block()
            for w in self._others:
                w.on_message_received(msg)
        self.count += 1
        if self.loses and (msg.is_remote_frame or msg.is_fd):
            self.lost["remote" if msg.is_remote_frame else "fd"] += 1
        if self.count % 5000 == 0:
            self.flush()

    def _write_block(self) -> None:
        block = self._block
        if block:
            self._log.file.write("".join(block))
            block.clear()

    def flush(self) -> None:
        if self._block is not None:
            self._write_block()
        for w in self.writers:
            file = getattr(w, "file", None)
            if file is not None and not file.closed:
                file.flush()

    def close(self) -> None:
        """Write what is pending and close every writer (the bench calls it whatever ends the run)."""
        try:
            if self._block is not None:
                self._write_block()
        finally:
            for w in self.writers:
                w.stop()

    def losses(self) -> list[str]:
        """One line per ``--record`` file that lost frames of a kind its format cannot hold."""
        lines = []
        for path, kinds in self.loses.items():
            for kind, how in kinds.items():
                if self.lost[kind]:
                    lines.append(f"--record {path}: {self.lost[kind]} {how} (bus.log has them)")
        return lines


class _SqliteRecorder:
    """``can.SqliteWriter`` made to keep every frame of a run.

    The writer takes frames in a queue that a thread writes in batches of
    about 500; its ``stop()`` ends the thread after the batch in hand and
    drops what is still queued (python-can 4.6), so a bench run lost all
    but the first thousand frames. Here ``stop()`` first waits for the
    queue to drain. Frames are copied when handed over: the thread reads
    them later, and the bench's frame objects are its own to reuse.
    """

    def __init__(self, path: Path) -> None:
        self.writer = can.SqliteWriter(str(path))

    def on_message_received(self, msg: can.Message) -> None:
        self.writer.on_message_received(can.Message(
            timestamp=msg.timestamp, arbitration_id=msg.arbitration_id,
            is_extended_id=msg.is_extended_id, is_remote_frame=msg.is_remote_frame,
            is_error_frame=msg.is_error_frame, dlc=msg.dlc, data=bytes(msg.data),
            is_rx=msg.is_rx, channel=msg.channel))

    def stop(self) -> None:
        deadline = time.monotonic() + 60.0  # a stuck thread must not hang the bench's end
        while not self.writer.buffer.empty() and time.monotonic() < deadline:
            time.sleep(0.01)
        self.writer.stop()


def _recorder(path: Path, lockstep: bool):
    """The python-can writer for *path*, keeping the lockstep time base where the format can.

    Lockstep frames are stamped with simulated time + ``LOG_EPOCH`` (about
    1000 s), not wall-clock time. BLF and MF4 store times as offsets from a
    start time in their header: BLF takes the first frame's time as start
    and writes a start below 1990 as "none", so a reader gets times from 0
    at the first frame (the 0.3 s pre-magnetisation lost); MF4 takes the
    wall-clock now (about 1.8e9 s) as start, so the offsets lose float64
    precision to about 2e-7 s. In lockstep both get start 0: the offsets are
    the frames' own times, read back exactly.
    """
    from dbc.logformats import asammdf_missing, log_format

    suffix, gz = log_format(path)
    if suffix == ".mf4":
        asammdf_missing()  # undoes dbc.logformats.defer_asammdf, so that python-can's MF4Writer works
    if suffix == ".db" and not gz:
        return _SqliteRecorder(path)
    writer = can.Logger(str(path))
    if lockstep and suffix == ".blf" and isinstance(writer, can.BLFWriter):
        writer.start_timestamp = 0.0
    elif lockstep and suffix == ".mf4" and type(writer).__name__ == "MF4Writer":
        import datetime

        writer._mdf.header.start_time = datetime.datetime.fromtimestamp(0, datetime.timezone.utc)
        writer._start_time = writer.last_timestamp = 0.0
    return writer


def _progress(t: float, duration: float, wall: float, sim_elapsed: float, stream) -> None:
    rtf = sim_elapsed / wall if wall > 0 else math.inf
    print(f"  t = {t:6.2f} s / {duration:.2f} s   real-time factor {rtf:5.1f}x", file=stream,
          flush=True)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", required=True, help="scenario name or TOML file")
    parser.add_argument("--preset", default="default", help="ECU preset name or TOML file")
    parser.add_argument("--bus", help="bus spec INTERFACE:CHANNEL[,key=value...] "
                        "(default: socketcan:vcan0 if it exists, else the in-process virtual bus)")
    parser.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    parser.add_argument("--out", help="output folder (default runs/<scenario>-<time>/)")
    parser.add_argument("--rerun", default="save",
                        help="spawn | save | save:PATH | connect[=URL] | off (default: save run.rrd)")
    parser.add_argument("--record", help="also record the bus to this file (any python-can format)")
    parser.add_argument("--timeout", type=float, default=2.0,
                        help="lockstep: seconds to wait for the ECU's answer of a period")
    parser.add_argument("--startup-timeout", type=float, default=120.0, metavar="S",
                        help="seconds to wait for an ECU process's start-up frame (default 120; "
                             "an emulated guest may need several minutes)")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")
    parser.add_argument("--junit", metavar="FILE",
                        help="also write the scenario's requirement verdicts as JUnit XML")
    from dbc.rt_options import add_arguments as add_rt_arguments

    add_rt_arguments(parser, "the plant's realtime loop (this process; the ECU child is not "
                     "affected: --ecu-rt-priority, --ecu-cpu)")
    g = parser.add_argument_group("the ECU child's realtime options (drive-ecu run)")
    g.add_argument("--ecu-rt-priority", type=int, metavar="N",
                   help="the ECU child's loop under SCHED_FIFO at priority N")
    g.add_argument("--ecu-cpu", type=int, metavar="N", help="pin the ECU child's loop to CPU N")
    parser.add_argument("--open", action="store_true",
                        help="open report.html in the browser after the run")
    parser.epilog = ("exit status: 0 completed and every requirement passed; 1 incomplete "
                     "(stopped early: the report says why) or a requirement failed; 2 bad input; "
                     "3 invalid (ran to the end, but foreign or out-of-period frames were on the "
                     "drive's identifiers: counts in report.json, emulator_commands); "
                     "4 incomplete, the ECU process exited during the run; "
                     "5 incomplete, the run ended before period 0")


@dataclass(frozen=True)
class BenchOutcome:
    """What one bench run ended with, and where its files are.

    ``status`` is the report's run status (``completed``, ``invalid`` or
    ``incomplete``), ``exit_code`` what ``drive-emulator bench`` exits with for
    it (:data:`EXIT_CODES`; 1 also when a requirement failed: ``verdicts_passed``).
    """

    status: str
    exit_code: int
    error: str | None
    out: Path
    report_json: Path
    trace: Path
    bus_log: Path
    verdicts_passed: bool = True


def virtual_bus() -> BusChoice:
    """The in-process virtual bus on a channel of its own (the embedded default)."""
    channel = f"bench-{uuid.uuid4().hex[:8]}"
    return BusChoice(f"virtual:{channel}", True,
                     "no SocketCAN vcan0 on this machine; both nodes in this process on "
                     "python-can's virtual interface (embedded default)")


def main(args: argparse.Namespace) -> int:
    # the start-up is counted from the command's start (emulator.cli), else from here
    started = getattr(args, "_started", None) or time.perf_counter()
    from dbc import BusSpecError, load_contract
    from controller.preset import PresetError, load_preset
    from emulator.scenario import ScenarioError, load_scenario

    err = sys.stderr
    from dbc import rt_options

    rt = rt_options.from_args(args)
    ecu_rt = rt_options.RtOptions(getattr(args, "ecu_rt_priority", None),
                                  getattr(args, "ecu_cpu", None), 0.0, rt.gc_freeze)
    try:
        rt_options.check(rt, args.mode)
        # the child would refuse the same: refused here, in one line, before anything runs
        rt_options.check(ecu_rt, args.mode, prefix="ecu-")
    except rt_options.RtSetupError as exc:
        print(f"drive-emulator bench: {exc}", file=err)
        return EXIT_CODES["bad_input"]
    contract = load_contract()
    try:
        scenario = load_scenario(args.scenario, contract)
        preset = load_preset(args.preset)
        choice = choose_bus(args.bus)
    except (ScenarioError, PresetError, BusSpecError) as exc:
        print(f"drive-emulator bench: {exc}", file=err)
        return 2
    if choice.in_process and args.mode == "realtime":
        print("drive-emulator bench: realtime needs the ECU in its own process; "
              "give a real bus with --bus (e.g. socketcan:vcan0)", file=err)
        return 2

    stamp = time.strftime("%Y%m%d-%H%M%S")
    out = Path(args.out) if args.out else Path("runs") / f"{scenario.name}-{stamp}"
    problem = _check_outputs(out, args.record) or _check_rerun_sink(args.rerun, out)
    if problem:
        print(f"drive-emulator bench: {problem}", file=err)
        return EXIT_CODES["bad_input"]
    try:
        outcome = run_bench(scenario, preset, out=out, preset_name=args.preset, bus=choice,
                            mode=args.mode, rerun=args.rerun, record=args.record,
                            timeout=args.timeout, startup_timeout=args.startup_timeout,
                            quiet=args.quiet, contract=contract, stamp=stamp,
                            junit=getattr(args, "junit", None), started=started, rt=rt,
                            ecu_rt=ecu_rt)
    except (BusSpecError, rt_options.RtSetupError) as exc:
        # run_bench opens a named bus before it writes anything
        print(f"drive-emulator bench: {exc}", file=err)
        return EXIT_CODES["bad_input"]
    if getattr(args, "open", False):
        open_report(outcome.out / "report.html", err)
    return outcome.exit_code


def open_report(path: Path, err: Any) -> bool:
    """Open *path* in the user's browser; one line and False when there is none (never raises)."""
    import webbrowser

    if not path.is_file():
        print(f"bench: --open: {path} was not written", file=err)
        return False
    try:
        opened = webbrowser.open(path.resolve().as_uri())
    except Exception as exc:  # a broken browser setup must not fail a run that is done
        print(f"bench: --open: could not start a browser: {type(exc).__name__}: {exc}", file=err)
        return False
    if not opened:
        print(f"bench: --open: no browser found; open {path} yourself", file=err)
    return bool(opened)


def run_bench(scenario: Any, preset: Any, *, out: Path, preset_name: str = "default",
              bus: BusChoice | None = None, mode: str = "lockstep", rerun: str = "off",
              record: str | None = None, timeout: float = 2.0, startup_timeout: float = 120.0,
              quiet: bool = True, contract: Any = None, stamp: str | None = None,
              stdout: Any = None, err: Any = None, junit: str | None = None,
              plots: bool = True, started: float | None = None, control: Any = None,
              rt: Any = None, ecu_rt: Any = None) -> BenchOutcome:
    """Run one scenario against one ECU preset and write the run's folder *out*.

    Parameters
    ----------
    scenario, preset
        A loaded :class:`emulator.scenario.Scenario` and
        :class:`controller.preset.Preset` (already validated).
    out
        Output folder (created).
    preset_name
        The preset as the user named it (report metadata; the ECU child
        process loads it by this name).
    bus
        Where to run; default the in-process virtual bus (:func:`virtual_bus`).
    mode, rerun, record, timeout, startup_timeout, quiet
        As the ``drive-emulator bench`` options of the same names (timeouts in s).
    stdout, err
        Streams for the KPI table and the bench's messages (default the
        process's stdout and stderr).
    junit
        Also write the requirement verdicts as JUnit XML to this file.
    plots
        Draw the report's PNG plots (a campaign leaves them out: same KPIs).
    started
        ``time.perf_counter()`` when the command started: the last line then
        gives the start-up (from there to the first period, numba's share
        apart) beside the run time.
    control
        In-process lockstep only: the control hook, ``control(k, t) -> frames``,
        called before each period k; its frames (``emulator.control.OperatorTool``'s
        requests, or any frame) go on the virtual bus from a third bus end, as
        ``drive-emulator setpoint``/``inject``/``clear`` would send them, and
        the plant applies what it takes from period k + 1 (docs/live-bench.md).
    rt
        Realtime only: :class:`dbc.rt_options.RtOptions` of the plant's
        loop (priority, CPU, busy wait, GC), applied once the ECU child runs.
        Every realtime run records its timing (``timing.realtime`` in
        report.json, ``timing.png``, the ``realtime/*`` Rerun series).
    ecu_rt
        Realtime only: the ECU child's :class:`~dbc.rt_options.RtOptions`
        (priority, CPU, GC), passed to ``drive-ecu run``.

    Returns
    -------
    BenchOutcome
        The status and the paths of ``report.json``, ``trace.parquet`` and ``bus.log``.
    """
    from dbc.busload import bus_load
    from emulator.node import (LockstepTimeout, PlantNode, PlantNotFinite, run_lockstep,
                               run_realtime, truth_row)
    from emulator.report import kpi_table, write_report
    from dbc.rt_options import RtSetupError

    if contract is None:
        from dbc import load_contract

        contract = load_contract()
    err = sys.stderr if err is None else err
    stdout = sys.stdout if stdout is None else stdout
    choice = virtual_bus() if bus is None else bus
    stamp = time.strftime("%Y%m%d-%H%M%S") if stamp is None else stamp
    out = Path(out)
    emu_bus = ecu_bus = op_bus = None
    if control is not None and not (choice.in_process and mode == "lockstep"):
        raise ValueError("the control hook needs the in-process lockstep bench; a bench on a "
                         "real bus takes drive-emulator setpoint/inject/clear")
    if not choice.in_process:
        from dbc.busspec import open_bus

        # opened now, so that missing hardware or drivers are refused (BusSpecError)
        # before any output is written
        emu_bus = open_bus(choice.spec)
    out.mkdir(parents=True, exist_ok=True)
    print(f"bench: scenario {scenario.name}, preset {preset_name}, {mode}", file=err)
    print(f"bench: bus {choice.spec}: {choice.why}", file=err)
    print(f"bench: output {out}/", file=err)

    recording_id = f"{scenario.name}-{stamp}-{uuid.uuid4().hex[:6]}"
    sink = rerun
    if sink == "save":
        sink = f"save:{out / 'run.rrd'}"
    # An ECU in its own process logs into the same recording itself: with a
    # file sink each process writes its own .rrd and the bench merges them.
    ecu_sink = sink
    if not choice.in_process and sink.startswith("save:"):
        ecu_sink = f"save:{out / 'run-ecu.rrd'}"
        sink = f"save:{out / 'run-emulator.rrd'}"

    lockstep = mode == "lockstep"
    log_paths = [out / "bus.log"] + ([Path(record)] if record else [])
    try:
        frame_log = FrameLog(log_paths, "vcan0" if not choice.in_process else "virtual", lockstep)
    except (ValueError, OSError) as exc:
        print(f"drive-emulator bench: cannot record the bus: {exc}", file=err)
        return BenchOutcome("not started", 2, f"cannot record the bus: {exc}", out,
                            out / "report.json", out / "trace.parquet", out / "bus.log")

    from emulator.rerun_log import TraceLogger

    rerun = TraceLogger(sink, recording_id, node="emulator", flush_every=SETTLE_RERUN_EVERY)
    # the in-process ECU logs as its own node into the same recording
    ecu_rerun = rerun.share("ecu")
    for ev in scenario.events():
        rerun.event(ev.t, ev.text)

    from emulator.rt_timing import TimingRecorder

    node = PlantNode(scenario, contract)
    timing = TimingRecorder()
    state = RunState()
    truth_rows = state.truth
    # wall clock of the run loop only: set again when the loop starts, so that
    # building the ECU and starting a child process are not in the real-time factor
    clock = [time.perf_counter()]
    sim0 = scenario.time_of(0)
    ecu_proc: subprocess.Popen | None = None
    ecu: InProcessEcu | None = None
    ecu_trace_path = out / "ecu-trace.parquet"
    stopping = {"flag": False}

    def on_period(rec) -> None:
        truth_rows.append(truth_row(rec))
        if rec.k % SETTLE_RERUN_EVERY == SETTLE_RERUN_EVERY - 1:
            if not quiet:
                _progress(rec.t, scenario.duration, time.perf_counter() - clock[0], rec.t - sim0, err)
            if rerun.enabled:
                _rerun_block(rerun, ecu_rerun, truth_rows[-SETTLE_RERUN_EVERY:],
                             ecu.signals[-SETTLE_RERUN_EVERY:] if ecu else None)

    ecu_exited = False

    def should_stop() -> bool:
        nonlocal ecu_exited
        if stopping["flag"]:
            return True
        if ecu_proc is not None and ecu_proc.poll() is not None:
            state.error = f"the ECU process exited with status {ecu_proc.returncode}"
            ecu_exited = True
            return True
        return False

    # signal handlers can only be set from the main thread; a run in a worker
    # thread (a campaign's Dask worker) is stopped by its process instead
    in_main_thread = threading.current_thread() is threading.main_thread()
    previous_sigterm = (signal.signal(signal.SIGTERM, lambda *_: stopping.update(flag=True))
                        if in_main_thread else None)
    try:
        if choice.in_process:
            from controller.core import EcuCore
            from dbc.busspec import parse_bus_spec

            channel = parse_bus_spec(choice.spec).channel
            emu_bus = LockstepVirtualBus(channel=channel, preserve_timestamps=True)
            ecu_bus = LockstepVirtualBus(channel=channel, preserve_timestamps=True)
            ecu = InProcessEcu(EcuCore(preset, contract, scenario.control_period), ecu_bus, contract)
            before_period = None
            if control is not None:
                op_bus = LockstepVirtualBus(channel=channel, preserve_timestamps=True)

                def before_period(k: int, t: float) -> None:
                    from emulator.control import iter_frames

                    op_bus.drain()  # it hears every frame; nothing of it is for the operator
                    for f in iter_frames(control(k, t)):
                        f.timestamp = t
                        op_bus.send(f)
            clock[0] = time.perf_counter()
            run_lockstep(node, emu_bus, ecu_service=ecu.service, on_period=on_period,
                         on_frame=frame_log, timeout=timeout, should_stop=should_stop,
                         before_period=before_period)
        else:
            cmd = [sys.executable, "-m", "controller", "run", "--bus", choice.spec,
                   "--preset", preset_name, "--mode", mode,
                   "--t0", repr(scenario.time_of(0)), "--period", repr(scenario.control_period),
                   "--trace", str(ecu_trace_path), "--rerun", ecu_sink,
                   "--recording-id", recording_id]
            if ecu_rt is not None and not lockstep:
                cmd += (["--rt-priority", str(ecu_rt.rt_priority)] if ecu_rt.rt_priority is not None
                        else []) + (["--cpu", str(ecu_rt.cpu)] if ecu_rt.cpu is not None else []
                                    ) + (["--gc-freeze"] if ecu_rt.gc_freeze else [])
            if lockstep:
                # should this process die, the child steps into its safe state and exits
                # on its own instead of waiting for a SimSync for ever
                cmd += ["--plant-silence", repr(max(ECU_PLANT_SILENCE_S, 3.0 * timeout))]
            print(f"bench: starting ECU: {' '.join(cmd[1:])}", file=err)
            ecu_proc = subprocess.Popen(cmd)
            clock[0] = time.perf_counter()
            if lockstep:
                run_lockstep(node, emu_bus, on_period=on_period, on_frame=frame_log,
                             timeout=timeout, startup_timeout=startup_timeout,
                             should_stop=should_stop)
            else:
                run_realtime(node, emu_bus, on_period=on_period, on_frame=frame_log,
                             should_stop=should_stop, startup_timeout=startup_timeout,
                             timing=timing, rt=rt)
        if state.error is None and stopping["flag"]:
            state.error = "stopped by SIGTERM"
    except (LockstepTimeout, PlantNotFinite) as exc:
        state.error = str(exc)
    except RtSetupError as exc:  # checked before the run; the OS changed its mind since
        state.error = str(exc)
    except EcuFailure as exc:
        state.error = str(exc)
        ecu_exited = True
    except KeyboardInterrupt:
        state.error = "interrupted (Ctrl-C)"
        state.interrupted = True
    finally:
        if in_main_thread:
            signal.signal(signal.SIGTERM, previous_sigterm)
        frame_log.close()
        for line in frame_log.losses():
            print(f"bench: warning: {line}", file=err)
        if ecu_proc is not None:
            if ecu_proc.poll() is not None and not stopping["flag"]:
                # it died on its own (the plant may have noticed only as a timeout)
                if not ecu_exited and state.error is not None:
                    state.error += f"; the ECU process had exited with status {ecu_proc.returncode}"
                ecu_exited = True
            _stop_child(ecu_proc, err, max(startup_timeout, 30.0))
            if ecu_proc.returncode != 0 and state.error is None:
                state.error = f"the ECU process exited with status {ecu_proc.returncode}"
        for b in (emu_bus, ecu_bus, op_bus):
            if b is not None:
                b.shutdown()
    loop_start = clock[0]
    wall = time.perf_counter() - loop_start
    state.status, exit_code = run_outcome(state.error, node.done, node.stats.corrupted,
                                          len(truth_rows), ecu_exited, state.interrupted)

    # --- outputs: whatever the run got to ---------------------------------
    # Ctrl-C from here on is held until the report is written: it would cost
    # the very files it is meant to keep. The run then exits 130 as usual.
    late_interrupt = _LateInterrupt()
    if ecu is not None:
        ecu_rows: Any = ecu.signals
        ecu_counts = {"rejects": _rejects(ecu.core),
                      "plausibility": dict(vars(ecu.core.plausibility))}
    else:
        ecu_rows = _read_ecu_trace(ecu_trace_path, err)
        ecu_counts = _read_ecu_counts(ecu_trace_path)
    cols = join_columns(truth_rows, ecu_rows)
    # A writer that fails (disk full, a folder gone) costs its own file, not the
    # others: every such failure is collected and the run marked incomplete.
    lost: list[str] = []
    try:
        write_parquet(cols, out / "trace.parquet")
    except OSError as exc:
        lost.append(f"trace.parquet could not be written: {exc}")
        print(f"bench: {lost[-1]}", file=err)
    from emulator.rerun_log import decision_events
    from emulator.scenario import Event

    decisions = decision_events(cols)
    # the operator's changes (docs/live-bench.md) as events beside the scenario's
    operator_events = node.control.events
    events = sorted([*scenario.events(), *operator_events,
                     *(Event(t, kind, text) for t, kind, text, _ in decisions)],
                    key=lambda e: e.t)
    for ev in operator_events:
        rerun.event(ev.t, f"operator: {ev.text}" if not ev.text.startswith("operator")
                    else ev.text)
    for k, reason, detail in node.control.stats.details:
        rerun.event(scenario.time_of(k), f"operator frame refused ({reason}): {detail}",
                    "WARN")
    for t, _, text, level in decisions:
        ecu_rerun.event(t, text, level)
    rt_block = None
    if not lockstep and len(timing):
        rt_block = _realtime_timing(out, timing, truth_rows, scenario.control_period, rt, rerun,
                                    plots, lost, err)
    if rerun.enabled and len(truth_rows) % SETTLE_RERUN_EVERY:
        tail = len(truth_rows) % SETTLE_RERUN_EVERY
        _rerun_block(rerun, ecu_rerun, truth_rows[-tail:], ecu.signals[-tail:] if ecu else None)
    try:
        rerun.close()
    except Exception as exc:  # rerun raises RuntimeError for a sink gone away; any: keep the report
        output_error = f"the Rerun sink {sink} failed: {type(exc).__name__}: {exc}"
        print(f"bench: {output_error}", file=err)
    else:
        output_error = None
    if lost:
        output_error = "; ".join(lost + ([output_error] if output_error else []))
    if output_error is not None:
        state.status = "incomplete"
        state.error = output_error if state.error is None else f"{state.error}; {output_error}"
        if exit_code == 0:
            exit_code = EXIT_CODES["output_lost"]
    if ecu_proc is not None and sink.startswith("save:"):
        _merge_recordings(out, err)

    sim = len(truth_rows) * scenario.control_period
    meta = {
        "scenario": scenario.name, "preset": preset_name, "bus": choice.spec,
        "bus_choice": choice.why, "mode": mode, "status": state.status,
        "error": state.error, "wall_time": wall, "simulated_time": sim,
        "real_time_factor": sim / wall if wall > 0 else None,
        "frames_logged": frame_log.count,
        "e2e_errors": None if ecu_counts is None else ecu_counts["rejects"],
        "ecu_plausibility": None if ecu_counts is None else ecu_counts["plausibility"],
        "ecu_process_status": None if ecu_proc is None else ecu_proc.returncode,
        "emulator_commands": node.stats.as_dict(),
        "operator": dict(node.control.stats.as_dict(),
                         ecu_operator_frames=None if ecu is None else ecu.core.operator_frames),
        "bus_load": {label: bus_load(contract, rate, scenario.control_period).drive_load
                     for label, rate in (("500k", 500e3), ("1M", 1e6))},
        "limit_counters": _limit_counts(cols, node.plant.power_stage),
        "clamped_on_send": node.injector.clamped,
        "realtime_timing": rt_block,
        "realtime_timing_reason": (None if rt_block is not None else
                                   _rt_timing_reason(lockstep)),
    }
    try:
        files = write_report(out, cols, events, meta, plots=plots)
    except OSError as exc:
        # nothing more can be written; bus.log (and the trace, if it made it) stay
        print(f"bench: the report could not be written: {exc}", file=err)
        print(f"bench: incomplete: {len(truth_rows)} periods run, outputs lost", file=err)
        late_interrupt.release()
        return BenchOutcome("incomplete", EXIT_CODES["output_lost"],
                            f"the report could not be written: {exc}", out, out / "report.json",
                            out / "trace.parquet", out / "bus.log", False)
    print(kpi_table(_load_json(files.json)), file=stdout)
    from emulator.verdict_report import write_verdicts

    # the scenario's [[expect]] requirements: a failed one makes the exit status 1
    verdicts_passed = write_verdicts(out, scenario.expect, _load_json(files.json), cols,
                                     junit, scenario.name, stdout)
    if exit_code == 0 and not verdicts_passed:
        exit_code = EXIT_CODES["requirement_failed"]
    # last, from the files above: a failure here (any, the page is only a view)
    # costs report.html alone; the run's status in report.json stays what it was
    html_name = ""
    # a campaign's runs (plots=False) leave the page out too: it asks git for the
    # commit, and nobody opens the folders of 10^4 runs
    if plots:
        html_name = ", report.html"
        try:
            from emulator.report_html import write_report_html

            write_report_html(out, _reproduce_commands(scenario, preset_name, choice, mode, timeout),
                              exit_code)
        except Exception as exc:
            html_name = ""
            print(f"bench: report.html could not be written: {type(exc).__name__}: {exc}", file=err)
            if exit_code == 0:
                exit_code = EXIT_CODES["output_lost"]
    # the run loop's time first, as before (scripts read it); the start-up after it
    print(f"bench: {state.status}: {len(truth_rows)} periods ({sim:.2f} s simulated) "
          f"in {wall:.1f} s wall, real-time factor {meta['real_time_factor'] or 0:.1f}x"
          + (_startup_text(loop_start - started, wall) if started is not None else ""), file=err)
    print(f"bench: wrote {out}/ (bus.log, trace.parquet, report.md{html_name}, report.json"
          f"{', run.rrd' if sink.startswith('save:') else ''})", file=err)
    if rt_block is not None:
        from emulator.rt_timing import timing_line

        print(f"bench: {timing_line(rt_block)}", file=err)
    if state.error:
        print(f"bench: stopped early: {state.error}", file=err)
    if state.status == "invalid":
        st = node.stats
        print(f"bench: invalid: frames on the drive's identifiers that are not the ECU's "
              f"commands of the period (rejected {st.rejected or 0}, out of period "
              f"{st.out_of_period}, on the plant's own identifiers {st.foreign_own_id})",
              file=err)
    if late_interrupt.release():
        print("bench: interrupted (Ctrl-C) while the outputs were written; they are complete",
              file=err)
        exit_code = EXIT_CODES["interrupted"]
    return BenchOutcome(state.status, exit_code, state.error, out, Path(files.json),
                        out / "trace.parquet", out / "bus.log", verdicts_passed)


def _rt_timing_reason(lockstep: bool) -> str:
    from emulator.rt_timing import LOCKSTEP_REASON

    return LOCKSTEP_REASON if lockstep else "the realtime run ended before its first period"


def _realtime_timing(out: Path, timing: Any, truth_rows: list[tuple], period: float, rt: Any,
                     rerun: Any, plots: bool, lost: list[str], err: Any) -> dict:
    """The ``timing.realtime`` block; ``timing.png`` and the ``realtime/*`` Rerun series beside it."""
    from emulator.rt_timing import per_period, summarise, timing_figure

    stamps = timing.arrays()
    block = summarise(stamps, period, options=None if rt is None else rt.as_dict())
    n = block["periods"]
    if plots:
        try:
            timing_figure(stamps, period).savefig(out / "timing.png")
            block["figure"] = "timing.png"
        except OSError as exc:
            lost.append(f"timing.png could not be written: {exc}")
            print(f"bench: {lost[-1]}", file=err)
    if rerun.enabled and n:
        f = per_period(stamps, period)
        rows = truth_rows[:n]
        rerun.log_block(np.array([r[1] for r in rows]),
                        {"rt_start_jitter": f["jitter"], "rt_response": f["response"],
                         "rt_overrun": f["overrun"].astype(np.float64),
                         "rt_missing": f["missing"].astype(np.float64)},
                        period=np.array([r[0] for r in rows], dtype=np.int64))
    return block


def _reproduce_commands(scenario: Any, preset_name: str, choice: BusChoice, mode: str,
                        timeout: float) -> list[str]:
    """The shell commands that run this bench again: the commit, the environment, the run."""
    from emulator.report_html import reproduce_command
    from emulator.scenario import SCENARIO_DIR

    source = Path(scenario.source)
    shipped = source.resolve() == (SCENARIO_DIR / f"{scenario.name}.toml").resolve()
    # the bench's own virtual channel is random: left out, the bench picks it again
    auto = choice.in_process and choice.spec.startswith("virtual:bench-")
    extra = [] if timeout == 2.0 else ["--timeout", repr(timeout)]
    commit = _git_commit()
    line = reproduce_command(scenario.name if shipped else str(source), preset_name,
                             None if auto else choice.spec, mode, extra)
    if commit is None:  # an installed package, not a checkout: the command alone
        return [line]
    return [f"git checkout {commit[0]}" + ("" if commit[1] else
            "  # the run's checkout had uncommitted changes"),
            "make .venv/.installed", f".venv/bin/{line}"]


@functools.lru_cache(maxsize=1)  # a campaign runs many benches from one checkout
def _git_commit() -> tuple[str, bool] | None:
    """(commit, no local changes) of the checkout this package runs from, else None."""
    here = Path(__file__).resolve().parent
    try:
        res = subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True,
                             text=True, timeout=5)
        if res.returncode != 0 or not res.stdout.strip():
            return None
        dirty = subprocess.run(["git", "-C", str(here), "status", "--porcelain",
                                "--untracked-files=no"], capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    return res.stdout.strip(), dirty.returncode == 0 and not dirty.stdout.strip()


class _LateInterrupt:
    """Holds SIGINT while the outputs are written (main thread only: Dask runs benches in threads)."""

    def __init__(self) -> None:
        self.seen = False
        self._previous = None
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._hold)

    def _hold(self, signum, frame) -> None:
        self.seen = True

    def release(self) -> bool:
        """Restore the previous handler; True when a Ctrl-C came meanwhile."""
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)
            self._previous = None
        return self.seen


def _startup_text(startup: float, run: float) -> str:
    """``"; start-up 1.9 s (numba compile 1.2 s), run 2.4 s"``: the bench's start-up beside its run.

    *startup* is the time (s) from the command's start to the first period
    (imports, scenario, preset, the plant and the ECU, numba's machine
    code); numba's share is :func:`dbc.jit.jit_time`'s, "load" when every
    kernel came from the cache, "compile" when any was compiled.
    """
    from dbc.jit import jit_time

    seconds, compiled, loaded = jit_time()
    numba = ""
    if compiled or loaded:
        numba = f" (numba {'compile' if compiled else 'cache load'} {seconds:.1f} s)"
    return f"; start-up {startup:.1f} s{numba}, run {run:.1f} s"


def _check_outputs(out: Path, record: str | None) -> str | None:
    """Why the output folder or the ``--record`` file cannot be written, in one line; else None."""
    from emulator.rerun_log import file_in_the_way

    if out.exists() and not out.is_dir():
        return f"--out {out}: is a file, not a folder"
    blocker = file_in_the_way(out)
    if blocker is not None:
        return f"--out {out}: {blocker} is a file, not a folder"
    if record:
        path = Path(record)
        from dbc.logformats import writable_problem

        problem = writable_problem(path)
        if problem is not None:
            return f"--record {record}: {problem}"
        blocker = file_in_the_way(path)
        if blocker is not None or path.is_dir():
            return f"--record {record}: {blocker or path} is {'a file' if blocker else 'a folder'}"
    return None


def _check_rerun_sink(sink: str, out: Path) -> str | None:
    """Why the ``--rerun`` sink cannot work (bad form, no viewer, a file in the way); else None."""
    from emulator.rerun_log import parse_sink, sink_problem

    if sink.strip() == "save":
        sink = f"save:{out / 'run.rrd'}"
    try:
        parsed = parse_sink(sink)
    except ValueError as exc:
        return f"--rerun: {exc}"
    return sink_problem(parsed)


def _rerun_block(plant_log, ecu_log, truth_rows: list[tuple], ecu_rows: list | None) -> None:
    """One batch of periods to Rerun: truth from the plant node, the rest from the ECU."""
    cols = join_columns(truth_rows, ecu_rows if ecu_rows is not None else [])
    period = cols["period"].astype(np.int64)
    plant_log.log_block(cols["t"], {c: cols[c] for c in RERUN_TRUTH_COLUMNS}, period=period)
    if ecu_rows:
        ecu_log.log_block(cols["t"], {c: cols[c] for c in RERUN_ECU_COLUMNS}, period=period)


def _merge_recordings(out: Path, err) -> None:
    """Join the two nodes' files into run.rrd with ``rerun rrd merge`` (both kept if it fails)."""
    import shutil

    parts = [out / "run-emulator.rrd", out / "run-ecu.rrd"]
    exe = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    present = [str(p) for p in parts if p.exists()]
    try:
        with open(out / "run.rrd", "wb") as merged:
            subprocess.run([exe, "rrd", "merge", *present], stdout=merged, check=True,
                           stderr=subprocess.PIPE, timeout=300)
    except (OSError, subprocess.SubprocessError) as exc:
        print(f"bench: could not merge {', '.join(p.name for p in parts)} into run.rrd "
              f"({exc}); both are kept", file=err)
        return
    for p in parts:
        p.unlink(missing_ok=True)


def _stop_child(proc: subprocess.Popen, err, timeout: float) -> None:
    """Ask the ECU child to stop (SIGTERM), then, after *timeout* (s), insist.

    The bench passes its ``--startup-timeout``: a child given that long to
    start is given as long to stop (it writes its trace on the way out). A
    fixed 30 s killed a lagging ECU in an emulated vcan guest on a busy
    machine while it was still writing, and its trace was lost.
    """
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            print(f"bench: the ECU did not stop within {timeout:g} s; killing it", file=err)
            proc.kill()
            proc.wait()
    print(f"bench: ECU process exited with status {proc.returncode}", file=err)


def _read_ecu_trace(path: Path, err) -> dict[int, dict]:
    """The ECU child's signals by period, from its --trace file."""
    if not path.exists():
        print(f"bench: the ECU wrote no trace ({path.name}); ECU columns are empty", file=err)
        return {}
    import pyarrow.parquet as pq

    table = pq.read_table(path).to_pydict()
    periods = table.get("period")
    if periods is None:
        return {}
    names = [n for n in table if ECU_SIGNAL_NAMES.get(n, n) in ECU_COLUMNS]
    return {int(k): {n: table[n][i] for n in names} for i, k in enumerate(periods)}


def _read_ecu_counts(path: Path) -> dict | None:
    """The ECU child's frame counts from its trace's metadata (None: no trace, or none in it)."""
    import json

    from controller.node import TRACE_COUNTS_KEY

    if not path.exists():
        return None
    import pyarrow.parquet as pq

    meta = pq.read_schema(path).metadata or {}
    raw = meta.get(TRACE_COUNTS_KEY)
    return None if raw is None else json.loads(raw)


def _rejects(core) -> dict[str, int]:
    r = core.rejects
    return {name: getattr(r, name) for name in
            ("wrong_crc", "repeated", "wrong_sequence", "wrong_length", "unknown_id",
             "out_of_range", "decode_error", "fd_frame", "overflow", "stale")}


def _limit_counts(cols: dict[str, np.ndarray], stage: Any) -> dict[str, int]:
    """Counters of the power stage's limits: periods with any limited inner step, inner steps.

    The periods come from the trace (``v_limit_active`` is the fraction of a
    period's inner steps on the voltage limit), the inner steps from the power
    stage's own counter over the whole run.
    """
    v, i = cols["v_limit_active"], cols["i_limit_active"]
    return {
        "voltage_limit_periods": int(np.count_nonzero(v > 0)),
        "voltage_limit_inner_steps": int(stage.v_limit_steps),
        "current_limit_periods": int(np.count_nonzero(i > 0)),
    }


def _load_json(path: Path) -> dict:
    import json

    return json.loads(Path(path).read_text())
