"""Runtime control of a running bench over the bus: the operator's requests.

Two E2E-protected, event-driven messages from the OPERATOR node to the plant
node (``dbc/drive.dbc``, docs/live-bench.md):

* ``BenchControl`` asks the plant node to change the set-points it sends in
  ``BenchSetpoint`` (only the plant sends BenchSetpoint: a second sender would
  break its alive counter), to enable or disable the drive, to request a
  safe-state reset, or to go back to the scenario's set-points;
* ``BenchFault`` starts or clears a fault of the plant's fault injector in one
  of :data:`RUNTIME_FAULT_SLOTS` runtime slots.

Both sides live here: :class:`OperatorTool` packs the requests (the CLI
commands and the bench's in-process control hook use it), :class:`PlantControl`
is the plant node's receiver: it checks each frame (E2E, ranges, the kind's
parameter rules), counts every refusal by reason, and applies what it took at
the start of the control period *after* the one it was received in, so that a
lockstep run is deterministic: a request received in period k acts from
period k + 1 exactly as a scenario event at ``time_of(k + 1)`` would.

The fault parameter travels as one raw integer, ``BenchFault_Value``, scaled
per kind (:func:`value_scale`); what does not fit one number (a ``bit_flip``
bits list or rate, an intermittent gate) is refused by the tool with its
reason, not half-sent.
"""

from __future__ import annotations

import enum
import json
import math
import os
import types
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping

import can

from emulator.fault_injection import FAULT_KINDS, SIGNAL_FAULTS
from emulator.scenario import REQUIRED, Event, Fault, fault_param_range

__all__ = [
    "RUNTIME_FAULT_SLOTS", "OPERATOR_MESSAGES", "FaultAction", "FaultKind", "FaultTarget",
    "EnableRequest", "ControlError", "OperatorTool", "PlantControl", "ControlStats",
    "value_scale", "parse_target", "CounterStore", "RUNTIME_SEED_KEY",
]

#: runtime fault slots of the plant's injector (BenchFault_Slot 0..3 in the DBC)
RUNTIME_FAULT_SLOTS = 4
#: the operator's messages, in DBC order
OPERATOR_MESSAGES = ("BenchControl", "BenchFault")
#: a runtime slot's fault is seeded with (scenario seed, RUNTIME_SEED_KEY + slot):
#: apart from every scenario fault's (seed, file index)
RUNTIME_SEED_KEY = 1000
#: BenchFault_Value's "the kind's default" (the most negative 24-bit raw)
DEFAULT_RAW = -(1 << 23)
_VALUE_MAX = (1 << 23) - 1
#: BenchControl_ResetSafeState frames in a row the plant needs (the ECU's rule,
#: controller.core.RESET_CONFIRM_FRAMES, repeated on this hop), and the
#: BenchSetpoint frames it then sets ResetSafeState in
RESET_CONFIRM_FRAMES = 3
#: the operator's messages are sporadic: a lost request must not block the next
#: one, so any counter step is taken and only an exact repeat (a frame sent
#: twice, a replay of the last one) is refused
OPERATOR_MAX_DELTA_COUNTER = 14


class FaultAction(enum.IntEnum):
    """BenchFault_Action (VAL_TABLE_ FaultAction)."""

    START = 0
    CLEAR = 1
    CLEAR_ALL = 2


class FaultKind(enum.IntEnum):
    """BenchFault_Kind (VAL_TABLE_ FaultKind): ``FAULT_KINDS`` in its order, upper case."""

    NOISE = 0
    BIAS = 1
    GAIN = 2
    STUCK = 3
    DRIFT = 4
    DROPOUT = 5
    DELAY = 6
    COUNTER_FROZEN = 7
    COUNTER_SKIP = 8
    BIT_FLIP = 9
    WRONG_LENGTH = 10
    FOREIGN_ID = 11


class FaultTarget(enum.IntEnum):
    """BenchFault_Target (VAL_TABLE_ FaultTarget): a faultable message or one of its signals."""

    ENCODER_FEEDBACK = 0
    ENCODER_POSITION = 1
    ENCODER_SPEED = 2
    ENCODER_EDGES = 3
    PHASE_CURRENTS = 4
    CURRENT_IA = 5
    CURRENT_IB = 6
    CURRENT_IC = 7


class EnableRequest(enum.IntEnum):
    """BenchControl_Enable (VAL_TABLE_ EnableRequest)."""

    KEEP = 0
    ENABLE = 1
    DISABLE = 2


