"""The scenario file (TOML) as a typed model: :class:`ScenarioFile`.

The model describes the file: its keys, their types and units, defaults, the
fixed bounds, and the rules across keys (times within the run, ``stop``
after ``start``, exactly one of ``speed_ref`` and ``speed_ref_rpm``). Bounds
that come from the wire contract (``dbc/drive.dbc``: set-point ranges, the
faulted signal's span, :func:`emulator.scenario.scenario_ranges`) are
checked against the contract the loader passes in ``context``
(:func:`scenario_context`); the JSON Schema carries the default contract's
bounds, built at import. :mod:`emulator.scenario` validates a file into this
model and builds its runtime :class:`~emulator.scenario.Scenario` from it.

The physics tables are generated from the parameter dataclasses
(``MotorParams``, ...) and each fault kind's table from
:data:`emulator.fault_injection.FAULT_KINDS`, so that a new field or a new
fault kind is defined once and appears in the schema with its parameters.
"""

import dataclasses
import functools
import math
import re
import types
import typing
from typing import Annotated, Any, Literal, Optional, Union

from pydantic import (AfterValidator, BeforeValidator, Discriminator, Field, Tag,
                      ValidationInfo, create_model, model_validator)

from dbc.toml_model import ProblemAt, TomlModel, toml_type_name
from emulator.current_sensor import CurrentSensorParams
from emulator.encoder import EncoderParams
from emulator.fault_injection import FAULT_KINDS, FAULTABLE_MESSAGES, FRAME_FAULTS, SIGNAL_FAULTS
from emulator.motor import MotorParams
from emulator.power_stage import PowerStageParams
from emulator.scenario import (CONTROLLER_MODES, E2E_SIGNALS, EMULATOR_NODE, REQUIRED,
                               RPM_TO_RAD_S, _signal, fault_param_range, scenario_ranges)

__all__ = ["ScenarioFile", "SCHEMA_TITLE", "SCHEMA_DESCRIPTION", "scenario_context"]

SCHEMA_TITLE = "drive-emulator scenario"
SCHEMA_DESCRIPTION = ("One run of the drive emulator bench: duration, physics, set-points, "
                      "load, parameter changes, faults on the wire and the expected verdicts.")


# -- the contract's bounds -------------------------------------------------------

def scenario_context(contract: Any) -> dict[str, Any]:
    """The ``context`` :class:`ScenarioFile` is validated with: *contract* and its bounds."""
    speed = _signal(contract, "BenchSetpoint", "SpeedRef")
    return {"contract": contract, "ranges": scenario_ranges(contract),
            "speed_limit": min(abs(speed.minimum), abs(speed.maximum)),
            "flux_max": _signal(contract, "BenchSetpoint", "FluxRef").maximum}


@functools.lru_cache(maxsize=1)
def _default_context() -> dict[str, Any]:
    from dbc import load_contract

    return scenario_context(load_contract())


def _env(info: ValidationInfo) -> dict[str, Any]:
    # without a context (a plain model_validate) the default contract's bounds apply
    return info.context if info.context and "ranges" in info.context else _default_context()


_DEFAULT = _default_context()


def _ranged(tp: Any, key: str, description: str | None = None) -> Any:
    """*tp* bounded by ``scenario_ranges()[key]``: checked against the context's contract."""
    bound = _DEFAULT["ranges"][key]

    def check(value: Any, info: ValidationInfo) -> Any:
        problem = _env(info)["ranges"][key].problem(value)
        if problem:
            raise ValueError(problem)
        return value

    extra = {"minimum": bound.lo, "maximum": bound.hi}
    return Annotated[tp, Field(description=description, json_schema_extra=extra),
                     AfterValidator(check)]


def _time(description: str) -> Any:
    # the run window [-premagnetisation, duration] is checked by ScenarioFile, which knows both
    return Annotated[float, Field(description=f"{description}, s; within [-premagnetisation, "
                                              "duration]")]


# -- physics tables, generated from the parameter dataclasses ---------------------

def _doc_lines(cls: type) -> dict[str, str]:
    """Field -> first line of its numpy-style ``Parameters`` entry (units in brackets)."""
    lines = (cls.__doc__ or "").splitlines()
    out = {}
    for line, following in zip(lines, lines[1:]):
        match = re.match(r"\s*(\w+) : ", line)
        if match:
            out[match.group(1)] = following.strip()
    return out


