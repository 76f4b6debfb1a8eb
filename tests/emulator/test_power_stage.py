"""Power stage: PI design, step response against its bandwidth and an exact discrete reference, limits."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.signal import cont2discrete

from emulator.motor import Motor, MotorParams, MotorState
from emulator.power_stage import CurrentCommand, PowerStage, PowerStageParams, design_current_pi

MP = MotorParams()


def test_pi_design_tends_to_the_continuous_cancellation():
    w_c = 2.0 * math.pi * 200.0
    g = design_current_pi(MP, 200.0, 1e7)  # fast sampling: continuous limit
    assert g.kp == pytest.approx(w_c * MP.sigma * MP.l_s, rel=1e-3)
    assert g.ki == pytest.approx(w_c * MP.r_transient, rel=1e-3)


def test_discrete_closed_loop_pole_is_at_the_design_bandwidth():
    f_bw, f_s = 500.0, 10e3
    h = 1.0 / f_s
    g = design_current_pi(MP, f_bw, f_s)
    # Loop of the design plant (ZOH of 1/(sigma l_s s + R')) with the PI, as polynomials in z.
    a = math.exp(-h * MP.r_transient / (MP.sigma * MP.l_s))
    b = (1.0 - a) / MP.r_transient
    num_c = np.array([g.kp, g.ki * h - g.kp])  # kp + ki h/(z - 1)
    den = np.polyadd(np.polymul([1.0, -1.0], [1.0, -a]), b * num_c)
    poles = np.roots(den)
    assert np.min(np.abs(poles - math.exp(-2.0 * math.pi * f_bw * h))) < 1e-9
    assert np.min(np.abs(poles - a)) < 1e-9  # the cancelled plant pole


def d_axis_step(params: PowerStageParams, i_ref: float, n: int) -> np.ndarray:
    """Stator current after each inner step for a d-axis step at standstill (frame angle 0)."""
    ps = PowerStage(params, MP)
    m = Motor(MP)
    ps.begin_period(CurrentCommand(i_ref, 0.0, 0.0, 0.0))
    out = []
    for _ in range(n):
        m.step(ps.voltage(m.i_s), 0.0, ps.h)
        out.append(m.i_s)
    return np.array(out)


def test_step_response_matches_exact_discrete_reference():
    # At standstill with everything on the real axis there is no torque: the plant is the
    # linear SISO locked-rotor model, discretised exactly (ZOH) by scipy.
    params = PowerStageParams(v_dc=1000.0)
    n = 400
    i_sim = d_axis_step(params, 5.0, n)
    assert np.max(np.abs(i_sim.imag)) < 1e-12
    g_ = 1.0 / (MP.sigma * MP.l_s)
    a_r, b_r, k_r = MP.r_r / MP.l_r, MP.r_r * MP.l_m / MP.l_r, MP.l_m / MP.l_r
    A = np.array([[-g_ * (MP.r_s + k_r * b_r), g_ * k_r * a_r], [b_r, -a_r]])
    B = np.array([[g_], [0.0]])
    h = 1.0 / params.f_inner
    Ad, Bd, *_ = cont2discrete((A, B, np.eye(2), np.zeros((2, 1))), h, method="zoh")
    gains = design_current_pi(MP, params.bandwidth_hz, params.f_inner)
    x = np.zeros(2)
    xi = 0.0
    ref = []
    for _ in range(n):
        e = 5.0 - x[0]
        v = gains.kp * e + xi
        xi += gains.ki * h * e
        x = Ad @ x + Bd[:, 0] * v
        ref.append(x[0])
    assert np.max(np.abs(i_sim.real - np.array(ref))) < 1e-6


def test_step_response_has_the_designed_bandwidth():
    params = PowerStageParams(v_dc=1000.0, bandwidth_hz=500.0)
    i = d_axis_step(params, 5.0, 20).real / 5.0
    w_c = 2.0 * math.pi * params.bandwidth_hz
    n = np.arange(1, 21)
    ideal = 1.0 - np.exp(-w_c * n / params.f_inner)
    # The design neglects the rotor flux build-up (time constant l_r/r_r = 62 ms): a few % at most.
    assert np.max(np.abs(i - ideal)) < 0.03
    # 63 % rise time within 10 % of 1/omega_c.
    k = np.argmax(i >= 1.0 - math.exp(-1.0))
    t63 = (k + (1.0 - math.exp(-1.0) - i[k - 1]) / (i[k] - i[k - 1])) / params.f_inner
    assert t63 == pytest.approx(1.0 / w_c, rel=0.1)


def test_voltage_limit_is_respected_counted_and_does_not_wind_up():
    params = PowerStageParams(v_dc=50.0)
    ps = PowerStage(params, MP)
    m = Motor(MP)
    ps.begin_period(CurrentCommand(6.0, 0.0, 0.0, 0.0))
    peak = 0.0
    for _ in range(3000):
        v = ps.voltage(m.i_s)
        assert abs(v) <= params.v_max * (1.0 + 1e-12)
        m.step(v, 0.0, ps.h)
        peak = max(peak, m.i_s.real)
    assert ps.v_limit_steps > 10
    assert m.i_s.real == pytest.approx(6.0, abs=0.01)
    assert peak < 6.0 * 1.02  # anti-windup: no overshoot after a long saturation


def test_current_limit_cuts_isq_first_and_is_counted():
    params = PowerStageParams()
    ps = PowerStage(params, MP)
    ps.begin_period(CurrentCommand(6.0, 100.0, 0.0, 0.0))
    assert ps.period_i_limit and ps.i_limit_periods == 1
    assert ps.i_ref.real == 6.0
    assert abs(ps.i_ref) == pytest.approx(params.i_max_vector)
    ps.begin_period(CurrentCommand(6.0, 1.0, 0.0, 0.0))
    assert not ps.period_i_limit and ps.i_limit_periods == 1


def test_reference_rotates_with_the_commanded_rate():
    # With a rotating frame, the stationary current follows i_ref exp(j(theta + w t)).
    params = PowerStageParams(v_dc=1000.0)
    ps = PowerStage(params, MP)
    m = Motor(MP, MotorState(omega_m=0.0))
    w = 2.0 * math.pi * 5.0
    theta = 0.0
    for _ in range(300):  # 0.3 s, long enough for the flux to build
        ps.run_period(m, CurrentCommand(6.0, 0.0, theta, w), 10, 0.0)
        theta += w * 1e-3
    i_frame = m.i_s * complex(math.cos(theta), -math.sin(theta))
    assert i_frame.real == pytest.approx(6.0, abs=0.05)
    assert abs(i_frame.imag) < 0.05


def test_disable_opens_the_stator():
    ps = PowerStage(PowerStageParams(), MP)
    m = Motor(MP, MotorState(i_s=5.0 + 0j, psi_r=0.8 + 0j))
    ps.run_period(m, CurrentCommand(6.0, 0.0, 0.0, 0.0, enable=False), 10, 0.0)
    assert m.i_s == 0j and not ps.enabled
    assert abs(m.psi_r) == pytest.approx(0.8 * math.exp(-1e-3 / MP.tau_r), rel=1e-9)


def test_invalid_parameters_are_rejected():
    with pytest.raises(ValueError):
        PowerStageParams(v_dc=-1.0)
    with pytest.raises(ValueError):
        PowerStageParams(bandwidth_hz=5e3, f_inner=10e3)