#: target -> (message, signal or "" for the whole frame)
TARGETS: Mapping[FaultTarget, tuple[str, str]] = {
    FaultTarget.ENCODER_FEEDBACK: ("EncoderFeedback", ""),
    FaultTarget.ENCODER_POSITION: ("EncoderFeedback", "Position"),
    FaultTarget.ENCODER_SPEED: ("EncoderFeedback", "Speed"),
    FaultTarget.ENCODER_EDGES: ("EncoderFeedback", "Edges"),
    FaultTarget.PHASE_CURRENTS: ("PhaseCurrents", ""),
    FaultTarget.CURRENT_IA: ("PhaseCurrents", "Ia"),
    FaultTarget.CURRENT_IB: ("PhaseCurrents", "Ib"),
    FaultTarget.CURRENT_IC: ("PhaseCurrents", "Ic"),
}
_TARGET_OF = {v: k for k, v in TARGETS.items()}

#: the one parameter each kind carries in BenchFault_Value (wrong_length: two, packed)
VALUE_PARAM: Mapping[str, str] = {
    "noise": "sigma", "bias": "offset", "gain": "factor", "stuck": "value", "drift": "rate",
    "dropout": "rate", "delay": "periods", "counter_frozen": "value", "counter_skip": "step",
    "bit_flip": "count", "wrong_length": "dlc", "foreign_id": "arbitration_id",
}
#: scale of BenchFault_Value for the kinds whose scale is not the signal's own
_FIXED_SCALE = {"gain": 1e-4, "dropout": 1e-6}


class ControlError(ValueError):
    """A request that cannot be sent as asked (one line, for the CLI)."""


def value_scale(kind: str, signal: Any = None) -> float:
    """Physical value of one raw LSB of ``BenchFault_Value`` for *kind*.

    Signal faults with a value in the signal's unit (noise, bias, stuck, drift
    per second) use the faulted signal's own DBC scale (*signal*: its
    :class:`dbc.contract.SignalSpec`), so the field resolves what the wire
    resolves; gain 1e-4, dropout rate 1e-6; the integer kinds 1.
    """
    if kind in _FIXED_SCALE:
        return _FIXED_SCALE[kind]
    if kind in SIGNAL_FAULTS:
        return float(signal.scale)
    return 1.0


def parse_target(text: str) -> FaultTarget:
    """``EncoderFeedback`` or ``EncoderFeedback.Speed`` -> :class:`FaultTarget`."""
    message, _, signal = text.partition(".")
    try:
        return _TARGET_OF[(message, signal)]
    except KeyError:
        names = ", ".join(m + (f".{s}" if s else "") for m, s in TARGETS.values())
        raise ControlError(f"unknown target {text!r} (one of {names})") from None


def _signal_spec(contract: Any, message: str, signal: str) -> Any:
    return next(s for s in contract.message(message).signals if s.name == signal)


def _param_problem(kind: str, name: str, value: Any, contract: Any, message: str,
                   signal: str) -> str:
    """The scenario loader's rule for this parameter (the kind's check, the signal's span)."""
    _, _, check = FAULT_KINDS[kind].params[name]
    spec_msg = contract.message(message)
    problem = check(value, spec_msg) if check else ""
    if not problem and signal and isinstance(value, float):
        bound = fault_param_range(kind, name, _signal_spec(contract, message, signal))
        if bound is not None:
            problem = bound.problem(value)
    return problem


