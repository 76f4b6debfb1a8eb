"""The report's limit activity counts any limited inner step, and its detection delay
is the first alarm rising at or after the fault onset (an alarm still on from before
is said as such)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from emulator.report import _summary_rows, compute_kpis, kpi_table

TS = 1e-3


def _trace(alarm, v_limit=None):
    t = np.arange(len(alarm)) * TS
    cols = {"t": t, "speed_ref": np.full_like(t, 100.0), "speed_true": np.full_like(t, 100.0),
            "alarm": np.asarray(alarm, float)}
    if v_limit is not None:
        cols["v_limit_active"] = np.asarray(v_limit, float)
        cols["i_limit_active"] = np.zeros_like(t)
    return cols


def test_a_period_with_any_limited_inner_step_counts():
    n = 2000
    v = np.zeros(n)
    v[100:130] = 0.1  # one inner step in ten on the limit, for 30 periods
    v[500] = 1.0
    k = compute_kpis(_trace(np.zeros(n), v), [], {})
    lim = k["limits"]["voltage"]
    assert lim["periods"] == 31
    assert lim["fraction"] == pytest.approx(31 / n)
    assert lim["inner_step_fraction"] == pytest.approx((30 * 0.1 + 1.0) / n)
    assert lim["first_s"] == pytest.approx(0.1)
    assert lim["intervals"] == 2
    row = dict(_summary_rows(k))["voltage limit active"]
    assert not row.startswith("0.00 %")


def _fault_at(t):
    return [SimpleNamespace(t=t, kind="fault_start", text="noise on EncoderFeedback.Speed")]


def test_detection_is_the_first_rising_edge_at_or_after_the_onset():
    n = 3000
    alarm = np.zeros(n)
    alarm[500:1500] = 1.0  # raised at 0.5 s, still on at the onset (1.0 s)
    alarm[2000:] = 1.0  # raised again at 2.0 s
    det = compute_kpis(_trace(alarm), _fault_at(1.0), {})["detection"]
    assert det["detection_delay_s"] == pytest.approx(1.0)
    assert det["first_alarm_after_fault_s"] == pytest.approx(2.0)
    assert det["alarm_on_at_onset_since_s"] == pytest.approx(0.5)


def test_an_alarm_on_through_the_onset_and_never_raised_again_detects_nothing():
    n = 3000
    alarm = np.zeros(n)
    alarm[500:] = 1.0
    k = compute_kpis(_trace(alarm), _fault_at(1.0), {})
    det = k["detection"]
    assert det["detection_delay_s"] is None
    assert det["alarm_on_at_onset_since_s"] == pytest.approx(0.5)
    assert "already on" in dict(_summary_rows(k))["alarm at fault onset"]


def test_an_alarm_rising_exactly_at_the_onset_is_a_zero_delay():
    alarm = np.zeros(2000)
    alarm[1000:] = 1.0
    det = compute_kpis(_trace(alarm), _fault_at(1.0), {})["detection"]
    assert det["detection_delay_s"] == pytest.approx(0.0, abs=1e-12)
    assert det["alarm_on_at_onset_since_s"] is None


def test_the_terminal_table_says_it_too():
    alarm = np.zeros(3000)
    alarm[500:] = 1.0
    assert "already on (raised at 0.500 s)" in kpi_table(compute_kpis(_trace(alarm),
                                                                        _fault_at(1.0), {}))
