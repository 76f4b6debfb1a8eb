"""Rerun logging of the bench: both nodes into one recording, batched.

Both nodes (emulator and ECU) create a :class:`TraceLogger` with the same
application id (:data:`APPLICATION_ID`) and the same recording id; the viewer
merges their streams into one recording. Each logger keeps the rows of the
current batch in numpy arrays and sends them with ``send_columns`` every
``flush_every`` periods, so that logging costs one array write per value and
period instead of one ``rr.log`` call.

Sinks (the ``sink`` string):

* ``off``: nothing is logged and ``rerun`` is not imported.
* ``save:PATH``: write an ``.rrd`` file. Two processes cannot write one file:
  give each node its own path (``{node}`` in PATH is replaced by the node
  name) and join them with ``rerun rrd merge``; two nodes in one process
  share one stream and one file through :meth:`TraceLogger.share`.
* ``spawn``: start a viewer (or use the one already listening) and stream to it.
* ``connect`` or ``connect=URL``: stream to a running viewer or server
  (default URL: the local viewer).

Timelines: ``t`` (scenario time, a duration in seconds) and ``period`` (the
control-period index k). Entity paths follow the report's plots (see
:data:`ENTITIES`); speeds are logged in rpm because the viewer is a plot for
a person, everything else in SI units.
"""

from __future__ import annotations

import math
import os
import shutil
import socket
import sys
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

#: application id shared by both nodes and by ``drive-emulator review``
APPLICATION_ID = "drive_hil_bench"

#: entity path of the event text log
EVENTS_ENTITY = "events"

#: trace columns that are timelines, not series
INDEX_COLUMNS = frozenset({"t", "period"})

#: where ``connect`` and ``spawn`` stream when no URL is given (rerun's own default)
DEFAULT_VIEWER_URL = "rerun+http://127.0.0.1:9876/proxy"

#: seconds to wait for a viewer's TCP port to accept a connection
VIEWER_PROBE_TIMEOUT = 2.0

#: rad/s -> rpm
RAD_S_TO_RPM = 60.0 / (2.0 * math.pi)


@dataclass(frozen=True)
class Entity:
    """Where a trace column goes in the recording.

    Parameters
    ----------
    path : str
        Entity path.
    scale : float
        Factor from the SI value to the logged value (rad/s -> rpm for speeds).
    label : str
        Series name shown in the plot legend.
    """

    path: str
    scale: float
    label: str


#: trace column -> entity; columns not listed go to ``signals/<column>``
ENTITIES: dict[str, Entity] = {
    "speed_ref": Entity("speed/ref", RAD_S_TO_RPM, "ref (rpm)"),
    "speed_true": Entity("speed/true", RAD_S_TO_RPM, "true (rpm)"),
    "speed_meas": Entity("speed/meas", RAD_S_TO_RPM, "measured (rpm)"),
    "torque_ref": Entity("torque/ref", 1.0, "ref (N·m)"),
    "torque_true": Entity("torque/true", 1.0, "true (N·m)"),
    "load_torque": Entity("torque/load", 1.0, "load (N·m)"),
    "bump": Entity("torque/bump", 1.0, "bump (N·m)"),
    "isd_ref": Entity("currents/isd_ref", 1.0, "isd ref (A)"),
    "isq_ref": Entity("currents/isq_ref", 1.0, "isq ref (A)"),
    "isd_true": Entity("currents/isd", 1.0, "isd (A)"),
    "isq_true": Entity("currents/isq", 1.0, "isq (A)"),
    "flux_true": Entity("flux/true", 1.0, "true (Wb)"),
    "flux_est": Entity("flux/est", 1.0, "estimated (Wb)"),
    "residual": Entity("residual/raw", 1.0, "residual"),
    "residual_level": Entity("residual/level", 1.0, "level"),
    "threshold": Entity("residual/threshold", 1.0, "threshold"),
    "alarm": Entity("residual/alarm", 1.0, "alarm"),
    "active_controller": Entity("controller/active", 1.0, "active controller"),
    "state": Entity("status/state", 1.0, "ECU state"),
    "v_limit_active": Entity("limits/voltage", 1.0, "voltage limit"),
    "i_limit_active": Entity("limits/current", 1.0, "current limit"),
    # realtime runs only (emulator.rt_timing): the plant loop's timing per period
    "rt_start_jitter": Entity("realtime/start_jitter", 1e6, "period start jitter (us)"),
    "rt_response": Entity("realtime/response", 1e6, "ECU response (us)"),
    "rt_overrun": Entity("realtime/overrun", 1.0, "overrun"),
    "rt_missing": Entity("realtime/missing", 1.0, "command missing"),
}