def _toml_type(hint: Any, key: str | None) -> Any:
    """The file's type for a dataclass field's *hint*: arrays for tuples, *key*'s bounds."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint in (float, int):
        return _ranged(hint, key) if key in _DEFAULT["ranges"] else hint
    if hint in (bool, str) or origin is Literal:
        return hint
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return list[_toml_type(args[0], key)]  # type: ignore[misc]
        if len(set(args)) == 1:
            return Annotated[list[_toml_type(args[0], key)],  # type: ignore[misc]
                             Field(min_length=len(args), max_length=len(args))]
    if origin in (Union, types.UnionType):
        members = [a for a in args if a is not type(None)]
        if len(members) < len(args) and len(members) == 1:
            return Optional[_toml_type(members[0], key)]
        scalars = [a for a in members if typing.get_origin(a) not in (tuple, list)]
        if len(scalars) == 1 and len(members) == 2:
            # a number or an array: told apart by the TOML type, so that the message
            # speaks of the one the file meant (tags are the types' names: the key path
            # leaves them out)
            scalar = scalars[0].__name__
            tagged = tuple(Annotated[_toml_type(a, key), Tag(scalar if a in scalars else "list")]
                           for a in members)
            return Annotated[Union[tagged],  # type: ignore[valid-type]
                             Discriminator(lambda v: "list" if isinstance(v, list) else scalar)]
    # a new kind of field must get a file type here, not pass unchecked
    raise TypeError(f"emulator/scenario_model.py: no TOML type for {hint!r} ({key})")


class _ParamsTable(TomlModel):
    """A physics table: fields of its dataclass, every other field at its default."""

    params_class: typing.ClassVar[type]

    def build(self) -> Any:
        """The dataclass, from the keys the file gives (tuples for arrays)."""
        kwargs = {k: tuple(v) if isinstance(v, list) else v
                  for k, v in self if k in self.model_fields_set}
        return self.params_class(**kwargs)

    @model_validator(mode="after")
    def _invariants(self) -> "_ParamsTable":
        # the dataclass checks its own invariants (l_m**2 < l_s*l_r, ...): its words,
        # on one line, at the key it names
        try:
            self.build()
        except (ValueError, TypeError) as exc:
            text = " ".join(str(exc).split())
            name = self.params_class.__name__
            given = sorted(self.model_fields_set)
            bad = [k for k in given if re.search(rf"(?<![\w.]){re.escape(name)}\.{k}\b", text)]
            if not bad:
                bad = [k for k in given if re.search(rf"\b{re.escape(k)}\b", text)]
            raise ProblemAt(bad[:1] if len(bad) == 1 else (), text) from None
        return self


def _params_model(cls: type, table: str) -> type[_ParamsTable]:
    hints = typing.get_type_hints(cls)
    docs = _doc_lines(cls)
    fields: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        if f.init:
            default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
            fields[f.name] = (_toml_type(hints[f.name], f"{table}.{f.name}"),
                              Field(default, description=docs.get(f.name)))
    model = create_model(f"{cls.__name__}Table", __base__=_ParamsTable,
                         __doc__=f"[{table}]: fields of {cls.__module__}.{cls.__name__}",
                         **fields)
    model.params_class = cls
    return model


MotorTable = _params_model(MotorParams, "motor")
PowerStageTable = _params_model(PowerStageParams, "power_stage")
EncoderTable = _params_model(EncoderParams, "encoder")
CurrentSensorTable = _params_model(CurrentSensorParams, "current_sensor")


# -- set-points --------------------------------------------------------------------

_SPEED = _DEFAULT["speed_limit"]


class _Speed(TomlModel):
    """``speed_ref`` (rad/s) or ``speed_ref_rpm``: exactly one, in BenchSetpoint.SpeedRef's range."""

    model_config = {"json_schema_extra": {"oneOf": [{"required": ["speed_ref"]},
                                                    {"required": ["speed_ref_rpm"]}]}}

    speed_ref: Optional[float] = Field(None, description="speed reference, rad/s (mechanical)",
                                       json_schema_extra={"minimum": -_SPEED, "maximum": _SPEED})
    speed_ref_rpm: Optional[float] = Field(
        None, description="speed reference, rpm (mechanical); or speed_ref",
        json_schema_extra={"minimum": -_SPEED / RPM_TO_RAD_S, "maximum": _SPEED / RPM_TO_RAD_S})

    @property
    def speed(self) -> float:
        """The speed reference, rad/s."""
        return self.speed_ref if self.speed_ref is not None else self.speed_ref_rpm * RPM_TO_RAD_S

    @model_validator(mode="after")
    def _one_speed(self, info: ValidationInfo) -> "_Speed":
        if self.speed_ref is not None and self.speed_ref_rpm is not None:
            raise ProblemAt(("speed_ref_rpm",), "give speed_ref or speed_ref_rpm, not both")
        if self.speed_ref is None and self.speed_ref_rpm is None:
            raise ProblemAt(("speed_ref",), "missing (speed_ref in rad/s or speed_ref_rpm)")
        limit = _env(info)["speed_limit"]
        if abs(self.speed) > limit:
            key = "speed_ref" if self.speed_ref is not None else "speed_ref_rpm"
            raise ProblemAt((key,), f"{self.speed:.5g} rad/s is outside the BenchSetpoint.SpeedRef "
                                    f"range +-{limit:g} rad/s")
        return self


