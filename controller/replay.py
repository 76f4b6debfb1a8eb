"""``drive-ecu replay``: recorded CAN traffic fed into the ECU core off-line, outputs compared.

Reading
    Any format python-can reads (``.log`` candump, ``.asc``, ``.blf``,
    ``.trc``, ``.csv``, ``.db`` SQLite, ``.mf4`` with asammdf; each but
    ``.db`` optionally ``.gz``), through its readers (:mod:`dbc.logformats`).
    ``.txt`` (python-can's printout, which it cannot read) and ``.mf4``
    without asammdf are refused with one line. For
    candump the file is read through ``can.CanutilsLogReader`` one line at a
    time from our own line source, so that a line its parser refuses
    (garbage), or a line outside the strict candump form that python-can
    would misread (a non-finite or underscored timestamp, no parentheses, an
    odd number of hex digits, too many data bytes; :mod:`controller.candump_line`),
    is skipped and counted as a bad line and the reading goes on; other
    formats stop at the first error and keep what was read.

Engines
    A candump log (``.log``, ``.log.gz``) with SimSync in its first frames
    and no ``--map`` is replayed in columns (:mod:`controller.replay_columns`):
    it is read by a compiled scanner (:mod:`controller.frame_table`, which
    hands every line outside the strict candump form to python-can's parser),
    and the frame checks, the packing of the ECU's frames and the comparison
    run over arrays, a chunk of the log at a time; the control law runs once
    per period (``EcuCore.step_checked``). Everything else, and any log with
    ``--stream``, goes frame by frame through ``EcuCore.step`` as described
    below. Both give the same report and the same ``replay.log`` (the tests
    run both on clean and damaged logs); the columnar engine is several
    times faster (``benchmarks/bench_replay.py`` prints the ratio). A log the table cannot
    hold (a CAN FD frame, a carriage return inside a line, a read error in a
    ``.gz``) falls back to the frame-by-frame engine from the start.

Which frames go where
    Frames whose identifier the project DBC says the ECU sends (DriveCommand,
    DriveFrame, EcuStatus, EcuFdi, EcuDiagnostics) are the *recorded
    outputs*; SimSync frames mark period boundaries; every other frame
    (including unknown identifiers, which the core counts as a live ECU
    would) is fed to the core, in the recorded order, with its recorded
    timestamp. With ``--map`` the log is another drive's: its frames are
    translated first (:mod:`controller.replay_map`) and nothing is compared
    unless the log also holds frames of our ECU.

Stepping rule
    *SimSync in the log* (a lockstep bench log): the core steps on each
    SimSync with the frames since the previous one, at
    ``t = round(timestamp - epoch, 6)``, as ``drive-ecu run`` and the bench's
    in-process ECU do. Frames after the last SimSync are not stepped (the
    live ECU never stepped them either). A recorded EcuStatus before the
    first SimSync is the start-up frame of an ECU node in its own process
    (``drive-ecu run`` sends one before period 0): it is answered with
    ``EcuCore.hello``, so that the alive counters stay in step.

    *No SimSync* (another drive, a realtime run): one step per control
    period. The period being collected is closed, just before the next
    frame, when (a) both feedback messages (EncoderFeedback and
    PhaseCurrents, or what the mapping makes of the foreign frames) are in
    and the next frame is stamped later than the period's last frame (so
    frames stamped together stay together, as a set-point sent with the
    feedback), or (b) the next frame repeats a feedback message already in
    the period, or (c) the next frame is stamped one control period or more
    after the period's start (its first feedback frame, else its first
    frame). The step's ``t`` is the period's last timestamp minus the
    epoch. When the next frame comes n >= 2 control
    periods (rounded) after the start of the period just closed, n - 1 empty
    steps follow it (at most :data:`MAX_EMPTY_STEPS`), so the feedback
    watchdog sees a silence as the live ECU's timer would.
    The log ends with a step of whatever is pending. A recorded EcuStatus
    before the first period's first frame is answered with ``hello`` too.

Streaming
    The log is never held in memory: the first 2000 frames decide the time
    base, the control period and the stepping, and then every frame goes
    through the core, the comparison (frames are paired as they come) and
    ``replay.log`` once. The columnar engine holds one chunk at a time (4 MiB
    of text, about 18 s of the bench's 1 kHz traffic).

Time base (``--epoch auto``)
    The bench stamps lockstep logs with scenario time + 1000 s
    (:data:`BENCH_LOG_EPOCH`); a SimSync log whose first frame lies in
    [900 s, 1001 s) gets that epoch, so the core sees the very t of the live
    run. Any other log gets its first timestamp as epoch (t = 0 at the first
    frame). ``--epoch SECONDS`` overrides it (e.g. a ``.blf`` copy of a
    bench log made with plain ``can.Logger``: python-can's BLF writer stores
    a start time before 1990 as none, so its timestamps start at 0 and
    ``--epoch 0.3`` restores a 0.3 s pre-magnetisation, t = ts - 0.3; the
    bench's ``--record`` keeps the base, ``docs/log-formats.md``). ``.asc`` files are read with their
    absolute start time. ``replay.log`` is written on the input's time base
    (``t + epoch``).

Plot
    With ``--out``, ``replay.png`` (:mod:`controller.replay_plot`) shows the
    recorded and the replayed DriveCommand, DriveFrame and active controller
    over time and their difference, with the first divergence marked; it is
    drawn when the replay fails, and with ``--plot`` also when it passes.

Comparison and exit status
    Per ECU message: recorded and replayed frame counts, which must pair
    (one to one per period on SimSync logs, in order otherwise), the
    maximum deviation of every signal (physical units), and the frames out
    of tolerance. DriveCommand and DriveFrame are compared bit for bit (the
    whole payload, CRC and alive counter included); the other messages per
    signal within 0.001 in physical units, CRC left out (it follows from
    the other bytes). ``--tolerance`` changes that (see its help). The first
    divergence (earliest recorded frame out of tolerance, or the first
    frame one side has and the other has not) is reported with its time,
    message, signal and both values. Exit status (:data:`EXIT_PASS` ...):
    0 within tolerance, 1 out of tolerance or a failed ``--expect``
    requirement (:mod:`controller.replay_expect`), 2 on a bad input (no
    file, unknown format, nothing readable, bad mapping/preset/option, or a
    damaged log: skipped lines, a read error, or a SimSync log that ends
    inside the ECU's answer to its last SimSync, whose unpaired frames of
    that period are then left out of the comparison; a damaged log is still
    replayed and reported), 3 nothing compared (the log holds none of the
    ECU's frames, e.g. another drive's traffic through ``--map``: the ECU
    ran, but there was nothing to hold its outputs against). Unknown
    identifiers and timestamps going backwards are reported with counts but
    do not change the status.

Cut last line
    A candump file whose last line has no line end was cut while it was
    written (candump ends every line). That line is not read (what is left
    of it may still parse, as a shorter frame), it is reported as
    ``input.cut_last_line``, and it does not make the log bad input: the
    period it belonged to is left out of the comparison as above, and a
    replay whose other frames all compare passes.
"""

from __future__ import annotations

import argparse
import gc
import itertools
import json
import math
import sys
import time
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from controller.candump_line import is_candump_line

#: exit statuses of ``drive-ecu replay`` (module docstring)
EXIT_PASS = 0
EXIT_FAIL = 1
EXIT_BAD_INPUT = 2
EXIT_NOTHING_COMPARED = 3
#: Offset of lockstep bench-log timestamps from scenario time (s). The same
#: value as emulator.trace.LOG_EPOCH (a test keeps them equal); not imported
#: because the ECU side shares nothing with the emulator but dbc/.
BENCH_LOG_EPOCH = 1000.0
#: a SimSync log whose first timestamp is in this window is a bench log
_BENCH_WINDOW = (BENCH_LOG_EPOCH - 100.0, BENCH_LOG_EPOCH + 1.0)
#: messages compared bit for bit unless ``--tolerance`` says otherwise
BITWISE_DEFAULT = ("DriveCommand", "DriveFrame")
#: default tolerance of the other ECU messages, physical units
DEFAULT_TOLERANCE = 1e-3
#: longest silence (in periods) filled with empty steps when stepping without SimSync
MAX_EMPTY_STEPS = 1000
#: frames read ahead to decide the time base, the control period and the stepping
_HEAD_FRAMES = 2000
#: bad lines quoted in the report
_QUOTED_LINES = 5
_FEEDBACK = ("EncoderFeedback", "PhaseCurrents")
#: the messages the ECU receives (controller.core.RECEIVED; kept here so that
#: the module imports without the core, a test keeps them equal)
ECU_INPUTS = ("EncoderFeedback", "PhaseCurrents", "BenchSetpoint")


