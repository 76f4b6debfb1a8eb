"""The drive plant: motor, power stage, encoder, current sensors and load, joined.

One control period (``control_period``, 1 ms by default) is
``f_inner * control_period`` inner steps (10 at 10 kHz). The bench calls
:meth:`DrivePlant.sample` at the start of a period (what the ECU gets) and
:meth:`DrivePlant.advance` with the ECU's command for that period (what the
motor does until the next one).

Simplifications, on top of those of the blocks: the load torque is evaluated
once per control period, at its start, and held over the period (a load step
is therefore applied on the control-period grid, and a speed-proportional
load sees the speed of the period start); a change of ``J`` or ``f_v`` takes
effect at the first period start at or after its time. "At its start" means
``t + 1e-6 * control_period``: the period grid ``t0 + k Ts`` falls a few ulp
below round times (``-0.3 + 1300e-3`` may be ``0.99999...``), and a step at
1 s must not slip by a whole period because of that.

Samples are ``NamedTuple`` (immutable, read by field name): building a frozen
dataclass with 26 fields costs about 7 us in CPython, a named tuple 0.4 us,
and the whole plant has a budget of a few tens of microseconds per period.
"""

from __future__ import annotations

import cmath
import math
from dataclasses import dataclass, replace
from typing import NamedTuple, Sequence

import numpy as np

from emulator.current_sensor import CurrentSensor, CurrentSensorParams
from emulator.encoder import Encoder, EncoderParams
from emulator.load import LoadProfile
from emulator.motor import Motor, MotorParams, MotorState, alphabeta_to_abc
from emulator.power_stage import CurrentCommand, PowerStage, PowerStageParams


class Measurements(NamedTuple):
    """What the plant's sensors show at one sample instant.

    Parameters
    ----------
    t : float
        Sample time [s].
    position_count : int
        Encoder position counter (wraps at the counter width).
    encoder_speed : float
        Encoder module's speed value [rad/s, mechanical].
    edges : int
        Signed encoder edges counted in the last period.
    ia, ib, ic : float
        Measured phase currents [A].
    """

    t: float
    position_count: int
    encoder_speed: float
    edges: int
    ia: float
    ib: float
    ic: float


class TruthSample(NamedTuple):
    """True plant signals at the end of a control period.

    Space vectors are power-invariant (see :mod:`emulator.motor`).

    Parameters
    ----------
    t : float
        Time [s].
    speed : float
        Mechanical speed [rad/s].
    theta_mech : float
        Mechanical angle [rad], unwrapped.
    torque : float
        Electromagnetic torque [N m].
    load_torque : float
        Load torque held over the period [N m].
    flux : float
        Rotor flux magnitude ``|psi_r|`` [Wb].
    flux_angle : float
        Rotor flux angle [rad], in ``(-pi, pi]``.
    isd, isq : float
        Stator current in the commanded frame at the end of the period [A].
    isd_ref, isq_ref : float
        Current reference after the current limit [A].
    ia, ib, ic : float
        True phase currents [A].
    i_alpha, i_beta : float
        Stator current, stationary frame [A].
    v_alpha, v_beta : float
        Stator voltage of the last inner step, stationary frame [V].
    v_d, v_q : float
        The same voltage in the commanded frame [V].
    v_limit_active : float
        Fraction of the period's inner steps with the voltage limit active.
    i_limit_active : bool
        Current limit active in this period.
    v_limit_count : int
        Inner steps with the voltage limit active since the start.
    i_limit_count : int
        Periods with the current limit active since the start.
    enabled : bool
        Inverter enabled in this period.
    """

    t: float
    speed: float
    theta_mech: float
    torque: float
    load_torque: float
    flux: float
    flux_angle: float
    isd: float
    isq: float
    isd_ref: float
    isq_ref: float
    ia: float
    ib: float
    ic: float
    i_alpha: float
    i_beta: float
    v_alpha: float
    v_beta: float
    v_d: float
    v_q: float
    v_limit_active: float
    i_limit_active: bool
    v_limit_count: int
    i_limit_count: int
    enabled: bool