#: (view origin, view name) of the default layout, in the order of the report
VIEWS = (
    ("speed", "Speed (rpm)"),
    ("torque", "Torque (N·m)"),
    ("currents", "Currents d/q (A)"),
    ("flux", "Rotor flux (Wb)"),
    ("residual", "Residual, threshold, alarm"),
    ("controller", "Active controller"),
    # realtime runs only (empty in lockstep): start jitter, ECU response (us), overruns
    ("realtime", "Realtime timing"),
)


def entity_for(column: str) -> Entity:
    """The entity of a trace column (``signals/<column>`` if it has none)."""
    return ENTITIES.get(column) or Entity(f"signals/{column}", 1.0, column)


def default_blueprint(extra_origins: Iterable[str] = ()) -> Any:
    """The default layout: the report's plots as time-series views and the event log.

    Parameters
    ----------
    extra_origins : Iterable[str]
        More entity subtrees to show, one time-series view each (the review
        adds its raw ``message`` tree as a tab).

    Returns
    -------
    rerun.blueprint.Blueprint
    """
    import rerun.blueprint as rrb

    plots = [rrb.TimeSeriesView(origin=f"/{o}", name=n) for o, n in VIEWS]
    right: list[Any] = [rrb.TextLogView(origin=f"/{EVENTS_ENTITY}", name="Events")]
    right += [rrb.TimeSeriesView(origin=f"/{o}", name=o) for o in extra_origins]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Grid(*plots, grid_columns=2),
            rrb.Tabs(*right) if len(right) > 1 else right[0],
            column_shares=[3, 1],
        ),
        rrb.TimePanel(timeline="t"),
        collapse_panels=False,
    )


@dataclass(frozen=True)
class Sink:
    """A parsed sink string: ``kind`` in off|save|spawn|connect, ``target`` path or URL."""

    kind: str
    target: str | None = None


def parse_sink(sink: str) -> Sink:
    """Parse ``off``, ``save:PATH``, ``spawn``, ``connect`` or ``connect=URL``.

    Raises
    ------
    ValueError
        With one line that lists the accepted forms.
    """
    s = sink.strip()
    if s in ("off", "spawn", "connect"):
        return Sink(s)
    if s.startswith("save:") and len(s) > 5:
        return Sink("save", s[5:])
    if s.startswith("connect=") and len(s) > 8:
        return Sink("connect", s[8:])
    raise ValueError(f"bad rerun sink {sink!r}: use off, save:PATH, spawn, connect or connect=URL")


def _host_port(url: str) -> tuple[str, int] | None:
    """``(host, port)`` of a viewer URL (``rerun+http://HOST:PORT/proxy``), None if unreadable."""
    from urllib.parse import urlsplit

    try:
        parts = urlsplit(url.removeprefix("rerun+"))
        port = parts.port
    except ValueError:
        return None
    if not parts.hostname:
        return None
    return parts.hostname, port if port is not None else 9876


def viewer_listening(url: str) -> bool:
    """True when something accepts a TCP connection at the host and port of *url*."""
    where = _host_port(url)
    if where is None:
        return False
    try:
        with socket.create_connection(where, timeout=VIEWER_PROBE_TIMEOUT):
            return True
    except OSError:
        return False


def file_in_the_way(path: Path) -> Path | None:
    """The first existing non-directory among the parents of *path*, if any."""
    for parent in reversed(path.parents):
        if parent.exists() and not parent.is_dir():
            return parent
    return None


