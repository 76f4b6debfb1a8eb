"""The preset file (``controller/presets/*.toml``) as a typed model.

:class:`PresetFile` describes the file: its tables, keys, types, units,
defaults and allowed values; pydantic checks a parsed document against it and
publishes the JSON Schema TOML editors complete from. :func:`controller.preset.parse_preset`
validates into it, then runs the numerical checks (stability, discretisation,
tracking, and the one bound that depends on another table) and builds the
runtime :class:`controller.preset.Preset`.

The range of every number is :func:`controller.preset.preset_ranges` (the
wire's ranges read from ``dbc/drive.dbc``, docs/safety.md "Configuration
limits"). A field takes it through :class:`Ranged`, not through
``Field(ge=..., le=...)``: pydantic's own bound message ("400 must be <= 327.66")
has neither the whole range, the unit nor the reason, which the bench's
refusal gives ("400 is outside [0.01, 327.66] rad/s: the trip ... can never
fire"). :class:`Ranged` puts the same bounds into the JSON Schema
(``minimum``/``maximum``, from the default contract, at schema time).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Any, ClassVar, Literal, Union

import numpy as np
from pydantic import Discriminator, Field, GetCoreSchemaHandler, GetJsonSchemaHandler, Tag, \
    field_validator, model_validator
from pydantic_core import core_schema

from dbc.toml_model import ProblemAt, TomlModel

__all__ = ["PresetFile", "SCHEMA_TITLE", "SCHEMA_DESCRIPTION", "Ranged"]

SCHEMA_TITLE = "drive-emulator controller preset"
SCHEMA_DESCRIPTION = ("A controller preset of the ECU node: its model of the machine, the "
                      "speed controllers K1 and K2, the flux loop, FDI, FTC, limits, safety and "
                      "start-up set-points (SI units).")


@dataclass(frozen=True)
class Ranged:
    """Annotation: the value must lie in ``preset_ranges()[key]``, refused with its range and why.

    A bound whose lower limit depends on another key (a callable ``lo``) is
    checked by the validator of the table that holds both (:class:`PresetFile`);
    its schema minimum is the lowest the other key's range allows.
    """

    key: str

    def _bound(self) -> Any:
        from controller.preset import LTI_COEFFICIENT, preset_ranges

        # the LTI coefficients are no key of their own (every num, den, A..D entry)
        return LTI_COEFFICIENT if self.key == "lti.coefficient" else preset_ranges()[self.key]

    def __get_pydantic_core_schema__(self, source: Any, handler: GetCoreSchemaHandler) -> Any:
        return core_schema.no_info_after_validator_function(self._check, handler(source))

    def _check(self, value: Any) -> Any:
        bound = self._bound()
        if not callable(bound.lo):
            problem = bound.check(value, {})
            if problem:
                raise ValueError(problem)
        return value

    def __get_pydantic_json_schema__(self, schema: Any, handler: GetJsonSchemaHandler) -> Any:
        from controller.preset import preset_ranges

        out = dict(handler(schema))
        bound = self._bound()
        lo = bound.lo
        if callable(lo):
            # the lowest the keys it depends on allow (their own lower bounds)
            lo = lo({k: b.lo for k, b in preset_ranges().items() if not callable(b.lo)})
        limits: dict[str, Any] = {"exclusiveMinimum" if bound.lo_open else "minimum": lo,
                                  "maximum": bound.hi}
        if bound.zero_off:
            out["anyOf"] = [{"const": 0}, limits]
        else:
            out.update(limits)
        return out

    def document(self, schema: dict[str, Any]) -> None:
        """``json_schema_extra`` of the field: the reason for the range after its description.

        (The field's own description replaces one set in the type's schema,
        so the reason is added here, after it.)
        """
        why = self._bound().why
        schema["description"] = f"{schema.get('description', '')}; range: {why}".lstrip("; ")


def F(key: str, description: str) -> Any:
    """A float field with its preset range (the description names the unit)."""
    return Annotated[float, Field(description=description, json_schema_extra=Ranged(key).document),
                     Ranged(key)]


def I(key: str, description: str) -> Any:  # noqa: E743 - reads as the type it is
    """An integer field with its preset range."""
    return Annotated[int, Field(description=description, json_schema_extra=Ranged(key).document),
                     Ranged(key)]


# -- LTI systems -----------------------------------------------------------------

Coefficient = Annotated[float, Ranged("lti.coefficient")]
Vector = Annotated[list[Coefficient], Field(min_length=1)]
Matrix = Annotated[list[Vector], Field(min_length=1, description="rows of numbers")]
Method = Literal["tustin", "zoh"]


def _tf_problem(num: list[float], den: list[float]) -> str:
    from controller.speed_control import tf_is_proper

    if not tf_is_proper(num, den):
        return (f"transfer function is not proper (numerator degree "
                f"{len(np.trim_zeros(num, 'f')) - 1} > denominator degree "
                f"{len(np.trim_zeros(den, 'f')) - 1})")
    return ""


def _den_not_zero(den: list[float]) -> list[float]:
    if not any(x != 0 for x in den):
        raise ValueError("all coefficients are zero")
    return den


class TransferFunction(TomlModel):
    """A continuous transfer function, descending powers of s, proper."""

    num: Vector = Field(description="numerator coefficients, descending powers of s")
    den: Vector = Field(description="denominator coefficients, descending powers of s")

    @field_validator("den")
    @classmethod
    def _den(cls, v: list[float]) -> list[float]:
        return _den_not_zero(v)

    @model_validator(mode="after")
    def _proper(self) -> "TransferFunction":
        problem = _tf_problem(self.num, self.den)
        if problem:
            raise ValueError(problem)
        return self


class _StateSpace(TomlModel):
    """A continuous state-space system with one output and ``NINPUTS`` inputs."""

    NINPUTS: ClassVar[int] = 1

    A: Matrix = Field(description="state matrix, n x n")
    B: Matrix = Field(description="input matrix, n x inputs")
    C: Matrix = Field(description="output matrix, 1 x n")
    D: Matrix = Field(description="feed-through, 1 x inputs")

    @field_validator("A", "B", "C", "D")
    @classmethod
    def _rows(cls, v: list[list[float]]) -> list[list[float]]:
        if len({len(r) for r in v}) != 1:
            raise ValueError("rows must have equal length")
        return v

    @model_validator(mode="after")
    def _shapes(self) -> "_StateSpace":
        n, m = len(self.A), self.NINPUTS
        for name, mat, rows, cols in (("A", self.A, n, n), ("B", self.B, n, m),
                                      ("C", self.C, 1, n), ("D", self.D, 1, m)):
            if (len(mat), len(mat[0])) != (rows, cols):
                what = "square" if name == "A" else f"{rows}x{cols}"
                raise ProblemAt(name, f"must be {what}, got {len(mat)}x{len(mat[0])}")
        return self


def _form(tf_keys: tuple[str, ...], tf_tag: str, ss_tag: str) -> Any:
    """Callable discriminator: the transfer-function or the state-space form, never both."""

    def pick(v: Any) -> str | None:
        if not isinstance(v, dict):
            return ss_tag  # the member's own "must be a table"
        has_tf = any(k in v for k in tf_keys)
        has_ss = any(k in v for k in "ABCD")
        if has_tf == has_ss:
            return None
        return tf_tag if has_tf else ss_tag

    return Discriminator(
        pick, custom_error_type="lti_form",
        custom_error_message=f"give either {'/'.join(tf_keys)} or A/B/C/D (one of the two, "
                             f"not both)")


class _ControllerCommon(TomlModel):
    label: str = Field("", description='free text, e.g. "paper eq. 23"')
    allow_integrator: bool = Field(False, description="true: poles with Re <= 0 accepted (a "
                                   "simple integrator); false: every pole Re < 0")


class ControllerTf(_ControllerCommon, TransferFunction):
    """A speed controller as num/den: speed error (rad/s) -> torque reference (N m)."""


class ControllerSs(_ControllerCommon, _StateSpace):
    """A speed controller as A/B/C/D, 1 input (speed error, rad/s), 1 output (torque, N m)."""


Controller = Annotated[Union[Annotated[ControllerTf, Tag("ControllerTf")],
                             Annotated[ControllerSs, Tag("ControllerSs")]],
                       _form(("num", "den"), "ControllerTf", "ControllerSs")]


class SpeedController(TomlModel):
    """[speed_controller]: K1 and K2, continuous, speed error (rad/s) -> torque reference (N m)."""

    method: Method = Field("tustin", description="discretisation at the control period Ts")
    anti_windup: Literal["clamp", "none"] = Field("clamp", description="integrator anti-windup")
    tracking_bandwidth: F("speed_controller.tracking_bandwidth",  # type: ignore[valid-type]
                          "bumpless transfer: 0 (the paper) the idle controller runs open on "
                          "the speed error; > 0 it also tracks the applied torque, tracking "
                          "poles at -bw, -1.5 bw, -2 bw rad/s") = 0.0
    K1: Controller = Field(description="the nominal controller")
    K2: Controller = Field(description="the sensor-fault controller")


class FluxController(TomlModel):
    """[flux_controller]: PI on psi_ref - psi_rd_est (Wb) -> i_sd_ref (A)."""

    Kp: F("flux_controller.Kp", "proportional gain, A/Wb")  # type: ignore[valid-type]
    Ki: F("flux_controller.Ki", "integral gain, A/(Wb s)")  # type: ignore[valid-type]
    feedforward: bool = Field(True, description="add psi_ref/Lm to i_sd_ref")


class Motor(TomlModel):
    """[motor]: the ECU's model of the machine (current model, torque constant)."""

    Rs: F("motor.Rs", "stator resistance, Ohm")  # type: ignore[valid-type]
    Rr: F("motor.Rr", "rotor resistance, Ohm")  # type: ignore[valid-type]
    Ls: F("motor.Ls", "stator inductance, H")  # type: ignore[valid-type]
    Lr: F("motor.Lr", "rotor inductance, H")  # type: ignore[valid-type]
    Lm: F("motor.Lm", "magnetising inductance, H; Lm^2 < Ls Lr")  # type: ignore[valid-type]
    p: I("motor.p", "pole pairs")  # type: ignore[valid-type]
    J: F("motor.J", "inertia, kg m^2")  # type: ignore[valid-type]
    fv: F("motor.fv", "viscous friction, N m s/rad")  # type: ignore[valid-type]

    @model_validator(mode="after")
    def _leakage(self) -> "Motor":
        if not self.Lm * self.Lm < self.Ls * self.Lr:
            raise ProblemAt("Lm", f"Lm^2 = {self.Lm * self.Lm:g} H^2 must be < Ls Lr = "
                             f"{self.Ls * self.Lr:g} H^2 (a machine has leakage: sigma > 0, "
                             f"as the plant's model requires)")
        return self


