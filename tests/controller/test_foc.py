"""Transforms, current-model flux observer and flux PI against textbook references."""

from __future__ import annotations

import cmath
import math

import numpy as np
import pytest

from controller.foc import (
    EncoderAngle,
    CurrentModelFluxObserver,
    FluxController,
    alphabeta_to_dq,
    clarke,
    dq_to_alphabeta,
    limit_torque_current,
    wrap_angle,
)
from controller.preset import load_preset

MOTOR = load_preset("default").motor
TS = 1e-3


def test_clarke_is_power_invariant_space_vector():
    a = cmath.exp(2j * math.pi / 3)
    rng = np.random.default_rng(1)
    for ia, ib, ic in rng.normal(size=(20, 3)) * 10:
        ref = math.sqrt(2 / 3) * (ia + a * ib + a * a * ic)
        al, be = clarke(ia, ib, ic)
        assert al == pytest.approx(ref.real) and be == pytest.approx(ref.imag)
    # Power invariance: a balanced set of phase peak I has |i_s| = sqrt(3/2) I.
    al, be = clarke(10.0, 10.0 * math.cos(-2 * math.pi / 3), 10.0 * math.cos(2 * math.pi / 3))
    assert math.hypot(al, be) == pytest.approx(10.0 * math.sqrt(1.5))


def test_park_roundtrip_and_rotation():
    d, q = alphabeta_to_dq(*dq_to_alphabeta(3.0, -2.0, 1.234), 1.234)
    assert (d, q) == pytest.approx((3.0, -2.0))
    assert alphabeta_to_dq(0.0, 1.0, math.pi / 2) == pytest.approx((1.0, 0.0))
    assert wrap_angle(-0.1) == pytest.approx(2 * math.pi - 0.1)


def test_torque_constant_matches_plant_convention():
    # Power-invariant: T_e = p Lm/Lr psi_rd i_sq; rated point 1 Wb, 10.39 A -> 32.9 N m.
    assert MOTOR.torque_per_flux_current * 1.0 * 10.39 == pytest.approx(32.96, abs=0.05)


def test_current_model_steady_state_flux_and_slip():
    obs = CurrentModelFluxObserver(MOTOR, TS, 0.05)
    i_sd, i_sq, omega_m = 6.06, 10.39, 151.84
    for _ in range(2000):
        w = obs.update(i_sd, i_sq, omega_m)
    assert obs.psi_rd == pytest.approx(MOTOR.Lm * i_sd, rel=1e-6)
    slip = MOTOR.Lm * MOTOR.Rr / MOTOR.Lr * i_sq / obs.psi_rd
    assert slip == pytest.approx(27.6, abs=0.2)          # power_stage docstring figure
    assert w == pytest.approx(2 * omega_m + slip, rel=1e-9)
    # One time constant after a step: 1 - 1/e of the final value.
    obs.reset()
    n = int(round(MOTOR.Tr / TS))
    for _ in range(n):
        obs.update(6.06, 0.0, 0.0)
    assert obs.psi_rd == pytest.approx(MOTOR.Lm * 6.06 * (1 - math.exp(-n * TS / MOTOR.Tr)))


def test_frame_angle_integrates_the_rate():
    obs = CurrentModelFluxObserver(MOTOR, TS, 0.05)
    obs.psi_rd = 1.0
    total = 0.0
    for _ in range(100):
        total += obs.update(1.0 / MOTOR.Lm, 0.0, 10.0) * TS
    assert obs.theta == pytest.approx(wrap_angle(total))


def test_flux_controller_reaches_reference_with_first_order_flux():
    p = load_preset("default")
    pi = FluxController(p.flux, MOTOR, TS)
    psi = 0.0
    a = math.exp(-TS / MOTOR.Tr)
    for _ in range(400):
        i_sd = pi.step(1.0, psi, 25.0)
        assert 0.0 <= i_sd <= 25.0
        psi = a * psi + (1 - a) * MOTOR.Lm * i_sd
    assert psi == pytest.approx(1.0, abs=1e-3)


def test_current_circle_limits_q_current():
    i_sq, t_max = limit_torque_current(500.0, 6.0, 1.0, 3.0, 10.0, 0.05)
    assert i_sq == pytest.approx(8.0)
    assert t_max == pytest.approx(24.0)
    i_sq, _ = limit_torque_current(-3.0, 6.0, 1.0, 3.0, 10.0, 0.05)
    assert i_sq == pytest.approx(-1.0)


# --------------------------------------------------------------------------- encoder angle


def _counts(theta_m: float, counts_per_rev: int = 8192, bits: int = 16) -> int:
    """The encoder's count of a rotor at theta_m (rad): whole counts, wrapping."""
    return math.floor(theta_m * counts_per_rev / (2 * math.pi)) % (1 << bits)


def test_encoder_angle_unwraps_the_counter_and_gives_the_rate():
    ts = 1e-3
    enc = EncoderAngle(8192, 16, ts)
    omega = 157.0  # rad/s: the 16-bit counter (8 revolutions) wraps every 0.32 s
    for k in range(1000):
        theta_m = enc.update(_counts(omega * k * ts))
        assert abs(theta_m - omega * k * ts) < 2 * math.pi / 8192
    assert enc.rate == pytest.approx(omega, abs=2 * math.pi / 8192 / ts)
    # backwards through zero as well
    enc = EncoderAngle(8192, 16, ts)
    for k in range(100):
        theta_m = enc.update(_counts(-omega * k * ts))
    assert abs(theta_m + omega * 99 * ts) < 2 * math.pi / 8192


def test_encoder_angle_extrapolates_missing_samples_and_snaps_back():
    ts = 1e-3
    enc = EncoderAngle(8192, 16, ts)
    delta = 2 * math.pi / 8192
    enc.update(0)
    enc.update(100)  # 100 counts a period
    assert enc.rate == pytest.approx(100 * delta / ts)
    for j in range(1, 4):  # three periods without a sample: the last rate carries on
        assert enc.update(None) == pytest.approx((100 + 100 * j) * delta)
    # the next sample (four periods after the last) sets the angle to its count exactly
    # and the rate to the step over the four periods
    assert enc.update(460) == pytest.approx(460 * delta, abs=1e-12)
    assert enc.rate == pytest.approx(360 * delta / (4 * ts))
    enc.reset()
    assert enc.update(None) == 0.0 and enc.update(7) == pytest.approx(7 * delta)


def test_aligned_frame_angle_is_rotor_angle_plus_integrated_slip():
    m = load_preset("default").motor
    obs = CurrentModelFluxObserver(m, 1e-3, 0.05)
    obs.psi_rd = 0.9
    slip = 0.0
    for k in range(50):
        obs.align(2.0 + 0.01 * k)
        assert obs.theta == pytest.approx((2.0 + 0.01 * k + slip) % (2 * math.pi), abs=1e-12)
        psi = obs.psi_rd
        obs.update(5.0, 3.0, 0.0)
        slip += m.Lm / m.Tr * 3.0 / psi * 1e-3
