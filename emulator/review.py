"""``drive-emulator review``: turn a recorded CAN log into a Rerun recording.

Any log python-can reads (candump ``.log``, ``.asc``, ``.blf``, ``.trc``,
``.csv``, ``.db``, ``.mf4`` with asammdf; gzipped too, but ``.db``) is decoded with the wire contract (``dbc/``):
every signal becomes a time series at ``<Message>/<Signal>`` on its frame
timestamps, in the DBC's units; the signals the bench also logs live are
mapped onto the bench's entity paths too (see :data:`WIRE_TO_TRACE`), so the
default layout of a live run (``emulator.rerun_log.default_blueprint``) shows
the log as it would show the bench. E2E failures (CRC, counter, length,
range) and undecodable frames are text events at ``events``, with the alarm,
switch and safe-state events that ``EcuStatus`` shows, and their running
count is the series ``e2e/errors``. The E2E check follows the ECU: a cycle
without a usable frame (a gap in the log, or a rejected frame) widens the
counter jump accepted next, so one lost frame is OK_SOME_LOST.

The whole log is read and decoded before anything is written, so a bad line
stops the command with one message and no half-written recording.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

#: (message, signal) on the wire -> trace column of the live bench logging
WIRE_TO_TRACE = {
    ("BenchSetpoint", "SpeedRef"): "speed_ref",
    ("EncoderFeedback", "Speed"): "speed_meas",
    ("DriveFrame", "TorqueRef"): "torque_ref",
    ("DriveCommand", "IsdRef"): "isd_ref",
    ("DriveCommand", "IsqRef"): "isq_ref",
    ("EcuFdi", "Residual"): "residual",
    ("EcuFdi", "ResidualLevel"): "residual_level",
    ("EcuFdi", "Threshold"): "threshold",
    ("EcuStatus", "Alarm"): "alarm",
    ("EcuStatus", "ActiveController"): "active_controller",
    ("EcuStatus", "State"): "state",
}

#: frames between two progress updates (dbc.progress shows a line at most every few seconds)
PROGRESS_EVERY = 2000

#: seconds of reading before progress is shown (a short log's review stays silent)
PROGRESS_DELAY = 2.0

#: most text events written (a log full of bad frames stays reviewable)
MAX_EVENTS = 20000

#: most periods without data counted between two frames (the counter range)
MAX_WIDEN = 14

#: timestamps above this are wall-clock epochs (s): shown relative to the first frame
EPOCH_THRESHOLD = 1e6


class ReviewError(Exception):
    """Bad input to the review: one line for the user, exit status 2."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the ``review`` options."""
    parser.add_argument("log", type=Path, help="CAN log (.log candump, .asc, .blf, .trc, .csv, .db, .mf4; .gz ok)")
    parser.add_argument("--dbc", type=Path, default=None, help="DBC file (default: the shipped dbc/drive.dbc)")
    parser.add_argument("--out", type=Path, default=None, help="output .rrd (default: LOG with suffix .rrd)")
    parser.add_argument("--spawn", action="store_true", help="also open a Rerun viewer on the recording")
    parser.add_argument("--recording-id", default=None, help="Rerun recording id (default: the log's file name)")
    parser.add_argument("--max-delta-counter", type=int, default=1,
                        help="largest alive-counter jump accepted by the E2E check (default 1)")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")


@dataclass
class _Series:
    """Columns of one message being collected."""

    t: list[float] = field(default_factory=list)
    values: dict[str, list[float]] = field(default_factory=dict)
    rows: int = 0

    def add(self, t: float, values: dict[str, float]) -> None:
        i = self.rows
        self.t.append(t)
        for name, v in values.items():
            col = self.values.get(name)
            if col is None:
                # a signal first seen late (it was absent from earlier frames)
                col = self.values[name] = [np.nan] * i
            col.append(v)
        self.rows = n = i + 1
        if len(values) != len(self.values):
            # a frame without some signal: NaN keeps the columns aligned
            for col in self.values.values():
                if len(col) < n:
                    col.append(np.nan)


@dataclass
class Decoded:
    """A decoded log, ready to be sent.

    Attributes
    ----------
    series : dict[str, _Series]
        Message name -> timestamps (s) and signal values (DBC units).
    events : list[tuple[float, str, str]]
        (t s, level, text) of E2E failures and undecodable frames.
    error_t : list[float]
        Timestamps of all rejected frames (s), for the running count.
    counts : dict[str, int]
        Frames per FrameStatus value.
    frames : int
        Frames read.
    t0 : float
        Offset subtracted from the timestamps, s (0 unless they are epochs).
    dropped_events : int
        Events not written beyond :data:`MAX_EVENTS`.
    """

    series: dict[str, _Series] = field(default_factory=dict)
    events: list[tuple[float, str, str]] = field(default_factory=list)
    error_t: list[float] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)
    frames: int = 0
    t0: float = 0.0
    dropped_events: int = 0