def sink_problem(sink: Sink) -> str | None:
    """Why *sink* cannot work on this machine now, in one line; None when it can.

    Checked before a run starts, so that a viewer that is not there does not
    cost the run's outputs at the end: rerun itself reports an unreachable
    viewer only when the recording is flushed (after a 10 s wait).

    * ``save``: the file's folder can be made (no file where a folder must be)
      and the file is not a folder.
    * ``connect``: a viewer accepts connections at the URL.
    * ``spawn``: a viewer is already listening on rerun's default port, or the
      ``rerun`` executable is on PATH and (Linux) there is a display for it.
    """
    if sink.kind == "save":
        target = Path(sink.target)
        blocker = file_in_the_way(target)
        if blocker is not None:
            return f"cannot save the recording to {target}: {blocker} is a file, not a folder"
        if target.is_dir():
            return f"cannot save the recording to {target}: it is a folder"
        return None
    if sink.kind == "connect":
        url = sink.target or DEFAULT_VIEWER_URL
        if _host_port(url) is None:
            return f"--rerun connect={url}: not a viewer URL (rerun+http://HOST:PORT/proxy)"
        if not viewer_listening(url):
            return (f"no Rerun viewer listening at {url}: start one (`rerun`), or record to a "
                    "file with --rerun save and open it later")
        return None
    if sink.kind == "spawn":
        if viewer_listening(DEFAULT_VIEWER_URL):
            return None  # rerun streams to the viewer already running
        if shutil.which("rerun") is None:
            return ("--rerun spawn: no `rerun` viewer executable on PATH (it comes with "
                    "rerun-sdk: activate the environment, or use --rerun save)")
        if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY")
                                                     or os.environ.get("WAYLAND_DISPLAY")):
            return ("--rerun spawn: no display (neither DISPLAY nor WAYLAND_DISPLAY is set) for "
                    "a viewer; use --rerun save and open run.rrd where there is one")
        return None
    return None


def open_recording(sink: Sink, recording_id: str | None, node: str, blueprint: Any) -> Any:
    """Create a RecordingStream (not the global one) and attach its sink.

    Parameters
    ----------
    sink : Sink
        Not ``off``.
    recording_id : str or None
        Shared by the nodes of one run; None lets rerun pick one.
    node : str
        Node name, replaces ``{node}`` in a save path.
    blueprint : rerun.blueprint.Blueprint
        Default layout sent with the sink.

    Returns
    -------
    rerun.RecordingStream
    """
    import rerun as rr

    rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id)
    if sink.kind == "save":
        target = Path(sink.target.replace("{node}", node))
        target.parent.mkdir(parents=True, exist_ok=True)
        rec.save(target, default_blueprint=blueprint)
    elif sink.kind == "spawn":
        rec.spawn(default_blueprint=blueprint)
    elif sink.kind == "connect":
        rec.connect_grpc(sink.target, default_blueprint=blueprint)
    else:
        raise ValueError(f"sink {sink.kind!r} has no recording")
    return rec