class ReplayInputError(ValueError):
    """An input the replay cannot use at all (exit status 2); one clear line."""


# --------------------------------------------------------------------------- reading


@dataclass
class LogRead:
    """What reading a log found (filled in as the frames are read).

    Attributes
    ----------
    format : str
        Reader used (``candump``, ``asc``, ...).
    count : int
        Frames read so far.
    skipped_lines : int
        Lines the candump parser refused (skipped).
    bad_lines : list of str
        The first few of them, ``"line N: text"``.
    read_error : str or None
        Why reading stopped early (truncated binary/compressed file, ...).
    backwards : int
        Frames stamped earlier than the frame before them (kept in order).
    frames : list of can.Message
        Every frame, in recorded order; filled by :func:`read_log` only
        (:func:`open_log` streams them).
    cut_last_line : str or None
        ``"line N: text"`` of a last line without line end (candump: not read,
        see the module docstring).
    """

    format: str = ""
    count: int = 0
    skipped_lines: int = 0
    bad_lines: list[str] = field(default_factory=list)
    read_error: str | None = None
    backwards: int = 0
    frames: list = field(default_factory=list)
    cut_last_line: str | None = None

    @property
    def damaged(self) -> bool:
        """True if part of the file could not be read."""
        return self.skipped_lines > 0 or self.read_error is not None

    def refused(self, number: int, text: str) -> None:
        """Count a line the parser refused (skipped), quoting the first few."""
        self.skipped_lines += 1
        if len(self.bad_lines) < _QUOTED_LINES:
            self.bad_lines.append(f"line {number}: {text.strip()[:80]!r}")

    def cut(self, number: int, text: str) -> None:
        """Note the last line of the file, which has no line end (not read)."""
        self.cut_last_line = f"line {number}: {text.strip()[:80]!r}"

    def nothing_read(self, name: str) -> "ReplayInputError":
        """The error of a log *name* in which no frame could be read."""
        return ReplayInputError(f"{name}: no CAN frame could be read"
                                + (f" ({self.skipped_lines} lines refused)"
                                   if self.skipped_lines else ""))


class _Lines:
    """A text stream as the candump reader iterates it, remembering the current line.

    ``CanutilsLogReader`` iterates ``self.file`` and closes it at the end;
    the stream is closed by its owner instead, so a new reader can carry on
    after a line the previous one refused.
    """

    def __init__(self, stream, stats: LogRead) -> None:
        self._it = iter(stream)
        self._stats = stats
        self.number = 0
        self.text = ""

    def __iter__(self):
        return self

    def __next__(self) -> str:
        self.text = next(self._it)
        self.number += 1
        if not self.text.endswith("\n") and self.text.strip():
            # only the last line of a file comes without its line end: cut
            self._stats.cut(self.number, self.text)
            raise StopIteration
        if not is_candump_line(self.text) and self.text.strip():
            # raised into the reader, which gives up; _candump_frames counts
            # the line as refused and starts a reader on the next one
            raise ValueError("not a candump line")
        return self.text

    def close(self) -> None:
        """Nothing: the owner closes the stream."""


def _suffixes(path: Path) -> tuple[str, bool]:
    suffixes = [s.lower() for s in path.suffixes]
    gz = bool(suffixes) and suffixes[-1] == ".gz"
    if gz:
        suffixes = suffixes[:-1]
    return (suffixes[-1] if suffixes else ""), gz


def open_log(path: str | Path) -> tuple[LogRead, Iterator]:
    """Open *path* with python-can's reader for its format; frames are read as iterated.

    The log is never held in memory: the returned iterator yields the
    frames in recorded order and fills the :class:`LogRead` as it goes
    (skipped lines, a read error, timestamps going backwards).

    Raises
    ------
    ReplayInputError
        Missing file, unknown format, or a file the reader cannot open;
        while iterating: nothing at all could be read.
    """
    import gzip

    import can
    from can.io.generic import TextIOMessageReader
    from can.io.player import MESSAGE_READERS

    path = Path(path)
    if not path.is_file():
        raise ReplayInputError(f"no such log file: {path}")
    suffix, gz = _suffixes(path)
    from dbc.logformats import readable_problem

    problem = readable_problem(path)  # unknown or write-only format, .mf4 without asammdf
    if problem is not None:
        raise ReplayInputError(problem)
    stats = LogRead(format=suffix.lstrip(".") if suffix != ".log" else "candump")
    reader_type = MESSAGE_READERS[suffix]
    stream = None
    try:
        if issubclass(reader_type, TextIOMessageReader):
            # Our own text stream, so that a stray non-UTF-8 byte is replaced
            # and left to the reader's parser instead of ending the reading.
            stream = (gzip.open(path, "rt", errors="replace") if gz
                      else open(path, "r", errors="replace"))
        if suffix == ".log":
            frames = _candump_frames(stream, stats)
        else:
            # ASC files carry the absolute start time: keep it, so that a
            # bench log saved as .asc keeps its time base (python-can's
            # default is relative to the first frame).
            kwargs = {"relative_timestamp": False} if suffix == ".asc" else {}
            reader = (reader_type(stream, **kwargs) if stream is not None
                      else can.LogReader(str(path)))  # binary; LogReader handles .gz
            frames = _reader_frames(reader, stats)
    except Exception as exc:  # OSError, or each reader's own parse error type
        if stream is not None:
            stream.close()
        raise ReplayInputError(f"{path.name}: cannot open as {stats.format}: {exc}") from None
    return stats, _counted(frames, stats, path.name)


def read_log(path: str | Path) -> LogRead:
    """:func:`open_log` with every frame read into ``LogRead.frames``."""
    stats, frames = open_log(path)
    stats.frames = list(frames)
    return stats


def _counted(frames, stats: LogRead, name: str):
    last = -math.inf
    try:
        for msg in frames:
            stats.count += 1
            ts = msg.timestamp
            if ts < last:
                stats.backwards += 1
            last = ts
            yield msg
    except (OSError, EOFError) as exc:
        # gzip and the binary readers report truncation and junk this way
        if not stats.count:
            raise ReplayInputError(f"{name}: cannot read: {exc}") from None
        stats.read_error = f"{type(exc).__name__}: {exc} (after {stats.count} frames)"
    if not stats.count:
        raise stats.nothing_read(name)


def _candump_frames(stream, stats: LogRead):
    import can

    with stream:
        lines = _Lines(stream, stats)
        while True:
            try:
                yield from can.CanutilsLogReader(lines)
                return
            except (OSError, EOFError):
                raise
            except Exception:  # the reader's parser raises ValueError/IndexError on junk
                stats.refused(lines.number, lines.text)


def _reader_frames(reader, stats: LogRead):
    try:
        yield from reader
    except (OSError, EOFError):
        raise
    except Exception as exc:  # the reader cannot go on: keep what it gave
        stats.read_error = f"{type(exc).__name__}: {exc} (after {stats.count} frames)"
    finally:
        try:
            reader.stop()
        except Exception:  # closing a half-read file must not hide what was read
            pass


# --------------------------------------------------------------------------- tolerances


@dataclass
class Tolerances:
    """Which messages are compared bit for bit, and the signal tolerances of the others.

    Attributes
    ----------
    bitwise : set of str
        Messages whose payloads must be equal.
    signal : dict of (str, str) to float
        Per message and signal (physical units).
    message : dict of str to float
        Per message, all its signals.
    default : float
        Every other signal.
    """

    bitwise: set[str] = field(default_factory=lambda: set(BITWISE_DEFAULT))
    signal: dict[tuple[str, str], float] = field(default_factory=dict)
    message: dict[str, float] = field(default_factory=dict)
    default: float = DEFAULT_TOLERANCE

    def of(self, message: str, signal: str) -> float:
        """Tolerance of one signal of a message that is not compared bit for bit."""
        tol = self.signal.get((message, signal))
        if tol is not None:
            return tol
        if message in self.message:
            return self.message[message]
        # A message taken out of the bit-for-bit set by a per-signal entry
        # keeps its other signals exact.
        return 0.0 if message in BITWISE_DEFAULT else self.default

    def describe(self, messages) -> dict[str, Any]:
        """Tolerances in force, for the report."""
        out: dict[str, Any] = {}
        for name in messages:
            if name in self.bitwise:
                out[name] = "bit-exact"
            else:
                per = {s: t for (m, s), t in self.signal.items() if m == name}
                out[name] = {"all": self.message.get(name, 0.0 if name in BITWISE_DEFAULT
                                                     else self.default), **per}
        return out


