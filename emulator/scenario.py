"""A scenario file (TOML) -> a validated, frozen :class:`Scenario`.

A scenario says everything about a run (docs/design.md, Conventions): duration,
control period, pre-magnetisation, seed, the parameters of the motor, power
stage, encoder and current sensors, the set-points, the load profile, the
parameter changes and the faults on the wire. A bad file is refused here,
before the run starts, with one line that names the file and the key::

    paper-test2.toml: faults[0].signal: 'Sped' is not a signal of
    EncoderFeedback (Position, Speed, Edges)

Units are SI inside (s, rad/s, N·m, Wb, kg·m², N·m·s/rad). rpm is accepted
only at the file edge, as keys that say so (``speed_ref_rpm``), and is
converted once, here.

Schema (every key; anything else is refused)::

    name = "paper-test2"          # optional label, default: the file stem
    description = "..."           # optional
    duration = 18.0               # s, run length after t = 0
    control_period = 1e-3         # s, default 1e-3
    premagnetisation = 0.3        # s before t = 0, default 0.3
    seed = 2                      # int >= 0, seeds every random fault

    [motor]                       # fields of emulator.motor.MotorParams
    [power_stage]                 # fields of emulator.power_stage.PowerStageParams
    [encoder]                     # fields of emulator.encoder.EncoderParams
    [current_sensor]              # fields of emulator.current_sensor.CurrentSensorParams

    [setpoints]
    speed_ref_rpm = 1450.0        # or speed_ref (rad/s); applies from t = 0
    flux_ref = 1.0                # Wb
    controller_mode = "FTC"       # "FTC" | "FORCE_K1" | "FORCE_K2"
    fdi_enable = true
    [[setpoints.speed_changes]]   # optional, any number
    t = 8.0                       # s
    speed_ref_rpm = 1000.0        # or speed_ref (rad/s)
    ramp = 0.5                    # s from the old to the new value, 0 = step

    [[load]]                      # parts add up; any number
    kind = "step"                 # torque (N·m) from t on
    t = 1.0
    torque = 32.93
    # kind = "ramp":               t_start, t_end, torque (reached at t_end, held)
    # kind = "speed_proportional": coefficient (N·m·s/rad), t (default: always)
    # kind = "table":              t = [...], torque = [...] (linear, held at the ends)

    [[parameter_changes]]         # mechanics of the rotor from t on
    t = 6.0
    j_factor = 1.2                # or j (kg·m²): factor times the nominal J
    f_v_factor = 1.3              # or f_v (N·m·s/rad)

    [[faults]]                    # see emulator.fault_injection for every kind
    kind = "noise"
    message = "EncoderFeedback"
    signal = "Speed"
    start = 10.0                  # s
    stop = 18.0                   # s, optional: default to the end of the run
    sigma = 10.0                  # rad/s

    [[expect]]                    # requirements the bench checks; any number
    check = "detection_latency <= 0.050"   # grammar: dbc.verdicts; KPIs: emulator.verdicts
    comment = "..."               # optional

The file is checked by the typed model :class:`emulator.scenario_model.ScenarioFile`
(which also publishes the file's JSON Schema); this module builds the runtime
:class:`Scenario` from it.

Every number has a range (:func:`scenario_ranges`, :func:`fault_param_range`;
the wire's from ``dbc/drive.dbc``; docs/safety.md, "Configuration limits"),
refused outside with the range and why, so that a run cannot be unbounded or
physically meaningless by mistake.

Factors in ``[[parameter_changes]]`` are relative to the nominal values of
``[motor]``, not to the previous change, so that "J + 20 % at 6 s" reads the
same whatever came before.
"""

from __future__ import annotations

import importlib
import math
import tomllib
import types
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

from dbc.toml_model import validate_file

__all__ = [
    "ScenarioError",
    "Scenario",
    "Setpoints",
    "SpeedChange",
    "ParameterChange",
    "Intermittent",
    "Fault",
    "Event",
    "CONTROLLER_MODES",
    "SCENARIO_DIR",
    "load_scenario",
    "list_scenarios",
    "parse_scenario",
]

#: shipped scenarios, looked up by name (``load_scenario("paper-test2")``)
SCENARIO_DIR = Path(__file__).resolve().parent / "scenarios"

