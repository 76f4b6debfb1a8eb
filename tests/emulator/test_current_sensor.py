"""Phase-current sensors: quantisation, offset, noise statistics, range, reproducibility."""

from __future__ import annotations

import numpy as np
import pytest

from emulator.current_sensor import CurrentSensor, CurrentSensorParams


def test_quantisation_to_lsb():
    s = CurrentSensor(CurrentSensorParams(lsb=0.1), np.random.default_rng(0))
    assert s.measure(1.04, -2.06, 1.02) == pytest.approx((1.0, -2.1, 1.0))


def test_ideal_sensor_passes_through():
    s = CurrentSensor(CurrentSensorParams(lsb=0.0), np.random.default_rng(0))
    assert s.measure(1.2345, -0.5, -0.7345) == (1.2345, -0.5, -0.7345)


def test_offsets_common_and_per_phase():
    common = CurrentSensorParams(lsb=0.0, offset=0.2)
    assert common.offset == (0.2, 0.2, 0.2)
    per = CurrentSensor(CurrentSensorParams(lsb=0.0, offset=[0.1, -0.2, 0.3]), np.random.default_rng(0))
    assert per.measure(0.0, 0.0, 0.0) == pytest.approx((0.1, -0.2, 0.3))
    with pytest.raises(ValueError):
        CurrentSensorParams(offset=(0.1, 0.2))


def test_noise_statistics_and_reproducibility():
    p = CurrentSensorParams(lsb=0.0, noise_std=0.05)
    a = CurrentSensor(p, np.random.default_rng(42))
    x = np.array([a.measure(1.0, 2.0, -3.0) for _ in range(20000)])
    assert np.mean(x, axis=0) == pytest.approx([1.0, 2.0, -3.0], abs=0.003)
    assert np.std(x, axis=0) == pytest.approx([0.05] * 3, rel=0.03)
    b = CurrentSensor(p, np.random.default_rng(42))
    assert b.measure(1.0, 2.0, -3.0) == tuple(x[0])


def test_quantisation_noise_of_a_sweep_is_lsb_over_sqrt12():
    lsb = 50.0 / 4096.0
    s = CurrentSensor(CurrentSensorParams(lsb=lsb), np.random.default_rng(0))
    true = np.linspace(-10.0, 10.0, 20001)
    err = np.array([s.measure(v, 0.0, 0.0)[0] for v in true]) - true
    assert np.max(np.abs(err)) <= lsb / 2 + 1e-12
    assert np.std(err) == pytest.approx(lsb / np.sqrt(12.0), rel=0.02)


def test_readings_clip_at_full_scale():
    s = CurrentSensor(CurrentSensorParams(lsb=0.0, full_scale=25.0), np.random.default_rng(0))
    assert s.measure(40.0, -30.0, 1.0) == (25.0, -25.0, 1.0)
