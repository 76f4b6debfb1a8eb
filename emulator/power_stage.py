"""Current-regulated voltage-source inverter (average-value model).

The power stage receives, once per control period, a stator-current
reference in the ECU's frame (``isd_ref``, ``isq_ref``), the frame angle at the
start of the period and its rate. Its own PI current controllers run at
``f_inner`` (10 kHz by default) in that frame, rotating the frame between
commands with the commanded rate, as a CAN-connected servo inverter does.

Simplifications, stated because the bench inherits them:

- **Average-value inverter**: the commanded voltage vector is applied exactly
  over each inner step (zero-order hold), no PWM ripple, no dead time, no
  switching losses, no computation delay. So there are no switching instants
  to report; the "switching instant" of this model is the inner-step grid.
- The voltage vector is held constant in the stationary frame over an inner
  step and is rotated by the angle of the frame at the middle of the step
  (the usual delay compensation of a digital modulator).
- The voltage limit is the circle inscribed in the SVM hexagon (linear range):
  phase peak ``<= v_dc/sqrt(3)``, i.e. power-invariant magnitude
  ``<= v_dc/sqrt(2)``; overmodulation is not modelled. The DC link is stiff.
- The controllers read the true stator current (the inverter's own sensors are
  ideal); the ECU's phase-current sensors are modelled separately in
  :mod:`emulator.current_sensor`.
- When disabled, the inverter is modelled as an open circuit: the stator
  current is zero and the rotor flux decays freely (diode conduction and
  regeneration into the DC link are not modelled).

DC-link voltage for the paper's scenarios (docs/findings.md, finding 4)
----------------------------------------------------------------
At 1450 rpm (151.8 rad/s), 1 Wb rotor flux and rated torque 32.9 N·m, the
steady state in the flux frame is ``i_sd = 6.06 A``, ``i_sq = 10.39 A``
(power-invariant), slip 27.7 rad/s, ``omega_e = 331.4 rad/s`` and
``v = r_s i + j omega_e (sigma l_s i + l_m/l_r psi_r) = -103.6 + j 611.0 V``,
``|v| = 619.7 V``: a phase peak of 506 V (358 V rms) against the name-plate
220 V rms. The linear SVM range needs ``v_dc >= sqrt(2) |v| = 876 V`` (768 V at
no load). ``V_DC_PAPER_SCENARIOS = 1000 V`` leaves 14 % headroom for the
current controllers' transients. The default ``v_dc`` is the name-plate's
539 V (220 V rms phase at the edge of the linear range), with which the paper
scenarios hit the voltage limit; :func:`emulator.motor.required_dc_link_voltage`
recomputes the figure for other operating points.
"""

from __future__ import annotations

import cmath
import math
from dataclasses import dataclass
from typing import NamedTuple

from emulator.exact_period import current_loop_period, warm_up
from emulator.motor import Motor, MotorParams

#: DC-link voltage [V] recommended for the paper's scenarios (module docstring).
V_DC_PAPER_SCENARIOS = 1000.0

_SQRT_3_2 = math.sqrt(1.5)


@dataclass(frozen=True)
class PowerStageParams:
    """Parameters of the current-regulated inverter.

    Parameters
    ----------
    v_dc : float
        DC-link voltage [V]. Default: 220 V rms phase at the edge of the
        linear SVM range, ``220 sqrt(2) sqrt(3) = 538.9 V`` (name-plate of the
        paper's motor). The paper's scenarios need ``V_DC_PAPER_SCENARIOS``.
    i_max : float
        Current limit, phase peak [A]. Default: twice the rated 7.5 A rms.
    f_inner : float
        Rate of the inner current controllers [Hz].
    bandwidth_hz : float
        Designed closed-loop bandwidth of the current loops [Hz].
    feedforward : bool
        Add the steady-state rotational EMF of the commanded frame,
        ``j omega_frame (sigma l_s i_ref + l_m**2/l_r i_sd_ref)``, to the PI output.
    """

    # Source: no inverter data in the paper; the defaults follow the motor's
    # name-plate (220 V, 7.5 A), docs/findings.md finding 4 for why v_dc matters.
    v_dc: float = 220.0 * math.sqrt(2.0) * math.sqrt(3.0)
    i_max: float = 2.0 * math.sqrt(2.0) * 7.5
    f_inner: float = 10e3
    bandwidth_hz: float = 500.0
    feedforward: bool = True

    def __post_init__(self) -> None:
        for name in ("v_dc", "i_max", "f_inner", "bandwidth_hz"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"PowerStageParams.{name} must be > 0, got {getattr(self, name)!r}")
        if self.bandwidth_hz >= 0.25 * self.f_inner:
            raise ValueError("PowerStageParams.bandwidth_hz must be below f_inner/4")

    @property
    def v_max(self) -> float:
        """Voltage limit as a power-invariant vector magnitude ``v_dc/sqrt(2)`` [V]."""
        return self.v_dc / math.sqrt(2.0)

    @property
    def i_max_vector(self) -> float:
        """Current limit as a power-invariant vector magnitude ``sqrt(3/2) i_max`` [A]."""
        return _SQRT_3_2 * self.i_max