def encode_fault(contract: Any, kind: str, target: FaultTarget, params: Mapping[str, Any]
                 ) -> int:
    """The raw ``BenchFault_Value`` of a request; :class:`ControlError` if it cannot travel.

    Parameters
    ----------
    kind : str
        Key of ``FAULT_KINDS``.
    target : FaultTarget
        A signal for signal faults, a whole message for frame faults.
    params : mapping
        The kind's parameters in their TOML units (a missing one takes the
        kind's default, as in a scenario).
    """
    if kind not in FAULT_KINDS:
        raise ControlError(f"unknown fault kind {kind!r} (one of {', '.join(FAULT_KINDS)})")
    message, signal = TARGETS[target]
    if (kind in SIGNAL_FAULTS) != bool(signal):
        need = "a signal (e.g. EncoderFeedback.Speed)" if kind in SIGNAL_FAULTS else \
            "a whole message (EncoderFeedback or PhaseCurrents)"
        raise ControlError(f"a {kind} fault needs {need} as its target, not "
                           f"{message + ('.' + signal if signal else '')}")
    spec = FAULT_KINDS[kind]
    unknown = sorted(set(params) - set(spec.params))
    if unknown:
        raise ControlError(f"a {kind} fault has no parameter {unknown[0]!r} "
                           f"(it takes {', '.join(spec.params) or 'none'})")
    if kind == "bit_flip" and ("bits" in params or "rate" in params):
        raise ControlError("bit_flip over the bus takes count (random bits in every frame); a "
                           "bits list or a rate does not fit the 8-byte BenchFault frame: "
                           "give them in a scenario's [[faults]]")
    values: dict[str, Any] = {}
    for name, (ptype, default, _) in spec.params.items():
        if kind == "bit_flip" and name != "count":
            continue
        if name in params:
            raw = params[name]
            try:
                value: Any = (float(raw) if ptype in (float, float | None)
                              else int(str(raw), 0) if isinstance(raw, str) else int(raw))
            except (TypeError, ValueError):
                raise ControlError(f"{kind} {name}={raw!r}: not a number") from None
        elif default is REQUIRED:
            raise ControlError(f"a {kind} fault needs {name}=VALUE")
        else:
            value = default
        if value is not None:
            problem = _param_problem(kind, name, value, contract, message, signal)
            if problem:
                raise ControlError(f"{kind} {name}: {problem}")
        values[name] = value
    if kind == "wrong_length":
        return int(values["dlc"]) + 256 * int(values["fill"])
    value = values[VALUE_PARAM[kind]]
    if value is None:
        return DEFAULT_RAW
    scale = value_scale(kind, _signal_spec(contract, message, signal) if signal else None)
    raw = round(value / scale)
    if not -_VALUE_MAX <= raw <= _VALUE_MAX:
        raise ControlError(f"{kind} {VALUE_PARAM[kind]}={value:g} does not fit BenchFault_Value "
                           f"(+-{_VALUE_MAX * scale:g} at {scale:g} a step)")
    return raw


def decode_fault(contract: Any, kind: str, target: FaultTarget, raw: int
                 ) -> tuple[dict[str, Any], str]:
    """The parameters of a received request, and ``""`` or why it is refused."""
    message, signal = TARGETS[target]
    if (kind in SIGNAL_FAULTS) != bool(signal):
        return {}, f"target {target.name} does not suit a {kind} fault"
    spec = FAULT_KINDS[kind]
    params: dict[str, Any] = {n: d for n, (_, d, _) in spec.params.items()}
    if kind == "wrong_length":
        if raw < 0:
            return {}, f"wrong_length value {raw} is negative"
        params["dlc"], params["fill"] = raw % 256, raw // 256
    else:
        name = VALUE_PARAM[kind]
        ptype, default, _ = spec.params[name]
        if raw == DEFAULT_RAW:
            if default is REQUIRED or default is not None:
                return {}, f"a {kind} fault has no default for {name}"
            params[name] = None
        else:
            scale = value_scale(kind, _signal_spec(contract, message, signal) if signal else None)
            params[name] = raw * scale if ptype in (float, float | None) else raw
    for name, value in params.items():
        if value is REQUIRED:
            return {}, f"a {kind} fault needs {name}"
        if value is None:
            continue
        problem = _param_problem(kind, name, value, contract, message, signal)
        if problem:
            return {}, f"{kind} {name}: {problem}"
    return params, ""


class CounterStore:
    """The OPERATOR node's alive counters across CLI invocations (one small JSON file).

    Each ``drive-emulator setpoint``/``inject``/``clear`` is a new process, but
    the plant refuses a frame that repeats the last counter it took: the tool
    keeps its counters per bus spec, as a node keeps them across sends.
    """

    def __init__(self, path: str | Path | None) -> None:
        self.path = None if path is None else Path(path)

    @staticmethod
    def default_path() -> Path:
        base = os.environ.get("XDG_STATE_HOME") or str(Path.home() / ".local" / "state")
        return Path(base) / "drive-emulator" / "operator-counters.json"

    def load(self, bus: str) -> dict[str, int]:
        if self.path is None or not self.path.exists():
            return {}
        try:
            return {k: int(v) for k, v in json.loads(self.path.read_text()).get(bus, {}).items()}
        except (OSError, ValueError, AttributeError):
            return {}

    def save(self, bus: str, counters: Mapping[str, int]) -> None:
        if self.path is None:
            return
        try:
            data = json.loads(self.path.read_text()) if self.path.exists() else {}
        except (OSError, ValueError):
            data = {}
        data[bus] = dict(counters)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_suffix(".tmp")
        tmp.write_text(json.dumps(data))
        tmp.replace(self.path)