#: BenchSetpoint.ControllerMode value table of the DBC
CONTROLLER_MODES = ("FTC", "FORCE_K1", "FORCE_K2")

#: rpm -> rad/s, applied once at the file edge
RPM_TO_RAD_S = 2.0 * math.pi / 60.0

#: the node whose frames the fault injector can touch
EMULATOR_NODE = "EMULATOR"

#: s; control-period times within this of a fault boundary count as on it
TIME_TOLERANCE = 1e-9

#: E2E fields and the feedback's freshness (the period index, dbc/freshness.py): set by
#: the packer, faulted only through frame faults
E2E_SIGNALS = ("CRC", "Counter", "Freshness")


#: longest run or pre-magnetisation a scenario may ask for, s: a day. Far beyond any
#: bench run (the paper's tests last seconds), and it keeps every derived count
#: (periods, inner steps, SimSync's uint32 period index at the smallest period
#: the inner loop allows, 0.1 ms) finite and in range.
MAX_DURATION = 86400.0
#: s: the control periods a scenario may ask for: 0.1 ms (one step of the plant's
#: 10 kHz inner loop) to 10 ms, the range the ECU presets are checked at
#: (controller.preset.CONTROL_PERIODS)
MIN_CONTROL_PERIOD = 1e-4
MAX_CONTROL_PERIOD = 1e-2


class ScenarioError(ValueError):
    """A scenario file that cannot run; ``str()`` is one line naming file and key."""


@dataclass(frozen=True)
class Bound:
    """The allowed ``[lo, hi]`` of one scenario value (in its SI unit) and why."""

    lo: float
    hi: float
    unit: str
    why: str

    def problem(self, value: float) -> str:
        """``""`` inside, else ``"<value> is outside [lo, hi] unit: why"``."""
        if self.lo <= value <= self.hi:
            return ""
        unit = f" {self.unit}" if self.unit else ""
        shown = str(value) if isinstance(value, int) else f"{value:g}"
        return f"{shown} is outside [{self.lo:g}, {self.hi:g}]{unit}: {self.why}"


_MACHINE = "a machine parameter, bounded to what a drive can be"