class CurrentCommand(NamedTuple):
    """One control period's command from the ECU (a NamedTuple: one is built every period).

    Parameters
    ----------
    isd_ref, isq_ref : float
        Stator-current reference in the ECU's frame [A] (power-invariant).
    theta : float
        Electrical angle of the frame at the start of the control period [rad].
    omega_frame : float
        Electrical angular rate of the frame [rad/s].
    enable : bool
        Inverter enabled; ``False`` opens the stator (module docstring).
    """

    isd_ref: float = 0.0
    isq_ref: float = 0.0
    theta: float = 0.0
    omega_frame: float = 0.0
    enable: bool = True


@dataclass(frozen=True)
class PiGains:
    """Gains of the complex PI current controller, ``v = kp e + ki integral(e)``.

    Parameters
    ----------
    kp : float
        Proportional gain [V/A].
    ki : float
        Integral gain [V/(A s)].
    """

    kp: float
    ki: float


def design_current_pi(motor: MotorParams, bandwidth_hz: float, f_inner: float) -> PiGains:
    """Discrete pole-zero-cancellation design of the current PI.

    The design plant is the stator-current dynamics with the rotor flux held
    (``sigma l_s di/dt = v - R' i``, ``R' = r_s + r_r (l_m/l_r)**2``), sampled
    with a zero-order hold at ``h = 1/f_inner``: ``i[n+1] = a i[n] + b v[n]``,
    ``a = exp(-h R'/(sigma l_s))``, ``b = (1 - a)/R'``. The PI with a
    forward-Euler integrator has its zero at ``1 - ki h/kp``; placing it on
    ``a`` cancels the plant pole, and ``kp b = 1 - exp(-omega_c h)`` puts the
    closed-loop pole at ``exp(-omega_c h)``: a first-order response with time
    constant ``1/omega_c`` at the sampling instants. For small ``omega_c h``
    this tends to the continuous design ``kp = omega_c sigma l_s``,
    ``ki = omega_c R'``. Rotor-flux build-up and frame coupling are left to
    the integrator (and the feed-forward).

    Parameters
    ----------
    motor : MotorParams
        Motor the inverter was commissioned for.
    bandwidth_hz : float
        Closed-loop bandwidth ``omega_c/(2 pi)`` [Hz].
    f_inner : float
        Controller rate [Hz].

    Returns
    -------
    PiGains
        ``kp`` [V/A] and ``ki`` [V/(A s)].
    """
    h = 1.0 / f_inner
    r_t = motor.r_transient
    a = math.exp(-h * r_t / (motor.sigma * motor.l_s))
    b = (1.0 - a) / r_t
    kp = (1.0 - math.exp(-2.0 * math.pi * bandwidth_hz * h)) / b
    ki = kp * (1.0 - a) / h
    return PiGains(kp=kp, ki=ki)