class OperatorTool:
    """Packs the OPERATOR node's requests (``BenchControl``, ``BenchFault``).

    Parameters
    ----------
    contract : dbc.WireContract
    counters : mapping, optional
        The next alive counter of each message (from a :class:`CounterStore`).
    """

    def __init__(self, contract: Any, counters: Mapping[str, int] | None = None) -> None:
        self.contract = contract
        self._tx = {n: contract.transmitter(n) for n in OPERATOR_MESSAGES}
        self._next = {n: int((counters or {}).get(n, 0)) % 15 for n in OPERATOR_MESSAGES}

    def counters(self) -> dict[str, int]:
        """The next alive counter of each message (for :meth:`CounterStore.save`)."""
        return dict(self._next)

    def frame(self, name: str, values: Mapping[str, float], t: float = 0.0) -> can.Message:
        """Any *values* of an operator message, unchecked, with the next counter (tests)."""
        return self._pack(name, values, t)

    def _pack(self, name: str, values: Mapping[str, float], t: float) -> can.Message:
        counter = self._next[name]
        self._next[name] = (counter + 1) % 15
        return self._tx[name].pack(values, timestamp=t, counter=counter)

    def setpoint(self, *, speed: float | None = None, flux: float | None = None,
                 enable: bool | None = None, reset: bool = False, release: bool = False,
                 t: float = 0.0) -> list[can.Message]:
        """BenchControl frame(s): *speed* rad/s, *flux* Wb, None to leave as they are.

        A reset request is one frame without the bit (with the other changes),
        then :data:`RESET_CONFIRM_FRAMES` frames with it (the plant takes it
        only so repeated, counted from a frame without it); otherwise one frame.
        """
        for what, value in (("speed", speed), ("flux", flux)):
            if value is not None and not math.isfinite(value):
                raise ControlError(f"--{what}: {value} is not a number")
        spec = {s.name: s for s in self.contract.message("BenchControl").signals}
        for what, sig, value in (("speed", "SpeedRef", speed), ("flux", "FluxRef", flux)):
            s = spec[sig]
            if value is not None and not s.minimum <= value <= s.maximum:
                raise ControlError(f"{what} {value:g} {s.unit} is outside BenchControl.{sig}'s "
                                   f"[{s.minimum:g}, {s.maximum:g}] {s.unit}")
        values = {
            "Enable": int(EnableRequest.KEEP if enable is None else
                          EnableRequest.ENABLE if enable else EnableRequest.DISABLE),
            "ResetSafeState": int(reset), "Release": int(release),
            "SpeedRef": 0.0 if speed is None else speed, "FluxRef": 0.0 if flux is None else flux,
            "SetSpeed": int(speed is not None), "SetFlux": int(flux is not None),
        }
        if not reset:
            return [self._pack("BenchControl", values, t)]
        # the changes first in a frame without the bit: the plant counts a reset
        # run from a frame without it, so that a second reset (after one was
        # taken, or one refused while its cause was there) is a new run of
        # RESET_CONFIRM_FRAMES and not the tail of the last one
        frames = [self._pack("BenchControl", dict(values, ResetSafeState=0), t)]
        plain = dict(values, Enable=int(EnableRequest.KEEP), Release=0, SetSpeed=0, SetFlux=0)
        frames += [self._pack("BenchControl", plain, t) for _ in range(RESET_CONFIRM_FRAMES)]
        return frames

    def inject(self, kind: str, target: FaultTarget | str, params: Mapping[str, Any] | None = None,
               *, slot: int = 0, duration: float = 0.0, t: float = 0.0) -> can.Message:
        """BenchFault START of *kind* on *target* in *slot* for *duration* s (0: until cleared)."""
        target = parse_target(target) if isinstance(target, str) else FaultTarget(target)
        _check_slot(slot)
        dur = self.contract.message("BenchFault").signals
        dmax = next(s for s in dur if s.name == "Duration").maximum
        if not (math.isfinite(duration) and 0.0 <= duration <= dmax):
            raise ControlError(f"--duration {duration:g} s is outside [0, {dmax:g}] s "
                               "(0: until cleared)")
        raw = encode_fault(self.contract, kind, target, params or {})
        return self._pack("BenchFault", {
            "Action": int(FaultAction.START), "Slot": slot, "Kind": int(FaultKind[kind.upper()]),
            "Target": int(target), "Duration": duration, "Value": raw}, t)

    def clear(self, slot: int | None = None, *, t: float = 0.0) -> can.Message:
        """BenchFault CLEAR of *slot*, or CLEAR_ALL when *slot* is None."""
        if slot is not None:
            _check_slot(slot)
        action = FaultAction.CLEAR_ALL if slot is None else FaultAction.CLEAR
        return self._pack("BenchFault", {"Action": int(action), "Slot": slot or 0, "Kind": 0,
                                         "Target": 0, "Duration": 0.0, "Value": 0}, t)