class TraceLogger:
    """Batched Rerun logger of one node.

    Parameters
    ----------
    sink : str
        ``off``, ``save:PATH``, ``spawn``, ``connect`` or ``connect=URL``.
    recording_id : str or None
        Recording id shared by both nodes of a run.
    node : str
        Node name (``"emulator"``, ``"ecu"``); prefixes the event texts.
    flush_every : int
        Periods per batch (1000 = 1 s at Ts = 1 ms).

    Notes
    -----
    Rows given to :meth:`log_row` must carry the same columns; a column that
    first appears later, or is missing in a row, is NaN there and those rows
    are not sent for it.
    """

    def __init__(self, sink: str, recording_id: str | None, node: str, flush_every: int = 1000) -> None:
        if flush_every < 1:
            raise ValueError(f"flush_every must be >= 1, got {flush_every}")
        self.sink = parse_sink(sink)
        self.node = node
        self.enabled = self.sink.kind != "off"
        self._cap = int(flush_every)
        self._n = 0
        self._next_period = 0
        # Python lists, not numpy arrays: list.append is several times cheaper
        # than a numpy element store, and the batch becomes arrays once per flush
        self._t: list[float] = []
        self._k: list[int] = []
        self._cols: dict[str, list[float]] = {}
        self._styled: set[str] = set()
        #: rows sent so far (all batches)
        self.rows_sent = 0
        self._rec = None
        self._children: list[TraceLogger] = []
        self._owner = True
        if self.enabled:
            self._rec = open_recording(self.sink, recording_id, node, default_blueprint())

    def share(self, node: str) -> TraceLogger:
        """A logger for another node of the same process, on this logger's stream.

        Both nodes of the embedded bench (one process, virtual bus) then write
        one recording and one ``.rrd`` file. The child has its own batch; this
        logger's :meth:`close` flushes it and closes the stream.

        Parameters
        ----------
        node : str
            Node name of the child.
        """
        child = TraceLogger("off", None, node, self._cap)
        child.sink = self.sink
        child.enabled = self.enabled
        child._rec = self._rec
        child._owner = False
        self._children.append(child)
        return child

    # -- rows ------------------------------------------------------------

    def log_row(self, t: float, values: Mapping[str, float], period: int | None = None) -> None:
        """Add one control period.

        Parameters
        ----------
        t : float
            Scenario time, s.
        values : Mapping[str, float]
            Trace column -> value in SI units (see :data:`ENTITIES`).
        period : int, optional
            Control-period index k; counts on from the last one if omitted.
        """
        if not self.enabled:
            return
        i = self._n
        k = self._next_period if period is None else int(period)
        self._t.append(t)
        self._k.append(k)
        self._next_period = k + 1
        cols = self._cols
        for name, v in values.items():
            col = cols.get(name)
            if col is None:
                col = cols[name] = [math.nan] * i
            col.append(v)
        self._n = n = i + 1
        if len(values) != len(cols):
            # rare: a row without some column; NaN keeps the columns aligned
            for col in cols.values():
                if len(col) < n:
                    col.append(math.nan)
        if n == self._cap:
            self.flush()

    def log_block(self, t: np.ndarray, columns: Mapping[str, np.ndarray], period: np.ndarray | None = None) -> None:
        """Send many periods at once (a whole trace, or a batch kept elsewhere).

        Parameters
        ----------
        t : numpy.ndarray
            Scenario times, s.
        columns : Mapping[str, numpy.ndarray]
            Trace column -> values (SI), each as long as *t*.
        period : numpy.ndarray, optional
            Period indices; counting on from the last one if omitted.
        """
        if not self.enabled:
            return
        self.flush()  # keep the rows in time order
        # copies: the caller may reuse its arrays while rerun still reads ours
        t = np.array(t, dtype=np.float64)
        if period is None:
            period = self._next_period + np.arange(len(t), dtype=np.int64)
        period = np.array(period, dtype=np.int64)
        if len(t):
            self._next_period = int(period[-1]) + 1
        self._send(t, period, {n: np.array(v, dtype=np.float64) for n, v in columns.items()})

    def flush(self) -> None:
        """Send the rows of the current batch."""
        if not self.enabled or self._n == 0:
            return
        # fresh arrays per batch: send_columns may keep a zero-copy view of
        # them until its background thread has encoded them
        t = np.array(self._t, dtype=np.float64)
        k = np.array(self._k, dtype=np.int64)
        cols = {name: np.array(col, dtype=np.float64) for name, col in self._cols.items()}
        self._n = 0
        self._t, self._k = [], []
        self._cols = {name: [] for name in self._cols}
        self._send(t, k, cols)

    def _send(self, t: np.ndarray, k: np.ndarray, cols: Mapping[str, np.ndarray]) -> None:
        import rerun as rr

        for name, values in cols.items():
            if name in INDEX_COLUMNS:
                continue  # a whole trace row may be passed: its index is the timeline
            ent = entity_for(name)
            if ent.path not in self._styled:
                # the legend name is static: sent once per entity
                self._rec.log(ent.path, rr.SeriesLines(names=ent.label), static=True)
                self._styled.add(ent.path)
            ok = np.isfinite(values)
            if not ok.any():
                continue
            if ok.all():
                tt, kk, vv = t, k, values
            else:
                tt, kk, vv = t[ok], k[ok], values[ok]
            self._rec.send_columns(
                ent.path,
                indexes=[rr.TimeColumn("t", duration=tt), rr.TimeColumn("period", sequence=kk)],
                columns=rr.Scalars.columns(scalars=vv * ent.scale if ent.scale != 1.0 else vv),
            )
        self.rows_sent += len(t)

    # -- events ----------------------------------------------------------

    def event(self, t: float, text: str, level: str = "INFO") -> None:
        """Log one event (fault injected, alarm, switch, safe state) at ``events``.

        Parameters
        ----------
        t : float
            Scenario time, s.
        text : str
            What happened; the node name is prefixed.
        level : str
            ``TRACE``, ``DEBUG``, ``INFO``, ``WARN``, ``ERROR`` or ``CRITICAL``.
        """
        if not self.enabled:
            return
        import rerun as rr

        # events are rare and should show at once in a live viewer: sent now
        self._rec.send_columns(
            EVENTS_ENTITY,
            indexes=[rr.TimeColumn("t", duration=[float(t)])],
            columns=rr.TextLog.columns(text=[f"[{self.node}] {text}"], level=[level]),
        )

    # -- end -------------------------------------------------------------

    def close(self) -> None:
        """Flush the last batch and close the sink (an ``.rrd`` file is complete after this)."""
        if not self.enabled or self._rec is None:
            return
        self.flush()
        if not self._owner:
            # the stream belongs to the parent, which closes it
            self.enabled = False
            return
        for child in self._children:
            child.close()
        self._rec.flush()
        self._rec.disconnect()
        self._rec = None
        self.enabled = False

    def __enter__(self) -> TraceLogger:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --------------------------------------------------------------------------- reading back


