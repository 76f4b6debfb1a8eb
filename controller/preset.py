"""Controller preset (TOML) -> validated :class:`Preset`.

A preset says everything the ECU needs. It is looked up by name in
``controller/presets/<name>.toml`` or given as a file path. A malformed preset
is refused with :class:`PresetError` naming the file and the key path
(``"default.toml: safety.speed_max: 400 is outside ..."``), before the node
starts. The file is checked by its model, :class:`controller.preset_model.PresetFile`
(which publishes the JSON Schema), then the LTI systems by the numerical checks below. Unknown keys are errors (a typo must not silently fall back to a
default). Units are SI. Every number has a range (:func:`preset_ranges`, the
wire's from ``dbc/drive.dbc``; docs/safety.md, "Configuration limits"): a value
that would switch a protection off or that the ECU core could not build and
step is refused with the range and why; the ``>= 0`` and ``> 0`` below are the
schema's sign, the ranges are tighter.

Schema (every key; ``?`` = optional, with its default)
-------------------------------------------------------

Top level::

    name?        = "<file stem>"   # str
    description? = ""              # str

``[motor]`` — the ECU's model of the machine (current model, torque constant);
all required, float::

    Rs  (Ohm)  Rr (Ohm)  Ls (H)  Lr (H)  Lm (H)  J (kg m^2)  fv (N m s/rad)
    p   (int, pole pairs)

``[speed_controller]`` — both continuous-time, input speed error
``omega_ref - omega_meas`` (rad/s), output torque reference (N m)::

    method?  = "tustin"            # "tustin" | "zoh", discretisation at Ts
    anti_windup? = "clamp"         # "clamp" | "none"
    tracking_bandwidth? = 0.0      # rad/s, >= 0: bumpless transfer. 0 (the paper):
                                   # the inactive controller runs open on the speed
                                   # error; > 0: it also tracks the applied torque
                                   # (observer-based bumpless transfer), its
                                   # tracking poles at -bw, -1.5 bw, -2 bw rad/s

    [speed_controller.K1]          # required, and [speed_controller.K2]
    num = [..]  den = [..]         # descending powers of s, proper
    # or  A = [[..]]  B = [[..]]  C = [[..]]  D = [[..]]  (1 input, 1 output)
    label? = ""                    # str, e.g. "paper eq. 23"
    allow_integrator? = false      # true: poles with Re <= 0 accepted (simple
                                   # integrator); false: all poles Re < 0

``[flux_controller]`` — PI on ``psi_ref - psi_rd_est`` -> ``i_sd_ref`` (A)::

    Kp  (A/Wb)   Ki (A/(Wb s))     # required, float >= 0
    feedforward? = true            # add psi_ref/Lm to i_sd_ref

``[foc]`` (optional) — where the current model takes the rotor angle from::

    angle_source? = "integrated_speed"  # "integrated_speed": the frame angle
                                      # integrates the speed below (the paper's
                                      # DR-FOC); "encoder_position": the rotor
                                      # angle is the encoder's position count and
                                      # only the slip is integrated (indirect FOC),
                                      # so speed-value noise stays out of it
    encoder_counts_per_rev? = 8192    # int >= 1, counts per revolution (x4 decoding)
    encoder_counter_bits? = 16        # int 2..32, the position counter wraps there
    orientation_speed? = "measured"   # with "integrated_speed" only:
                                      # "measured": the encoder speed always
                                      # (the paper's DR-FOC); "observer_when_k2":
                                      # while K2 is active (sensor-fault mode) the
                                      # speed estimate of a load-torque observer
                                      # (model + torque, so no lag in accelerations)
                                      # replaces the noisy measurement
    observer_bandwidth? = 30.0 (rad/s, > 0)   # double pole of that observer
    # Bench paper-test2 (default preset otherwise): K2-phase speed std 66 rpm
    # with "measured", 200/91/82 rpm with the observer at 30/100/300 rad/s, so
    # the shipped presets keep "measured"; the option stays for designed presets.

``[limits]``::

    torque_max  (N m, > 0)         # required
    current_max (A, > 0)           # required, |i_s| = sqrt(i_sd^2 + i_sq^2),
                                   # power-invariant (sqrt(3/2) x phase peak)
    psi_min? = 0.05 (Wb, > 0)      # floor of psi_rd_est in divisions

``[fdi]`` — one LTI residual generator with inputs ``[speed_meas (rad/s),
torque (N m)]`` and one output r, then an evaluation and a threshold::

    threshold  (> 0, residual-level units)      # required
    method? = speed_controller.method  # "tustin" | "zoh" for the residual
                                   # generator and its filter (controller/fdi.py)
    torque_input? = "reference"    # "reference": the applied torque reference
                                   # (held over the period, as the power stage does);
                                   # "estimated": p Lm/Lr psi_rd_est i_sq_meas
    label? = ""

    [fdi.residual]                 # required: one of the two forms
    A = [[..]]  B = [[..]]  C = [[..]]  D = [[..]]   # B, D have 2 columns
    # or
    hy = { num = [..], den = [..] }                  # r = hy*y + hu*u
    hu = { num = [..], den = [..] }

    [fdi.evaluation]               # required
    norm = "abs"                   # "abs" | "rms" of the filtered residual
    window? = 0.02 (s)             # moving-RMS window (rms only), >= Ts
    filter? = { num = [..], den = [..] }   # continuous, stable, proper;
                                   # absent: no filter

The residual generator and the evaluation filter must be stable and are
discretised with ``fdi.method``.

``[ftc]`` — Eq. (1) of the paper with a hold delay::

    hold_time? = 2.0 (s, >= 0)     # level >= threshold for this long -> K2
    clear_time? (s, > 0)           # absent: K2 latched; present: back to K1
                                   # after the level stayed below for this long

``[safety]``::

    feedback_timeout_periods? = 5  # int >= 1: last good value held at most N
                                   # periods, then safe state
    speed_max? = 250.0 (rad/s)     # |speed_meas| above -> OVERSPEED
    current_trip? = 30.0 (A)       # any |i_a|, |i_b|, |i_c| above -> OVERCURRENT
    torque_ramp_rate? = 500.0 (N m/s)  # safe state: torque ref ramped to 0
    max_delta_counter? = 1         # int >= 1, E2E Profile 1 alive-counter delta
    current_sum_tolerance? = 0.5 (A)  # |i_a + i_b + i_c| above -> PhaseCurrents frame
                                   # implausible, dropped like an E2E error (docs/safety.md)
    freshness_window_periods? = 2  # int 0..119, realtime only: how far the feedback's
                                   # period index may be off the ECU's count
                                   # (dbc/freshness.py; lockstep is exact)

``[design]`` (optional) — how the speed controllers were designed; read by
``drive-ecu analyze`` only, never by the ECU::

    weights? = "paper"             # performance weights: "paper" (eq. 21) or
                                   # "design" (controller/design/synthesis.py)

``[defaults]`` — set-points used until the first BenchSetpoint arrives::

    enable? = true  speed_ref? = 0.0 (rad/s)  flux_ref? = 1.0 (Wb)
    controller_mode? = "FTC"       # "FTC" | "FORCE_K1" | "FORCE_K2"
    fdi_enable? = true
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from controller.speed_control import ContinuousLti, Discretisation, max_real_pole

PRESET_DIR = Path(__file__).resolve().parent / "presets"


class PresetError(ValueError):
    """A preset that cannot be used; the message names the file and the key."""


@dataclass(frozen=True)
class MotorModel:
    """ECU model of the induction machine (SI).

    Attributes
    ----------
    Rs, Rr : float
        Stator and rotor resistance (Ohm).
    Ls, Lr, Lm : float
        Stator, rotor and magnetising inductance (H).
    p : int
        Pole pairs.
    J : float
        Inertia (kg m^2).
    fv : float
        Viscous friction (N m s/rad).
    """

    Rs: float
    Rr: float
    Ls: float
    Lr: float
    Lm: float
    p: int
    J: float
    fv: float

    @property
    def Tr(self) -> float:
        """Rotor time constant Lr/Rr (s)."""
        return self.Lr / self.Rr

    @property
    def torque_per_flux_current(self) -> float:
        """``p Lm/Lr`` (N m / (Wb A)): ``T_e = k psi_rd i_sq``, power-invariant Clarke (as the plant)."""
        return self.p * self.Lm / self.Lr


@dataclass(frozen=True)
class ControllerSpec:
    """One continuous speed controller and its label."""

    sys: ContinuousLti
    label: str = ""


@dataclass(frozen=True)
class FluxControllerSpec:
    """Flux PI gains: Kp (A/Wb), Ki (A/(Wb s)), with psi_ref/Lm feed-forward if set."""

    Kp: float
    Ki: float
    feedforward: bool = True


@dataclass(frozen=True)
class FocSpec:
    """Rotor-angle source of the frame angle, the encoder counter, the orientation speed.

    ``angle_source``: "integrated_speed" | "encoder_position";
    ``encoder_counts_per_rev`` (counts/rev) and ``encoder_counter_bits`` (bit)
    describe the position count; ``orientation_speed`` ("measured" |
    "observer_when_k2") and ``observer_bandwidth`` (rad/s) apply to
    "integrated_speed".
    """

    orientation_speed: str = "measured"
    observer_bandwidth: float = 30.0
    angle_source: str = "integrated_speed"
    encoder_counts_per_rev: int = 8192
    encoder_counter_bits: int = 16


@dataclass(frozen=True)
class Limits:
    """torque_max (N m), current_max (A, |i_s|), psi_min (Wb)."""

    torque_max: float
    current_max: float
    psi_min: float = 0.05



@dataclass(frozen=True)
class EvaluationSpec:
    """Residual evaluation: optional continuous filter, then ``norm`` (abs|rms over window s)."""

    norm: str
    window: float = 0.02
    filter: ContinuousLti | None = None


@dataclass(frozen=True)
class FdiSpec:
    """Residual generator (2 inputs [speed, torque] -> r), evaluation, threshold."""

    residual: ContinuousLti
    evaluation: EvaluationSpec
    threshold: float
    torque_input: str = "reference"
    label: str = ""
    method: Discretisation | None = None


@dataclass(frozen=True)
class FtcSpec:
    """hold_time (s); clear_time (s) or None for a latched K2."""

    hold_time: float = 2.0
    clear_time: float | None = None


@dataclass(frozen=True)
class SafetySpec:
    """Feedback timeout (periods), trips and safe-state ramp."""

    feedback_timeout_periods: int = 5
    speed_max: float = 250.0
    current_trip: float = 30.0
    torque_ramp_rate: float = 500.0
    max_delta_counter: int = 1
    #: A: largest |i_a + i_b + i_c| of a plausible PhaseCurrents frame (docs/safety.md)
    current_sum_tolerance: float = 0.5
    #: realtime: periods the feedback's period index may be off the ECU's count
    freshness_window_periods: int = 2


@dataclass(frozen=True)
class Defaults:
    """Set-points before the first BenchSetpoint frame."""

    enable: bool = True
    speed_ref: float = 0.0
    flux_ref: float = 1.0
    controller_mode: str = "FTC"
    fdi_enable: bool = True


@dataclass(frozen=True)
class Preset:
    """A validated controller preset (see the module docstring for the TOML schema)."""

    name: str
    source: str
    motor: MotorModel
    K1: ControllerSpec
    K2: ControllerSpec
    flux: FluxControllerSpec
    limits: Limits
    fdi: FdiSpec
    ftc: FtcSpec = field(default_factory=FtcSpec)
    safety: SafetySpec = field(default_factory=SafetySpec)
    defaults: Defaults = field(default_factory=Defaults)
    method: Discretisation = Discretisation.TUSTIN
    anti_windup: str = "clamp"
    tracking_bandwidth: float = 0.0
    description: str = ""
    foc: FocSpec = field(default_factory=FocSpec)
    #: performance weights the speed controllers were designed with ([design] weights)
    design_weights: str = "paper"



# --------------------------------------------------------------------------- ranges
#
# Every number a preset gives has a physical range, declared here and nowhere
# else (docs/safety.md, "Configuration limits"). A value that would switch a
# protection off (a trip the DBC field cannot carry, a watchdog that never
# fires, a safe-state ramp that never reaches zero torque) or that the ECU
# core cannot build and step is refused at load time with the range and why.

#: s: longest FTC hold or clear time, a day, the same cap as a scenario's duration
#: (emulator/scenario.py MAX_DURATION): beyond it the delay can never elapse in a run
MAX_DURATION = 86400.0
#: s: the safe state ramps the torque from ``limits.torque_max`` to zero within
#: this (a stop category 1 of IEC 60204-1 / SS1 of IEC 61800-5-2: torque off after
#: a bounded controlled stop); the shipped presets take 70 N m / 500 N m/s = 0.14 s
SAFE_STOP_TIME = 1.0
#: periods: longest a feedback value may be held before the safe state. At the
#: DBC's 1 ms feedback cycle that is 20 ms, in which the drive at its largest
#: acceleration (2 torque_max/J = 14 000 rad/s^2 for the paper's machine) changes
#: speed by 280 rad/s, beyond speed_max: a longer hold lets the control act on a
#: value that no longer bounds the machine (the shipped presets hold 5)
MAX_FEEDBACK_TIMEOUT_PERIODS = 20
#: largest |coefficient| of an LTI system as realised (A, B, C, D; a transfer
#: function after normalising den[0] to 1): a pole or gain of 1e12 is far beyond
#: any control period, and with it the discretised system stays finite
MAX_LTI_COEFFICIENT = 1e12
#: s: longest moving-RMS window; the ECU keeps window/Ts squares (6e5 at 0.1 ms)
MAX_RMS_WINDOW = 60.0
#: s: the control periods the ECU core is built for, the 1-2-5 series over the
#: scenarios' range (emulator/scenario.py: 0.1 ms, one step of the plant's 10 kHz
#: inner loop, to 10 ms, ten times the DBC's 1 ms cycle either way). Every LTI
#: system of a preset must discretise to finite numbers at each, and the
#: bumpless-transfer tracking loop must be stable at each.
CONTROL_PERIODS = (1e-4, 2e-4, 5e-4, 1e-3, 2e-3, 5e-3, 1e-2)


@dataclass(frozen=True)
class Bound:
    """The allowed range of one preset value and why.

    Attributes
    ----------
    lo, hi : float or callable
        Limits in the value's unit; a callable takes the values parsed so far
        (key path -> value) and returns the limit (a bound that depends on
        another key, parsed before it).
    unit : str
        SI unit, for the message.
    why : str
        The reason, for the message and docs/safety.md.
    lo_open : bool
        ``lo`` itself is refused (``value > lo``).
    lo_text : str
        How a derived ``lo`` is computed, for the message.
    """

    lo: float | Callable[[dict[str, float]], float]
    hi: float
    unit: str
    why: str
    lo_open: bool = False
    lo_text: str = ""
    #: 0 is allowed too (the feature off), besides [lo, hi]
    zero_off: bool = False

    def check(self, value: float, values: dict[str, float]) -> str:
        """``""`` if *value* is inside, else the reason it is not (one line)."""
        lo = self.lo(values) if callable(self.lo) else self.lo
        inside = (value > lo if self.lo_open else value >= lo) and value <= self.hi
        if inside or (self.zero_off and value == 0):
            return ""
        left = "(" if self.lo_open else "["
        where = f" ({self.lo_text} = {lo:g})" if self.lo_text else ""
        unit = f" {self.unit}" if self.unit else ""
        off = " or 0 (off)" if self.zero_off else ""
        shown = str(value) if isinstance(value, int) else f"{value:g}"
        return f"{shown} is outside {left}{lo:g}, {self.hi:g}]{unit}{off}{where}: {self.why}"


@functools.cache
def preset_ranges() -> dict[str, Bound]:
    """Key path -> :class:`Bound` of every number a preset can give.

    The limits of whatever goes on the wire are read from ``dbc/drive.dbc``
    (the contract's physical ranges), not written here.
    """
    from dbc import load_contract

    from dbc.freshness import CYCLE as FRESHNESS_CYCLE

    wc = load_contract()

    def sig(message: str, name: str):
        return next(s for s in wc.message(message).signals if s.name == name)

    speed = sig("EncoderFeedback", "Speed")
    phase = sig("PhaseCurrents", "Ia")
    isd, isq = sig("DriveCommand", "IsdRef"), sig("DriveCommand", "IsqRef")
    torque = sig("DriveFrame", "TorqueRef")
    flux_cmd, flux_set = sig("DriveFrame", "FluxRef"), sig("BenchSetpoint", "FluxRef")
    speed_set = sig("BenchSetpoint", "SpeedRef")
    threshold = sig("EcuFdi", "Threshold")
    counter = sig("EncoderFeedback", "Counter")
    position = sig("EncoderFeedback", "Position")
    current_max = min(isd.maximum, -isd.minimum, isq.maximum, -isq.minimum)
    flux_max = min(flux_cmd.maximum, flux_set.maximum)
    machine = "a machine parameter of the ECU's model, bounded to what a drive can be"
    return {
        "motor.Rs": Bound(1e-3, 1e3, "Ohm", machine),
        "motor.Rr": Bound(1e-3, 1e3, "Ohm", machine + " (Tr = Lr/Rr >= 10 ns keeps the "
                          "current model's slip gain Lm/Tr finite)"),
        "motor.Ls": Bound(1e-5, 10.0, "H", machine),
        "motor.Lr": Bound(1e-5, 10.0, "H", machine),
        "motor.Lm": Bound(1e-5, 10.0, "H", machine + " (psi_ref/Lm is the d-current feed-forward)"),
        "motor.p": Bound(1, 50, "", "pole pairs of a machine"),
        "motor.J": Bound(1e-5, 1e3, "kg m^2", machine),
        "motor.fv": Bound(0.0, 10.0, "N m s/rad", machine),
        "speed_controller.tracking_bandwidth": Bound(
            1.0, 50.0, "rad/s", "the tracking poles at -bw..-2 bw are placed on a "
            "controller whose observability is poorly conditioned (K2: cond 1e11): below "
            "1 rad/s they coincide at z = 1, above 50 rad/s the designed K2's tracking loop "
            "is unstable at some control period (100 rad/s at 2 ms)", zero_off=True),
        "flux_controller.Kp": Bound(0.0, 1e4, "A/Wb", "1e4 A/Wb asks the whole DBC current "
                                    "range for 3 mWb of flux error: beyond it no flux loop"),
        "flux_controller.Ki": Bound(0.0, 1e6, "A/(Wb s)", "integral gain of the flux loop "
                                    "(paper 303): beyond 1e6 it is no longer a PI"),
        "foc.observer_bandwidth": Bound(0.0, 300.0, "rad/s", "the observer's double pole "
                                        "must stay below the control rate, pi/Ts = 314 rad/s "
                                        "at the longest period (10 ms)", lo_open=True),
        "foc.encoder_counts_per_rev": Bound(
            4, position.raw_max - position.raw_min + 1, "counts",
            "x4 decoding of at least 1 line; at most the DBC Position field's range, so "
            "that a revolution fits before the count wraps"),
        "foc.encoder_counter_bits": Bound(2, 32, "bit", "width of the encoder's counter"),
        "limits.torque_max": Bound(torque.scale, torque.maximum, "N m", "the torque reference "
                                   "goes on the wire in DriveFrame.TorqueRef (from one LSB)"),
        "limits.current_max": Bound(isd.scale, current_max, "A", "|i_s| bounds |i_sd| and "
                                    "|i_sq|, which go on the wire in DriveCommand.IsdRef/IsqRef "
                                    "(from one LSB): a larger limit is clamped on the wire, not "
                                    "by the ECU"),
        "limits.psi_min": Bound(1e-3, flux_max, "Wb", "floor of the flux estimate in the "
                                "divisions by psi (paper 0.05): below 1 mWb the slip and "
                                "current quotients are meaningless"),
        "fdi.threshold": Bound(threshold.scale, threshold.maximum, "", "the threshold goes on "
                               "the wire in EcuFdi.Threshold (from one LSB)"),
        "fdi.evaluation.window": Bound(0.0, MAX_RMS_WINDOW, "s", "the ECU keeps window/Ts "
                                       "squares", lo_open=True),
        "ftc.hold_time": Bound(0.0, MAX_DURATION, "s", "a day, the longest run a scenario "
                               "may ask for: a longer hold never elapses"),
        "ftc.clear_time": Bound(0.0, MAX_DURATION, "s", "a day, the longest run a scenario "
                                "may ask for: a longer clear time never elapses", lo_open=True),
        "safety.feedback_timeout_periods": Bound(
            1, MAX_FEEDBACK_TIMEOUT_PERIODS, "periods",
            f"the watchdog must put the drive in the safe state within "
            f"{MAX_FEEDBACK_TIMEOUT_PERIODS} ms at the DBC's 1 ms feedback cycle; a longer "
            f"hold runs the drive on a stale value"),
        "safety.speed_max": Bound(speed.scale, speed.maximum - speed.scale, "rad/s",
                                  f"the trip is |speed| > speed_max and EncoderFeedback.Speed "
                                  f"saturates at {speed.maximum:g} rad/s: a trip at or above "
                                  f"it can never fire (from one LSB)"),
        "safety.current_trip": Bound(phase.scale, phase.maximum - phase.scale, "A",
                                     f"the trip is |i| > current_trip and PhaseCurrents.Ia/Ib/Ic "
                                     f"saturate at {phase.maximum:g} A: a trip at or above it "
                                     f"can never fire (from one LSB)"),
        "safety.torque_ramp_rate": Bound(
            lambda v: v["limits.torque_max"] / SAFE_STOP_TIME, 1e7, "N m/s",
            f"the safe state must reach zero torque (and pulses off) within "
            f"{SAFE_STOP_TIME:g} s; 1e7 N m/s is already one period at any torque",
            lo_text=f"limits.torque_max / {SAFE_STOP_TIME:g} s"),
        "safety.max_delta_counter": Bound(
            1, counter.maximum, "", f"the E2E alive counter runs 0..{counter.maximum:g}: a "
            f"delta of a whole cycle accepts every counter"),
        "safety.current_sum_tolerance": Bound(
            phase.scale, phase.maximum, "A", "a tolerance of a whole phase current lets a "
            "frame with one phase lost pass the ia+ib+ic check (from one LSB)"),
        "safety.freshness_window_periods": Bound(
            0, FRESHNESS_CYCLE // 2 - 1, "periods", f"realtime: how far the feedback's period "
            f"index may trail the ECU's own count; half the {FRESHNESS_CYCLE}-period cycle it "
            f"runs through would accept any age"),
        "defaults.speed_ref": Bound(speed_set.minimum, speed_set.maximum, "rad/s",
                                    "the set-point BenchSetpoint.SpeedRef can carry"),
        "defaults.flux_ref": Bound(0.0, flux_max, "Wb", "the flux reference goes on the wire "
                                   "in DriveFrame.FluxRef"),
    }

#: every LTI coefficient as written (num, den, A, B, C, D): no key of its own, one range
LTI_COEFFICIENT = Bound(-MAX_LTI_COEFFICIENT, MAX_LTI_COEFFICIENT, "",
                        "an LTI coefficient beyond it is no controller or filter at any "
                        "control period")

# --------------------------------------------------------------------------- parsing
#
# The file's keys, types, defaults and ranges are the model
# (controller/preset_model.py); what follows runs after it validates: the
# numerical checks of the LTI systems (stability, discretisation, tracking),
# then the runtime objects.


class _Fail:
    """Makes the one-line :class:`PresetError` of *source*: ``"<file>: <key path>: <why>"``."""

    def __init__(self, source: str) -> None:
        self.source = Path(source).name

    def __call__(self, key: str, why: str) -> PresetError:
        return PresetError(f"{self.source}: {key}: {why}")


def _check_stable(fail: _Fail, sys: ContinuousLti, key: str, allow_integrator: bool) -> None:
    worst = max_real_pole(sys)
    if allow_integrator:
        if worst > 1e-9:
            raise fail(key, f"unstable: pole with real part {worst:.4g} rad/s > 0")
    elif worst >= 0.0:
        raise fail(key, f"not stable: pole with real part {worst:.4g} rad/s >= 0 "
                        f"(set allow_integrator = true to accept an integrator)")


def _check_buildable(fail: _Fail, sys: ContinuousLti, key: str, method: Discretisation) -> None:
    """Refuse a system whose realisation or discretisation the ECU cannot run.

    The realised coefficients (a transfer function normalised to den[0] = 1)
    are bounded by :data:`MAX_LTI_COEFFICIENT`, and the system must discretise
    to finite numbers at every period of :data:`CONTROL_PERIODS`.
    """
    from controller.speed_control import DiscreteLti

    worst = max((float(np.max(np.abs(a))) for a in sys.arrays() if a.size), default=0.0)
    if not worst <= MAX_LTI_COEFFICIENT:
        raise fail(key, f"realised coefficient {worst:g} (num/den normalised to den[0] = 1) "
                        f"is outside [{-MAX_LTI_COEFFICIENT:g}, {MAX_LTI_COEFFICIENT:g}]: "
                        f"no controller or filter at any control period")
    for Ts in CONTROL_PERIODS:
        with np.errstate(all="ignore"):
            try:
                d = DiscreteLti.from_continuous(sys, Ts, method)
                finite = all(np.all(np.isfinite(np.asarray(m, dtype=float)))
                             for m in (d.Ad, d.Bd, d.Cd, d.Dd) if np.size(m))
            except (np.linalg.LinAlgError, ValueError, OverflowError):
                finite = False
        if not finite:
            raise fail(key, f"does not discretise to finite numbers at Ts = {Ts:g} s "
                            f"({method.value})")


def _check_tracking(fail: _Fail, sys: ContinuousLti, key: str, method: Discretisation,
                    bandwidth: float) -> None:
    """Refuse a controller whose bumpless-transfer tracking loop is not stable.

    The idle controller runs as an observer of the applied torque
    (controller.speed_control.SpeedControllerPair); its loop ``Ad - L Cd``
    must have every eigenvalue inside the unit circle at every period of
    :data:`CONTROL_PERIODS`, or the idle controller's state diverges and the
    switch hands over a torque from it.
    """
    from controller.speed_control import DiscreteLti, tracking_gain

    for Ts in CONTROL_PERIODS:
        d = DiscreteLti.from_continuous(sys, Ts, method)
        if not d.Ad:
            return
        with np.errstate(all="ignore"):
            try:
                L = np.asarray(tracking_gain(d, bandwidth))
                radius = float(np.max(np.abs(np.linalg.eigvals(
                    np.asarray(d.Ad) - np.outer(L, np.asarray(d.Cd)[0])))))
            except (np.linalg.LinAlgError, ValueError):
                radius = math.inf
        if not radius < 1.0:
            raise fail("speed_controller.tracking_bandwidth",
                       f"{bandwidth:g} rad/s: the tracking loop of {key.split('.')[-1]} "
                       f"is not stable at Ts = {Ts:g} s (spectral radius {radius:.6g} >= 1); "
                       f"the idle controller would diverge")


def _lti(model: Any) -> ContinuousLti:
    """The realisation of a validated transfer-function or state-space table."""
    from controller import preset_model as pm

    if isinstance(model, pm.ResidualTf):
        return ContinuousLti.hstack_tf([(model.hy.num, model.hy.den),
                                        (model.hu.num, model.hu.den)])
    if isinstance(model, pm.TransferFunction):
        return ContinuousLti.from_tf(model.num, model.den)
    return ContinuousLti.from_ss(model.A, model.B, model.C, model.D)


def parse_preset(data: dict, source: str = "<string>") -> Preset:
    """Validate a parsed TOML document and build the :class:`Preset`.

    Parameters
    ----------
    data : dict
        Output of :func:`tomllib.loads`.
    source : str
        File name used in error messages.

    Raises
    ------
    PresetError
        On any schema violation; the message names ``source`` and the key.
    """
    from controller.preset_model import PresetFile
    from dbc.toml_model import validate_file

    f = validate_file(PresetFile, data, source, error=PresetError)
    fail = _Fail(source)

    sc = f.speed_controller
    method = Discretisation(sc.method)
    specs = {}
    for name in ("K1", "K2"):
        key = f"speed_controller.{name}"
        spec = ControllerSpec(_lti(getattr(sc, name)), getattr(sc, name).label)
        _check_stable(fail, spec.sys, key, getattr(sc, name).allow_integrator)
        specs[name] = spec
    for name, spec in specs.items():
        _check_buildable(fail, spec.sys, f"speed_controller.{name}", method)
    if sc.tracking_bandwidth > 0.0:
        for name, spec in specs.items():
            _check_tracking(fail, spec.sys, f"speed_controller.{name}", method,
                            sc.tracking_bandwidth)

    fd = f.fdi
    fdi_method = Discretisation(fd.method or sc.method)
    residual = _lti(fd.residual)
    _check_stable(fail, residual, "fdi.residual", allow_integrator=False)
    _check_buildable(fail, residual, "fdi.residual", fdi_method)
    flt = None
    if fd.evaluation.filter is not None:
        flt = _lti(fd.evaluation.filter)
        _check_stable(fail, flt, "fdi.evaluation.filter", allow_integrator=False)
        _check_buildable(fail, flt, "fdi.evaluation.filter", fdi_method)
    ev = fd.evaluation

    m, fo, lt, ft, sf, df = f.motor, f.foc, f.limits, f.ftc, f.safety, f.defaults
    return Preset(
        name=f.name if f.name is not None else Path(source).stem, source=source,
        motor=MotorModel(m.Rs, m.Rr, m.Ls, m.Lr, m.Lm, m.p, m.J, m.fv),
        K1=specs["K1"], K2=specs["K2"],
        flux=FluxControllerSpec(f.flux_controller.Kp, f.flux_controller.Ki,
                                f.flux_controller.feedforward),
        limits=Limits(lt.torque_max, lt.current_max, lt.psi_min),
        fdi=FdiSpec(residual, EvaluationSpec(ev.norm, ev.window, flt), fd.threshold,
                    fd.torque_input, fd.label, fdi_method),
        ftc=FtcSpec(ft.hold_time, ft.clear_time),
        safety=SafetySpec(sf.feedback_timeout_periods, sf.speed_max, sf.current_trip,
                          sf.torque_ramp_rate, sf.max_delta_counter, sf.current_sum_tolerance,
                          sf.freshness_window_periods),
        defaults=Defaults(df.enable, df.speed_ref, df.flux_ref, df.controller_mode,
                          df.fdi_enable),
        method=method, anti_windup=sc.anti_windup, tracking_bandwidth=sc.tracking_bandwidth,
        description=f.description, foc=FocSpec(fo.orientation_speed, fo.observer_bandwidth,
                                               fo.angle_source, fo.encoder_counts_per_rev,
                                               fo.encoder_counter_bits),
        design_weights=f.design.weights)


def resolve_preset_path(name_or_path: str | Path) -> Path:
    """A shipped preset name (``controller/presets/<name>.toml``) or a file path."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.parent != Path(".") or p.exists():
        if not p.is_file():
            raise PresetError(f"preset {p}: file not found")
        return p
    cand = PRESET_DIR / f"{name_or_path}.toml"
    if not cand.is_file():
        names = ", ".join(sorted(q.stem for q in PRESET_DIR.glob("*.toml")))
        raise PresetError(f"preset {name_or_path!r}: no such shipped preset (have: {names}) "
                          f"and no such file")
    return cand


def load_preset(name_or_path: str | Path) -> Preset:
    """Load and validate a preset by name or path.

    Raises
    ------
    PresetError
        File missing, TOML syntax error, or schema violation.
    """
    path = resolve_preset_path(name_or_path)
    from controller.toml_file import read_toml

    try:
        data = read_toml(path)
    except ValueError as exc:
        raise PresetError(f"preset {exc}") from None
    try:
        return parse_preset(data, source=path.name)
    except RecursionError:
        raise PresetError(f"preset {path.name}: values nested too deeply") from None