class SpeedChangeTable(_Speed):
    """``[[setpoints.speed_changes]]``: a later step or ramp of the speed reference."""

    t: float = Field(description="start of the change, s; within [0, duration]")
    ramp: float = Field(0.0, ge=0.0, description="s from the old to the new value, 0 = step")


def _flux(value: float, info: ValidationInfo) -> float:
    top = _env(info)["flux_max"]
    if not 0.0 < value <= top:
        raise ValueError(f"must be in (0, {top:g}] Wb, not {value:g}")
    return value


def _string(value: Any) -> Any:
    # a number where a mode's name belongs is a type error, said as such
    if not isinstance(value, str):
        raise ValueError(f"must be a string, not {toml_type_name(value)} (one of "
                         f"{', '.join(map(repr, CONTROLLER_MODES))})")
    return value


class SetpointsTable(_Speed):
    """``[setpoints]``: what the bench sends to the ECU (BenchSetpoint), from t = 0."""

    flux_ref: Annotated[float, AfterValidator(_flux)] = Field(
        description="rotor flux reference, Wb",
        json_schema_extra={"exclusiveMinimum": 0.0, "maximum": _DEFAULT["flux_max"]})
    controller_mode: Annotated[Literal[CONTROLLER_MODES],  # type: ignore[valid-type]
                               BeforeValidator(_string)] = Field(
        "FTC", description="FTC switches on a fault; FORCE_K1 / FORCE_K2 hold one controller")
    fdi_enable: bool = Field(True, description="whether the ECU evaluates the FDI residual")
    speed_changes: list[SpeedChangeTable] = Field([], description="in time order, not overlapping")


# -- load ---------------------------------------------------------------------------

_TORQUE = "load torque, N·m"


class StepLoad(TomlModel):
    """A torque from t on."""

    kind: Literal["step"]
    t: _time("time of the step")
    torque: _ranged(float, "load.torque", _TORQUE)


class RampLoad(TomlModel):
    """A torque rising linearly from 0 at t_start to torque at t_end, then held."""

    kind: Literal["ramp"]
    t_start: _time("start of the ramp")
    t_end: _time("end of the ramp")
    torque: _ranged(float, "load.torque", _TORQUE)

    @model_validator(mode="after")
    def _after_start(self) -> "RampLoad":
        if self.t_end <= self.t_start:
            raise ProblemAt(("t_end",), f"must be after t_start ({self.t_start:g} s), "
                                        f"not {self.t_end:g}")
        return self


class SpeedProportionalLoad(TomlModel):
    """A braking torque coefficient times the speed, from t on (default: always)."""

    kind: Literal["speed_proportional"]
    coefficient: _ranged(float, "load.coefficient", "N·m·s/rad")
    t: Optional[_time("start")] = None


class TableLoad(TomlModel):
    """A torque table: linear between the points, held at the ends."""

    kind: Literal["table"]
    t: list[float] = Field(description="times, s, strictly increasing, within the run")
    torque: list[_ranged(float, "load.torque", _TORQUE)] = Field(description="N·m, one per time")

    @model_validator(mode="after")
    def _points(self) -> "TableLoad":
        if len(self.t) != len(self.torque) or len(self.t) < 2:
            raise ProblemAt(("torque",), f"needs as many values as t, at least 2 ({len(self.t)} "
                                         f"times, {len(self.torque)} torques)")
        for i in range(1, len(self.t)):
            if self.t[i] <= self.t[i - 1]:
                raise ProblemAt(("t", i), "times must be strictly increasing")
        return self


