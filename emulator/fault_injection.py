"""Faults on the wire: the emulator's frames as they leave the node.

The injector packs EncoderFeedback and PhaseCurrents from the plant's
measurements and applies the scenario's faults, each only inside its window
``[start, stop)`` (and, if it has one, the on phase of its intermittent gate).
Before start and after stop the frames are exactly the fault-free ones.

Two layers, as the ECU sees them (docs/design.md, "so that a corrupted frame is
told apart from a valid frame with a wrong value"):

- **signal faults** change a value *before* packing, so the frame's CRC and
  alive counter are valid and only the model-based FDI can see the fault;
- **frame faults** change the frame *after* packing (or its counter while
  packing), so the ECU's E2E, length and identifier checks see them.

Fault kinds and their TOML keys (besides ``kind``, ``message``, ``start``,
optional ``stop``, ``name`` and ``intermittent = {period = s, duty = 0..1}``)::

    signal faults (also need ``signal``; values in the signal's unit)
      noise          sigma = 10.0        additive N(0, sigma) per frame, sigma >= 0
      bias           offset = 5.0        value + offset
      gain           factor = 0.9        value * factor
      stuck          value = 0.0         hold *value*; without it, hold the
                                         value of the first period of the window
      drift          rate = 2.0          value + rate * (t - start), unit/s
    frame faults (whole frame, no ``signal``)
      dropout        rate = 1.0          drop each frame with probability rate
                                         (1.0, the default: a burst, all dropped)
      delay          periods = 3         send each frame k periods late (stale
                                         data, its own counter and freshness, so
                                         the ECU drops it as stale; the send time
                                         as timestamp); the first k periods of the
                                         window send nothing, frames still queued
                                         at stop are lost
      counter_frozen value = 5           alive counter held at *value* (0..15);
                                         without it, at the window's first value
      counter_skip   step = 2            alive counter advances by *step* (2..14)
                                         per frame instead of 1
      bit_flip       bits = [17, 40]     flip these payload bits (0 = LSB of
                     count = 1           byte 0); without bits, *count* distinct
                     rate = 1.0          random bits; each frame with probability
                                         rate. The CRC fails.
      wrong_length   dlc = 6, fill = 0   data truncated to, or padded with *fill*
                                         up to, dlc bytes (0..8, not the DBC length)
      foreign_id     arbitration_id = 0x123   the frame under another 11-bit id

Randomness: one ``numpy.random.Generator`` per fault, seeded from
``(scenario seed, fault index)``, so that adding a fault does not change the
noise of the others.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Mapping, Protocol

import can
import numpy as np

from dbc.freshness import FRESHNESS_MODULUS
from emulator.scenario import REQUIRED, Fault

__all__ = [
    "FAULT_KINDS",
    "SIGNAL_FAULTS",
    "FRAME_FAULTS",
    "FAULTABLE_MESSAGES",
    "FaultKind",
    "FaultInjector",
    "SIGNAL_UNIT",
    "MeasurementsLike",
]

#: messages the injector packs, and which measurement field feeds each signal
SIGNAL_SOURCES: Mapping[str, Mapping[str, str]] = {
    "EncoderFeedback": {"Position": "position_count", "Speed": "encoder_speed", "Edges": "edges"},
    "PhaseCurrents": {"Ia": "ia", "Ib": "ib", "Ic": "ic"},
}

#: the drive messages the emulator sends (SimSync is a lockstep artifact, not faulted)
FAULTABLE_MESSAGES = tuple(SIGNAL_SOURCES)

#: counter signals that wrap in the DBC (uint16): faulted values wrap the same way
WRAPPING_SIGNALS = {("EncoderFeedback", "Position"): 1 << 16, ("EncoderFeedback", "Edges"): 1 << 16}

#: lockstep artifact id (SimSync): a foreign id there would break the lockstep
_SIMSYNC_ID = 0x7F0

#: E2E Profile 1 alive counter: 0..14 valid, 15 sent only by a fault
_COUNTER_MODULO = 15

#: Pack the plant's frames (the feedback here, SimSync in emulator.node)
#: through ``Transmitter.compiled`` packers from positional values; False:
#: ``Transmitter.pack`` from a dict, the reference (the same bytes;
#: emulator.framepath switches both paths)
COMPILED_FRAMES = True


class MeasurementsLike(Protocol):
    """What :meth:`FaultInjector.frames` reads (``emulator.plant.Measurements``)."""

    position_count: float
    encoder_speed: float
    edges: float
    ia: float
    ib: float
    ic: float


Check = Callable[[Any, Any], str]


@dataclass(frozen=True)
class FaultKind:
    """Schema of one fault kind.

    Attributes
    ----------
    layer : str
        ``"signal"`` (value before packing) or ``"frame"`` (frame after packing).
    params : Mapping[str, tuple]
        Parameter name -> ``(type hint, default or REQUIRED, check)``; the check
        takes ``(value, MessageSpec)`` and returns a problem text or ``""``.
    units : Mapping[str, str]
        Parameter name -> its unit as ``drive-emulator list faults`` shows it:
        ``SIGNAL_UNIT`` for the faulted signal's DBC unit (the loader bounds
        such a value by that signal's range, ``scenario.fault_param_range``),
        ``-`` for a dimensionless number. One entry for every parameter.
    summary : str
        What the fault does, one line.
    """

    layer: str
    params: Mapping[str, tuple[Any, Any, Check | None]]
    units: Mapping[str, str]
    summary: str

    def __post_init__(self) -> None:
        # a parameter without a unit would be listed without one: refuse at import
        if set(self.units) != set(self.params):
            raise ValueError(f"units {sorted(self.units)} do not match params {sorted(self.params)}")


def _nonneg(v: float, _m: Any) -> str:
    return "" if v >= 0.0 else f"must be >= 0, not {v:g}"


def _probability(v: float, _m: Any) -> str:
    return "" if 0.0 < v <= 1.0 else f"must be in (0, 1], not {v:g}"


def _periods(v: int, _m: Any) -> str:
    return "" if 1 <= v <= 1000 else f"must be 1..1000 periods, not {v}"


def _counter_value(v: int | None, _m: Any) -> str:
    return "" if v is None or 0 <= v <= 15 else f"must be 0..15, not {v}"


def _step(v: int, _m: Any) -> str:
    return "" if 2 <= v <= 14 else f"must be 2..14 (1 is the normal sequence), not {v}"


def _bits(v: tuple[int, ...], m: Any) -> str:
    n = 8 * m.length
    for b in v:
        if not 0 <= b < n:
            return f"bit {b} is outside the {m.length}-byte payload of {m.name} (0..{n - 1})"
    if len(set(v)) != len(v):
        return "lists a bit twice (two flips cancel)"
    return ""


def _count(v: int, m: Any) -> str:
    n = 8 * m.length
    return "" if 1 <= v <= n else f"must be 1..{n}, not {v}"


def _dlc(v: int, m: Any) -> str:
    if not 0 <= v <= 8:
        return f"must be 0..8 (classic CAN), not {v}"
    if v == m.length:
        return f"{v} is the DBC length of {m.name}: that is no fault"
    return ""


def _byte(v: int, _m: Any) -> str:
    return "" if 0 <= v <= 255 else f"must be 0..255, not {v}"


def _foreign_id(v: int, m: Any) -> str:
    if not 0 <= v <= 0x7FF:
        return f"must be an 11-bit identifier 0..0x7FF, not {v:#x}"
    if v == m.frame_id:
        return f"{v:#x} is {m.name}'s own identifier: that is no fault"
    if v == _SIMSYNC_ID:
        return f"{v:#x} is SimSync, the lockstep marker: it would break the lockstep"
    return ""


#: unit of a signal fault's number: the faulted signal's own DBC unit
SIGNAL_UNIT = "signal unit"

#: every fault kind, by its TOML name
FAULT_KINDS: Mapping[str, FaultKind] = {
    "noise": FaultKind("signal", {"sigma": (float, REQUIRED, _nonneg)}, {"sigma": SIGNAL_UNIT},
                       "additive N(0, sigma) on the value of each frame"),
    "bias": FaultKind("signal", {"offset": (float, REQUIRED, None)}, {"offset": SIGNAL_UNIT},
                      "value + offset"),
    "gain": FaultKind("signal", {"factor": (float, REQUIRED, None)}, {"factor": "-"},
                      "value * factor"),
    "stuck": FaultKind("signal", {"value": (float | None, None, None)}, {"value": SIGNAL_UNIT},
                       "hold value; without it, the value of the window's first period"),
    "drift": FaultKind("signal", {"rate": (float, REQUIRED, None)}, {"rate": SIGNAL_UNIT + "/s"},
                       "value + rate * (t - start)"),
    "dropout": FaultKind("frame", {"rate": (float, 1.0, _probability)}, {"rate": "-"},
                         "drop each frame with probability rate (1.0: a burst, all dropped)"),
    "delay": FaultKind("frame", {"periods": (int, REQUIRED, _periods)}, {"periods": "periods"},
                       "send each frame periods late (stale: the ECU drops it)"),
    "counter_frozen": FaultKind("frame", {"value": (int | None, None, _counter_value)},
                                {"value": "-"},
                                "alive counter held at value (0..15); without it, at the "
                                "window's first value"),
    "counter_skip": FaultKind("frame", {"step": (int, 2, _step)}, {"step": "-"},
                              "alive counter advances by step (2..14) per frame instead of 1"),
    "bit_flip": FaultKind(
        "frame",
        {
            "bits": (tuple[int, ...], (), _bits),
            "count": (int, 1, _count),
            "rate": (float, 1.0, _probability),
        },
        {"bits": "bit index", "count": "bits", "rate": "-"},
        "flip these payload bits (0 = LSB of byte 0), or count random ones, in each frame "
        "with probability rate; the CRC fails",
    ),
    "wrong_length": FaultKind("frame", {"dlc": (int, REQUIRED, _dlc), "fill": (int, 0, _byte)},
                              {"dlc": "bytes", "fill": "-"},
                              "data truncated to, or padded with fill up to, dlc bytes"),
    "foreign_id": FaultKind("frame", {"arbitration_id": (int, REQUIRED, _foreign_id)},
                            {"arbitration_id": "-"}, "the frame under another 11-bit identifier"),
}

SIGNAL_FAULTS = frozenset(k for k, v in FAULT_KINDS.items() if v.layer == "signal")
FRAME_FAULTS = frozenset(k for k, v in FAULT_KINDS.items() if v.layer == "frame")
#: frame faults that act while packing (the forced alive counter), not after
COUNTER_FAULTS = frozenset({"counter_frozen", "counter_skip"})


class _State:
    """Mutable per-fault state: its generator and what it holds between periods."""

    def __init__(self, fault: Fault, seed: int) -> None:
        self.fault = fault
        # (seed, index) -> an independent stream per fault (SeedSequence spawning by key)
        self.rng = np.random.default_rng([seed, fault.index])
        self.held: float | None = None  # stuck value / frozen counter, set at window start
        self.count = 0  # frames seen in the window (counter_skip)
        self.queue: deque[can.Message] = deque()  # delay

    def leave_window(self) -> None:
        # after stop the fault leaves nothing behind: queued frames are lost,
        # a later window (none today) would start afresh
        self.held = None
        self.count = 0
        self.queue.clear()


class FaultInjector:
    """Packs the emulator's frames of one control period and applies the faults.

    Parameters
    ----------
    faults : iterable of Fault
        Usually ``scenario.faults``; each keeps its file index for its seed.
    seed : int
        Root seed (``scenario.seed``).
    contract : dbc.WireContract, optional
        Default ``dbc.load_contract()``.

    Notes
    -----
    The alive counter of each frame is forced (``tx.pack(counter=N)``) to the
    period index k mod 15, and the Freshness field is k mod 16
    (:mod:`dbc.freshness`): both follow the period whatever a fault does, so
    that after a fault the frames are exactly the fault-free ones, and the
    ECU can tell a frame's age (a ``delay`` fault's frames carry the period
    they were made in).
    """

    def __init__(self, faults: Iterable[Fault], seed: int, *, contract: Any = None) -> None:
        if contract is None:
            from dbc import load_contract

            contract = load_contract()
        self.contract = contract
        self.faults: tuple[Fault, ...] = tuple(faults)
        for f in self.faults:
            if f.kind not in FAULT_KINDS:
                raise ValueError(f"{f.name}: unknown fault kind {f.kind!r}")
            if f.message not in SIGNAL_SOURCES:
                raise ValueError(f"{f.name}: the injector does not send {f.message!r}")
        self._tx = {name: contract.transmitter(name) for name in SIGNAL_SOURCES}
        # per message: its compiled packer (sources' signals, then Freshness;
        # the counter forced), the measurement attributes, the wrapping
        # signals by argument index
        self._packers = {}
        for name, sources in SIGNAL_SOURCES.items():
            sigs = tuple(sources)
            self._packers[name] = (
                self._tx[name].compiled(sigs + ("Freshness",), forced_counter=True),
                tuple(sources.values()),
                tuple((sigs.index(sig), modulo) for (msg_name, sig), modulo
                      in WRAPPING_SIGNALS.items() if msg_name == name))
        self._states = [_State(f, seed) for f in self.faults]
        self._seed = seed
        self._scenario_faults = self.faults
        # runtime slot -> its state (emulator.control: the operator's BenchFault)
        self._runtime: dict[int, _State] = {}
        self._build_plan()

    def _build_plan(self) -> None:
        # per message, prepared once (frames() runs every period; again when a
        # runtime slot changes): its signal sources, the fault states acting on
        # it by layer, its wrapping signals
        states = self._states + [self._runtime[s] for s in sorted(self._runtime)]
        self.faults = self._scenario_faults + tuple(st.fault for st in states[len(self._states):])
        self._plan = tuple(
            (name, tuple(sources.items()),
             tuple(s for s in states if s.fault.message == name and s.fault.kind in SIGNAL_FAULTS),
             tuple(s for s in states if s.fault.message == name and s.fault.kind in COUNTER_FAULTS),
             tuple(s for s in states if s.fault.message == name
                   and s.fault.kind in FRAME_FAULTS - COUNTER_FAULTS),
             tuple((sig, modulo) for (msg_name, sig), modulo in WRAPPING_SIGNALS.items()
                   if msg_name == name),
             self._packers[name])
            for name, sources in SIGNAL_SOURCES.items())

    def set_runtime(self, slot: int, fault: Fault | None) -> None:
        """Put *fault* into runtime *slot* (None: empty it), acting from the next :meth:`frames`.

        A runtime fault acts after the scenario's faults on the same message;
        its generator is seeded from ``(seed, fault.index)`` like a scenario
        fault's (emulator.control gives slot s the index 1000 + s). Emptying a
        slot drops its state (a delay's queued frames are lost, as at a stop).
        """
        if fault is None:
            self._runtime.pop(slot, None)
        else:
            if fault.kind not in FAULT_KINDS or fault.message not in SIGNAL_SOURCES:
                raise ValueError(f"{fault.name}: not a fault the injector can apply")
            self._runtime[slot] = _State(fault, self._seed)
        self._build_plan()

    @classmethod
    def from_scenario(cls, scenario: Any, contract: Any = None) -> "FaultInjector":
        """The injector of ``scenario.faults`` seeded with ``scenario.seed``."""
        return cls(scenario.faults, scenario.seed, contract=contract)

    @property
    def clamped(self) -> int:
        """Signal values clamped to their DBC range so far (all messages)."""
        return sum(tx.clamped for tx in self._tx.values())

    def active(self, t: float) -> list[str]:
        """Names of the faults acting at time *t* (s), in file order."""
        return [f.name for f in self.faults if f.in_window(t)]

    def frames(self, k: int, t: float, measurements: MeasurementsLike) -> list[can.Message]:
        """The frames of control period *k* at time *t* (s), faults applied.

        Parameters
        ----------
        k : int
            Control period index, >= 0: the alive counter (k mod 15) and the
            Freshness (k mod 16) of the frames. The windows use *t*.
        t : float
            Simulated time of the period, s; also the frames' timestamp.
        measurements : Measurements
            Any object with ``position_count`` (counts), ``encoder_speed``
            (rad/s), ``edges`` (counts), ``ia``, ``ib``, ``ic`` (A).

        Returns
        -------
        list of can.Message
            EncoderFeedback then PhaseCurrents, minus dropped or delayed
            frames, plus delayed frames that are due.
        """
        out: list[can.Message] = []
        freshness = k % FRESHNESS_MODULUS
        compiled = COMPILED_FRAMES
        for (name, sources, signal_states, counter_states, frame_states, wrapping,
             (packer, attrs, wrap_at)) in self._plan:
            if compiled and not signal_states:
                # no signal fault on this message: positional values, no dict
                args = [float(getattr(measurements, attr)) for attr in attrs]
                for i, modulo in wrap_at:
                    args[i] = float(int(round(args[i])) % modulo)
            else:
                values = {sig: float(getattr(measurements, attr)) for sig, attr in sources}
                for st in signal_states:
                    self._signal_fault(st, t, values)
                for sig, modulo in wrapping:
                    values[sig] = float(int(round(values[sig])) % modulo)
                args = None
            counter = k % _COUNTER_MODULO
            for st in counter_states:
                counter = self._counter_fault(st, t, counter)
            frame: can.Message | None
            if compiled:
                if args is None:
                    args = [values[sig] for sig, _ in sources]
                frame = packer(*args, freshness, counter, t)
            else:
                values["Freshness"] = freshness
                frame = self._tx[name].pack(values, timestamp=t, counter=counter)
            for st in frame_states:
                if frame is None:
                    break
                frame = self._frame_fault(st, t, frame)
            if frame is not None:
                out.append(frame)
        return out

    # -- the faults, one method a layer

    def _signal_fault(self, st: _State, t: float, values: dict[str, float]) -> None:
        f = st.fault
        if not f.in_span(t):
            st.leave_window()
            return
        sig = f.signal
        if f.kind == "stuck" and st.held is None:
            # the value at fault start, whether or not an intermittent gate is on
            given = f.params["value"]
            st.held = values[sig] if given is None else float(given)
        if not f.in_window(t):
            return
        p = f.params
        if f.kind == "noise":
            values[sig] += p["sigma"] * float(st.rng.standard_normal())
        elif f.kind == "bias":
            values[sig] += p["offset"]
        elif f.kind == "gain":
            values[sig] *= p["factor"]
        elif f.kind == "stuck":
            values[sig] = st.held
        elif f.kind == "drift":
            values[sig] += p["rate"] * max(t - f.start, 0.0)

    def _counter_fault(self, st: _State, t: float, counter: int) -> int:
        f = st.fault
        if not f.in_span(t):
            st.leave_window()
            return counter
        if f.kind == "counter_frozen":
            if st.held is None:
                given = f.params["value"]
                st.held = counter if given is None else given
            return int(st.held) if f.in_window(t) else counter
        # counter_skip: each frame in the window jumps (step - 1) further
        if f.in_window(t):
            st.count += 1
        return (counter + (f.params["step"] - 1) * st.count) % _COUNTER_MODULO

    def _frame_fault(self, st: _State, t: float, frame: can.Message) -> can.Message | None:
        f = st.fault
        if not f.in_span(t):
            st.leave_window()
            return frame
        p = f.params
        if f.kind == "dropout":
            # one draw per period in the window: the stream does not depend on the gate
            drop = float(st.rng.random()) < p["rate"]
            return None if drop and f.in_window(t) else frame
        if f.kind == "bit_flip":
            n = 8 * len(frame.data)
            hit = float(st.rng.random()) < p["rate"]
            bits = p["bits"] or tuple(int(b) for b in st.rng.choice(n, size=p["count"], replace=False))
            if not (hit and f.in_window(t)):
                return frame
            data = bytearray(frame.data)
            for b in bits:
                data[b // 8] ^= 1 << (b % 8)
            return _copy(frame, data=data)
        if not f.in_window(t):
            if f.kind == "delay":
                # an intermittent gate's off phase ends the delay like a stop does
                st.queue.clear()
            return frame
        if f.kind == "delay":
            st.queue.append(frame)
            if len(st.queue) <= p["periods"]:
                return None
            late = st.queue.popleft()
            return _copy(late, timestamp=frame.timestamp)
        if f.kind == "wrong_length":
            dlc = p["dlc"]
            data = bytearray(frame.data[:dlc])
            data.extend([p["fill"]] * (dlc - len(data)))
            return _copy(frame, data=data)
        if f.kind == "foreign_id":
            return _copy(frame, arbitration_id=p["arbitration_id"])
        raise RuntimeError(f"unhandled frame fault {f.kind}")  # FAULT_KINDS and this must agree


def _copy(frame: can.Message, **changes: Any) -> can.Message:
    """A new frame like *frame* with *changes* (``data`` also sets the dlc)."""
    fields = {
        "timestamp": frame.timestamp,
        "arbitration_id": frame.arbitration_id,
        "is_extended_id": frame.is_extended_id,
        "data": bytearray(frame.data),
    }
    fields.update(changes)
    fields["dlc"] = len(fields["data"])
    return can.Message(**fields)

