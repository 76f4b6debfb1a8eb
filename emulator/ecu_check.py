"""``drive-emulator run --check-ecu``: what an ECU sends, classified frame by frame.

Pure logic, no bus and no clock: :class:`EcuChecker` is fed by the plant
node's run loop (emulator/node.py) with every frame the plant receives and
with the moment it sent each period's trigger (the frame the ECU steps on:
``SimSync`` in lockstep, ``PhaseCurrents`` in realtime), all times in seconds
of one monotonic clock. At the end :meth:`EcuChecker.summary` gives the
classes with their counts and first occurrence, and the response times.

The checks are the contract's own, not new ones: every frame goes through a
:class:`dbc.Receiver` over the ECU's messages (identifier, length, E2E
Profile 1 CRC and alive counter, the DBC ranges and value tables), which is
what the plant applies to DriveCommand and DriveFrame. Two differences, both
because this is a diagnosis and not a guard in front of the control law:

* the alive counter must step by exactly one per transmission
  (``max_delta_counter = 1``; the plant tolerates one lost frame), except
  after a period the checker saw without the message (AUTOSAR's growing
  delta, :meth:`dbc.Receiver.no_new_data`, so a missing command is counted
  as missing and not again as a counter jump);
* after a counter jump the jumped counter is taken as the new reference, so
  that one jump is counted once (a receiver keeps its reference, and a sender
  that skipped once would show as up to 14 errors).

The response deadline is the contract's: DriveCommand and DriveFrame are
cyclic with ``GenMsgCycleTime`` = the control period (1 ms in dbc/drive.dbc),
and the plant needs the period's command by the period's end (realtime: the
command not in by then is held, ``emulator.rt_timing``). The checker measures
the response as the plant's realtime timing does: from the trigger to the
period's first checked DriveFrame (it closes the period on the wire), and
calls a response late when it exceeds the deadline, measured from the
trigger (the plant sends PhaseCurrents a little after its period starts, so
this is the most the ECU can have).

Frame classes (``CLASSES``; ``VIOLATIONS`` are those that fail the check):

========================  ====================================================
``startup``               the ECU's start-up frame: its first EcuStatus that
                          passes its E2E check (the plant starts on it)
``before_start``          any other frame before it (the plant ignores them)
``valid``                 an ECU frame that passes every check
``operator``              BenchControl / BenchFault (an operator tool, not the
                          ECU; docs/live-bench.md)
``wrong_length``          DLC not the DBC's length
``wrong_crc``             E2E Profile 1 CRC wrong (data ID and bytes 1..7)
``counter_repeated``      alive counter equal to the previous frame's
``counter_skipped``       alive counter jumped by more than one
``out_of_range``          a signal outside its DBC range or value table
                          (counter 15 included)
``unknown_id``            an identifier the ECU does not send in the contract
                          (extended identifiers included)
``plant_id``              a frame on an identifier only the plant sends
``not_data``              CAN FD, remote or error frame, or undecodable
``extra_command``         a second checked DriveCommand or DriveFrame in one
                          period (the plant takes one a period)
``late_response``         a period whose DriveFrame came after the deadline
``missing_command``       a period without a checked DriveCommand or without
                          a checked DriveFrame (the plant held the previous
                          command); a frame that failed a check is counted in
                          its own class and, when it was the period's only
                          one, here as well: the plant had no command
========================  ====================================================
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import can

from dbc import FrameStatus, WireContract

#: every class, in the order of the printed table
CLASSES = ("startup", "before_start", "valid", "operator", "wrong_length", "wrong_crc",
           "counter_repeated", "counter_skipped", "out_of_range", "unknown_id", "plant_id",
           "not_data", "extra_command", "late_response", "missing_command")
#: the classes that make the check fail
VIOLATIONS = frozenset(CLASSES[4:])
#: the Receiver's statuses -> class
_CLASS_OF = {
    FrameStatus.OK: "valid",
    FrameStatus.OK_SOME_LOST: "valid",  # only after a period seen without the message
    FrameStatus.WRONG_LENGTH: "wrong_length",
    FrameStatus.WRONG_CRC: "wrong_crc",
    FrameStatus.REPEATED: "counter_repeated",
    FrameStatus.WRONG_SEQUENCE: "counter_skipped",
    FrameStatus.OUT_OF_RANGE: "out_of_range",
    FrameStatus.UNKNOWN_ID: "unknown_id",
    FrameStatus.FD_FRAME: "not_data",
    FrameStatus.DECODE_ERROR: "not_data",
    FrameStatus.NO_NEW_DATA: "missing_command",
}
#: the command pair the plant needs every period
COMMANDS = ("DriveCommand", "DriveFrame")


def contract_deadline(contract: WireContract) -> float:
    """The response deadline of the contract, s: the command pair's cycle time.

    DriveCommand and DriveFrame are sent once per control period
    (``GenMsgCycleTime``); the command of period k is due before period
    k + 1 starts.
    """
    times = {contract.cycle_time(n) for n in COMMANDS}
    if len(times) != 1 or None in times:
        raise ValueError(f"DriveCommand and DriveFrame need one GenMsgCycleTime, got {times}")
    return times.pop()


@dataclass
class _Period:
    k: int
    t: float
    trigger: float
    seen: dict[str, int] = field(default_factory=dict)
    response: float = math.nan


@dataclass
class Occurrence:
    """One class's count and its first occurrence (period index, scenario time in s, detail)."""

    count: int = 0
    first_period: int | None = None
    first_t: float | None = None
    first_detail: str = ""
    by_message: dict[str, int] = field(default_factory=dict)