class PowerStage:
    """Inner current loops, voltage and current limits, and their counters.

    Call :meth:`begin_period` once per control period, then :meth:`voltage`
    once per inner step with the present stator current; apply the returned
    voltage to the motor for one inner step.

    Parameters
    ----------
    params : PowerStageParams
        Inverter parameters.
    motor : MotorParams
        Motor the current controllers are designed for.

    Attributes
    ----------
    v_limit_steps : int
        Inner steps with the voltage limit active, since construction.
    i_limit_periods : int
        Control periods with the current limit active, since construction.
    """

    def __init__(self, params: PowerStageParams, motor: MotorParams) -> None:
        self.params = params
        self.gains = design_current_pi(motor, params.bandwidth_hz, params.f_inner)
        self._h = 1.0 / params.f_inner
        warm_up()  # the compiled period loop is ready before the first period
        self._kp = self.gains.kp
        self._ki_h = self.gains.ki * self._h
        self._v_max = params.v_max
        self._i_max = params.i_max_vector
        self._sls = motor.sigma * motor.l_s
        self._lm2_lr = motor.l_m * motor.l_m / motor.l_r
        self._x = 0j  # integrator state [V], in the commanded frame
        self._i_ref = 0j
        self._v_ff = 0j
        self._rot = 1 + 0j
        self._rot_step = 1 + 0j
        self._rot_half = 1 + 0j
        self.enabled = False
        self.v_limit_steps = 0
        self.i_limit_periods = 0
        self.period_v_limit_steps = 0
        self.period_i_limit = False
        self.v_dq = 0j  # last applied voltage in the commanded frame [V]
        self.v_alphabeta = 0j  # last applied voltage, stationary frame [V]

    @property
    def h(self) -> float:
        """Inner step ``1/f_inner`` [s]."""
        return self._h

    @property
    def i_ref(self) -> complex:
        """Current reference after the current limit, commanded frame [A]."""
        return self._i_ref

    @property
    def frame(self) -> complex:
        """Unit vector ``exp(j theta)`` of the commanded frame at the next inner step."""
        return self._rot

    def begin_period(self, command: CurrentCommand) -> None:
        """Latch a new command: limit the reference and set up the frame rotation.

        The current limit keeps ``i_sd`` (flux first) and cuts ``i_sq`` so that
        ``|i_ref| <= i_max_vector``.
        """
        self.period_v_limit_steps = 0
        self.enabled = bool(command.enable)
        w = command.omega_frame
        h = self._h
        # The frame turns even when disabled, so the truth's frame currents stay defined.
        self._rot = cmath.exp(1j * command.theta)
        self._rot_step = cmath.exp(1j * w * h)
        self._rot_half = cmath.exp(0.5j * w * h)
        if not self.enabled:
            self._x = 0j
            self._i_ref = 0j
            self._v_ff = 0j
            self.period_i_limit = False
            return
        i_max = self._i_max
        isd = command.isd_ref
        isq = command.isq_ref
        limited = False
        if isd > i_max:
            isd, limited = i_max, True
        elif isd < -i_max:
            isd, limited = -i_max, True
        q_max = math.sqrt(max(i_max * i_max - isd * isd, 0.0))
        if isq > q_max:
            isq, limited = q_max, True
        elif isq < -q_max:
            isq, limited = -q_max, True
        self.period_i_limit = limited
        if limited:
            self.i_limit_periods += 1
        self._i_ref = complex(isd, isq)
        if self.params.feedforward:
            self._v_ff = 1j * w * (self._sls * self._i_ref + self._lm2_lr * isd)
        else:
            self._v_ff = 0j

    def voltage(self, i_s: complex) -> complex:
        """One inner step of the current controller.

        Parameters
        ----------
        i_s : complex
            Stator current, stationary frame [A], sampled at the start of the step.

        Returns
        -------
        complex
            Stator voltage to hold over the step, stationary frame [V].
        """
        rot = self._rot
        self._rot = rot * self._rot_step
        e = self._i_ref - i_s * rot.conjugate()
        v_u = self._kp * e + self._x + self._v_ff
        m = abs(v_u)
        if m > self._v_max:
            v = v_u * (self._v_max / m)
            self.v_limit_steps += 1
            self.period_v_limit_steps += 1
            # Back-calculation anti-windup: the integrator tracks the saturated
            # output, so it does not wind up while the limit is active.
            self._x += self._ki_h * e + (v - v_u)
        else:
            v = v_u
            self._x += self._ki_h * e
        self.v_dq = v
        v_ab = v * rot * self._rot_half
        self.v_alphabeta = v_ab
        return v_ab

    def run_period(
        self, motor: Motor, command: CurrentCommand, n_steps: int, load_torque: float, substeps: int = 1
    ) -> None:
        """Latch ``command`` and drive ``motor`` for ``n_steps`` inner steps.

        Parameters
        ----------
        motor : Motor
            Motor to drive (stepped in place).
        command : CurrentCommand
            Command of the period.
        n_steps : int
            Inner steps in the period.
        load_torque : float
            Load torque held over the period [N m].
        substeps : int
            Integration steps of the motor per inner step (the controller rate
            stays ``f_inner``); 2 halves the integration step, for accuracy checks.
        """
        self.begin_period(command)
        h = self._h
        if substeps != 1:
            h = h / substeps
        if not self.enabled:
            for _ in range(n_steps * substeps):
                motor.step_open(load_torque, h)
            self._rot = self._rot * self._rot_step**n_steps
            self.v_alphabeta = motor.open_circuit_voltage
            self.v_dq = self.v_alphabeta * self._rot.conjugate()
            return
        step = motor.step
        voltage = self.voltage
        if motor.method == "exact":
            self._run_exact(motor, n_steps, load_torque, substeps, h)
            return
        if substeps == 1:
            for _ in range(n_steps):
                step(voltage(motor.i_s), load_torque, h)
            return
        for _ in range(n_steps):
            v = voltage(motor.i_s)
            for _ in range(substeps):
                step(v, load_torque, h)


    def _run_exact(self, motor: Motor, n_steps: int, load_torque: float, substeps: int, h: float) -> None:
        """The bench's hot path: controller and ``"exact"`` motor steps fused in one period.

        One electrical map ``Phi(w_bar)`` serves the whole period, at the speed
        ``w_bar`` predicted for the middle of the period from the acceleration
        at its start. The speed still moves by up to a few rad/s in 1 ms, so
        each step adds the first-order correction of the map in the speed:
        ``A(w) = A(w_bar) + j p (w - w_bar) N`` with ``N x = [-g k_r psi, psi]``
        (the rotational EMF), and ``d Phi/dw = j p (h N + h**2/2 (A N + N A))``
        to second order in ``|A| h``, evaluated at the step's mid-point speed. Without it, the speed trace
        drifted 0.2 rpm from a solve_ivp reference after a rated load step;
        with it, 0.01 rpm (tests/emulator/test_plant.py), and 0.022 rpm from
        RK4 over a 3.3 s run-up with a load step (benchmarks/bench_plant.py).
        The controller arithmetic is that of :meth:`voltage`; the loop itself
        is :func:`emulator.exact_period.current_loop_period`, compiled.
        """
        # float()/int(): a compiled function is specialised on argument types, and
        # an int load torque (Step(final=30)) would compile a second version mid-run
        i_s, psi, w, theta, x, rot, v, v_ab, n_lim = current_loop_period(
            int(n_steps), int(substeps), self._h, float(h), motor.i_s, motor.psi_r, motor.omega_m,
            motor.theta_m, float(load_torque), motor._k_t, motor._inv_j, motor._f_v, motor._p,
            motor._a11, motor._inv_sls, motor._inv_sls * motor._k_r, motor._b_r, motor._a_r,
            self._kp, self._ki_h, self._v_max, self._v_ff, self._i_ref, self._x,
            self._rot, self._rot_step, self._rot_half)
        motor.i_s = i_s
        motor.psi_r = psi
        motor.omega_m = w
        motor.theta_m = theta
        self._x = x
        self._rot = rot
        self.v_dq = v
        self.v_alphabeta = v_ab
        self.v_limit_steps += n_lim
        self.period_v_limit_steps = n_lim


__all__ = [
    "V_DC_PAPER_SCENARIOS",
    "PowerStageParams",
    "CurrentCommand",
    "PiGains",
    "design_current_pi",
    "PowerStage",
]