def parse_tolerances(specs: list[str], contract) -> Tolerances:
    """Apply ``--tolerance`` entries in order.

    ``VALUE`` (every non-bit-exact signal), ``MSG=VALUE``, ``MSG.SIGNAL=VALUE``,
    ``MSG=exact`` (bit for bit). A value is in the signal's physical units.

    Raises
    ------
    ReplayInputError
        Unknown message or signal, or a value that is not a number >= 0.
    """
    tol = Tolerances()
    ecu = contract.sent_by("ECU")
    for spec in specs:
        target, sep, value_text = spec.partition("=")
        if not sep:
            target, value_text = "*", spec
        target = target.strip()
        value_text = value_text.strip()
        msg, _, sig = target.partition(".")
        if msg != "*" and msg not in ecu:
            raise ReplayInputError(f"--tolerance {spec}: {msg!r} is not a message the ECU sends "
                                   f"({', '.join(ecu)})")
        if sig and sig not in contract.signal_names(msg):
            raise ReplayInputError(f"--tolerance {spec}: {msg} has no signal {sig!r} "
                                   f"({', '.join(contract.signal_names(msg))})")
        if value_text.lower() == "exact":
            if msg == "*" or sig:
                raise ReplayInputError(f"--tolerance {spec}: 'exact' applies to a whole message")
            tol.bitwise.add(msg)
            continue
        try:
            value = float(value_text)
        except ValueError:
            value = math.nan
        if not value >= 0.0 or math.isinf(value):
            raise ReplayInputError(f"--tolerance {spec}: {value_text!r} is not a number >= 0")
        if msg == "*":
            tol.default = value
        elif sig:
            tol.signal[(msg, sig)] = value
            tol.bitwise.discard(msg)
        else:
            tol.message[msg] = value
            tol.bitwise.discard(msg)
    return tol


# --------------------------------------------------------------------------- stepping


@dataclass
class ReplayRun:
    """What the core did with the log.

    Attributes
    ----------
    outputs : list of (float, can.Message, int)
        With the default sink only: replayed ECU frames with their log
        timestamp (``t + epoch``) and pairing key, in the order the ECU
        sends them (the core's order).
    recorded : list of (int, can.Message, int)
        With the default sink only: recorded ECU frames with their index in
        the log and pairing key.
    n_recorded, n_replayed : int
        Recorded and replayed ECU frames.
    periods : int
        Core steps.
    empty_steps : int
        Steps added for silences (stepping without SimSync).
    hello : bool
        The log starts with the ECU node's start-up EcuStatus, answered with
        ``EcuCore.hello`` (controller/node.py sends one before its first
        period; a bench run with the ECU in its own process records it).
    not_stepped : int
        Frames after the last SimSync.
    stepping : str
        ``"simsync"`` or ``"period"``.
    engine : str
        ``"columnar"`` (:mod:`controller.replay_columns`) or ``"frame-by-frame"``.
    unknown_ids : int
        Frames with an identifier the project DBC does not know.
    inputs : int
        Frames of the messages the ECU receives that reached the core
        (translated frames with a mapping).
    wall : float
        Wall time of the stepping loop, reading and comparing included when
        they are streamed through it (s).
    tail_cut : bool
        The log ends inside the recorded ECU's answer to the last SimSync;
        that period's unpaired frames are not compared.
    tail_key : int or None
        Pairing key of that period.
    first_t, last_t : float
        t of the first and last step (s).
    """

    outputs: list = field(default_factory=list)
    recorded: list = field(default_factory=list)
    n_recorded: int = 0
    n_replayed: int = 0
    periods: int = 0
    empty_steps: int = 0
    hello: bool = False
    not_stepped: int = 0
    stepping: str = ""
    engine: str = "frame-by-frame"
    unknown_ids: int = 0
    inputs: int = 0
    wall: float = 0.0
    tail_cut: bool = False
    tail_key: int | None = None
    first_t: float = math.nan
    last_t: float = math.nan


class _Collect:
    """Default sink of :func:`step_log`: keeps everything in the run."""

    def __init__(self, run: ReplayRun) -> None:
        self.run = run

    def recorded(self, index: int, msg, key: int) -> None:
        self.run.recorded.append((index, msg, key))

    def replayed(self, ts: float, msg, key: int) -> None:
        self.run.outputs.append((ts, msg, key))

    def complete(self, key: float) -> None:
        """Every frame of the periods up to *key* has been given."""


def step_log(core, contract, frames, epoch: float, control_period: float,
             translate=None, *, has_sync: bool | None = None, sink=None) -> ReplayRun:
    """Feed *frames* to *core* by the module's stepping rule.

    Parameters
    ----------
    core : controller.core.EcuCore
    contract : dbc.WireContract
    frames : iterable of can.Message
        The log, in recorded order (streamed once).
    epoch : float
        Log timestamp of t = 0 (s).
    control_period : float
        Ts (s), for stepping without SimSync.
    translate : callable or None
        Foreign frame -> list of project frames (``Translator.translate``);
        None for a log of the project's own traffic.
    has_sync : bool or None
        Step on SimSync; None: look for SimSync in *frames* (a sequence).
    sink : object or None
        Receives ``recorded(index, msg, key)``, ``replayed(ts, msg, key)``
        and ``complete(key)`` as the replay goes (e.g. a :class:`Comparator`
        and a log writer); None keeps them in ``ReplayRun.outputs`` and
        ``ReplayRun.recorded``.

    Returns
    -------
    ReplayRun
    """
    run = ReplayRun()
    if sink is None:
        sink = _Collect(run)
    sync_id = contract.frame_id("SimSync")
    if has_sync is None:
        has_sync = translate is None and any(
            m.arbitration_id == sync_id and not m.is_extended_id for m in frames)
    ids = _Ids(contract)
    t0 = time.perf_counter()
    if has_sync:
        _step_on_sync(run, core, frames, epoch, ids, sink)
    else:
        _step_by_period(run, core, frames, epoch, control_period, translate, ids, sink)
    sink.complete(math.inf)
    run.wall = time.perf_counter() - t0
    return run


class _Ids:
    """Frame identifiers the stepping loops test against, looked up once."""

    def __init__(self, contract) -> None:
        fid = contract.frame_id
        self.sync = fid("SimSync")
        self.ecu = frozenset(fid(n) for n in contract.sent_by("ECU"))
        self.known = frozenset(fid(n) for n in contract.message_names)
        self.inputs = frozenset(fid(n) for n in ECU_INPUTS)
        self.enc, self.cur = (fid(n) for n in _FEEDBACK)
        self.status = fid("EcuStatus")
        self.closing = fid("DriveFrame")


def _emit(run: ReplayRun, sink, result, epoch: float, key: int, t: float) -> None:
    frames = result.frames
    replayed = sink.replayed
    # In the core's order, as the ECU nodes send them (the core puts the
    # command pair last, so that DriveFrame closes the period on the wire).
    for f in frames:
        replayed(f.timestamp + epoch, f, key)
    run.n_replayed += len(frames)
    if run.periods == 0:
        run.first_t = t
    run.last_t = t
    run.periods += 1


def _hello(run: ReplayRun, core, sink, msg, epoch: float, key: int) -> None:
    """Answer the recorded start-up EcuStatus as the node did (same alive counter use)."""
    t = round(msg.timestamp - epoch, 6)
    frame = core.hello(t)
    sink.replayed(frame.timestamp + epoch, frame, key)
    run.n_replayed += 1
    run.hello = True


def _step_on_sync(run: ReplayRun, core, frames, epoch: float, ids: _Ids, sink) -> None:
    run.stepping = "simsync"
    step = core.step
    pending: list = []
    answered = True  # the recorded ECU closed its last period with DriveFrame
    sync_id, ecu_ids, known, input_ids = ids.sync, ids.ecu, ids.known, ids.inputs
    recorded = sink.recorded
    for i, msg in enumerate(frames):
        aid = msg.arbitration_id
        if not msg.is_extended_id:
            if aid == sync_id:
                k = run.periods
                if k:
                    sink.complete(k - 1)  # the recorded answer to period k-1 is all in
                t = round(msg.timestamp - epoch, 6)
                _emit(run, sink, step(t, pending), epoch, k, t)
                pending = []
                answered = False
                continue
            if aid in ecu_ids:
                # start-up EcuStatus: before the first SimSync (the bench records
                # it before period 0 when the ECU runs in its own process)
                if run.periods == 0 and aid == ids.status and not run.hello \
                        and not run.n_recorded:
                    _hello(run, core, sink, msg, epoch, -1)
                recorded(i, msg, run.periods - 1)
                run.n_recorded += 1
                answered = answered or aid == ids.closing
                continue
        if aid not in known or msg.is_extended_id:
            run.unknown_ids += 1
        elif aid in input_ids:
            run.inputs += 1
        pending.append(msg)
    run.not_stepped = len(pending)
    if run.n_recorded and not answered:
        # The log ends inside the ECU's answer to its last SimSync: it was
        # cut (the ECU always closes a period with DriveFrame). That period's
        # replayed frames have nothing complete to be compared with.
        run.tail_cut = True
        run.tail_key = run.periods - 1
        drop = getattr(sink, "drop", None)
        if drop is not None:
            drop(run.tail_key)