@dataclass(frozen=True)
class RecordedScalars:
    """One scalar entity read back from an ``.rrd`` file.

    Parameters
    ----------
    t : numpy.ndarray
        Timeline ``t``, s, sorted.
    values : numpy.ndarray
        Logged values (logged units: rpm for speeds).
    period : numpy.ndarray or None
        Timeline ``period`` where logged.
    """

    t: np.ndarray
    values: np.ndarray
    period: np.ndarray | None


@dataclass(frozen=True)
class Recorded:
    """Contents of an ``.rrd`` file: ids, scalar entities, events, blueprint presence."""

    application_id: str
    recording_id: str
    scalars: dict[str, RecordedScalars]
    events: list[tuple[float, str, str]]
    has_blueprint: bool


def read_recording(path: str) -> Recorded:
    """Read the scalar series and text events of the first recording of an ``.rrd``.

    Static rows (series names) are skipped; rows are sorted by ``t``.

    Parameters
    ----------
    path : str or Path
        The ``.rrd`` file.

    Returns
    -------
    Recorded
        Entity paths without the leading slash; events as (t s, level, text).
    """
    import pyarrow as pa
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    entry = reader.recordings()[0]
    parts: dict[str, list[tuple[np.ndarray, np.ndarray, np.ndarray | None]]] = {}
    events: list[tuple[float, str, str]] = []
    for chunk in reader.stream():
        if chunk.is_static or "t" not in chunk.timeline_names:
            continue
        b = chunk.to_record_batch()
        names = b.schema.names
        path_ = chunk.entity_path.lstrip("/")
        t = b.column("t").cast(pa.int64()).to_numpy() * 1e-9
        if "Scalars:scalars" in names:
            v = b.column("Scalars:scalars").flatten().to_numpy(zero_copy_only=False)
            k = b.column("period").to_numpy() if "period" in names else None
            parts.setdefault(path_, []).append((t, v, k))
        elif "TextLog:text" in names:
            texts = b.column("TextLog:text").to_pylist()
            levels = b.column("TextLog:level").to_pylist() if "TextLog:level" in names else [None] * len(t)
            for ti, lv, tx in zip(t, levels, texts):
                events.append((float(ti), (lv or [""])[0], (tx or [""])[0]))
    scalars = {}
    for name, ps in parts.items():
        t = np.concatenate([p[0] for p in ps])
        v = np.concatenate([p[1] for p in ps])
        k = None if any(p[2] is None for p in ps) else np.concatenate([p[2] for p in ps])
        order = np.argsort(t, kind="stable")
        scalars[name] = RecordedScalars(t[order], v[order], None if k is None else k[order])
    return Recorded(
        application_id=entry.application_id,
        recording_id=entry.recording_id,
        scalars=scalars,
        events=sorted(events),
        has_blueprint=bool(reader.blueprints()),
    )


