"""Load profiles: each part against a direct formula, and their sum."""

from __future__ import annotations

import math

import numpy as np
import pytest

from emulator.load import Constant, LoadSum, Ramp, SpeedProportional, Step, Table


def test_step_default_is_the_papers_rated_load_at_1s():
    s = Step()
    assert s.torque(0.999, 0.0) == 0.0
    assert s.torque(1.0, 0.0) == pytest.approx(5000.0 / (1450.0 * math.pi / 30.0))


def test_ramp_interpolates_and_holds():
    r = Ramp(t_start=1.0, t_end=3.0, torque_start=2.0, torque_end=10.0)
    assert [r.torque(t, 0.0) for t in (0.0, 1.0, 2.0, 2.5, 3.0, 9.0)] == pytest.approx([2, 2, 6, 8, 10, 10])
    with pytest.raises(ValueError):
        Ramp(t_start=1.0, t_end=1.0)


def test_speed_proportional():
    sp = SpeedProportional(k=0.2, t_start=0.5)
    assert sp.torque(0.4, 100.0) == 0.0
    assert sp.torque(0.6, 100.0) == pytest.approx(20.0)


def test_table_matches_numpy_interp():
    times, torques = [0.0, 1.0, 1.5, 4.0], [0.0, 10.0, -5.0, 3.0]
    tab = Table(times=times, torques=torques)
    ts = np.linspace(-1.0, 5.0, 601)
    assert [tab.torque(t, 0.0) for t in ts] == pytest.approx(np.interp(ts, times, torques))
    with pytest.raises(ValueError):
        Table(times=[0.0, 0.0], torques=[1.0, 2.0])
    hash(tab)  # lists normalised to tuples


def test_sum_of_parts():
    total = Step(time=1.0, final=30.0) + SpeedProportional(k=0.01) + Constant(1.0)
    assert isinstance(total, LoadSum) and len(total.parts) == 3
    assert total.torque(2.0, 100.0) == pytest.approx(30.0 + 1.0 + 1.0)
    assert LoadSum().torque(0.0, 0.0) == 0.0