def _step_by_period(run: ReplayRun, core, frames, epoch: float, Ts: float, translate,
                    ids: _Ids, sink) -> None:
    run.stepping = "period"
    step = core.step
    enc_id, cur_id = ids.enc, ids.cur
    pending: list = []
    have_enc = have_cur = False
    ref_ts = last_ts = 0.0  # start of the period being collected; its latest frame
    eps = 1e-6 * Ts  # timestamps are rounded to the log's resolution

    def close(next_ts: float | None) -> None:
        nonlocal pending, have_enc, have_cur
        t = last_ts - epoch
        _emit(run, sink, step(t, pending), epoch, 0, t)
        pending = []
        have_enc = have_cur = False
        if next_ts is not None:
            # periods between the starts of the two periods, rounded: jitter
            # in a realtime log moves frames by a fraction of a period
            missing = round((next_ts - ref_ts) / Ts) - 1
            for j in range(1, min(missing, MAX_EMPTY_STEPS) + 1):
                _emit(run, sink, step(t + j * Ts, []), epoch, 0, t + j * Ts)
                run.empty_steps += 1

    for i, foreign in enumerate(frames):
        if translate is None:
            aid = foreign.arbitration_id
            if aid in ids.ecu and not foreign.is_extended_id:
                # start-up EcuStatus: before the first period's first frame
                if run.periods == 0 and not pending and aid == ids.status and not run.hello \
                        and not run.n_recorded:
                    _hello(run, core, sink, foreign, epoch, 0)
                sink.recorded(i, foreign, 0)
                run.n_recorded += 1
                continue
            if aid not in ids.known or foreign.is_extended_id:
                run.unknown_ids += 1
            elif aid in ids.inputs:
                run.inputs += 1
            batch = (foreign,)
        else:
            batch = translate(foreign)
            run.inputs += len(batch)
        for msg in batch:
            ts = msg.timestamp
            is_enc = msg.arbitration_id == enc_id and not msg.is_extended_id
            is_cur = msg.arbitration_id == cur_id and not msg.is_extended_id
            if pending and ((have_enc and have_cur and ts > last_ts + eps)
                            or (is_enc and have_enc) or (is_cur and have_cur)
                            or ts >= ref_ts + Ts - eps):
                close(ts)
            if not pending:
                ref_ts = ts
            elif (is_enc or is_cur) and not (have_enc or have_cur):
                # a period starts with its feedback; a frame before it (a
                # set-point sent late in the previous period) does not move it
                ref_ts = ts
            pending.append(msg)
            last_ts = ts
            have_enc = have_enc or is_enc
            have_cur = have_cur or is_cur
    if pending:
        close(None)


# --------------------------------------------------------------------------- comparison


class _MessageStats:
    """Comparison figures of one message."""

    def __init__(self, signals: tuple[str, ...]) -> None:
        self.signals = signals
        self.recorded = 0
        self.replayed = 0
        self.bad = 0
        self.missing = 0  # recorded frames without a replayed counterpart
        self.extra = 0  # replayed frames without a recorded counterpart
        self.undecodable = 0
        self.maxdev = dict.fromkeys(signals, 0.0)


class Comparator:
    """Recorded against replayed ECU frames, paired as they come.

    Frames of one message are paired by key (the period on SimSync logs,
    so that a frame lost from the recording costs one pair, not a shift of
    every later pair; one key for all in per-period stepping, i.e. in
    order). A frame is declared unpaired when the other side has moved past
    its key, or its period is complete (:meth:`complete`), or at the end.

    Parameters
    ----------
    contract : dbc.WireContract
    tol : Tolerances
    epoch : float
        Log timestamp of t = 0, for the reported divergence time.
    """

    def __init__(self, contract, tol: Tolerances, epoch: float) -> None:
        from dbc import DecodeError

        self._decode_error = DecodeError
        self._names = contract.sent_by("ECU")
        self._decode = contract.decode
        self._tol = tol
        self._epoch = epoch
        self._queues = {n: (deque(), deque()) for n in self._names}
        self._stats = {n: _MessageStats(contract.signal_names(n)) for n in self._names}
        # per-frame lookups by identifier (the ECU's messages are standard frames)
        self._by_id = {contract.frame_id(n): (n, self._stats[n], *self._queues[n])
                       for n in self._names}
        self._first: dict[str, Any] | None = None
        self._first_key = (math.inf, math.inf)

    def recorded(self, index: int, msg, key: int) -> None:
        """A recorded ECU frame (its index in the log and pairing key)."""
        name, st, rq, pq = self._by_id[msg.arbitration_id]
        st.recorded += 1
        rq.append((key, msg.timestamp, index, msg))
        if pq:
            self._pair(name, rq, pq)

    def replayed(self, ts: float, msg, key: int) -> None:
        """A replayed ECU frame (its log timestamp and pairing key)."""
        name, st, rq, pq = self._by_id[msg.arbitration_id]
        st.replayed += 1
        pq.append((key, ts, msg))
        if rq:
            self._pair(name, rq, pq)

    def complete(self, key: float) -> None:
        """Every frame with a key up to *key* has been given: the unpaired ones are final."""
        for name, (rq, pq) in self._queues.items():
            if not rq and not pq:
                continue  # the usual state: everything paired as it came
            self._pair(name, rq, pq)
            st = self._stats[name]
            while rq and rq[0][0] <= key:
                _, ts, index, _ = rq.popleft()
                st.missing += 1
                self._unpaired(name, ts, index, "recorded", "replayed")
            while pq and pq[0][0] <= key:
                _, ts, _ = pq.popleft()
                st.extra += 1
                self._unpaired(name, ts, math.inf, "replayed", "recorded")

    def idle(self) -> bool:
        """True when no frame waits for its counterpart."""
        return not any(rq or pq for rq, pq in self._queues.values())

    def matched(self, name: str, n: int) -> None:
        """*n* frames of *name* recorded and replayed, paired and equal (compared as arrays)."""
        st = self._stats[name]
        st.recorded += n
        st.replayed += n

    def drop(self, key: int) -> None:
        """Forget the unpaired frames with *key* (a period cut short by the end of the log)."""
        for rq, pq in self._queues.values():
            for q in (rq, pq):
                kept = [e for e in q if e[0] != key]
                q.clear()
                q.extend(kept)

    def _pair(self, name: str, rq: deque, pq: deque) -> None:
        st = self._stats[name]
        while rq and pq:
            kr, kp = rq[0][0], pq[0][0]
            if kr == kp:
                self._check(name, st, rq.popleft(), pq.popleft())
            elif kr < kp:
                _, ts, index, _ = rq.popleft()
                st.missing += 1
                self._unpaired(name, ts, index, "recorded", "replayed")
            else:
                _, ts, _ = pq.popleft()
                st.extra += 1
                self._unpaired(name, ts, math.inf, "replayed", "recorded")

    def _check(self, name: str, st: _MessageStats, rec, rep) -> None:
        _, ts, index, a = rec
        b = rep[2]
        if a.data == b.data:
            return  # equal payloads: every deviation is 0 (the common case)
        try:
            va = self._decode(a)
        except self._decode_error as exc:
            st.undecodable += 1
            st.bad += 1
            self._candidate(ts, index, name, None, None, None, f"recorded frame undecodable: {exc}")
            return
        vb = self._decode(b)
        tol = self._tol
        bitwise = name in tol.bitwise
        worst = None
        maxdev = st.maxdev
        for s in st.signals:
            d = abs(va[s] - vb[s])
            if d > maxdev[s]:
                maxdev[s] = d
            if bitwise or s == "CRC":
                continue
            if worst is None and d > tol.of(name, s) + 1e-9:
                worst = s
        if bitwise:
            diff = [s for s in st.signals if va[s] != vb[s] and s != "CRC"]
            worst = diff[0] if diff else "CRC"
        if worst is not None:
            st.bad += 1
            self._candidate(ts, index, name, worst, va[worst], vb[worst],
                            "payload differs" if bitwise else "outside tolerance")

    def _unpaired(self, name: str, ts: float, index: float, side: str, other: str) -> None:
        self._candidate(ts, index, name, None, None, None,
                        f"a {side} frame without a {other} counterpart")

    def _candidate(self, ts: float, index: float, message: str, signal: str | None,
                   a: float | None, b: float | None, detail: str) -> None:
        # earliest in log time; on a tie the recorded frame's place in the log
        if (ts, index) < self._first_key:
            self._first_key = (ts, index)
            self._first = {"t": round(ts - self._epoch, 9), "log_time": ts, "message": message,
                           "signal": signal, "recorded": a, "replayed": b, "detail": detail}

    def result(self) -> dict[str, Any]:
        """The comparison as reported.

        Returns
        -------
        dict
            ``compared`` (bool), ``ok`` (bool), ``messages`` (per message:
            ``recorded``, ``replayed``, ``out_of_tolerance``,
            ``unmatched_recorded``, ``unmatched_replayed``,
            ``undecodable_recorded``, ``max_deviation`` by signal, ``ok``),
            ``tolerance`` (in force, per message), ``first_divergence``
            (None or ``t``, ``log_time``, ``message``, ``signal``,
            ``recorded``, ``replayed``, ``detail``).
        """
        self.complete(math.inf)
        compared = any(st.recorded for st in self._stats.values())
        messages: dict[str, Any] = {}
        for name, st in self._stats.items():
            if not compared:
                messages[name] = {"recorded": 0, "replayed": st.replayed}
                continue
            messages[name] = {
                "recorded": st.recorded, "replayed": st.replayed, "out_of_tolerance": st.bad,
                "unmatched_recorded": st.missing, "unmatched_replayed": st.extra,
                "undecodable_recorded": st.undecodable, "max_deviation": dict(st.maxdev),
                "ok": not st.missing and not st.extra and not st.bad,
            }
        ok = not compared or all(m["ok"] for m in messages.values())
        return {"compared": compared, "ok": ok, "tolerance": self._tol.describe(self._names),
                "messages": messages, "first_divergence": self._first if compared else None}