def scenario_ranges(contract: Any) -> dict[str, Bound]:
    """Key path -> :class:`Bound` of every number a scenario can give (docs/safety.md).

    ``load.torque`` stands for every load part's torque, ``faults.<kind>.<param>``
    for a fault parameter (bounded by the faulted signal's own DBC range, see
    :func:`fault_param_range`). The limits of what goes on the wire are read
    from the contract, not written here.
    """
    torque = _signal(contract, "DriveFrame", "TorqueRef")
    phase = _signal(contract, "PhaseCurrents", "Ia")
    position = _signal(contract, "EncoderFeedback", "Position")
    counts = position.raw_max - position.raw_min + 1
    return {
        "duration": Bound(MIN_CONTROL_PERIOD, MAX_DURATION, "s", "a day at most, so that a run "
                          "is bounded (SimSync's uint32 period index stays in range)"),
        "premagnetisation": Bound(0.0, MAX_DURATION, "s", "a day at most, as the duration"),
        "control_period": Bound(MIN_CONTROL_PERIOD, MAX_CONTROL_PERIOD, "s",
                                "ten times the DBC's 1 ms cycle either way, the periods the "
                                "ECU presets are checked at"),
        "seed": Bound(0, 2**64 - 1, "", "a numpy seed word"),
        "motor.r_s": Bound(1e-3, 1e3, "Ohm", _MACHINE),
        "motor.r_r": Bound(1e-3, 1e3, "Ohm", _MACHINE),
        "motor.l_s": Bound(1e-5, 10.0, "H", _MACHINE),
        "motor.l_r": Bound(1e-5, 10.0, "H", _MACHINE),
        "motor.l_m": Bound(1e-5, 10.0, "H", _MACHINE),
        "motor.p": Bound(1, 50, "", "pole pairs of a machine"),
        "motor.j": Bound(1e-5, 1e3, "kg·m²", _MACHINE),
        "motor.f_v": Bound(0.0, 10.0, "N·m·s/rad", _MACHINE),
        "motor.p_rated": Bound(1.0, 1e7, "W", _MACHINE),
        "motor.v_rated": Bound(1.0, 1e5, "V", _MACHINE),
        "motor.i_rated": Bound(1e-3, 1e4, "A", _MACHINE),
        "motor.speed_rated": Bound(1e-3, 1e4, "rad/s", _MACHINE),
        "power_stage.v_dc": Bound(1.0, 1e5, "V", "a DC link of a drive"),
        "power_stage.i_max": Bound(1e-3, 1e4, "A", "a power stage's current limit"),
        "power_stage.f_inner": Bound(1e3, 1e6, "Hz", "the inner current loop's rate: above "
                                     "1 MHz a run's inner steps (f_inner x duration) are "
                                     "unbounded by mistake"),
        "power_stage.bandwidth_hz": Bound(1e-3, 2.5e5, "Hz", "below f_inner/4"),
        "encoder.lines": Bound(1, counts // 4, "lines", "x4 decoding: a revolution must fit "
                               "in the DBC Position field before the count wraps"),
        "encoder.counter_bits": Bound(2, 32, "bit", "width of the encoder's counter"),
        "encoder.delay_periods": Bound(0, 1000, "periods", "the encoder keeps this many "
                                       "periods of samples (as a delay fault: 1..1000)"),
        "encoder.mt_clock_hz": Bound(1e3, 1e9, "Hz", "a timer clock of an MT-method encoder"),
        "current_sensor.lsb": Bound(0.0, 1.0, "A", "an ADC step of a current sensor"),
        "current_sensor.noise_std": Bound(0.0, phase.maximum, "A", "beyond the PhaseCurrents "
                                          "field's range the noise is all clamping"),
        "current_sensor.offset": Bound(phase.minimum, phase.maximum, "A", "an offset the "
                                       "PhaseCurrents field can carry"),
        "current_sensor.full_scale": Bound(1e-3, phase.maximum, "A", "the sensor's range "
                                           "beyond the PhaseCurrents field is clamped on the "
                                           "wire"),
        "load.torque": Bound(-torque.maximum, torque.maximum, "N·m",
                             "a load the drive's torque (DriveFrame.TorqueRef) can oppose"),
        "load.coefficient": Bound(0.0, 100.0, "N·m·s/rad", "a braking load (< 0 feeds energy "
                                  "in); 100 N·m·s/rad already takes 327 N·m at 3.3 rad/s"),
    }


def fault_param_range(kind: str, param: str, signal: Any) -> Bound | None:
    """The :class:`Bound` of a signal fault's number, from the faulted signal's DBC range.

    A value beyond the signal's span only moves it into the transmitter's
    clamping, so nothing further is a different fault.
    """
    span = signal.maximum - signal.minimum
    unit = signal.unit
    why = f"the span of {signal.full_name} ({signal.minimum:g}..{signal.maximum:g} {unit})"
    table = {
        ("noise", "sigma"): Bound(0.0, span, unit, why),
        ("bias", "offset"): Bound(-span, span, unit, why),
        ("stuck", "value"): Bound(signal.minimum, signal.maximum, unit, why),
        ("drift", "rate"): Bound(-span / MIN_CONTROL_PERIOD, span / MIN_CONTROL_PERIOD,
                                 f"{unit}/s", why + " per 0.1 ms"),
        ("gain", "factor"): Bound(-100.0, 100.0, "", "a sensor gain error; beyond x100 the "
                                  "value is all clamping"),
    }
    return table.get((kind, param))


# ---------------------------------------------------------------- data classes


@dataclass(frozen=True)
class SpeedChange:
    """A change of the speed reference.

    Attributes
    ----------
    t : float
        Start of the change, s.
    speed_ref : float
        New mechanical speed reference, rad/s.
    ramp : float
        Duration of the linear ramp from the previous value, s; 0 is a step.
    """

    t: float
    speed_ref: float
    ramp: float = 0.0