@dataclass(frozen=True)
class MechanicsChange:
    """A change of the mechanical parameters at a given time (the paper's multiplicative fault).

    Parameters
    ----------
    time : float
        Time of the change [s].
    j : float or None
        New inertia [kg m^2]; None keeps it.
    f_v : float or None
        New viscous friction [N m s/rad]; None keeps it.
    """

    # Source: the paper's test 2, J + 20 % and fv + 30 % at 6 s.
    time: float = 6.0
    j: float | None = 0.01 * 1.2
    f_v: float | None = 0.00027 * 1.3


class DrivePlant:
    """Motor, power stage, encoder, current sensors and load, stepped per control period.

    Parameters
    ----------
    motor : MotorParams
        Motor parameters.
    power_stage : PowerStageParams
        Inverter parameters; ``f_inner * control_period`` must be an integer.
    encoder : EncoderParams
        Encoder parameters.
    current_sensor : CurrentSensorParams
        Current-sensor parameters.
    load : LoadProfile
        Load-torque profile.
    rng : numpy.random.Generator
        Noise source of the current sensors (seeded by the caller).
    t0 : float
        Time of the first sample [s] (negative during pre-magnetisation).
    control_period : float
        Control period [s].
    mechanics_changes : sequence of MechanicsChange
        Scheduled changes of J and f_v.
    initial_state : MotorState or None
        Initial motor state (default: at rest, demagnetised).
    method : {"exact", "rk4", "rk2"}
        Integrator of the motor (see :class:`emulator.motor.Motor`).
    substeps : int
        Motor integration steps per inner (controller) step.
    """

    def __init__(
        self,
        motor: MotorParams,
        power_stage: PowerStageParams,
        encoder: EncoderParams,
        current_sensor: CurrentSensorParams,
        load: LoadProfile,
        rng: np.random.Generator,
        t0: float = 0.0,
        control_period: float = 1e-3,
        mechanics_changes: Sequence[MechanicsChange] = (),
        initial_state: MotorState | None = None,
        method: str = "exact",
        substeps: int = 1,
    ) -> None:
        n = power_stage.f_inner * control_period
        n_inner = round(n)
        if n_inner < 1 or abs(n - n_inner) > 1e-9 * n:
            raise ValueError(
                f"f_inner * control_period must be a positive integer, got {power_stage.f_inner} * {control_period}"
            )
        if int(substeps) != substeps or substeps < 1:
            raise ValueError(f"substeps must be a positive integer, got {substeps!r}")
        self.motor_params = motor
        self.motor = Motor(motor, initial_state, method=method)
        self.power_stage = PowerStage(power_stage, motor)
        self.encoder = Encoder(encoder, control_period, t0=t0, theta0=self.motor.theta_m)
        self.current_sensor = CurrentSensor(current_sensor, rng)
        self.load = load
        self.control_period = control_period
        self.n_inner = n_inner
        self.substeps = int(substeps)
        self.t0 = t0
        self._k = 0
        self._changes = sorted(mechanics_changes, key=lambda c: c.time)
        self._next_change = 0
        self._sampled_k = -1
        self._last_sample: Measurements | None = None

    @property
    def t(self) -> float:
        """Present time [s]; computed from the period index so it does not drift."""
        return self.t0 + self._k * self.control_period

    @property
    def state(self) -> MotorState:
        """Motor state snapshot."""
        return self.motor.state

    def sample(self) -> Measurements:
        """Sensor readings at the present time.

        The encoder module is sampled once per period; a second call in the
        same period returns the same readings.
        """
        if self._sampled_k == self._k and self._last_sample is not None:
            return self._last_sample
        t = self.t
        m = self.motor
        enc = self.encoder.sample(t, m.theta_m)
        ia, ib, ic = alphabeta_to_abc(m.i_s)
        ma, mb, mc = self.current_sensor.measure(ia, ib, ic)
        out = Measurements(t, enc.position_count, enc.speed, enc.edges, ma, mb, mc)
        self._sampled_k = self._k
        self._last_sample = out
        return out

    def set_mechanics(self, j: float | None = None, f_v: float | None = None) -> None:
        """Change the inertia [kg m^2] and/or viscous friction [N m s/rad] from now on."""
        params = self.motor.params
        new = replace(
            params,
            j=params.j if j is None else float(j),
            f_v=params.f_v if f_v is None else float(f_v),
        )
        self.motor.set_params(new)

    def advance(self, command: CurrentCommand, dt_control: float | None = None) -> TruthSample:
        """Integrate one control period at the inner rate with ``command``.

        Parameters
        ----------
        command : CurrentCommand
            The ECU's command for this period.
        dt_control : float or None
            Must equal ``control_period`` if given (the step is fixed at construction).

        Returns
        -------
        TruthSample
            True signals at the end of the period.
        """
        if dt_control is not None and abs(dt_control - self.control_period) > 1e-12:
            raise ValueError(f"dt_control {dt_control} differs from control_period {self.control_period}")
        t = self.t
        t_eval = t + 1e-6 * self.control_period  # guard against round-off of the period grid
        changes = self._changes
        while self._next_change < len(changes) and changes[self._next_change].time <= t_eval:
            c = changes[self._next_change]
            self.set_mechanics(c.j, c.f_v)
            self._next_change += 1
        m = self.motor
        load_torque = self.load.torque(t_eval, m.omega_m)
        ps = self.power_stage
        ps.run_period(m, command, self.n_inner, load_torque, self.substeps)
        self._k += 1
        i_s = m.i_s
        psi = m.psi_r
        i_dq = i_s * ps.frame.conjugate()
        v_dq = ps.v_dq
        v_ab = ps.v_alphabeta
        ia, ib, ic = alphabeta_to_abc(i_s)
        i_ref = ps.i_ref
        return TruthSample(
            self.t,
            m.omega_m,
            m.theta_m,
            m.torque,
            load_torque,
            abs(psi),
            cmath.phase(psi),
            i_dq.real,
            i_dq.imag,
            i_ref.real,
            i_ref.imag,
            ia,
            ib,
            ic,
            i_s.real,
            i_s.imag,
            v_ab.real,
            v_ab.imag,
            v_dq.real,
            v_dq.imag,
            ps.period_v_limit_steps / self.n_inner,
            ps.period_i_limit,
            ps.v_limit_steps,
            ps.i_limit_periods,
            ps.enabled,
        )