def compare(run: ReplayRun, contract, tol: Tolerances, epoch: float) -> dict[str, Any]:
    """:class:`Comparator` over a run made with the default sink (see :meth:`Comparator.result`)."""
    cmp_ = Comparator(contract, tol, epoch)
    for index, msg, key in run.recorded:
        cmp_.recorded(index, msg, key)
    for ts, msg, key in run.outputs:
        cmp_.replayed(ts, msg, key)
    if run.tail_cut:
        cmp_.drop(run.tail_key)
    return cmp_.result()


class _Tee:
    """Sink of a CLI replay: the comparison and the replay.log writer."""

    def __init__(self, comparator: Comparator | None, writer, channel) -> None:
        import can

        self._message = can.Message
        self.comparator = comparator
        self.writer = writer
        self.channel = channel

    def recorded(self, index: int, msg, key: int) -> None:
        if self.comparator is not None:
            self.comparator.recorded(index, msg, key)

    def replayed(self, ts: float, f, key: int) -> None:
        if self.comparator is not None:
            self.comparator.replayed(ts, f, key)
        if self.writer is not None:
            self.writer.on_message_received(self._message(
                timestamp=ts, arbitration_id=f.arbitration_id, is_extended_id=f.is_extended_id,
                dlc=f.dlc, data=f.data, channel=self.channel, is_rx=False))

    def complete(self, key: float) -> None:
        if self.comparator is not None:
            self.comparator.complete(key)

    def drop(self, key: int) -> None:
        if self.comparator is not None:
            self.comparator.drop(key)


# --------------------------------------------------------------------------- CLI


def add_arguments(parser) -> None:
    """Register the ``replay`` options."""
    parser.add_argument("log", nargs="+",
                        help="recorded CAN log (.log candump, .asc, .blf, .trc, .csv, .db, .mf4; .gz ok); "
                             "several logs or a folder replay as a corpus, one Dask task per log "
                             "(controller/replay_corpus.py)")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=2,
                       help="corpus: worker processes of the local Dask cluster (default 2)")
    where.add_argument("--scheduler", default=None,
                       help="corpus: address of an existing Dask scheduler (tcp://HOST:8786)")
    parser.add_argument("--preset", default="default",
                        help="ECU preset name (controller/presets) or TOML file (default: default)")
    parser.add_argument("--dbc", default=None,
                        help="the foreign drive's DBC (with --map; default: the mapping's 'dbc')")
    parser.add_argument("--map", default=None, dest="mapping",
                        help="mapping file (TOML) from the foreign DBC to the ECU's inputs "
                             "(controller/replay_map.py documents it)")
    parser.add_argument("--out", default=None,
                        help="folder for replay.log (the ECU's frames, candump) and replay.json")
    parser.add_argument("--json", default=None, help="also write the JSON result to FILE")
    parser.add_argument("--plot", action="store_true",
                        help="with --out: also draw replay.png when the replay passes (it is "
                             "drawn whenever it fails): recorded and replayed ECU outputs over "
                             "time, the first divergence marked")
    parser.add_argument("--tolerance", action="append", default=[], metavar="SPEC",
                        help="VALUE | MSG=VALUE | MSG.SIGNAL=VALUE | MSG=exact (physical units; "
                             "repeatable; default: DriveCommand, DriveFrame bit for bit, "
                             f"other ECU signals {DEFAULT_TOLERANCE:g})")
    parser.add_argument("--epoch", default="auto",
                        help="log timestamp of t = 0 in seconds, or auto (default; see the "
                             "module docs: 1000 s for bench lockstep logs)")
    parser.add_argument("--stream", action="store_true",
                        help="read and step the log one frame at a time even where the "
                             "columnar replay applies (candump logs with SimSync, no --map); "
                             "the results are the same, the columnar path is faster")
    parser.add_argument("--expect", default=None, metavar="FILE",
                        help="TOML file of [[expect]] requirements on the replay's KPIs "
                        "(controller/replay_expect.py); a failed one exits 1")
    parser.add_argument("--junit", default=None, metavar="FILE",
                        help="with --expect: also write the verdicts as JUnit XML")
    parser.add_argument("--period", type=float, default=None,
                        help="control period Ts (s); default: from the SimSync timestamps, "
                             "the mapping, or 1 ms")


def _infer_period(frames, sync_id: int) -> float | None:
    first = last = None
    for msg in frames:
        if msg.arbitration_id == sync_id and not msg.is_extended_id and len(msg.data) >= 4:
            k = int.from_bytes(bytes(msg.data[:4]), "little")
            if first is None:
                first = (k, msg.timestamp)
            last = (k, msg.timestamp)
    return _period_between(first, last)


def _period_between(first: tuple[int, float] | None,
                    last: tuple[int, float] | None) -> float | None:
    """Ts from two SimSyncs' (period index, timestamp); None unless the index grew."""
    if first is None or last[0] <= first[0]:
        return None
    return round((last[1] - first[1]) / (last[0] - first[0]), 9)


def _epoch(arg: str, ts0: float, has_sync: bool) -> tuple[float, str]:
    if arg != "auto":
        try:
            value = float(arg)
        except ValueError:
            raise ReplayInputError(f"--epoch {arg!r}: seconds or 'auto'") from None
        if not math.isfinite(value):
            raise ReplayInputError(f"--epoch {arg!r}: seconds or 'auto'")
        return value, "given"
    if has_sync and _BENCH_WINDOW[0] <= ts0 < _BENCH_WINDOW[1]:
        return BENCH_LOG_EPOCH, "bench lockstep log"
    return ts0, "first frame"


def _fmt(v: float | None) -> str:
    return "-" if v is None else f"{v:.6g}"