@dataclass(frozen=True)
class Setpoints:
    """What the bench sends to the ECU (BenchSetpoint).

    Attributes
    ----------
    speed_ref : float
        Mechanical speed reference from t = 0, rad/s (0 during pre-magnetisation).
    flux_ref : float
        Rotor flux reference, Wb.
    controller_mode : str
        One of :data:`CONTROLLER_MODES`.
    fdi_enable : bool
        Whether the ECU evaluates the FDI residual.
    speed_changes : tuple of SpeedChange
        Later changes of the speed reference, in time order.
    """

    speed_ref: float
    flux_ref: float
    controller_mode: str = "FTC"
    fdi_enable: bool = True
    speed_changes: tuple[SpeedChange, ...] = ()

    def speed_ref_at(self, t: float) -> float:
        """Speed reference at time *t* (s), rad/s; 0 before t = 0."""
        if t < 0.0:
            # the rotor stands still while the flux builds up
            return 0.0
        value = self.speed_ref
        for change in self.speed_changes:
            if t < change.t:
                break
            if change.ramp > 0.0 and t < change.t + change.ramp:
                return value + (change.speed_ref - value) * (t - change.t) / change.ramp
            value = change.speed_ref
        return value


#: the load parts a scenario can name: the load model's own blocks (emulator/load.py)
LoadPart = Any


@dataclass(frozen=True)
class ParameterChange:
    """New rotor mechanics from *t* on, resolved to absolute values.

    Attributes
    ----------
    t : float
        Time of the change, s.
    j : float
        Total inertia from *t* on, kg·m².
    f_v : float
        Viscous friction coefficient from *t* on, N·m·s/rad.
    text : str
        How the file said it (``"J x1.2, f_v x1.3"``), for reports.
    """

    t: float
    j: float
    f_v: float
    text: str


@dataclass(frozen=True)
class Intermittent:
    """On/off gate of a fault: on for ``duty * period`` at the start of each period.

    Attributes
    ----------
    period : float
        Length of one on/off cycle, s; 0 means always on.
    duty : float
        Fraction of the cycle the fault is on, 0 < duty <= 1.
    """

    period: float = 0.0
    duty: float = 1.0

    def on(self, elapsed: float) -> bool:
        """Whether the fault is on *elapsed* seconds after its start."""
        if self.period <= 0.0:
            return True
        phase = math.fmod(elapsed, self.period) / self.period
        return phase < self.duty


@dataclass(frozen=True)
class Fault:
    """One fault on the wire; its effect is one of ``emulator.fault_injection``'s kinds.

    Attributes
    ----------
    name : str
        Unique label for the trace and the event log.
    kind : str
        Key of ``emulator.fault_injection.FAULT_KINDS`` (``"noise"``, ``"dropout"``, ...).
    message : str
        DBC message sent by the emulator (``"EncoderFeedback"``).
    signal : str
        Short signal name for signal faults (``"Speed"``), ``""`` for frame faults.
    start : float
        First time the fault acts, s.
    stop : float
        Time from which it no longer acts, s; ``math.inf``: to the end of the run.
    params : Mapping[str, Any]
        The kind's parameters (``{"sigma": 10.0}``), read-only.
    intermittent : Intermittent
        On/off gate inside [start, stop).
    index : int
        Position in the file's fault list; with the scenario seed it seeds the fault.
    """

    name: str
    kind: str
    message: str
    signal: str
    start: float
    stop: float
    params: Mapping[str, Any]
    intermittent: Intermittent = Intermittent()
    index: int = 0

    def in_span(self, t: float) -> bool:
        """Whether *t* (s) is in [start, stop), gate not considered."""
        # t = k*Ts - t_premag carries rounding error; a period that lands on
        # start within TIME_TOLERANCE belongs to the fault, on every machine
        return self.start - TIME_TOLERANCE <= t < self.stop - TIME_TOLERANCE

    def in_window(self, t: float) -> bool:
        """Whether *t* (s) is in [start, stop) and the intermittent gate is on."""
        return self.in_span(t) and self.intermittent.on(max(t - self.start, 0.0) + TIME_TOLERANCE)

    def describe(self) -> str:
        """One line: what, where and how much (``noise on EncoderFeedback.Speed (sigma=10)``)."""
        where = f"{self.message}.{self.signal}" if self.signal else self.message
        args = ", ".join(f"{k}={_fmt(v)}" for k, v in self.params.items())
        text = f"{self.kind} on {where}" + (f" ({args})" if args else "")
        if self.intermittent.period > 0.0:
            text += (
                f", intermittent {self.intermittent.duty:g} of {self.intermittent.period:g} s"
            )
        return text


