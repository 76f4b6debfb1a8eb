"""Motor model against independent references: equivalent circuit, synchronous speed, energy, solve_ivp."""

from __future__ import annotations

import cmath
import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from emulator.motor import (
    Motor,
    MotorParams,
    MotorState,
    abc_to_alphabeta,
    alphabeta_to_abc,
    copper_losses,
    derivatives,
    electromagnetic_torque,
    equivalent_circuit_torque,
    magnetic_energy,
    required_dc_link_voltage,
    rotor_current,
    steady_state_voltage,
)

H = 1e-4  # the inner step of the bench
V_RMS = 220.0  # name-plate phase voltage [V rms]
W_SUPPLY = 2.0 * math.pi * 50.0


def run_voltage_source(motor: Motor, v_rms: float, w_e: float, t_end: float, load: float = 0.0, h: float = H):
    """Drive ``motor`` from a balanced sinusoidal source (ZOH at mid-step phase); return per-step states."""
    amp = math.sqrt(3.0) * v_rms  # power-invariant vector magnitude of a balanced set
    n = round(t_end / h)
    rot_step = cmath.exp(1j * w_e * h)
    v = amp * cmath.exp(0.5j * w_e * h)
    out = []
    for _ in range(n):
        motor.step(v, load, h)
        v *= rot_step
        out.append((motor.i_s, motor.psi_r, motor.omega_m))
    return out


def test_defaults_are_the_papers_values():
    p = MotorParams()
    assert (p.r_s, p.r_r, p.l_s, p.l_r, p.l_m, p.j, p.f_v, p.p) == (1.78, 1.68, 0.295, 0.104, 0.165, 0.01, 0.00027, 2)
    assert p.sigma == pytest.approx(0.1126, abs=1e-4)
    assert p.rated_torque == pytest.approx(32.93, abs=0.01)


def test_invalid_parameters_are_rejected():
    with pytest.raises(ValueError):
        MotorParams(l_m=0.2)  # l_m**2 > l_s l_r
    with pytest.raises(ValueError):
        MotorParams(j=0.0)


def test_transform_is_power_invariant():
    # A balanced set of phase peak 10: vector magnitude sqrt(3/2)*10, power preserved.
    ph = [10.0 * math.cos(0.3 - k * 2.0 * math.pi / 3.0) for k in range(3)]
    x = abc_to_alphabeta(*ph)
    assert abs(x) == pytest.approx(math.sqrt(1.5) * 10.0, rel=1e-12)
    assert alphabeta_to_abc(x) == pytest.approx(ph, abs=1e-12)
    iv = [3.0 * math.cos(0.3 - 0.5 - k * 2.0 * math.pi / 3.0) for k in range(3)]
    i = abc_to_alphabeta(*iv)
    assert (x * i.conjugate()).real == pytest.approx(sum(a * b for a, b in zip(ph, iv)), rel=1e-12)


@pytest.mark.parametrize("speed_rpm", [0.0, 750.0, 1300.0, 1420.0, 1450.0, 1480.0, 1550.0])
def test_torque_speed_curve_matches_equivalent_circuit(speed_rpm):
    # Speed held by a huge inertia. The slowest electrical mode of a voltage-fed machine at
    # standstill decays with about l_s/r_s = 0.17 s, so 1.5 s leaves < 1e-4 of the start transient.
    p = MotorParams(j=1e12, f_v=0.0)
    w_m = speed_rpm * math.pi / 30.0
    m = Motor(p, MotorState(omega_m=w_m))
    states = run_voltage_source(m, V_RMS, W_SUPPLY, 1.5)
    torque = np.mean([electromagnetic_torque(p, i, f) for i, f, _ in states[-200:]])
    ref = equivalent_circuit_torque(p, V_RMS, W_SUPPLY, w_m)
    assert torque == pytest.approx(ref, rel=1e-4, abs=1e-3)


def test_steady_state_voltage_matches_equivalent_circuit():
    # Phasor circuit and flux-frame steady state are two derivations of the same point.
    p = MotorParams()
    v_dq, i_dq, w_e = steady_state_voltage(p, 140.0, 0.8, 20.0)
    t_circuit = equivalent_circuit_torque(p, abs(v_dq) / math.sqrt(3.0), w_e, 140.0)
    assert t_circuit == pytest.approx(20.0, rel=1e-9)


def test_no_load_speed_is_synchronous():
    p = MotorParams(f_v=0.0)
    m = Motor(p)
    run_voltage_source(m, V_RMS, W_SUPPLY, 1.5)
    assert m.omega_m == pytest.approx(W_SUPPLY / p.p, abs=1e-3)


def test_friction_speed_matches_equivalent_circuit():
    # With friction only, the final speed solves T_circuit(w) = f_v w.
    p = replace(MotorParams(), f_v=0.05)
    m = Motor(p)
    run_voltage_source(m, V_RMS, W_SUPPLY, 1.5)
    w_sync = W_SUPPLY / p.p
    w_ref = brentq(lambda w: equivalent_circuit_torque(p, V_RMS, W_SUPPLY, w) - p.f_v * w, w_sync - 20.0, w_sync - 1e-6)
    assert m.omega_m == pytest.approx(w_ref, abs=2e-3)
    assert m.omega_m < w_sync - 0.01