def summary_lines(result: dict[str, Any]) -> list[str]:
    """The few lines a CI log shows."""
    inp = result["input"]
    run = result["run"]
    lines = [f"replay: {inp['file']} ({inp['format']}, {inp['frames']} frames), preset "
             f"{result['preset']}, {run['periods']} periods stepped on {run['stepping']} "
             f"({run['engine']}), "
             f"epoch {run['epoch']:g} s ({run['epoch_source']}), Ts {run['control_period'] * 1e3:g} ms"]
    problems = []
    if inp["skipped_lines"]:
        problems.append(f"{inp['skipped_lines']} unreadable line(s) skipped "
                        f"(first: {inp['bad_lines'][0]})")
    if inp["read_error"]:
        problems.append(f"reading stopped: {inp['read_error']}")
    if inp.get("cut_last_line"):
        problems.append(f"the last line has no line end (the log was cut short?) and is not "
                        f"read: {inp['cut_last_line']}")
    if inp["backwards"]:
        problems.append(f"{inp['backwards']} timestamp(s) going backwards (kept in recorded order)")
    if run["unknown_ids"]:
        problems.append(f"{run['unknown_ids']} frame(s) with identifiers the ECU does not know")
    if run["tail_cut"]:
        problems.append("the log ends inside the ECU's answer to the last SimSync (cut short?); "
                        "that period's unpaired frames are not compared")
    if run["not_stepped"]:
        problems.append(f"{run['not_stepped']} frame(s) after the last SimSync not stepped")
    lines += [f"replay: warning: {p}" for p in problems]
    if result.get("mapping"):
        m = result["mapping"]
        lines.append(f"replay: mapping {m['file']}: {m['translated']} foreign frames translated, "
                     f"{m['unmapped']} unmapped, {m['undecodable']} undecodable, "
                     f"{m['clamped']} value(s) clamped to the project DBC's range")
    cmp_ = result["comparison"]
    if cmp_["compared"]:
        parts = []
        for name, m in cmp_["messages"].items():
            if m["ok"]:
                how = "bit-exact" if cmp_["tolerance"][name] == "bit-exact" else "within tolerance"
                parts.append(f"{name} {m['recorded']} {how}")
                continue
            text = f"{name} {m['recorded']} recorded/{m['replayed']} replayed"
            if m["out_of_tolerance"]:
                text += f", {m['out_of_tolerance']} differ"
            unmatched = m["unmatched_recorded"] + m["unmatched_replayed"]
            if unmatched:
                text += f", {unmatched} unpaired"
            parts.append(text)
        lines.append("replay: " + "; ".join(parts))
        fd = cmp_["first_divergence"]
        if fd is not None:
            where = f"{fd['message']}.{fd['signal']}" if fd["signal"] else fd["message"]
            lines.append(f"replay: first divergence at t = {fd['t']:.6f} s (log {fd['log_time']:.6f}): "
                         f"{where} recorded {_fmt(fd['recorded'])} replayed {_fmt(fd['replayed'])} "
                         f"({fd['detail']})")
    else:
        lines.append("replay: the log holds no frames of this ECU; nothing compared")
    rtf = run["real_time_factor"]
    ver = result.get("verdicts")
    req = (f", {ver['failed']} of {ver['total']} requirements failed"
           if ver and not ver["passed"] else "")
    lines.append(f"replay: {result['status'].upper()}{req} (exit {result['exit_status']}); "
                 f"{run['simulated_time']:.3f} s of traffic replayed in {run['wall_time']:.2f} s"
                 + (f" ({rtf:.0f}x real time)" if rtf else "")
                 + f" after {run['startup_time']:.2f} s start-up")
    return lines


def run_replay(args) -> dict[str, Any]:
    """Do the replay described by the parsed *args*; the result as :func:`main` reports it.

    Raises
    ------
    ReplayInputError
        Anything that makes the input unusable (exit status 2).
    """
    from controller.preset import PresetError, load_preset
    from dbc import load_contract

    if isinstance(args.log, list):  # the command line's one log (several are a corpus)
        if len(args.log) != 1:
            raise ReplayInputError("run_replay replays one log; a corpus goes through main")
        args = argparse.Namespace(**{**vars(args), "log": args.log[0]})
    wall0 = time.perf_counter()
    try:
        preset = load_preset(args.preset)
    except PresetError as exc:
        raise ReplayInputError(str(exc)) from None
    contract = load_contract()
    tol = parse_tolerances(args.tolerance, contract)
    translator = None
    mapping_info = None
    mapping = None
    if args.dbc and not args.mapping:
        raise ReplayInputError("--dbc needs --map (the mapping says which signals carry what)")
    if args.mapping:
        import cantools

        from controller.replay_map import MappingError, Translator, load_mapping

        try:
            mapping = load_mapping(args.mapping)
            if "position" not in mapping.roles and preset.foc.angle_source == "encoder_position":
                raise MappingError(
                    f"{Path(args.mapping).name} maps no [feedback.position], but preset "
                    f"{preset.name!r} takes the frame angle from the encoder position "
                    "([foc] angle_source); map the rotor angle, or use a preset whose frame "
                    "angle integrates the speed (e.g. --preset designed)")
            dbc_path = Path(args.dbc) if args.dbc else mapping.dbc
            if dbc_path is None:
                raise MappingError(f"{Path(args.mapping).name}: no 'dbc' key and no --dbc given")
            try:
                foreign = cantools.database.load_file(str(dbc_path))
            except Exception as exc:  # cantools: OSError, ParseError, UnsupportedDatabaseFormatError
                raise MappingError(f"cannot load DBC {dbc_path}: {exc}") from None
            d = preset.defaults
            translator = Translator(mapping, foreign, contract, {
                "speed_ref": d.speed_ref, "flux_ref": d.flux_ref, "enable": float(d.enable),
                "controller_mode": float(["FTC", "FORCE_K1", "FORCE_K2"].index(d.controller_mode)),
                "fdi_enable": float(d.fdi_enable)})
        except MappingError as exc:
            raise ReplayInputError(str(exc)) from None
    columnar_possible = (translator is None and not getattr(args, "stream", False)
                         and _suffixes(Path(args.log))[0] == ".log")
    if columnar_possible:
        from controller import frame_table

        frame_table.warm_up()  # numba: load (or compile) the scanner before the clock starts
    from controller import core as core_mod

    if core_mod.DEFAULT_LAW == "kernel":
        # the same for the control law: a core built makes its kernel ready
        # (compiling it takes 10-30 s on a cold cache, which is start-up, not replay)
        _core(preset, contract, 1e-3)
    # The start-up's objects (modules, preset, DBC) live as long as the
    # process: out of the cyclic collector's way, its first full pass does
    # not fall into the replay (it cost about as much as the whole ECU there).
    # The first replay of a process does not collect before: that took 50 ms
    # of a 1 s start-up, to free what the imports left behind (a few cycles,
    # kept now, frozen with the rest). A later one (a corpus worker's next
    # log) collects first, so no replay's garbage is frozen for good.
    if gc.get_freeze_count():
        gc.collect()
    gc.freeze()
    replay0 = time.perf_counter()  # start-up (imports, preset, contract) is timed apart
    startup = replay0 - wall0
    columnar = None
    if columnar_possible:
        columnar = _replay_columnar(args, preset, contract, tol)
    if columnar is not None:
        log, run, core, comparison, epoch, epoch_source, Ts, ts_source = columnar
        return _result(args, preset, log, run, core, comparison, None, epoch, epoch_source, Ts,
                       ts_source, startup, replay0)
    log, stream = open_log(args.log)
    # The time base, the control period and the stepping are decided from
    # the head of the log; the rest is streamed through the core.
    head = list(itertools.islice(stream, _HEAD_FRAMES))
    sync_id = contract.frame_id("SimSync")
    has_sync = translator is None and any(
        m.arbitration_id == sync_id and not m.is_extended_id for m in head)
    epoch, epoch_source = _epoch(args.epoch, head[0].timestamp, has_sync)
    Ts, ts_source = _period_choice(args, has_sync and _infer_period(head, sync_id), mapping)
    if translator is None:
        problem = _old_wire_problem(Path(args.log).name, contract, (
            (m.arbitration_id, m.is_extended_id, bytes(m.data)) for m in head))
        if problem:
            raise ReplayInputError(problem)
    core = _core(preset, contract, Ts, has_sync)
    comparator = Comparator(contract, tol, epoch) if translator is None else None
    import can

    writer = _out_file(args, lambda path: can.Logger(str(path)))
    channel = head[0].channel if head[0].channel is not None else "replay"
    shown = _shown(Path(args.log), getattr(args, "progress", True))
    try:
        run = step_log(core, contract, _counting(itertools.chain(head, stream), shown), epoch, Ts,
                       translator.translate if translator is not None else None,
                       has_sync=has_sync, sink=_Tee(comparator, writer, channel))
        shown(shown.done, shown.done)
    finally:
        shown.close()
        if writer is not None:
            writer.stop()
    if translator is not None and translator.translated == 0:
        wanted = sorted({r.message for r in mapping.roles.values() if r.message})
        raise ReplayInputError(f"{Path(args.log).name}: none of its {log.count} frames is a "
                               f"message the mapping names ({', '.join(wanted)})")
    if translator is None and run.inputs == 0 and not run.n_recorded:
        raise _nothing_for_the_ecu(Path(args.log).name, log.count, contract)
    comparison = comparator.result() if comparator is not None else {
        "compared": False, "ok": True, "tolerance": tol.describe(contract.sent_by("ECU")),
        "messages": {}, "first_divergence": None}
    if translator is not None:
        mapping_info = {"file": Path(args.mapping).name, "translated": translator.translated,
                        "unmapped": translator.unmapped, "undecodable": translator.undecodable,
                        "clamped": translator.clamped}
    return _result(args, preset, log, run, core, comparison, mapping_info, epoch, epoch_source,
                   Ts, ts_source, startup, replay0)


