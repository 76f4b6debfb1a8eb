"""Encoder module: counts, wrapping, M-method quantisation, MT method, delay."""

from __future__ import annotations

import math

import numpy as np
import pytest

from emulator.encoder import Encoder, EncoderParams

TS = 1e-3


def run(params: EncoderParams, w: float, n: int, theta0: float = 0.0):
    enc = Encoder(params, TS, t0=0.0, theta0=theta0)
    return [enc.sample(k * TS, theta0 + w * k * TS) for k in range(1, n + 1)]


def test_m_method_quantisation_matches_resolution_formula():
    params = EncoderParams()
    dw = 2.0 * math.pi / (4 * 2048 * TS)
    assert params.m_resolution(TS) == pytest.approx(dw)
    w = 151.84
    out = run(params, w, 2000)
    speeds = np.array([s.speed for s in out])
    q = speeds / dw
    assert np.allclose(q, np.round(q), atol=1e-9)  # speed values are multiples of the quantum
    assert np.max(np.abs(speeds - w)) < dw  # each value within one quantum
    assert set(np.round(q).astype(int)) == {math.floor(w / dw), math.floor(w / dw) + 1}
    assert np.mean(speeds) == pytest.approx(w, abs=dw / 100)  # no bias over many windows


def test_position_count_wraps_at_counter_width():
    params = EncoderParams(lines=2048, counter_bits=16)
    w = 150.0
    out = run(params, w, 3000)
    k = 4 * 2048 / (2.0 * math.pi)
    for i, s in enumerate(out, start=1):
        assert s.position_count == math.floor(w * i * TS * k) % 65536
    assert max(s.position_count for s in out) < 65536
    assert sum(s.edges for s in out) == math.floor(w * 3000 * TS * k)


def test_reverse_rotation_gives_negative_edges_and_speed():
    out = run(EncoderParams(), -50.0, 100)
    assert all(s.edges < 0 and s.speed < 0 for s in out)
    assert all(0 <= s.position_count < 65536 for s in out)


def test_delay_returns_older_samples():
    base = run(EncoderParams(), 100.0, 20)
    late = run(EncoderParams(delay_periods=3), 100.0, 20)
    assert late[3:] == base[:-3]
    assert all(s.edges == 0 for s in late[:3])


@pytest.mark.parametrize("w", [151.84, 10.3, -37.7])
def test_mt_method_is_far_finer_than_m(w):
    params = EncoderParams(method="MT", mt_clock_hz=10e6)
    out = run(params, w, 500)
    err = np.array([s.speed - w for s in out[2:]])
    # Timer quantum 0.1 us over a window of ~1 ms: relative error ~1e-4.
    assert np.max(np.abs(err)) < 2e-4 * abs(w) + 1e-9
    assert np.max(np.abs(err)) < EncoderParams().m_resolution(TS) / 10


def test_mt_method_decays_when_the_shaft_stops():
    params = EncoderParams(method="MT")
    enc = Encoder(params, TS)
    for k in range(1, 11):
        enc.sample(k * TS, 50.0 * k * TS)
    theta = 50.0 * 10 * TS
    speeds = [enc.sample(k * TS, theta).speed for k in range(11, 200)]
    assert speeds[-1] < 0.05 and speeds[-1] >= 0.0


def test_invalid_parameters_are_rejected():
    with pytest.raises(ValueError):
        EncoderParams(method="T")
    with pytest.raises(ValueError):
        EncoderParams(lines=0)
    with pytest.raises(ValueError):
        EncoderParams(delay_periods=-1)