def _check_slot(slot: int) -> None:
    if not 0 <= slot < RUNTIME_FAULT_SLOTS:
        raise ControlError(f"--slot {slot}: the plant has runtime fault slots "
                           f"0..{RUNTIME_FAULT_SLOTS - 1}")


@dataclass
class ControlStats:
    """What the plant node did with the operator's frames.

    Attributes
    ----------
    received : int
        Frames on the operator's identifiers.
    applied : int
        Requests applied.
    refused : dict
        Frames refused, by reason: a :class:`dbc.FrameStatus` name
        (``WRONG_CRC``, ``REPEATED``, ``OUT_OF_RANGE`` for a slot or kind
        outside the DBC's range, ...) or ``bad_request`` (a target that does
        not suit the kind, a parameter outside the kind's range).
    details : list
        ``(period, reason, detail)`` of the first refusals (at most 100).
    """

    received: int = 0
    applied: int = 0
    refused: dict[str, int] = field(default_factory=dict)
    details: list[tuple[int, str, str]] = field(default_factory=list)

    def refuse(self, k: int, reason: str, detail: str) -> None:
        self.refused[reason] = self.refused.get(reason, 0) + 1
        if len(self.details) < 100:
            self.details.append((k, reason, detail))

    def as_dict(self) -> dict:
        return {"received": self.received, "applied": self.applied,
                "refused": dict(self.refused),
                "refusals": [{"period": k, "reason": r, "detail": d} for k, r, d in self.details]}