_LOAD_KINDS = {"step": StepLoad, "ramp": RampLoad, "speed_proportional": SpeedProportionalLoad,
               "table": TableLoad}


def _known_kind(kinds: typing.Collection[str], what: str,
                frame_kinds: typing.Collection[str] = ()) -> Any:
    """A tagged table's ``kind`` checked first, so that the message names ``[i].kind``.

    A *frame_kinds* table with a ``signal`` is told why, not only that the key is unknown.
    """

    def check(value: Any) -> Any:
        if isinstance(value, dict):
            kind = value.get("kind")
            if kind is None:
                raise ProblemAt(("kind",), "missing")
            if not isinstance(kind, str):
                raise ProblemAt(("kind",), f"must be a string, not {toml_type_name(kind)}")
            if kind not in kinds:
                raise ProblemAt(("kind",), f"{kind!r} is not a {what} ({', '.join(kinds)})")
            if kind in frame_kinds and "signal" in value:
                raise ProblemAt(("signal",), f"a {kind} fault acts on the whole frame, not on a "
                                             "signal")
        return value

    return BeforeValidator(check)


LoadPart = Annotated[Union[tuple(_LOAD_KINDS.values())],  # type: ignore[valid-type]
                     Field(discriminator="kind"), _known_kind(_LOAD_KINDS, "load kind")]


# -- parameter changes ----------------------------------------------------------------

class ParameterChangeTable(TomlModel):
    """New rotor mechanics from t on; factors are of the nominal ``[motor]`` values."""

    t: _time("time of the change")
    j: Optional[float] = Field(None, description="total inertia, kg·m²")
    j_factor: Optional[float] = Field(None, description="factor of the nominal J")
    f_v: Optional[float] = Field(None, description="viscous friction, N·m·s/rad")
    f_v_factor: Optional[float] = Field(None, description="factor of the nominal f_v")

    @model_validator(mode="after")
    def _one_each(self) -> "ParameterChangeTable":
        for sym in ("j", "f_v"):
            if getattr(self, sym) is not None and getattr(self, f"{sym}_factor") is not None:
                raise ProblemAt((f"{sym}_factor",), f"give {sym} or {sym}_factor, not both")
        if all(getattr(self, k) is None for k in ("j", "j_factor", "f_v", "f_v_factor")):
            raise ValueError("changes nothing (give j, j_factor, f_v or f_v_factor)")
        return self

    def resolve(self, nominal: tuple[float, float], before: tuple[float, float],
                ranges: dict[str, Any] | None = None) -> tuple[float, float, str]:
        """``(j, f_v, text)`` from *t* on: absolute values, kg·m² and N·m·s/rad.

        Raises ProblemAt when a value leaves ``motor.j`` / ``motor.f_v``'s range in
        *ranges* (``scenario_ranges``; None: not checked, the file was validated).
        """
        out, words = list(before), []
        for i, (sym, label, unit) in enumerate((("j", "J", "kg·m²"), ("f_v", "f_v", "N·m·s/rad"))):
            value, factor = getattr(self, sym), getattr(self, f"{sym}_factor")
            if value is not None:
                key = sym
                words.append(f"{label} = {value:g} {unit}")
            elif factor is not None:
                key, value = f"{sym}_factor", factor * nominal[i]
                words.append(f"{label} x{factor:g}")
            else:
                continue
            problem = ranges[f"motor.{sym}"].problem(value) if ranges else ""
            if problem:
                raise ProblemAt((key,), f"gives {label}: {problem}")
            out[i] = value
        return out[0], out[1], ", ".join(words)


# -- faults, one table a kind of emulator.fault_injection ---------------------------------

class IntermittentTable(TomlModel):
    """On for duty x period at the start of each period, inside [start, stop)."""

    period: float = Field(gt=0.0, description="length of one on/off cycle, s")
    duty: float = Field(gt=0.0, le=1.0, description="fraction of the cycle the fault is on")