@dataclass(frozen=True, order=True)
class Event:
    """A point in time worth marking in reports and the Rerun event log.

    Attributes
    ----------
    t : float
        Time, s.
    kind : str
        ``"speed_ref"``, ``"load"``, ``"parameter_change"``, ``"fault_start"``,
        ``"fault_stop"`` or ``"end"``.
    text : str
        One human-readable line.
    """

    t: float
    kind: str
    text: str


@dataclass(frozen=True)
class Scenario:
    """Everything about one run, validated.

    Attributes
    ----------
    name : str
        Scenario name (the file stem unless the file sets ``name``).
    source : Path
        File it was read from.
    description : str
        Free text.
    duration : float
        Run length after t = 0, s.
    control_period : float
        Control period Ts, s.
    premagnetisation : float
        Time before t = 0 during which the flux builds up, s.
    seed : int
        Root seed of every random fault.
    motor : emulator.motor.MotorParams
    power_stage : emulator.power_stage.PowerStageParams
    encoder : emulator.encoder.EncoderParams
    current_sensor : emulator.current_sensor.CurrentSensorParams
        The physics parameters, built from their tables by field name with
        every other field at its default.
    setpoints : Setpoints
        Bench set-points.
    load : tuple of emulator.load.LoadProfile
        Load parts (``Step``, ``Ramp``, ``SpeedProportional``, ``Table``), summed.
    parameter_changes : tuple of ParameterChange
        In time order.
    faults : tuple of Fault
        In file order (the order fixes their seeds).
    expect : tuple of emulator.verdicts.Requirement
        The ``[[expect]]`` requirements the bench checks after the run, in
        file order (grammar: :mod:`dbc.verdicts`).
    """

    name: str
    source: Path
    description: str
    duration: float
    control_period: float
    premagnetisation: float
    seed: int
    motor: Any
    power_stage: Any
    encoder: Any
    current_sensor: Any
    setpoints: Setpoints
    load: tuple[LoadPart, ...] = ()
    parameter_changes: tuple[ParameterChange, ...] = ()
    faults: tuple[Fault, ...] = ()
    expect: tuple[Any, ...] = ()

    @property
    def period_count(self) -> int:
        """Number of control periods k = 0 .. n-1 from -premagnetisation to duration."""
        return int(round((self.premagnetisation + self.duration) / self.control_period))

    def time_of(self, k: int) -> float:
        """Time of control period *k*: ``k * Ts - premagnetisation``, s."""
        return k * self.control_period - self.premagnetisation

    def load_torque(self, t: float, omega: float) -> float:
        """Load torque at time *t* (s) and speed *omega* (rad/s), N·m."""
        return self.load_profile().torque(t, omega)

    def mechanics_at(self, t: float) -> tuple[float, float]:
        """Rotor ``(j, f_v)`` at time *t* (s): kg·m², N·m·s/rad."""
        j, f_v = _nominal_mechanics(self.motor)
        for change in self.parameter_changes:
            if t >= change.t:
                j, f_v = change.j, change.f_v
        return j, f_v

    def load_profile(self) -> Any:
        """The load as an ``emulator.load.LoadProfile`` (a ``LoadSum``) for the plant."""
        return importlib.import_module("emulator.load").LoadSum(tuple(self.load))

    def mechanics_changes(self) -> tuple[Any, ...]:
        """The parameter changes as ``emulator.plant.MechanicsChange`` (absolute J, f_v)."""
        plant = importlib.import_module("emulator.plant")
        return tuple(
            plant.MechanicsChange(time=c.t, j=c.j, f_v=c.f_v) for c in self.parameter_changes
        )

    def rng(self, stream: str) -> Any:
        """A seeded ``numpy.random.Generator`` for the named *stream* (``"current_sensor"``).

        Derived from the scenario seed and a stable checksum of *stream*; the
        faults use ``(seed, fault index)``, a key of another length, so no
        stream repeats another.
        """
        import numpy as np

        return np.random.default_rng([self.seed, zlib.crc32(stream.encode()), 0])

    def plant(self, **integration: Any) -> Any:
        """A ``DrivePlant`` at ``t0 = -premagnetisation`` with this scenario's physics.

        The current sensors draw from ``self.rng("current_sensor")``.
        *integration* goes to ``DrivePlant`` (``method``, ``substeps``): the
        accuracy checks run the same scenario with other settings.
        """
        plant = importlib.import_module("emulator.plant")
        return plant.DrivePlant(
            self.motor,
            self.power_stage,
            self.encoder,
            self.current_sensor,
            self.load_profile(),
            rng=self.rng("current_sensor"),
            t0=-self.premagnetisation,
            control_period=self.control_period,
            mechanics_changes=self.mechanics_changes(),
            **integration,
        )

    def events(self) -> list[Event]:
        """The scenario's events in time order (stable: file order breaks ties)."""
        events: list[Event] = []
        sp = self.setpoints
        events.append(
            Event(0.0, "speed_ref", f"speed reference {_rpm(sp.speed_ref)} rpm, "
                  f"flux {sp.flux_ref:g} Wb, {sp.controller_mode}"
                  f"{'' if sp.fdi_enable else ', FDI off'}")
        )
        for ch in sp.speed_changes:
            how = f"ramp over {ch.ramp:g} s" if ch.ramp > 0.0 else "step"
            events.append(
                Event(ch.t, "speed_ref", f"speed reference {_rpm(ch.speed_ref)} rpm ({how})")
            )
        load = importlib.import_module("emulator.load")
        for part in self.load:
            if isinstance(part, load.Step):
                events.append(Event(part.time, "load", f"load step {part.final:+.4g} N·m"))
            elif isinstance(part, load.Ramp):
                events.append(
                    Event(part.t_start, "load",
                          f"load ramp to {part.torque_end:+.4g} N·m at {part.t_end:g} s")
                )
            elif isinstance(part, load.SpeedProportional):
                events.append(
                    Event(part.t_start, "load",
                          f"speed-proportional load {part.k:g} N·m·s/rad")
                )
            else:
                events.append(
                    Event(part.times[0], "load",
                          f"load table, {len(part.times)} points to {part.times[-1]:g} s")
                )
        for change in self.parameter_changes:
            events.append(
                Event(change.t, "parameter_change",
                      f"mechanics: {change.text} -> J = {change.j:.4g} kg·m², "
                      f"f_v = {change.f_v:.4g} N·m·s/rad")
            )
        for fault in self.faults:
            events.append(Event(fault.start, "fault_start", f"{fault.name}: {fault.describe()}"))
            if fault.stop < self.duration:
                events.append(Event(fault.stop, "fault_stop", f"{fault.name} ends"))
        events.append(Event(self.duration, "end", "end of run"))
        # sorted() is stable, so events at the same time keep the order above
        return sorted(events, key=lambda e: e.t)