class PlantControl:
    """The plant node's side of the operator's requests.

    :meth:`take` is called with each frame on an operator identifier received
    in period k; :meth:`apply` at the start of period k + 1 applies what was
    taken (set-point overrides, fault slots in *injector*) and records an
    :class:`emulator.scenario.Event` for each change (``events``).

    Attributes
    ----------
    speed_ref, flux_ref : float or None
        The operator's set-points (rad/s, Wb); None: the scenario's.
    enable : bool or None
        The operator's enable; None: the scenario's (enabled).
    """

    def __init__(self, scenario: Any, contract: Any, injector: Any) -> None:
        self.scenario = scenario
        self.contract = contract
        self.injector = injector
        self.rx = contract.receiver(OPERATOR_MAX_DELTA_COUNTER, names=OPERATOR_MESSAGES)
        self.ids = frozenset(contract.frame_id(n) for n in OPERATOR_MESSAGES)
        self.stats = ControlStats()
        self.events: list[Event] = []
        self._pending: list[tuple[str, Mapping[str, float]]] = []
        self.speed_ref: float | None = None
        self.flux_ref: float | None = None
        self.enable: bool | None = None
        self._reset_run = 0
        self._reset_frames = 0
        self.slots: list[Fault | None] = [None] * RUNTIME_FAULT_SLOTS
        self._planned_stop: dict[int, Event] = {}
        self._used = False

    @property
    def has_pending(self) -> bool:
        """Requests taken and not yet applied."""
        return bool(self._pending)

    def take(self, msg: can.Message, k: int) -> None:
        """Check one received operator frame of period *k*; queue it for period k + 1."""
        self.stats.received += 1
        res = self.rx.check(msg)
        if not res.usable:
            self.stats.refuse(k, res.status.name, res.detail)
            return
        v = res.values
        if res.name == "BenchFault":
            action = FaultAction(int(v["Action"]))
            if action is FaultAction.START:
                kind = FaultKind(int(v["Kind"])).name.lower()
                _, why = decode_fault(self.contract, kind, FaultTarget(int(v["Target"])),
                                      int(v["Value"]))
                if why:
                    self.stats.refuse(k, "bad_request", why)
                    return
        else:
            # the reset is a repeated request on this hop too: the bit in
            # RESET_CONFIRM_FRAMES consecutive checked frames after one without
            if v["ResetSafeState"] < 0.5:
                self._reset_run = 0
            elif self._reset_run >= 0:
                self._reset_run += 1
                if self._reset_run >= RESET_CONFIRM_FRAMES:
                    self._reset_run = -1
                    v = dict(v, _reset=1)
        self._pending.append((res.name, v))

    def apply(self, k: int, t: float) -> None:
        """Apply the requests taken in period k - 1, at the start of period *k* (time *t*, s)."""
        pending, self._pending = self._pending, []
        for name, v in pending:
            if name == "BenchFault":
                self._fault(v, t)
            else:
                self._setpoint(v, t)
            self.stats.applied += 1

    def _setpoint(self, v: Mapping[str, float], t: float) -> None:
        from emulator.scenario import RPM_TO_RAD_S

        if v["Release"] >= 0.5:
            self.speed_ref = self.flux_ref = self.enable = None
            self.events.append(Event(t, "speed_ref", "operator: the scenario's set-points again"))
        if v["SetSpeed"] >= 0.5:
            self.speed_ref = v["SpeedRef"]
            # the scenario's text for a step, so that reports read alike
            self.events.append(Event(t, "speed_ref", f"speed reference "
                                     f"{self.speed_ref / RPM_TO_RAD_S:.6g} rpm (step)"))
        if v["SetFlux"] >= 0.5:
            self.flux_ref = v["FluxRef"]
            self.events.append(Event(t, "operator", f"operator: flux reference {self.flux_ref:g} Wb"))
        req = EnableRequest(int(v["Enable"]))
        if req is not EnableRequest.KEEP:
            self.enable = req is EnableRequest.ENABLE
            self.events.append(Event(t, "operator", f"operator: drive {req.name.lower()}d"))
        if v.get("_reset"):
            self._reset_frames = RESET_CONFIRM_FRAMES
            self.events.append(Event(t, "operator", "operator: safe-state reset requested"))

    def reset_bit(self) -> int:
        """ResetSafeState for the BenchSetpoint frame being packed (counts the frames down)."""
        if self._reset_frames > 0:
            self._reset_frames -= 1
            return 1
        return 0

    def _fault(self, v: Mapping[str, float], t: float) -> None:
        action = FaultAction(int(v["Action"]))
        slots = (range(RUNTIME_FAULT_SLOTS) if action is FaultAction.CLEAR_ALL
                 else [int(v["Slot"])])
        for slot in slots:
            old = self.slots[slot]
            # the slot's planned end belongs to the fault in it now; once that
            # fault has run out the end did happen and its event stays
            planned = self._planned_stop.pop(slot, None)
            if old is not None and old.in_span(t):
                # ended early: its planned end (recorded at its start) did not happen
                if planned is not None:
                    self.events.remove(planned)
                self.events.append(Event(t, "fault_stop", f"{old.name} ends"))
            self.slots[slot] = None
            self.injector.set_runtime(slot, None)
        if action is not FaultAction.START:
            return
        slot = int(v["Slot"])
        kind = FaultKind(int(v["Kind"])).name.lower()
        target = FaultTarget(int(v["Target"]))
        message, signal = TARGETS[target]
        params, _ = decode_fault(self.contract, kind, target, int(v["Value"]))
        duration = float(v["Duration"])
        fault = Fault(name=f"slot{slot}", kind=kind, message=message, signal=signal, start=t,
                      stop=t + duration if duration > 0.0 else math.inf,
                      params=types.MappingProxyType(params), index=RUNTIME_SEED_KEY + slot)
        self.slots[slot] = fault
        self._used = True
        self.injector.set_runtime(slot, fault)
        # the scenario's texts (Scenario.events), so that the report's KPIs
        # (detection from the first fault_start on the speed) read them alike
        self.events.append(Event(t, "fault_start", f"{fault.name}: {fault.describe()}"))
        if fault.stop < self.scenario.duration:
            self._planned_stop[slot] = Event(fault.stop, "fault_stop", f"{fault.name} ends")
            self.events.append(self._planned_stop[slot])

    def active_slots(self, t: float) -> int:
        """Bit mask of the runtime slots whose fault acts at *t* (s) (the trace's ``runtime_faults``)."""
        if not self._used:
            return 0  # every period of a run without an operator: one attribute read
        return sum(1 << i for i, f in enumerate(self.slots) if f is not None and f.in_span(t))


def iter_frames(frames: Iterable[can.Message] | can.Message | None) -> list[can.Message]:
    """A list of frames from one, several or none."""
    if frames is None:
        return []
    if isinstance(frames, can.Message):
        return [frames]
    return list(frames)