def energy_residual(h: float) -> tuple[float, float]:
    """Relative residual of the energy balance over a loaded start, and the final speed."""
    p = replace(MotorParams(), f_v=0.01)
    load = 10.0
    m = Motor(p)
    amp = math.sqrt(3.0) * V_RMS
    rot_step = cmath.exp(1j * W_SUPPLY * h)
    v = amp * cmath.exp(0.5j * W_SUPPLY * h)
    e_in = e_out = e_loss = 0.0
    stored0 = magnetic_energy(p, m.i_s, m.psi_r) + 0.5 * p.j * m.omega_m**2
    i_prev, f_prev, w_prev = m.i_s, m.psi_r, m.omega_m
    for _ in range(round(0.6 / h)):  # start-up and settling
        m.step(v, load, h)
        i, f, w = m.i_s, m.psi_r, m.omega_m
        # Trapezoid rule: v is constant over the step, the states are smooth.
        e_in += 0.5 * h * ((v * i_prev.conjugate()).real + (v * i.conjugate()).real)
        e_out += 0.5 * h * ((load + p.f_v * w_prev) * w_prev + (load + p.f_v * w) * w)
        e_loss += 0.5 * h * (copper_losses(p, i_prev, f_prev) + copper_losses(p, i, f))
        v *= rot_step
        i_prev, f_prev, w_prev = i, f, w
    stored = magnetic_energy(p, m.i_s, m.psi_r) + 0.5 * p.j * m.omega_m**2
    return (e_in - (e_out + e_loss + stored - stored0)) / e_in, m.omega_m


def test_energy_balance_over_a_start():
    # Electrical input = load + friction + copper losses + change of magnetic and kinetic energy.
    # Stated tolerance 0.05 % of the input energy at the bench step; the residual is the
    # trapezoid quadrature's and must shrink as h**2 (a model error would not).
    r1, w1 = energy_residual(H)
    r2, _ = energy_residual(H / 2)
    assert w1 > 140.0  # a real transient happened
    assert abs(r1) < 5e-4
    assert abs(r2) < abs(r1) / 3.0


@pytest.mark.parametrize("method", ["exact", "rk4", "rk2"])
def test_motor_step_matches_solve_ivp_of_derivatives(method):
    # The fixed-step integrator against a tight-tolerance general-purpose one, same equations.
    p = MotorParams()
    amp = math.sqrt(3.0) * V_RMS
    t_end = 0.3
    h = 1e-5  # small enough that the staircase (ZOH) source is within 1e-6 of the sine
    m = Motor(p, method=method)
    states = run_voltage_source(m, V_RMS, W_SUPPLY, t_end, h=h)

    def rhs(t, x):
        v = amp * cmath.exp(1j * W_SUPPLY * t)
        return derivatives(t, x, v.real, v.imag, 0.0, p)

    sol = solve_ivp(rhs, (0.0, t_end), np.zeros(6), method="DOP853", rtol=1e-10, atol=1e-10, dense_output=True)
    t_grid = h * np.arange(1, len(states) + 1)
    ref_w = sol.sol(t_grid)[4]
    w = np.array([s[2] for s in states])
    # At h = 1e-4 the difference is 0.015 rad/s during the direct-on-line start and scales as
    # h**2: it is the staircase source, not the integrator (see the plant test for the ZOH case).
    assert np.max(np.abs(w - ref_w)) < 1e-3
    assert abs(m.theta_m - sol.y[5, -1]) < 1e-3


def test_rk2_and_rk4_agree():
    p = MotorParams()
    m2, m4 = Motor(p, method="rk2"), Motor(p, method="rk4")
    run_voltage_source(m2, V_RMS, W_SUPPLY, 0.2)
    run_voltage_source(m4, V_RMS, W_SUPPLY, 0.2)
    # A direct-on-line start (60 A peaks) is the hard case for RK2: 0.026 rad/s apart at 0.2 s.
    assert abs(m2.omega_m - m4.omega_m) < 0.05
    with pytest.raises(ValueError):
        Motor(p, method="euler")


def test_open_stator_flux_decays_with_rotor_time_constant():
    p = MotorParams()
    m = Motor(p, MotorState(i_s=0j, psi_r=1.0 + 0j, omega_m=0.0))
    for _ in range(500):
        m.step_open(0.0, H)
    assert abs(m.psi_r) == pytest.approx(math.exp(-0.05 / p.tau_r), rel=1e-9)
    assert m.i_s == 0j


def test_rotor_current_and_torque_helpers():
    p = MotorParams()
    i_s, psi = 6.0 + 10.0j, 1.0 + 0.0j
    assert electromagnetic_torque(p, i_s, psi) == pytest.approx(p.torque_constant * 10.0)
    i_r = rotor_current(p, i_s, psi)
    assert p.l_m * i_s + p.l_r * i_r == pytest.approx(psi)


def test_dc_link_needed_for_paper_scenarios():
    # docs/findings.md finding 4: rated torque at 1450 rpm and 1 Wb needs ~876 V, far above the name-plate 539 V.
    p = MotorParams()
    v = required_dc_link_voltage(p, p.speed_rated, 1.0, p.rated_torque)
    assert v == pytest.approx(876.0, abs=2.0)
    assert v > 220.0 * math.sqrt(6.0)