def field_oriented_command(
    plant: DrivePlant, isd_ref: float, isq_ref: float, omega_frame: float | None = None
) -> CurrentCommand:
    """An ideal field-oriented command built from the plant's true rotor flux.

    For tests and references only (a real ECU must estimate the flux). The
    frame rate defaults to the true flux rate at the present state,
    ``p omega_m + r_r l_m Im(conj(psi_r) i_s)/(l_r |psi_r|^2)``.

    Parameters
    ----------
    plant : DrivePlant
        The plant whose flux angle is used.
    isd_ref, isq_ref : float
        Current reference in the flux frame [A].
    omega_frame : float or None
        Frame rate [rad/s electrical]; None computes it from the state.

    Returns
    -------
    CurrentCommand
        The command.
    """
    m = plant.motor
    p = plant.motor_params
    psi = m.psi_r
    mag2 = psi.real * psi.real + psi.imag * psi.imag
    if omega_frame is None:
        if mag2 > 1e-12:
            cross = psi.real * m.i_s.imag - psi.imag * m.i_s.real
            omega_frame = p.p * m.omega_m + p.r_r * p.l_m * cross / (p.l_r * mag2)
        else:
            omega_frame = p.p * m.omega_m
    theta = math.atan2(psi.imag, psi.real) if mag2 > 1e-12 else 0.0
    return CurrentCommand(isd_ref, isq_ref, theta, omega_frame, True)


__all__ = ["Measurements", "TruthSample", "MechanicsChange", "DrivePlant", "field_oriented_command"]