#: seconds of replay before its progress shows (a short log's replay stays silent)
PROGRESS_DELAY = 2.0


class _shown:
    """The frames of one log replayed, on stderr once the replay is long (:mod:`dbc.progress`).

    A plain candump ``.log``'s lines (its frames) are counted only once the
    delay has passed, for the bar's total: a short replay pays nothing.
    """

    def __init__(self, path: Path, enabled: bool = True) -> None:
        from dbc.progress import Progress

        self.path = path
        self.bar = Progress(f"replay: {path.name}", None, "frames", enabled=enabled,
                            delay=PROGRESS_DELAY)
        self.counted = False
        self.t0 = time.monotonic()

    @property
    def done(self) -> int:
        return self.bar.done

    def __call__(self, done: int, total: int | None = None) -> None:
        if (total is None and not self.counted and self.path.suffix == ".log"
                and time.monotonic() - self.t0 >= PROGRESS_DELAY):
            self.counted = True
            from dbc.progress import line_count

            total = line_count(self.path)
        self.bar.update(done, total)

    def close(self) -> None:
        self.bar.close()


def _counting(frames, shown: _shown, every: int = 2000):
    """*frames* as they are, telling *shown* every *every* frames."""
    n = 0
    for msg in frames:
        n += 1
        if n % every == 0:
            shown(n)
        yield msg
    shown(n)


def _nothing_for_the_ecu(name: str, count: int, contract) -> ReplayInputError:
    return ReplayInputError(
        f"{name}: none of its {count} frames is one the ECU receives or sends "
        f"({', '.join(f'{n} 0x{contract.frame_id(n):X}' for n in ECU_INPUTS)}, ...); "
        "traffic of another drive needs --map and its DBC")


def _out_file(args, opener):
    """*opener* (a path -> writer) on ``--out``/replay.log, the folder made first; None without --out."""
    if not args.out:
        return None
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        return opener(out / "replay.log")
    except (OSError, ValueError) as exc:
        raise ReplayInputError(f"cannot write {out / 'replay.log'}: "
                               f"{getattr(exc, 'strerror', None) or exc}") from None


def _period_choice(args, inferred: float | None, mapping) -> tuple[float, str]:
    """The control period and where it came from: ``--period``, SimSync, the mapping, 1 ms."""
    if args.period is not None:
        if not args.period > 0.0:
            raise ReplayInputError(f"--period must be > 0, got {args.period}")
        return args.period, "given"
    if inferred:
        return inferred, "SimSync"
    if mapping is not None and mapping.control_period:
        return mapping.control_period, "mapping"
    return 1e-3, "default"


#: CRC-valid EncoderFeedback frames in a log's head, all with Freshness 0, that mark a log
#: recorded before the feedback carried its period index (a new log has every
#: value 0..15 in 16 consecutive frames)
_OLD_WIRE_FRAMES = 16


def _old_wire_problem(name: str, contract, frames) -> str | None:
    """Why a log from before the feedback's freshness field cannot be replayed; None if it can.

    *frames* are ``(arbitration_id, is_extended_id, data)`` of the log's head.
    Such a log (the plant wrote bits 12..15 of its feedback as 0, and its
    BenchSetpoint had no E2E protection) would be refused frame by frame:
    every feedback frame stale and every set-point a CRC error, and the
    replay would compare a safe state with a run. So it is refused whole,
    in one line (docs/safety.md, "Logs recorded before").
    """
    from dbc.e2e import check_p01_crc

    fid = contract.frame_id("EncoderFeedback")
    data_id = contract.data_id("EncoderFeedback")
    length = contract.message("EncoderFeedback").length
    seen = 0
    for arbitration_id, extended, data in frames:
        if arbitration_id != fid or extended or len(data) != length:
            continue
        if not check_p01_crc(data, data_id):
            continue
        if data[1] >> 4:
            return None
        seen += 1
        if seen >= _OLD_WIRE_FRAMES:
            return (f"{name}: recorded with the wire contract before the feedback carried its "
                    f"period index (EncoderFeedback_Freshness is 0 in its first {seen} frames; "
                    f"BenchSetpoint had no E2E protection then), so this ECU would refuse its "
                    f"frames: record the log again with this version")
    return None


def _core(preset, contract, Ts: float, has_sync: bool = True):
    """The core of a replay: a SimSync log is lockstep (exact freshness), any other realtime."""
    from controller.core import EcuCore
    from dbc import DbcError

    try:
        return EcuCore(preset, contract, Ts, freshness_window=(
            0 if has_sync else preset.safety.freshness_window_periods))
    except (ValueError, DbcError) as exc:
        raise ReplayInputError(f"cannot build the ECU core: {exc}") from None


def _replay_columnar(args, preset, contract, tol: Tolerances):
    """The columnar replay (:mod:`controller.replay_columns`) of a candump log with SimSync.

    Returns what :func:`_result` needs, or None when the log is not one
    for it (another format, no SimSync in its head, a frame the table
    cannot hold): then the frame-by-frame replay reads it from the start.
    """
    from controller import frame_table

    path = Path(args.log)
    suffix, _ = _suffixes(path)
    if suffix != ".log" or not path.is_file():
        return None
    log = LogRead(format="candump")
    run = ReplayRun(stepping="simsync", engine="columnar")
    t0 = time.perf_counter()
    reader = _TableChunks(path, log)
    parts = iter(reader)
    out_file = None
    try:
        head: list = []
        for part in parts:
            head.append(part)
            if log.count >= _HEAD_FRAMES:
                break
        if not log.count:
            raise log.nothing_read(path.name)
        started = _columnar_start(args, preset, contract, tol,
                                  frame_table.FrameTable.concat([t for t, _ in head]),
                                  run, reader.channel)
        if started is None:
            return None
        stepper, core, comparator, epoch, epoch_source, Ts, ts_source = started
        out_file = stepper.out
        shown = _shown(path, getattr(args, "progress", True))
        try:
            for table, index in itertools.chain(head, parts):
                stepper.feed(table, index, final=False)
                shown(int(index[-1]) + 1 if len(index) else log.count)
            stepper.feed(frame_table.FrameTable.empty(), np.zeros(0, np.int64), final=True)
            shown(log.count, log.count)
        finally:
            shown.close()
    except frame_table.NotTabular:
        return None
    finally:
        if out_file is not None:
            out_file.close()
    run.wall = time.perf_counter() - t0
    if run.inputs == 0 and not run.n_recorded:
        raise _nothing_for_the_ecu(path.name, log.count, contract)
    return log, run, core, comparator.result(), epoch, epoch_source, Ts, ts_source


class _TableChunks:
    """A candump log as (FrameTable, frame numbers) chunks, filling a :class:`LogRead`.

    A read error (a truncated ``.gz``) raises ``NotTabular``, so that the
    frame-by-frame replay reads the file and reports what it could read.
    """

    def __init__(self, path: Path, log: LogRead) -> None:
        self.path = path
        self.log = log
        self.channel = None

    def __iter__(self):
        from controller import frame_table

        log = self.log
        lines = 0
        last_ts = -math.inf
        try:
            for chunk in frame_table.iter_candump_chunks(self.path):
                if not chunk.endswith((b"\n", b"\r")):
                    # the file's last line, without its line end: cut (see LogRead.cut);
                    # a lone CR ends a line for python's text mode, so it does here
                    cut = chunk.rfind(b"\n") + 1
                    tail = chunk[cut:].decode("utf-8", errors="replace")
                    chunk = chunk[:cut]
                    if tail.strip():
                        log.cut(lines + chunk.count(b"\n") + 1, tail)
                table, _, refused, n_lines = frame_table.scan_candump(chunk, lines)
                if self.channel is None and len(table):
                    self.channel = frame_table.first_channel(chunk)
                lines += n_lines
                for number, text in refused:
                    log.refused(number, text)
                if not len(table):
                    continue
                ts = table.timestamp
                log.backwards += int(np.count_nonzero(ts[1:] < ts[:-1])) + int(ts[0] < last_ts)
                last_ts = float(ts[-1])
                first = log.count
                log.count += len(table)
                yield table, np.arange(first, log.count)
        except (OSError, EOFError) as exc:  # a truncated or damaged .gz
            # how much of a damaged stream is readable depends on how it is
            # read: the frame-by-frame reader's answer is the reference
            raise frame_table.NotTabular(f"read error: {exc}") from None