class _FaultTable(TomlModel):
    """Keys every fault has; the kind's parameters are added per kind."""

    name: str = Field("", description="label in the trace and the event log; default "
                                      "kind:message.signal#index")
    message: str = Field(description=f"DBC message the emulator sends: "
                                     f"{', '.join(FAULTABLE_MESSAGES)}",
                         json_schema_extra={"enum": list(FAULTABLE_MESSAGES)})
    start: _time("first time the fault acts")
    stop: Optional[_time("time from which it no longer acts (default: the end of the run)")] = None
    intermittent: Optional[IntermittentTable] = None

    @property
    def stop_time(self) -> float:
        """s; ``math.inf`` when the file gives no stop."""
        return math.inf if self.stop is None else self.stop

    def param_values(self) -> dict[str, Any]:
        """The kind's parameters (defaults for those not given), arrays as tuples."""
        out = {}
        for pname, (_, default, _) in FAULT_KINDS[self.kind].params.items():
            value = getattr(self, pname) if pname in self.model_fields_set else default
            out[pname] = tuple(value) if isinstance(value, list) else value
        return out

    @model_validator(mode="after")
    def _on_the_wire(self, info: ValidationInfo) -> "_FaultTable":
        wc = _env(info)["contract"]
        faultable = ", ".join(FAULTABLE_MESSAGES)
        message = self.message
        if message not in wc.message_names:
            raise ProblemAt(("message",), f"{message!r} is not a message of the DBC (faults "
                                          f"apply to {faultable})")
        spec = wc.message(message)
        if EMULATOR_NODE not in spec.senders:
            raise ProblemAt(("message",), f"{message!r} is sent by "
                                          f"{', '.join(spec.senders) or 'nobody'}, not by the "
                                          f"{EMULATOR_NODE} (faults apply to {faultable})")
        if message not in FAULTABLE_MESSAGES:
            raise ProblemAt(("message",), f"{message!r} is not a drive message the fault "
                                          f"injector sends (faults apply to {faultable})")
        signal = getattr(self, "signal", "")
        if signal:
            valid = [s for s in wc.signal_names(message) if s not in E2E_SIGNALS]
            if signal not in valid:
                extra = (" (E2E fields are faulted with counter_frozen, counter_skip or bit_flip)"
                         if signal in E2E_SIGNALS else "")
                raise ProblemAt(("signal",), f"{signal!r} is not a signal of {message} "
                                             f"({', '.join(valid)}){extra}")
        if self.stop_time <= self.start:
            raise ProblemAt(("stop",), f"{self.stop_time:g} s is not after start ({self.start:g} s)")
        for pname, (_, _, check) in FAULT_KINDS[self.kind].params.items():
            if pname not in self.model_fields_set:
                continue
            value = self.param_values()[pname]
            problem = check(value, spec) if check else ""
            bound = (fault_param_range(self.kind, pname, _signal(wc, message, signal))
                     if signal and isinstance(value, float) else None)
            if not problem and bound is not None:
                problem = bound.problem(value)
            if problem:
                raise ProblemAt((pname,), problem)
        return self


class _SignalFaultTable(_FaultTable):
    signal: str = Field(description="short name of the faulted signal (Speed, Ia, ...)")


def _fault_model(kind: str) -> type[_FaultTable]:
    spec = FAULT_KINDS[kind]
    fields: dict[str, Any] = {"kind": (Literal[kind], Field(description=spec.summary))}
    for pname, (hint, default, _) in spec.params.items():
        unit = spec.units[pname].replace("signal unit", "the faulted signal's DBC unit")
        fields[pname] = (_toml_type(hint, None),
                         Field(... if default is REQUIRED else default, description=unit))
    base = _SignalFaultTable if kind in SIGNAL_FAULTS else _FaultTable
    camel = "".join(w.capitalize() for w in kind.split("_"))
    return create_model(f"{camel}Fault", __base__=base,
                        __doc__=f"{spec.layer} fault: {spec.summary}", **fields)


FAULT_MODELS = {kind: _fault_model(kind) for kind in FAULT_KINDS}

FaultTable = Annotated[Union[tuple(FAULT_MODELS.values())],  # type: ignore[valid-type]
                       Field(discriminator="kind"), _known_kind(FAULT_KINDS, "fault kind", FRAME_FAULTS)]


class ExpectTable(TomlModel):
    """A requirement the bench checks after the run (grammar: dbc.verdicts)."""

    check: str = Field(description='e.g. "detection_latency <= 0.050" (KPIs: emulator.verdicts)')
    comment: str = ""


# -- the file -------------------------------------------------------------------------