class Foc(TomlModel):
    """[foc]: where the current model takes the rotor angle from."""

    orientation_speed: Literal["measured", "observer_when_k2"] = Field(
        "measured", description='with angle_source "integrated_speed" only: "measured" the '
        'encoder speed always (the paper\'s DR-FOC); "observer_when_k2" while K2 is active the '
        "speed estimate of a load-torque observer replaces the measurement")
    observer_bandwidth: F("foc.observer_bandwidth",  # type: ignore[valid-type]
                          "double pole of the load-torque observer, rad/s") = 30.0
    angle_source: Literal["integrated_speed", "encoder_position"] = Field(
        "integrated_speed", description='"integrated_speed": the frame angle integrates the '
        'speed (the paper\'s DR-FOC); "encoder_position": the rotor angle is the encoder\'s '
        "position count, only the slip is integrated (indirect FOC)")
    encoder_counts_per_rev: I("foc.encoder_counts_per_rev",  # type: ignore[valid-type]
                              "counts per revolution (x4 decoding)") = 8192
    encoder_counter_bits: I("foc.encoder_counter_bits",  # type: ignore[valid-type]
                            "width of the position counter, bit (it wraps there)") = 16

    @model_validator(mode="after")
    def _orientation(self) -> "Foc":
        if self.angle_source == "encoder_position" and self.orientation_speed != "measured":
            raise ProblemAt("orientation_speed", 'applies to angle_source = "integrated_speed" '
                             "only (the encoder angle integrates no speed)")
        return self