def _reader(path: Path) -> Any:
    import can

    from dbc.logformats import readable_problem

    if not path.is_file():
        raise ReviewError(f"no such log file: {path}")

    problem = readable_problem(path)  # unknown or write-only format, .mf4 without asammdf
    if problem is not None:
        raise ReviewError(problem)
    try:
        return can.LogReader(path)
    except Exception as exc:  # noqa: BLE001 - every reader fails its own way
        raise ReviewError(f"cannot open {path.name}: {type(exc).__name__}: {exc}") from None


def decode_log(path: Path, contract: Any, max_delta_counter: int = 1, progress: bool = True) -> Decoded:
    """Read and E2E-check every frame of a log.

    Parameters
    ----------
    path : Path
        The CAN log.
    contract : dbc.WireContract
        The wire contract that decodes and checks the frames.
    max_delta_counter : int
        Largest alive-counter jump accepted.
    progress : bool
        Show the frames read on stderr (:mod:`dbc.progress`: a bar on a
        terminal, a line every few seconds otherwise) once reading takes
        longer than :data:`PROGRESS_DELAY`; a candump ``.log``'s lines are
        counted first, so that the bar has a total.

    Returns
    -------
    Decoded

    Raises
    ------
    ReviewError
        Missing file, unknown format, or a line the reader cannot parse.
    """
    from dbc import FrameStatus

    reader = _reader(path)
    rx = contract.receiver(max_delta_counter=max_delta_counter)
    out = Decoded()
    unknown_seen: set[int] = set()
    ok = {FrameStatus.OK.value, FrameStatus.OK_SOME_LOST.value}
    widen_after = {FrameStatus.WRONG_CRC, FrameStatus.WRONG_LENGTH, FrameStatus.DECODE_ERROR}
    # cycle time of each E2E-protected message, s
    cycles = {
        n: contract.cycle_time(n)
        for n in contract.message_names
        if contract.is_protected(n) and contract.cycle_time(n)
    }
    last_t: dict[str, float] = {}
    from dbc.progress import Progress

    shown = Progress(f"review: {path.name}", _line_count(path), "frames", enabled=progress,
                     delay=PROGRESS_DELAY)
    it = iter(reader)
    try:
        while True:
            try:
                msg = next(it)
            except StopIteration:
                shown.update(out.frames, out.frames)  # all read: the count is the total
                break
            except Exception as exc:  # noqa: BLE001 - a reader's parse error is the user's input
                raise ReviewError(
                    f"{path.name}: cannot read the frame after frame {out.frames}: {type(exc).__name__}: {exc}"
                ) from None
            if out.frames == 0 and msg.timestamp > EPOCH_THRESHOLD:
                out.t0 = float(msg.timestamp)
            out.frames += 1
            name = rx.name_of_msg(msg)
            if name in cycles:
                # as the ECU does: every period without a usable frame widens
                # the counter jump the next frame may make (AUTOSAR
                # MaxDeltaCounter), so a lost frame is OK_SOME_LOST, not a
                # WRONG_SEQUENCE; a period is a whole cycle without any frame
                last = last_t.get(name)
                if last is not None:
                    missed = int(round((msg.timestamp - last) / cycles[name])) - 1
                    for _ in range(min(max(missed, 0), MAX_WIDEN)):
                        rx.no_new_data(name, float(msg.timestamp))
                last_t[name] = float(msg.timestamp)
            res = rx.check(msg)
            if name in cycles and res.status in widen_after:
                rx.no_new_data(name, float(msg.timestamp))  # this period had no usable frame
            status = res.status.value
            out.counts[status] = out.counts.get(status, 0) + 1
            t = float(msg.timestamp) - out.t0
            if out.frames % PROGRESS_EVERY == 0:
                shown.update(out.frames)
            if res.values:
                # OUT_OF_RANGE frames carry values too: they are what was on the wire
                out.series.setdefault(res.name, _Series()).add(t, res.values)
            if status in ok:
                continue
            if status == FrameStatus.UNKNOWN_ID.value:
                # other traffic on the bus: one event per identifier, not per frame
                if msg.arbitration_id in unknown_seen:
                    continue
                unknown_seen.add(msg.arbitration_id)
                level = "INFO"
            else:
                out.error_t.append(t)
                level = "WARN"
            if len(out.events) < MAX_EVENTS:
                out.events.append((t, level, f"{res.name or f'0x{msg.arbitration_id:X}'}: {status} {res.detail}".strip()))
            else:
                out.dropped_events += 1
    finally:
        stop = getattr(reader, "stop", None)
        if stop is not None:
            stop()
        shown.close()
    return out