def _rpm(omega: float) -> str:
    return f"{omega / RPM_TO_RAD_S:.6g}"


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, tuple):
        return "[" + ", ".join(_fmt(v) for v in value) + "]"
    return str(value)


# ------------------------------------------------------------------ loading


def list_scenarios() -> list[str]:
    """Names of the shipped scenarios (``emulator/scenarios/*.toml``), sorted."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def load_scenario(name_or_path: str | Path, contract: Any = None) -> Scenario:
    """Load a shipped scenario by name, or any scenario file by path.

    Parameters
    ----------
    name_or_path : str or Path
        ``"paper-test2"`` (looked up in :data:`SCENARIO_DIR`) or a path to a
        ``.toml`` file.
    contract : dbc.WireContract, optional
        Wire contract for the fault checks; default ``dbc.load_contract()``.

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        Unknown name, unreadable file or invalid content; one line.
    """
    text = str(name_or_path)
    looks_like_path = (
        isinstance(name_or_path, Path) or text.endswith(".toml") or "/" in text or "\\" in text
    )
    path = Path(text) if looks_like_path else SCENARIO_DIR / f"{text}.toml"
    if not path.is_file():
        if looks_like_path:
            raise ScenarioError(f"{path.name}: no such scenario file")
        raise ScenarioError(
            f"no scenario named {text!r} (shipped: {', '.join(list_scenarios()) or 'none'})"
        )
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ScenarioError(f"{path.name}: cannot read: {exc.strerror}") from exc
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{path.name}: not UTF-8 text ({exc.reason})") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path.name}: TOML syntax: {exc}") from exc
    except RecursionError:  # tomllib parses arrays and inline tables recursively
        raise ScenarioError(f"{path.name}: arrays or tables nested too deeply to read") from None
    try:
        return parse_scenario(data, source=path, contract=contract)
    except RecursionError:
        raise ScenarioError(f"{path.name}: values nested too deeply") from None


def parse_scenario(data: Mapping[str, Any], source: Path, contract: Any = None) -> Scenario:
    """Validate the parsed TOML *data* of the file *source* into a :class:`Scenario`.

    Parameters
    ----------
    data : mapping
        What ``tomllib`` read.
    source : Path
        The file, for the messages and ``Scenario.source``.
    contract : dbc.WireContract, optional
        The wire contract the faults are checked against; default
        ``dbc.load_contract()``.

    Raises
    ------
    ScenarioError
        On the first problem, naming ``source.name`` and the key.
    """
    if contract is None:
        from dbc import load_contract

        contract = load_contract()
    from emulator.scenario_model import ScenarioFile, scenario_context

    source = Path(source)
    model = validate_file(ScenarioFile, data, source, error=ScenarioError,
                          context=scenario_context(contract))
    return _scenario_of(model, source)


#: marks a fault parameter without default (fault_injection.FAULT_KINDS uses it)
REQUIRED = object()


def _scenario_of(model: Any, source: Path) -> Scenario:
    """The runtime :class:`Scenario` of a validated ``ScenarioFile``."""
    from emulator.verdicts import RequirementError, parse_expect

    load = importlib.import_module("emulator.load")
    sp = model.setpoints
    setpoints = Setpoints(
        speed_ref=sp.speed, flux_ref=sp.flux_ref, controller_mode=sp.controller_mode,
        fdi_enable=sp.fdi_enable,
        speed_changes=tuple(SpeedChange(t=c.t, speed_ref=c.speed, ramp=c.ramp)
                            for c in sp.speed_changes))
    parts = []
    for part in model.load:
        if part.kind == "step":
            parts.append(load.Step(time=part.t, final=part.torque, initial=0.0))
        elif part.kind == "ramp":
            parts.append(load.Ramp(t_start=part.t_start, t_end=part.t_end, torque_start=0.0,
                                   torque_end=part.torque))
        elif part.kind == "speed_proportional":
            t = -model.premagnetisation if part.t is None else part.t
            parts.append(load.SpeedProportional(k=part.coefficient, t_start=t))
        else:
            parts.append(load.Table(times=tuple(part.t), torques=tuple(part.torque)))
    changes = tuple(ParameterChange(t=ch.t, j=j, f_v=f_v, text=text) for ch, (j, f_v, text)
                    in zip(model.parameter_changes, model.mechanics()))
    faults = tuple(
        Fault(name=name, kind=f.kind, message=f.message, signal=getattr(f, "signal", ""),
              start=f.start, stop=f.stop_time,
              params=types.MappingProxyType(f.param_values()),
              intermittent=(Intermittent(period=f.intermittent.period, duty=f.intermittent.duty)
                            if f.intermittent is not None else Intermittent()),
              index=i)
        for i, (f, name) in enumerate(zip(model.faults, model.fault_names())))
    try:
        expect = parse_expect([e.model_dump() for e in model.expect], source.name,
                              (-model.premagnetisation, model.duration))
    except RequirementError as exc:
        raise ScenarioError(str(exc)) from None
    return Scenario(
        name=model.name or source.stem, source=source, description=model.description,
        duration=model.duration, control_period=model.control_period,
        premagnetisation=model.premagnetisation, seed=model.seed,
        motor=model.motor.build(), power_stage=model.power_stage.build(),
        encoder=model.encoder.build(), current_sensor=model.current_sensor.build(),
        setpoints=setpoints, load=tuple(parts), parameter_changes=changes, faults=faults,
        expect=expect)


def _nominal_mechanics(motor: Any) -> tuple[float, float]:
    """``(J, f_v)`` of the motor parameters, kg·m² and N·m·s/rad."""
    return float(motor.j), float(motor.f_v)


def _signal(contract: Any, message: str, short: str) -> Any:
    """The ``SignalSpec`` of *message*.*short* in the contract."""
    return next(s for s in contract.message(message).signals if s.name == short)