# --------------------------------------------------------------------------- whole runs

#: scenario event kind -> text-log level
EVENT_LEVELS = {"fault_start": "WARN", "fault_stop": "INFO", "load": "INFO",
                "parameter_change": "INFO", "speed_ref": "INFO", "end": "INFO"}

#: EcuState code of the safe state (VAL_TABLE_ EcuState in dbc/drive.dbc)
SAFE_STATE_CODE = 3


def decision_events(columns: Mapping[str, np.ndarray]) -> list[tuple[float, str, str, str]]:
    """Events a trace shows by itself: alarm on/off, controller switches, safe state.

    Parameters
    ----------
    columns : Mapping[str, numpy.ndarray]
        Trace columns; ``t`` (s) and any of ``alarm``, ``active_controller``,
        ``state`` (and ``fault_code``, named in the safe-state text).

    Returns
    -------
    list of (t s, kind, text, level), in time order; kinds ``alarm``,
    ``alarm_clear``, ``switch``, ``safe_state``.
    """
    t = np.asarray(columns["t"], dtype=np.float64)
    out: list[tuple[float, str, str, str]] = []

    def changes(name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        v = np.asarray(columns[name], dtype=np.float64)
        ok = np.isfinite(v) & (v >= 0)  # -1 / NaN: rows the bench did not fill
        rows, v = np.flatnonzero(ok), np.rint(v[ok])
        k = np.flatnonzero(v[1:] != v[:-1]) + 1
        return t[rows[k]], v[k - 1], v[k], rows[k]

    if "alarm" in columns:
        for ti, _, new, _ in zip(*changes("alarm")):
            if new > 0.5:
                out.append((float(ti), "alarm", "FDI alarm raised", "WARN"))
            else:
                out.append((float(ti), "alarm_clear", "FDI alarm cleared", "INFO"))
    if "active_controller" in columns:
        for ti, old, new, _ in zip(*changes("active_controller")):
            out.append((float(ti), "switch", f"switch K{int(old)} -> K{int(new)}", "WARN"))
    if "state" in columns:
        code = columns.get("fault_code")
        for ti, _, new, row in zip(*changes("state")):
            if new == SAFE_STATE_CODE:
                text = "safe state entered"
                if code is not None and np.isfinite(code[row]):
                    text += f" (fault code {int(code[row])})"
                out.append((float(ti), "safe_state", text, "ERROR"))
    return sorted(out)


def trace_events(columns: Mapping[str, np.ndarray]) -> list[tuple[float, str, str]]:
    """:func:`decision_events` as (t s, text, level), in time order."""
    return [(t, text, level) for t, _, text, level in decision_events(columns)]


def log_run(logger: TraceLogger, columns: Mapping[str, np.ndarray], events: Iterable[Any] = ()) -> None:
    """Log a finished run: the whole trace, its scenario events and :func:`trace_events`.

    Parameters
    ----------
    logger : TraceLogger
        Target (an ``off`` logger does nothing).
    columns : Mapping[str, numpy.ndarray]
        Trace columns (SI), ``t`` and optionally ``period`` among them.
    events : Iterable
        Scenario events with attributes ``t`` (s), ``kind`` and ``text``.
    """
    if not logger.enabled:
        return
    period = columns.get("period")
    if period is not None:
        period = np.asarray(period)
        if not np.all(np.isfinite(period)):
            period = None  # an unfilled index cannot be a timeline
    logger.log_block(columns["t"], {n: v for n, v in columns.items() if n not in INDEX_COLUMNS}, period)
    for e in events:
        logger.event(float(e.t), f"{e.kind}: {e.text}", EVENT_LEVELS.get(e.kind, "INFO"))
    for t, text, level in trace_events(columns):
        logger.event(t, text, level)