class ScenarioFile(TomlModel):
    """A scenario file: everything about one run (SI units; rpm only where a key says so)."""

    name: str = Field("", description="label; default: the file stem")
    description: str = ""
    duration: _ranged(float, "duration", "run length after t = 0, s")
    control_period: _ranged(float, "control_period", "control period Ts, s") = 1e-3
    premagnetisation: _ranged(float, "premagnetisation", "s before t = 0 the flux builds up") = 0.3
    seed: _ranged(int, "seed", "seeds every random fault")
    motor: MotorTable = MotorTable()
    power_stage: PowerStageTable = PowerStageTable()
    encoder: EncoderTable = EncoderTable()
    current_sensor: CurrentSensorTable = CurrentSensorTable()
    setpoints: SetpointsTable
    load: list[LoadPart] = Field([], description="load parts; they add up")
    parameter_changes: list[ParameterChangeTable] = Field([], description="in time order")
    faults: list[FaultTable] = Field([], description="see emulator.fault_injection for the kinds")
    expect: list[ExpectTable] = []

    def mechanics(self, ranges: dict[str, Any] | None = None) -> list[tuple[float, float, str]]:
        """``(j, f_v, text)`` of each parameter change, resolved against the nominal motor."""
        motor = self.motor.build()
        nominal = state = (float(motor.j), float(motor.f_v))
        out = []
        for i, change in enumerate(self.parameter_changes):
            try:
                j, f_v, text = change.resolve(nominal, state, ranges)
            except ProblemAt as exc:
                raise ProblemAt(("parameter_changes", i) + exc.loc, str(exc)) from None
            state = (j, f_v)
            out.append((j, f_v, text))
        return out

    @model_validator(mode="after")
    def _run_rules(self, info: ValidationInfo) -> "ScenarioFile":
        # the inner current loops run a whole number of steps per control period
        f_inner = self.power_stage.build().f_inner
        inner = f_inner * self.control_period
        if abs(inner - round(inner)) > 1e-9 * inner or round(inner) < 1:
            raise ProblemAt(("control_period",), f"{self.control_period:g} s is not a whole "
                                                 f"number of inner steps at power_stage.f_inner "
                                                 f"= {f_inner:g} Hz")
        lo, hi = -self.premagnetisation, self.duration
        for loc, t in self._times():
            if not lo <= t <= hi:
                raise ProblemAt(loc, f"{t:g} s is outside the run [{lo:g}, {hi:g}] s")
        previous = None
        for i, ch in enumerate(self.setpoints.speed_changes):
            at = ("setpoints", "speed_changes", i)
            if ch.t < 0.0:
                raise ProblemAt(at + ("t",), f"{ch.t:g} s is before t = 0 (the set-points "
                                             "start at 0)")
            if ch.t + ch.ramp > self.duration:
                raise ProblemAt(at + ("ramp",), f"ramp ends at {ch.t + ch.ramp:g} s, after the run")
            if previous is not None and ch.t < previous.t + previous.ramp:
                raise ProblemAt(at + ("t",), "changes must be in time order and not overlap")
            previous = ch
        self.mechanics(_env(info)["ranges"])
        changes = self.parameter_changes
        for i in range(1, len(changes)):
            if changes[i].t < changes[i - 1].t:
                raise ProblemAt(("parameter_changes", i, "t"), "changes must be in time order")
        names = self.fault_names()
        for i, name in enumerate(names):
            if name in names[:i]:
                raise ProblemAt(("faults", i, "name"), f"{name!r} is used by another fault")
        return self

    def fault_names(self) -> list[str]:
        """Each fault's name: the file's, or ``kind:message.signal#index``."""
        out = []
        for i, f in enumerate(self.faults):
            signal = getattr(f, "signal", "")
            out.append(f.name or f"{f.kind}:{f.message}" + (f".{signal}" if signal else "") + f"#{i}")
        return out

    def _times(self) -> typing.Iterator[tuple[tuple[Any, ...], float]]:
        """Every time of the file with its key path, in file order."""
        for i, ch in enumerate(self.setpoints.speed_changes):
            yield ("setpoints", "speed_changes", i, "t"), ch.t
        for i, part in enumerate(self.load):
            for key in ("t", "t_start", "t_end"):
                value = getattr(part, key, None)
                if isinstance(value, list):
                    yield from ((("load", i, key, k), v) for k, v in enumerate(value))
                elif value is not None:
                    yield ("load", i, key), value
        for i, ch in enumerate(self.parameter_changes):
            yield ("parameter_changes", i, "t"), ch.t
        for i, f in enumerate(self.faults):
            yield ("faults", i, "start"), f.start
            if f.stop is not None:
                yield ("faults", i, "stop"), f.stop