def _line_count(path: Path) -> int | None:
    """Lines of a plain candump ``.log`` (one frame a line: the frames to read), else None.

    Other formats (binary, compressed) have no cheap count and show the
    frames read only.
    """
    from dbc.progress import line_count

    if path.suffix.lower() != ".log" or not path.is_file():
        return None
    return line_count(path)


def write_recording(decoded: Decoded, out: Path, recording_id: str, spawn: bool = False) -> int:
    """Send a decoded log to an ``.rrd`` file (and a viewer), batched per entity.

    Parameters
    ----------
    decoded : Decoded
        From :func:`decode_log`.
    out : Path
        The ``.rrd`` file.
    recording_id : str
        Rerun recording id.
    spawn : bool
        Also stream to a spawned viewer.

    Returns
    -------
    int
        Scalar rows sent.
    """
    import rerun as rr

    from emulator.rerun_log import APPLICATION_ID, EVENTS_ENTITY, default_blueprint, entity_for, trace_events

    blueprint = default_blueprint(extra_origins=sorted(decoded.series) + ["e2e"])
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id)
    out.parent.mkdir(parents=True, exist_ok=True)
    if spawn:
        rr.spawn(connect=False)
        rec.set_sinks(rr.FileSink(str(out)), rr.GrpcSink(), default_blueprint=blueprint)
    else:
        rec.save(out, default_blueprint=blueprint)
    rows = 0

    def send(path: str, t: np.ndarray, values: np.ndarray, label: str) -> int:
        ok = np.isfinite(values)
        if not ok.any():
            return 0
        rec.log(path, rr.SeriesLines(names=label), static=True)
        rec.send_columns(path, indexes=[rr.TimeColumn("t", duration=t[ok])],
                         columns=rr.Scalars.columns(scalars=values[ok]))
        return int(ok.sum())

    for msg_name, s in decoded.series.items():
        t = np.asarray(s.t, dtype=np.float64)
        for sig, vals in s.values.items():
            v = np.asarray(vals, dtype=np.float64)
            rows += send(f"{msg_name}/{sig}", t, v, sig)
            column = WIRE_TO_TRACE.get((msg_name, sig))
            if column is not None:
                ent = entity_for(column)
                rows += send(ent.path, t, v * ent.scale, ent.label)
    if decoded.error_t:
        et = np.asarray(decoded.error_t, dtype=np.float64)
        rows += send("e2e/errors", et, np.arange(1, len(et) + 1, dtype=np.float64), "rejected frames (running count)")
    evs = list(decoded.events)
    status = decoded.series.get("EcuStatus")
    if status is not None:
        # the same alarm / switch / safe-state events a live run logs
        cols = {"t": np.asarray(status.t)}
        for sig, col in (("Alarm", "alarm"), ("ActiveController", "active_controller"), ("State", "state")):
            if sig in status.values:
                cols[col] = np.asarray(status.values[sig], dtype=np.float64)
        evs += [(t, level, f"[ecu] {text}") for t, text, level in trace_events(cols)]
    if evs:
        evs.sort()
        rec.send_columns(
            EVENTS_ENTITY,
            indexes=[rr.TimeColumn("t", duration=[e[0] for e in evs])],
            columns=rr.TextLog.columns(text=[e[2] for e in evs], level=[e[1] for e in evs]),
        )
    rec.flush()
    rec.disconnect()
    return rows


def main(args: argparse.Namespace) -> int:
    """Run ``drive-emulator review``; 0 on success, 2 on bad input."""
    t_start = time.perf_counter()
    try:
        from dbc import DbcError, load_contract

        try:
            contract = load_contract(args.dbc)
        except DbcError as exc:
            raise ReviewError(str(exc)) from None
        decoded = decode_log(args.log, contract, args.max_delta_counter, progress=not args.quiet)
        if decoded.frames == 0:
            raise ReviewError(f"{args.log.name}: no frames in the log")
        out = args.out if args.out is not None else args.log.with_suffix(".rrd")
        rows = write_recording(decoded, out, args.recording_id or args.log.name, args.spawn)
    except ReviewError as exc:
        print(f"drive-emulator review: error: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # noqa: BLE001 - log readers and sinks raise assorted types; one line, no traceback
        print(f"drive-emulator review: error: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 2
    counts = ", ".join(f"{k} {v}" for k, v in sorted(decoded.counts.items()))
    note = f" (timestamps relative to {decoded.t0:.6f})" if decoded.t0 else ""
    more = f", {decoded.dropped_events} events not written" if decoded.dropped_events else ""
    print(f"{out}: {decoded.frames} frames, {len(decoded.series)} messages, {rows} samples, "
          f"{len(decoded.events)} frame events{more}{note}; {counts}; {time.perf_counter() - t_start:.2f} s")
    return 0