class Limits(TomlModel):
    """[limits]: torque and current limits, flux floor."""

    torque_max: F("limits.torque_max", "torque reference limit, N m")  # type: ignore[valid-type]
    current_max: F("limits.current_max",  # type: ignore[valid-type]
                   "|i_s| = sqrt(i_sd^2 + i_sq^2) limit, A, power-invariant")
    psi_min: F("limits.psi_min",  # type: ignore[valid-type]
               "floor of psi_rd_est in divisions, Wb") = 0.05


class ResidualSs(_StateSpace):
    """The residual generator as A/B/C/D: inputs [speed (rad/s), torque (N m)], output r."""

    NINPUTS: ClassVar[int] = 2


class ResidualTf(TomlModel):
    """The residual generator as r = hy y + hu u (speed y in rad/s, torque u in N m)."""

    hy: TransferFunction = Field(description="from the measured speed")
    hu: TransferFunction = Field(description="from the torque")


Residual = Annotated[Union[Annotated[ResidualTf, Tag("ResidualTf")],
                           Annotated[ResidualSs, Tag("ResidualSs")]],
                     _form(("hy", "hu"), "ResidualTf", "ResidualSs")]


class Evaluation(TomlModel):
    """[fdi.evaluation]: optional continuous filter, then a norm."""

    norm: Literal["abs", "rms"] = Field(description="of the filtered residual")
    window: F("fdi.evaluation.window",  # type: ignore[valid-type]
              "moving-RMS window (rms only), s") = 0.02
    filter: TransferFunction | None = Field(None, description="continuous, stable, proper; "
                                            "absent: no filter")