class EcuChecker:
    """Classifies the frames an ECU sends against the wire contract.

    Parameters
    ----------
    contract : dbc.WireContract
        The contract (dbc/drive.dbc).
    deadline : float, optional
        Response deadline, s; default :func:`contract_deadline` (1 ms).
    t0 : float
        Scenario time of period 0, s (frames before the first trigger are
        reported at period 0, t0).
    """

    def __init__(self, contract: WireContract, deadline: float | None = None,
                 t0: float = 0.0) -> None:
        self.contract = contract
        self.deadline = contract_deadline(contract) if deadline is None else float(deadline)
        if not self.deadline > 0.0:
            raise ValueError(f"the deadline must be > 0 s, got {self.deadline}")
        self._ecu_names = contract.sent_by("ECU")
        self.rx = contract.receiver(max_delta_counter=1, names=self._ecu_names)
        self._startup = contract.receiver(names=("EcuStatus",))
        self._startup_id = contract.frame_id("EcuStatus")
        self._operator_ids = frozenset(contract.frame_id(n) for n in contract.sent_by("OPERATOR"))
        self._plant_ids = frozenset(contract.frame_id(n) for n in
                                    contract.sent_by("EMULATOR") + contract.sent_by("BENCH"))
        self.started = False
        self.classes: dict[str, Occurrence] = {c: Occurrence() for c in CLASSES}
        self.responses: list[float] = []
        self._period: _Period | None = None
        self._last = (0, float(t0))  # period and scenario time of the last event

    # --- feeding -------------------------------------------------------------

    def trigger(self, k: int, t: float, when: float) -> None:
        """The plant sent period *k*'s trigger at *when* (s); *t* is its scenario time (s).

        Closes the previous period (its missing commands are counted).
        """
        self._close()
        self._period = _Period(k, t, when)
        self._last = (k, t)

    def frame(self, msg: can.Message, when: float) -> str:
        """Classify one received frame, received at *when* (s); its class is returned."""
        k, t = self._last
        arb = msg.arbitration_id
        classic = not (msg.is_fd or msg.is_remote_frame or msg.is_error_frame)
        if classic and not msg.is_extended_id and arb in self._operator_ids:
            return self._count("operator", contract_name(self.contract, arb), "")
        if not self.started:
            if classic and not msg.is_extended_id and arb == self._startup_id:
                if self._startup.check(msg).usable:
                    self.started = True
                    # the start-up frame is the first of EcuStatus's sequence
                    self.rx.check(msg)
                    return self._count("startup", "EcuStatus", "")
            return self._count("before_start", contract_name(self.contract, msg.arbitration_id),
                               "")
        if classic and not msg.is_extended_id and arb in self._plant_ids:
            return self._count("plant_id", contract_name(self.contract, arb),
                               f"0x{arb:X} is sent by the plant only")
        res = self.rx.check(msg)
        cls = _CLASS_OF[res.status]
        name = res.name
        if res.status is FrameStatus.WRONG_SEQUENCE:
            # one jump, one count: the jumped counter is the new reference
            self.rx.reset(name)
            self.rx.check(msg)
        if cls == "valid" and name in COMMANDS and self._period is not None:
            p = self._period
            n = p.seen.get(name, 0)
            p.seen[name] = n + 1
            if n:
                return self._count("extra_command", name, f"a second {name} in period {p.k}")
            if name == "DriveFrame":
                p.response = when - p.trigger
                self.responses.append(p.response)
                if p.response > self.deadline:
                    self._count("late_response", name,
                                f"{p.response * 1e3:.3f} ms after the trigger")
        return self._count(cls, name or f"0x{msg.arbitration_id:X}", res.detail)

    def finish(self) -> None:
        """The run ended: close the last period (a period never triggered is not judged)."""
        self._close()
        self._period = None

    # --- results -------------------------------------------------------------

    @property
    def violations(self) -> int:
        """Frames and periods in the violation classes."""
        return sum(self.classes[c].count for c in VIOLATIONS)

    def counts(self) -> dict[str, int]:
        """Count of each class (every class, zeros included)."""
        return {c: o.count for c, o in self.classes.items()}

    def timing(self) -> dict[str, float | int | None]:
        """Response times (s): ``n``, ``p50``, ``p99``, ``max`` and the ``deadline``."""
        import numpy as np

        r = np.asarray(self.responses, dtype=np.float64)
        out: dict[str, float | int | None] = {"n": int(r.size), "deadline": self.deadline}
        for key, q in (("p50", 50.0), ("p99", 99.0)):
            out[key] = float(np.percentile(r, q)) if r.size else None
        out["max"] = float(r.max()) if r.size else None
        return out

    def table(self) -> str:
        """The printed report: one line per class that occurred, then the timing."""
        lines = [f"{'class':<18} {'count':>7}  {'first period':>12}  {'first t (s)':>11}  "
                 "messages / first detail"]
        for c in CLASSES:
            o = self.classes[c]
            if not o.count and c not in ("valid", "startup"):
                continue
            mark = "!" if c in VIOLATIONS else " "
            msgs = ", ".join(f"{m} {n}" for m, n in o.by_message.items())
            first_k = "-" if o.first_period is None else str(o.first_period)
            first_t = "-" if o.first_t is None else f"{o.first_t:.4f}"
            detail = f"; {o.first_detail}" if o.first_detail and c in VIOLATIONS else ""
            lines.append(f"{mark}{c:<17} {o.count:>7}  {first_k:>12}  {first_t:>11}  "
                         f"{msgs}{detail}")
        tm = self.timing()
        if tm["n"]:
            lines.append(f"response (trigger -> DriveFrame): n {tm['n']}, p50 "
                         f"{tm['p50'] * 1e3:.3f} ms, p99 {tm['p99'] * 1e3:.3f} ms, max "
                         f"{tm['max'] * 1e3:.3f} ms, deadline {self.deadline * 1e3:.3f} ms")
        else:
            lines.append(f"response: no DriveFrame taken, deadline {self.deadline * 1e3:.3f} ms")
        v = self.violations
        lines.append("ECU check: passed, no violation" if v == 0 and self.started else
                     "ECU check: FAILED, no start-up frame" if not self.started else
                     f"ECU check: FAILED, {v} violation(s) (rows marked !)")
        return "\n".join(lines)

    # --- internals -----------------------------------------------------------

    def _count(self, cls: str, name: str | None, detail: str) -> str:
        o = self.classes[cls]
        if o.count == 0:
            o.first_period, o.first_t = self._last
            o.first_detail = detail
        o.count += 1
        key = name or "-"
        o.by_message[key] = o.by_message.get(key, 0) + 1
        return cls

    def _close(self) -> None:
        p = self._period
        if p is None or not self.started:
            return
        lacking = [n for n in COMMANDS if not p.seen.get(n)]
        for name in lacking:
            # the next frame may then step the counter by two (AUTOSAR's growing delta)
            self.rx.no_new_data(name)
        if lacking:
            self._last = (p.k, p.t)
            self._count("missing_command", "+".join(lacking), f"period {p.k}: no {' or '.join(lacking)}")


def contract_name(contract: WireContract, frame_id: int) -> str:
    """The message name of *frame_id*, or its hex identifier."""
    return contract.name_of(frame_id) or f"0x{frame_id:X}"