def _columnar_start(args, preset, contract, tol, head, run, channel):
    """Decide time base and period from the head; None when the log has no SimSync there."""
    from controller.replay_columns import ColumnarStepper

    sync_id = contract.frame_id("SimSync")
    std = ~head.is_extended
    is_sync = std & (head.arbitration_id == sync_id)
    if not is_sync[:_HEAD_FRAMES].any():
        return None
    epoch, epoch_source = _epoch(args.epoch, float(head.timestamp[0]), True)
    # SimSync data frames with their period index (as _infer_period reads them)
    data_frame = ~head.is_remote & ~head.is_error
    rows = np.flatnonzero((is_sync & data_frame & (head.dlc >= 4))[:_HEAD_FRAMES])
    ends = [(int.from_bytes(head.data[r, :4].tobytes(), "little"), float(head.timestamp[r]))
            for r in rows[[0, -1]]] if len(rows) else [None, None]
    Ts, ts_source = _period_choice(args, _period_between(*ends), None)
    problem = _old_wire_problem(Path(args.log).name, contract, (
        (int(head.arbitration_id[r]), bool(head.is_extended[r]),
         head.data[r, :int(head.dlc[r])].tobytes()) for r in range(min(len(head), _HEAD_FRAMES))))
    if problem:
        raise ReplayInputError(problem)
    core = _core(preset, contract, Ts)
    comparator = Comparator(contract, tol, epoch)
    out_file = _out_file(args, lambda path: open(path, "w"))
    stepper = ColumnarStepper(core, contract, epoch, run, comparator, out_file,
                              channel if channel is not None else "replay")
    return stepper, core, comparator, epoch, epoch_source, Ts, ts_source


def _result(args, preset, log: LogRead, run: ReplayRun, core, comparison: dict, mapping_info,
            epoch: float, epoch_source: str, Ts: float, ts_source: str, startup: float,
            replay0: float) -> dict[str, Any]:
    """The replay's report (see :func:`main`)."""
    sim = run.periods * Ts
    wall = time.perf_counter() - replay0
    # a log cut in its last line ends inside a period: that period's unpaired
    # frames are not compared, which is what the cut did, not bad input
    if log.damaged or (run.tail_cut and log.cut_last_line is None):
        status, code = "bad-input", EXIT_BAD_INPUT
    elif not comparison["compared"]:
        status, code = "nothing-compared", EXIT_NOTHING_COMPARED
    elif comparison["ok"]:
        status, code = "pass", EXIT_PASS
    else:
        status, code = "fail", EXIT_FAIL
    r = core.rejects
    result = {
        "status": status, "exit_status": code, "preset": preset.name,
        "input": {"file": Path(args.log).name, "format": log.format, "frames": log.count,
                  "skipped_lines": log.skipped_lines, "bad_lines": log.bad_lines,
                  "read_error": log.read_error, "backwards": log.backwards,
                  "cut_last_line": log.cut_last_line},
        "mapping": mapping_info,
        "run": {"stepping": run.stepping, "engine": run.engine, "periods": run.periods,
                "empty_steps": run.empty_steps,
                "hello": run.hello, "tail_cut": run.tail_cut,
                "not_stepped": run.not_stepped, "unknown_ids": run.unknown_ids,
                "epoch": epoch, "epoch_source": epoch_source,
                "control_period": Ts, "control_period_source": ts_source,
                "first_t": round(run.first_t, 9), "last_t": round(run.last_t, 9),
                "simulated_time": sim, "startup_time": startup, "wall_time": wall,
                "real_time_factor": sim / wall if wall > 0 else None,
                "ecu_state": core.state.name, "ecu_fault": core.fault_code.name,
                "ecu_rejects": {k: getattr(r, k) for k in (
                    "wrong_crc", "repeated", "wrong_sequence", "wrong_length", "unknown_id",
                    "out_of_range", "decode_error", "fd_frame", "overflow", "stale")},
                "ecu_plausibility": dict(vars(core.plausibility))},
        "comparison": comparison,
    }
    if args.out:
        result["outputs"] = {"log": "replay.log", "json": "replay.json"}
    return result


def main(args) -> int:
    """Replay, print the summary, write the outputs; 0 pass, 1 fail, 2 bad input, 3 nothing compared.

    With ``--expect FILE`` the file's requirements are checked against the
    result (:mod:`controller.replay_expect`): a failed one makes a passing
    replay exit 1, and the verdicts go into the JSON (``verdicts``) and,
    with ``--junit``, into a JUnit XML file.
    """
    err = sys.stderr
    logs = args.log if isinstance(args.log, list) else [args.log]
    if len(logs) > 1 or Path(logs[0]).is_dir():
        from controller.replay_corpus import corpus_main

        return corpus_main(argparse.Namespace(**{**vars(args), "log": logs}))
    args = argparse.Namespace(**{**vars(args), "log": logs[0]})
    try:
        requirements = _requirements(args)
        result = run_replay(args)
    except ReplayInputError as exc:
        print(f"drive-ecu replay: {exc}", file=err)
        if args.json:
            _dump({"status": "bad-input", "exit_status": EXIT_BAD_INPUT, "error": str(exc)},
                  Path(args.json))
        return EXIT_BAD_INPUT
    verdicts = _check(requirements, result)
    if args.out and (args.plot or result["status"] == "fail"):
        result.setdefault("outputs", {})["plot"] = _plot(args, result)
    text = json.dumps(_finite(result), indent=2, allow_nan=False, default=str)
    targets = ([Path(args.out) / "replay.json"] if args.out else []) + \
              ([Path(args.json)] if args.json else [])
    try:
        for path in targets:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text + "\n")
    except OSError as exc:
        print(f"drive-ecu replay: cannot write {exc.filename}: {exc.strerror}", file=err)
        return 2
    for line in summary_lines(result):
        print(line)
    if verdicts is not None:
        from dbc.verdicts import junit_xml, verdicts_table

        print(verdicts_table(verdicts))
        if args.junit:
            try:
                Path(args.junit).write_text(junit_xml(verdicts, f"replay {Path(args.log).name}"))
            except OSError as exc:
                print(f"drive-ecu replay: cannot write {exc.filename}: {exc.strerror}", file=err)
                return 2
    return result["exit_status"]


def _requirements(args) -> tuple | None:
    """The ``--expect`` file's requirements (None without one), read before the replay."""
    if getattr(args, "junit", None) and not getattr(args, "expect", None):
        raise ReplayInputError("--junit needs --expect (the requirements to report)")
    if not getattr(args, "expect", None):
        return None
    from controller.replay_expect import ExpectFileError, load_expect

    try:
        return load_expect(args.expect)
    except ExpectFileError as exc:
        raise ReplayInputError(str(exc)) from None


def _check(requirements: tuple | None, result: dict[str, Any]) -> list | None:
    """Evaluate the requirements on *result*; a failed one turns exit 0 or 3 into 1 (2 stays)."""
    if requirements is None:
        return None
    from controller.replay_expect import REPLAY_KPIS
    from dbc.verdicts import evaluate, verdicts_to_json

    verdicts = evaluate(requirements, REPLAY_KPIS, result, {})
    result["verdicts"] = verdicts_to_json(verdicts)
    if not result["verdicts"]["passed"] and result["exit_status"] in (EXIT_PASS,
                                                                      EXIT_NOTHING_COMPARED):
        result["exit_status"] = EXIT_FAIL
    return verdicts


def _plot(args, result: dict) -> str | None:
    """Draw replay.png into --out; its name, or None (with a warning) if it cannot be drawn."""
    from controller.replay_plot import write_replay_plot
    from dbc import load_contract

    out = Path(args.out)
    try:
        write_replay_plot(out / "replay.png", Path(args.log), out / "replay.log", load_contract(),
                          result["run"]["epoch"], result["comparison"]["first_divergence"])
    except Exception as exc:  # a plot must not cost the report (odd log, no display libs)
        print(f"drive-ecu replay: warning: no replay.png: {type(exc).__name__}: {exc}",
              file=sys.stderr)
        return None
    return "replay.png"


def _finite(value: Any) -> Any:
    """*value* with NaN and infinities as None: strict JSON has neither."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    return value


def _dump(obj: dict, path: Path) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(obj, indent=2) + "\n")
    except OSError:
        pass  # the message on stderr already says what went wrong