class Fdi(TomlModel):
    """[fdi]: one LTI residual generator, an evaluation and a threshold."""

    threshold: F("fdi.threshold", "residual level that raises the alarm")  # type: ignore[valid-type]
    method: Method | None = Field(None, description="discretisation of the residual generator "
                                  "and its filter; absent: speed_controller.method")
    torque_input: Literal["reference", "estimated"] = Field(
        "reference", description='"reference": the applied torque reference; "estimated": '
        "p Lm/Lr psi_rd_est i_sq_meas")
    label: str = Field("", description="free text")
    residual: Residual = Field(description="hy/hu or A/B/C/D (B, D with 2 columns)")
    evaluation: Evaluation


class Ftc(TomlModel):
    """[ftc]: Eq. (1) of the paper with a hold delay."""

    hold_time: F("ftc.hold_time",  # type: ignore[valid-type]
                 "level >= threshold for this long -> K2, s") = 2.0
    clear_time: F("ftc.clear_time",  # type: ignore[valid-type]
                  "absent: K2 latched; present: back to K1 after the level stayed below for "
                  "this long, s") | None = None


class Safety(TomlModel):
    """[safety]: feedback watchdog, trips, safe-state ramp, E2E and plausibility checks."""

    feedback_timeout_periods: I("safety.feedback_timeout_periods",  # type: ignore[valid-type]
                                "last good value held at most this many periods") = 5
    speed_max: F("safety.speed_max",  # type: ignore[valid-type]
                 "|speed_meas| above -> OVERSPEED, rad/s") = 250.0
    current_trip: F("safety.current_trip",  # type: ignore[valid-type]
                    "any |i_a|, |i_b|, |i_c| above -> OVERCURRENT, A") = 30.0
    torque_ramp_rate: F("safety.torque_ramp_rate",  # type: ignore[valid-type]
                        "safe state: torque reference ramped to 0 at this rate, N m/s; at "
                        "least limits.torque_max / 1 s") = 500.0
    max_delta_counter: I("safety.max_delta_counter",  # type: ignore[valid-type]
                         "E2E Profile 1 alive-counter delta") = 1
    current_sum_tolerance: F("safety.current_sum_tolerance",  # type: ignore[valid-type]
                             "|i_a + i_b + i_c| above -> PhaseCurrents frame implausible, A") = 0.5
    freshness_window_periods: I("safety.freshness_window_periods",  # type: ignore[valid-type]
                                "realtime only: how far the feedback's period index may be "
                                "off the ECU's count, periods") = 2


class Design(TomlModel):
    """[design]: how the speed controllers were designed (drive-ecu analyze only)."""

    weights: Literal["paper", "design"] = Field("paper", description="performance weights: "
                                                '"paper" (eq. 21) or "design"')


class Defaults(TomlModel):
    """[defaults]: set-points until the first BenchSetpoint arrives."""

    enable: bool = True
    speed_ref: F("defaults.speed_ref", "speed reference, rad/s") = 0.0  # type: ignore[valid-type]
    flux_ref: F("defaults.flux_ref", "rotor-flux reference, Wb") = 1.0  # type: ignore[valid-type]
    controller_mode: Literal["FTC", "FORCE_K1", "FORCE_K2"] = "FTC"
    fdi_enable: bool = True


class PresetFile(TomlModel):
    """A controller preset file (SI units)."""

    name: str | None = Field(None, description="absent: the file stem")
    description: str = ""
    motor: Motor
    speed_controller: SpeedController
    flux_controller: FluxController
    foc: Foc = Foc()
    limits: Limits
    fdi: Fdi
    ftc: Ftc = Ftc()
    safety: Safety = Safety()
    defaults: Defaults = Defaults()
    design: Design = Design()

    @model_validator(mode="after")
    def _ramp(self) -> "PresetFile":
        # the one range whose limit is another table's key (limits.torque_max)
        from controller.preset import preset_ranges

        key = "safety.torque_ramp_rate"
        problem = preset_ranges()[key].check(self.safety.torque_ramp_rate,
                                             {"limits.torque_max": self.limits.torque_max})
        if problem:
            raise ProblemAt(tuple(key.split(".")), problem)
        return self
