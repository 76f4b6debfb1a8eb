"""Rerun logging of the ECU node in its own process (``drive-ecu run --rerun ...``).

The ECU writes its signals into the run's recording: the same application id
and recording id as the plant node, and the entity paths of the bench's
layout (docs/architecture.md, "Rerun recording"), so that the viewer (or
``rerun rrd merge``) shows both nodes as one recording. The nodes share the
wire contract only, not code, so the few names below are the convention
written out again, not imported from the emulator. In one process (the
embedded bench) the ECU logs through the bench's own stream instead.

Batched: the node calls :meth:`EcuRerun.log_rows` with blocks of periods and
each signal goes out in one ``send_columns`` call.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

#: shared with the plant node and ``drive-emulator review``
APPLICATION_ID = "drive_hil_bench"

_RPM = 60.0 / (2.0 * math.pi)

#: ECU signal -> (entity path, factor to the logged unit); speeds in rpm
ENTITIES = {
    "speed_ref": ("speed/ref", _RPM),
    "speed_meas": ("speed/meas", _RPM),
    "torque_ref": ("torque/ref", 1.0),
    "bump": ("torque/bump", 1.0),
    "isd_ref": ("currents/isd_ref", 1.0),
    "isq_ref": ("currents/isq_ref", 1.0),
    "flux_est": ("flux/est", 1.0),
    "residual": ("residual/raw", 1.0),
    "residual_level": ("residual/level", 1.0),
    "threshold": ("residual/threshold", 1.0),
    "alarm": ("residual/alarm", 1.0),
    "active_controller": ("controller/active", 1.0),
    "state": ("status/state", 1.0),
}


class EcuRerun:
    """The ECU's Rerun stream.

    Parameters
    ----------
    sink : str
        ``save:PATH``, ``spawn``, ``connect`` or ``connect=URL``.
    recording_id : str
        The run's recording id (the bench passes its own).
    """

    def __init__(self, sink: str, recording_id: str) -> None:
        import rerun as rr

        self._rr = rr
        self.rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id)
        if sink.startswith("save:") and len(sink) > 5:
            path = Path(sink[5:])
            path.parent.mkdir(parents=True, exist_ok=True)
            self.rec.save(path)
        elif sink == "spawn":
            self.rec.spawn()
        elif sink == "connect":
            self.rec.connect_grpc()
        elif sink.startswith("connect="):
            self.rec.connect_grpc(sink[8:])
        else:
            raise ValueError(f"bad rerun sink {sink!r}: use save:PATH, spawn, connect or connect=URL")
        self._previous: tuple | None = None

    def log_rows(self, rows: Sequence[tuple[int, tuple]]) -> None:
        """Send a block of ``(period, EcuSignals)`` rows, and the decisions in it as events."""
        if not rows:
            return
        rr = self._rr
        k = np.array([r[0] for r in rows], dtype=np.int64)
        signals = rows[0][1]._fields
        table = np.array([r[1] for r in rows], dtype=float)
        t = table[:, signals.index("t")]
        for name, (path, scale) in ENTITIES.items():
            values = table[:, signals.index(name)] * scale
            self.rec.send_columns(
                path, indexes=[rr.TimeColumn("t", duration=t), rr.TimeColumn("period", sequence=k)],
                columns=rr.Scalars.columns(scalars=values))
        for (period, s) in rows:
            decision = (s.alarm, s.active_controller, s.state)
            if self._previous is not None and decision != self._previous:
                text = (f"[ecu] alarm {'raised' if s.alarm else 'cleared'}"
                        if s.alarm != self._previous[0] else
                        f"[ecu] switch to K{int(s.active_controller)}"
                        if s.active_controller != self._previous[1] else
                        f"[ecu] state {int(s.state)} (fault code {int(s.fault_code)})")
                self.rec.send_columns(
                    "events", indexes=[rr.TimeColumn("t", duration=[s.t])],
                    columns=rr.TextLog.columns(text=[text], level=["WARN"]))
            self._previous = decision

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()
