"""Tests of emulator.report on synthetic traces whose KPIs are known analytically."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np
import pyarrow as pa
import pytest

from emulator.report import (
    KpiSettings,
    active_intervals,
    compute_kpis,
    kpi_table,
    rising_edges,
    write_report,
)

RPM = 2.0 * math.pi / 60.0  # 1 rpm in rad/s
TS = 1e-3  # s
T_SWITCH = 12.2  # s
A_SPEED_FAULT, A_SPEED_K2 = 20.0, 5.0  # rpm, amplitude of the speed ripple
A_TQ_FAULT, A_TQ_K2 = 2.0, 0.5  # N·m


@dataclass
class Ev:
    t: float
    kind: str
    text: str


EVENTS = [
    Ev(1.0, "load", "rated load 10 N·m"),
    Ev(6.0, "parameter_change", "J +20 %, fv +30 %"),
    Ev(10.0, "fault_start", "speed sensor noise"),
]

META = {
    "scenario": "synthetic",
    "preset": "paper",
    "bus": "virtual:test",
    "mode": "lockstep",
    "wall_time": 6.0,
    "sim_time": 18.0,
    "e2e_errors": {"WRONG_CRC": 3, "REPEATED": 2},
    "bus_load": {"500k": 0.5, "1M": 0.25},
    "limit_counters": {"v_limit_periods": 500},
}


def synthetic_trace() -> dict[str, np.ndarray]:
    """Speed error (rpm): 0, linear rise to 100 at 1.1 s, linear fall to 2 at 1.6 s, then 2.

    From 10 s a 50 Hz ripple of 20 rpm / 2 N·m amplitude, from the switch at
    12.2 s 5 rpm / 0.5 N·m. Alarm: false pulse 3.0-3.05 s, then high from 10.2 s.
    """
    k = np.arange(18000)
    t = k * TS
    ref = np.full_like(t, 1450.0 * RPM)
    e = np.zeros_like(t)  # rpm
    rise = (t >= 1.0) & (t < 1.1)
    e[rise] = 100.0 * (t[rise] - 1.0) / 0.1
    fall = (t >= 1.1) & (t < 1.6)
    e[fall] = 100.0 - 98.0 * (t[fall] - 1.1) / 0.5
    e[t >= 1.6] = 2.0
    s = np.sin(2 * math.pi * 50.0 * t)
    fault = (t >= 10.0) & (t < T_SWITCH)
    k2 = t >= T_SWITCH
    ripple = np.where(fault, A_SPEED_FAULT, 0.0) + np.where(k2, A_SPEED_K2, 0.0)
    speed_true = ref - e * RPM + ripple * s * RPM
    torque_true = np.where(t >= 1.0, 10.0, 0.0) + (
        np.where(fault, A_TQ_FAULT, 0.0) + np.where(k2, A_TQ_K2, 0.0)
    ) * s
    alarm = (((t >= 3.0) & (t < 3.05)) | (t >= 10.2)).astype(float)
    active = np.where(t >= T_SWITCH, 2.0, 1.0)
    torque_ref = np.where(t >= T_SWITCH, 10.7, 10.0)
    v_lim = ((t >= 1.0) & (t < 1.5)).astype(float)
    state = np.where(t >= 17.5, 3.0, 2.0)
    return {
        "t": t,
        "speed_ref": ref,
        "speed_true": speed_true,
        "speed_meas": speed_true,
        "torque_ref": torque_ref,
        "torque_true": torque_true,
        "load_torque": np.where(t >= 1.0, 10.0, 0.0),
        "isd_ref": np.full_like(t, 4.0),
        "isq_ref": torque_ref / 2,
        "isd_true": np.full_like(t, 4.0),
        "isq_true": torque_true / 2,
        "flux_true": np.ones_like(t),
        "flux_est": np.ones_like(t),
        "residual": alarm * 0.3,
        "residual_level": alarm * 0.3,
        "threshold": np.full_like(t, 0.15),
        "alarm": alarm,
        "active_controller": active,
        "state": state,
        "v_limit_active": v_lim,
        "i_limit_active": np.zeros_like(t),
        "bump": np.where(np.abs(t - T_SWITCH) < TS / 2, 0.7, 0.0),
    }


SETTINGS = KpiSettings(settling_time=0.7)


@pytest.fixture(scope="module")
def kpis():
    return compute_kpis(synthetic_trace(), EVENTS, META, SETTINGS)


def test_detection_and_false_alarms(kpis):
    det = kpis["detection"]
    assert det["false_alarms"] == 1
    assert det["false_alarm_times_s"] == pytest.approx([3.0], abs=1.5e-3)
    assert det["alarm_times_s"] == pytest.approx([3.0, 10.2], abs=1.5e-3)
    assert det["first_fault_start_s"] == 10.0
    assert det["detection_delay_s"] == pytest.approx(0.2, abs=1.5e-3)


def test_switch(kpis):
    sw = kpis["switch"]
    assert sw["switch_time_s"] == pytest.approx(T_SWITCH, abs=1.5e-3)
    assert sw["switch_delay_after_alarm_s"] == pytest.approx(2.0, abs=3e-3)
    assert sw["torque_ref_step_nm"] == pytest.approx(0.7)
    assert sw["bump_nm"] == pytest.approx(0.7)
    assert [(s["from"], s["to"]) for s in sw["switches"]] == [(1, 2)]


def test_load_step_dip_and_recovery(kpis):
    ls = kpis["load_step"]
    assert ls["dip_rpm"] == pytest.approx(100.0, abs=1.0)
    assert ls["dip_time_s"] == pytest.approx(1.1, abs=1.5e-3)
    assert ls["final_error_rpm"] == pytest.approx(2.0, abs=1e-9)
    # band = 2 % of (100 - 2) = 1.96 rpm; the fall leaves it at
    # 1.1 + 0.5 * (100 - 3.96) / 98 = 1.59 s
    assert ls["recovery_band_rpm"] == pytest.approx(1.96, abs=0.03)
    assert ls["recovery_time_s"] == pytest.approx(0.59, abs=3e-3)
    # the parameter change causes no dip: the error stays at 2 rpm
    pc = [d for d in kpis["disturbances"] if d["kind"] == "parameter_change"][0]
    assert pc["dip_rpm"] == pytest.approx(2.0, abs=1e-9)
    assert pc["recovery_time_s"] == 0.0


def test_steady_state_errors(kpis):
    by_kind = {e["kind"]: e["mean_error_rpm"] for e in kpis["steady_state"]}
    assert by_kind["load"] == pytest.approx(0.0, abs=1e-9)
    assert by_kind["parameter_change"] == pytest.approx(2.0, abs=1e-9)
    assert by_kind["fault_start"] == pytest.approx(2.0, abs=1e-9)


def test_ripple_per_phase(kpis):
    phases = {p["starts_with"]: p for p in kpis["phases"]}
    assert list(phases) == ["start", "load", "parameter_change", "fault_start", "switch"]
    assert phases["parameter_change"]["speed_std_rpm"] == pytest.approx(0.0, abs=1e-6)
    assert phases["fault_start"]["evaluated_from_s"] == pytest.approx(10.7)
    assert phases["fault_start"]["speed_std_rpm"] == pytest.approx(A_SPEED_FAULT / math.sqrt(2), rel=1e-3)
    assert phases["fault_start"]["torque_std_nm"] == pytest.approx(A_TQ_FAULT / math.sqrt(2), rel=1e-3)
    assert phases["switch"]["speed_std_rpm"] == pytest.approx(A_SPEED_K2 / math.sqrt(2), rel=1e-3)
    assert phases["switch"]["torque_std_nm"] == pytest.approx(A_TQ_K2 / math.sqrt(2), rel=1e-3)
    assert phases["switch"]["speed_error_mean_rpm"] == pytest.approx(2.0, abs=0.01)


def test_limits_bus_e2e_timing(kpis):
    v = kpis["limits"]["voltage"]
    assert v["fraction"] == pytest.approx(500 / 18000)
    assert len(v["intervals_s"]) == 1
    assert v["intervals_s"][0] == pytest.approx([1.0, 1.5], abs=1.5e-3)
    assert kpis["limits"]["current"]["fraction"] == 0.0
    assert kpis["e2e_errors"]["total"] == 5
    assert kpis["bus_load"] == {"500k": 0.5, "1M": 0.25}
    assert kpis["timing"]["real_time_factor"] == pytest.approx(3.0)
    assert kpis["safe_state_t_s"] == pytest.approx(17.5, abs=1.5e-3)


def test_arrow_table_gives_same_kpis(kpis):
    table = pa.table(synthetic_trace())
    assert compute_kpis(table, EVENTS, META, SETTINGS) == kpis


def test_no_fault_means_every_alarm_is_false():
    tr = synthetic_trace()
    k = compute_kpis(tr, EVENTS[:2], META, SETTINGS)
    assert k["detection"]["false_alarms"] == 2
    assert k["detection"]["detection_delay_s"] is None


def test_missing_columns_give_none_and_required_ones_raise():
    tr = synthetic_trace()
    small = {n: tr[n] for n in ("t", "speed_ref", "speed_true")}
    k = compute_kpis(small, EVENTS, {}, SETTINGS)
    assert k["detection"]["alarm_times_s"] is None
    assert k["switch"]["switch_time_s"] is None
    assert k["limits"]["voltage"] is None
    assert k["load_step"]["dip_rpm"] == pytest.approx(100.0, abs=1.0)
    with pytest.raises(ValueError, match="speed_true"):
        compute_kpis({"t": tr["t"], "speed_ref": tr["speed_ref"]}, [], {})


def test_edges_and_intervals():
    t = np.arange(6.0)
    f = np.array([1, 1, 0, 1, 0, 1])
    assert list(rising_edges(t, f)) == [0.0, 3.0, 5.0]
    assert active_intervals(t, f) == [(0.0, 2.0), (3.0, 4.0), (5.0, 5.0)]


def test_write_report(tmp_path, kpis):
    files = write_report(tmp_path / "out", synthetic_trace(), EVENTS, META, SETTINGS)
    assert json.loads(files.json.read_text()) == kpis
    md = files.markdown.read_text()
    # no phase currents in the synthetic trace: no phase_currents.png
    assert {p.stem for p in files.plots} == {"speed", "torque", "currents", "flux", "residual", "controller",
                                            "spectrum"}
    for p in files.plots:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert f"]({p.name})" in md
    assert "speed sensor noise" in md
    table = kpi_table(kpis)
    assert "false alarms" in table and "switch K1->K2" in table


def test_premagnetisation_rows_and_unfilled_rows():
    tr = synthetic_trace()
    pre = 500  # 0.5 s before t = 0, the first 100 rows not filled (NaN)
    ext = {}
    for name, col in tr.items():
        head = np.full(pre, col[0])
        ext[name] = np.concatenate([head, col])
    ext["t"] = (np.arange(len(ext["t"])) - pre) * TS
    ext["speed_true"][:100] = np.nan
    ext["torque_true"][:100] = np.nan
    events = [*EVENTS, Ev(18.0, "end", "end of run")]
    k = compute_kpis(ext, events, META, SETTINGS)
    labels = [p["starts_with"] for p in k["phases"]]
    assert labels[:2] == ["premagnetisation", "start"]
    assert k["phases"][0]["end_s"] == 0.0
    assert k["phases"][0]["speed_std_rpm"] == pytest.approx(0.0, abs=1e-6)
    assert [e["kind"] for e in k["steady_state"]].count("end") == 1
    assert k["load_step"]["dip_rpm"] == pytest.approx(100.0, abs=1.0)
    assert k["detection"]["false_alarms"] == 1


def test_detection_delay_counts_from_the_speed_fault():
    events = [
        Ev(0.0, "load", "speed-proportional load 0.001 N·m·s/rad"),
        *EVENTS[:2],
        Ev(8.0, "fault_start", "cur: bias on PhaseCurrents.Ia (bias=0.1)"),
        Ev(10.0, "fault_start", "enc: noise on EncoderFeedback.Speed (sigma=10)"),
    ]
    k = compute_kpis(synthetic_trace(), events, META, SETTINGS)
    det = k["detection"]
    assert det["first_fault_start_s"] == 8.0 and det["speed_fault_start_s"] == 10.0
    assert det["false_alarms"] == 1  # the 3 s pulse; the 10.2 s alarm is after a fault
    assert det["detection_delay_s"] == pytest.approx(0.2, abs=1.5e-3)
    # the load from t = 0 is not the load step, and no disturbance
    assert k["load_step"]["t_s"] == 1.0
    assert [d["t_s"] for d in k["disturbances"]] == [1.0, 6.0]


def test_ecu_columns_that_stop_early_give_a_report(tmp_path):
    """The ECU process died at 40 % of the run: its columns are NaN from there on."""
    tr = synthetic_trace()
    cut = int(0.4 * len(tr["t"]))
    for name in ("speed_meas", "torque_ref", "residual_level", "alarm", "active_controller",
                 "state", "threshold"):
        if name in tr:
            tr[name] = np.array(tr[name], dtype=float)
            tr[name][cut:] = np.nan
    meta = {**META, "status": "incomplete", "error": "the ECU process exited with status -9"}
    files = write_report(tmp_path / "out", tr, EVENTS, meta, SETTINGS)
    k = json.loads(files.json.read_text())
    assert k["run"]["status"] == "incomplete"
    # only the switch before the cut is a switch; NaN -> number is none
    assert all(s["t_s"] < tr["t"][cut] for s in k["switch"]["switches"] or [])
    assert "status -9" in files.markdown.read_text()


def test_a_run_without_any_period_still_gives_a_report(tmp_path):
    empty = {name: np.array([], dtype=float) for name in synthetic_trace()}
    meta = {"status": "incomplete", "error": "no frame from the ECU within 60 s of the start"}
    files = write_report(tmp_path / "out", empty, EVENTS, meta, SETTINGS)
    k = json.loads(files.json.read_text())
    assert k["run"]["periods"] == 0 and k["run"]["t_start_s"] is None
    assert "no frame from the ECU" in files.markdown.read_text()
