"""Runtime control through the bus (docs/live-bench.md), in-process lockstep.

The operator's requests go on the virtual bus from a third bus end through the
bench's control hook, exactly as ``drive-emulator setpoint``/``inject``/``clear``
send them; the plant applies each from the period after the one it read it
in. So a run with "inject at period k" must be the run of a scenario whose
fault starts at ``time_of(k + 1)``: the second method the tests compare with
is the scenario path, which knows nothing of the control path.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from controller.preset import load_preset
from dbc import load_contract
from emulator.bench import run_bench
from emulator.control import OperatorTool
from emulator.scenario import load_scenario

WC = load_contract()

BASE = """
description = "live-bench test: run-up, rated load, a bias on the speed"
duration = {duration}
control_period = 1e-3
premagnetisation = 0.3
seed = 5

[motor]
j = 0.01
f_v = 0.00027

[power_stage]
v_dc = 1000.0

[setpoints]
speed_ref = 120.0
flux_ref = 1.0
controller_mode = "FTC"
fdi_enable = true

[[load]]
kind = "step"
t = 0.3
torque = 20.0
"""


def _scenario(tmp_path: Path, name: str, extra: str = "", duration: float = 1.0):
    path = tmp_path / f"{name}.toml"
    path.write_text(BASE.format(duration=duration) + extra)
    return load_scenario(path, WC)


def _run(tmp_path: Path, scenario, name: str, control=None) -> tuple[dict, dict]:
    out = tmp_path / name
    outcome = run_bench(scenario, load_preset("default"), out=out, rerun="off", plots=False,
                        contract=WC, control=control, stdout=open(out.parent / f"{name}.txt", "w"),
                        err=open(out.parent / f"{name}.err", "w"))
    assert outcome.status in ("completed", "invalid", "incomplete")
    report = json.loads(outcome.report_json.read_text())
    cols = pq.read_table(outcome.trace).to_pydict()
    return report, cols


def _kpis(report: dict) -> dict:
    """The report's measured values: everything but the run's own bookkeeping."""
    return {k: v for k, v in report.items() if k not in ("run", "timing", "wall_time")}


def _hook(schedule: dict[int, list]):
    def control(k: int, t: float):
        return schedule.pop(k, None)
    return control


def test_inject_clear_and_setpoint_through_the_bus_equal_the_scenario(tmp_path):
    probe = _scenario(tmp_path, "probe")
    k_fault, k_clear, k_speed = 700, 1000, 850  # periods the operator sends in
    t_fault, t_clear, t_speed = (probe.time_of(k + 1) for k in (k_fault, k_clear, k_speed))
    extra = f"""
[[setpoints.speed_changes]]
t = {t_speed!r}
speed_ref = 100.0

[[faults]]
name = "slot2"
kind = "bias"
message = "EncoderFeedback"
signal = "Speed"
start = {t_fault!r}
stop = {t_clear!r}
offset = 25.0
"""
    ref_report, ref_cols = _run(tmp_path, _scenario(tmp_path, "ref", extra), "ref")

    tool = OperatorTool(WC)
    schedule = {
        k_fault: [tool.inject("bias", "EncoderFeedback.Speed", {"offset": 25.0}, slot=2)],
        k_speed: tool.setpoint(speed=100.0),
        k_clear: [tool.clear(2)],
    }
    live_report, live_cols = _run(tmp_path, probe, "live", _hook(schedule))

    # the fault acted: the alarm came, and the reference run saw the same
    assert ref_report["detection"]["first_alarm_after_fault_s"] is not None
    assert _kpis(live_report) == _kpis(ref_report)
    for c in ref_cols:
        if c != "runtime_faults":
            np.testing.assert_array_equal(np.asarray(live_cols[c]), np.asarray(ref_cols[c]),
                                          err_msg=c)
    # the trace marks the slot (bit 2) exactly over the scenario fault's window
    t = np.asarray(ref_cols["t"])
    in_window = (t >= t_fault - 1e-9) & (t < t_clear - 1e-9)
    np.testing.assert_array_equal(np.asarray(live_cols["runtime_faults"]),
                                  np.where(in_window, 4, 0))
    assert not np.any(ref_cols["runtime_faults"])
    op = live_report["run"]["operator"]
    assert op["received"] == 3 and op["applied"] == 3 and op["refused"] == {}
    assert ref_report["run"]["operator"]["received"] == 0
    # the operator's frames are in bus.log; the ECU counted them apart, not as unknown ids
    assert op["ecu_operator_frames"] == 3
    assert live_report["run"]["status"] == "completed"


def _fault_values(**changes) -> dict:
    values = {"Action": 0, "Slot": 0, "Kind": 1, "Target": 2, "Duration": 0.0, "Value": 100}
    values.update(changes)
    return values


def _raw_field(msg, start: int, length: int, raw: int):
    """*msg* with one bit field set to *raw* (beyond what the transmitter would clamp), CRC valid."""
    import can

    from dbc.e2e import protect_p01

    word = int.from_bytes(msg.data, "little")
    mask = ((1 << length) - 1) << start
    word = (word & ~mask) | ((raw << start) & mask)
    data = protect_p01(word.to_bytes(8, "little"), WC.data_id("BenchFault"))
    return can.Message(arbitration_id=msg.arbitration_id, is_extended_id=False, data=data)


def test_bad_control_frames_are_refused_counted_and_never_applied(tmp_path):
    scenario = _scenario(tmp_path, "clean", duration=0.5)
    clean_report, clean_cols = _run(tmp_path, scenario, "clean")
    tool = OperatorTool(WC)
    good = tool.inject("bias", "EncoderFeedback.Speed", {"offset": 25.0}, slot=1)
    flipped = bytearray(good.data)
    flipped[5] ^= 0x10  # the offset's raw value: a CRC error, not another fault
    import can

    corrupt = can.Message(arbitration_id=good.arbitration_id, is_extended_id=False,
                          data=flipped)
    schedule = {
        350: [_raw_field(tool.frame("BenchFault", _fault_values()), 14, 3, 5)],  # no slot 5
        360: [tool.frame("BenchFault", _fault_values(Value=8_000_000))],  # 80 000 rad/s bias
        370: [tool.frame("BenchFault", _fault_values(Kind=0, Target=0))],  # noise on a frame
        380: [_raw_field(tool.frame("BenchFault", _fault_values()), 17, 4, 12)],  # no kind 12
        390: [corrupt],                                               # wrong E2E (CRC)
        400: [tool.frame("BenchControl", {"SetSpeed": 1, "SpeedRef": 50.0})],
    }
    repeat = schedule[400][0]
    schedule[410] = [repeat]                                          # the same frame again
    live_report, live_cols = _run(tmp_path, scenario, "bad", _hook(schedule))
    op = live_report["run"]["operator"]
    assert op["received"] == 7
    assert op["refused"] == {"OUT_OF_RANGE": 2, "bad_request": 2, "WRONG_CRC": 1, "REPEATED": 1}
    # the one good frame (speed 50 rad/s at 400) acts; nothing of the bad ones does:
    # the trace is the clean run's up to the step, and after it the step's alone
    assert op["applied"] == 1
    assert [d["reason"] for d in op["refusals"]] == ["OUT_OF_RANGE", "bad_request",
                                                      "bad_request", "OUT_OF_RANGE",
                                                      "WRONG_CRC", "REPEATED"]
    assert "Slot" in op["refusals"][0]["detail"]
    assert "outside" in op["refusals"][1]["detail"]
    n = 401  # the step acts from period 401, its BenchSetpoint from 410
    for c in ("speed_true", "torque_ref", "speed_meas", "residual"):
        np.testing.assert_array_equal(np.asarray(live_cols[c])[:n], np.asarray(clean_cols[c])[:n])
    ref = _scenario(tmp_path, "step", f"""
[[setpoints.speed_changes]]
t = {scenario.time_of(401)!r}
speed_ref = 50.0
""", duration=0.5)
    _, step_cols = _run(tmp_path, ref, "step")
    for c in step_cols:
        np.testing.assert_array_equal(np.asarray(live_cols[c]), np.asarray(step_cols[c]), err_msg=c)
    assert live_report["run"]["status"] == "completed"  # refused requests do not invalidate a run


def test_reset_through_the_operator_path_follows_the_reset_rule(tmp_path):
    scenario = _scenario(tmp_path, "reset", duration=0.6)
    tool = OperatorTool(WC)
    # packed in the order they are sent, as the CLI would send them
    schedule = {
        350: [tool.inject("dropout", "EncoderFeedback", slot=0, duration=0.2)],
        450: tool.setpoint(reset=True),      # while the encoder is lost: the cause is present
        650: tool.setpoint(reset=True)[:2],  # the lead frame and one with the bit: never a reset
        # no bare frame in between (the CLI cannot send one): each request
        # starts with a frame without the bit, so this one is a new run of 3
        700: tool.setpoint(reset=True),      # confirmed, the cause gone
    }
    assert len(schedule[700]) == 4
    report, cols = _run(tmp_path, scenario, "reset", _hook(schedule))
    state = np.asarray(cols["state"])
    SAFE, RUN = 3, 2
    assert state[360] == SAFE                       # the encoder lost: safe state
    assert (state[450:700] == SAFE).all()           # early and lone requests: not honoured
    assert state[-1] == RUN                         # the confirmed one, cause gone: left
    left = int(np.flatnonzero(state[700:] != SAFE)[0]) + 700
    # applied from 701; BenchSetpoint frames at 710, 720, 730 carry the bit, the
    # ECU takes the third in period 730
    assert left == 730, left
    events = [e["text"] for e in report["events"] if "reset" in e["text"]]
    assert len(events) == 2  # the plant took the early request and the last one


def test_disable_enable_and_release_through_the_operator_path(tmp_path):
    scenario = _scenario(tmp_path, "enable", duration=0.6)
    tool = OperatorTool(WC)
    schedule = {
        500: tool.setpoint(enable=False),
        650: tool.setpoint(enable=True, flux=0.9),
        750: tool.setpoint(speed=50.0),
        800: tool.setpoint(release=True),
    }
    report, cols = _run(tmp_path, scenario, "enable", _hook(schedule))
    state = np.asarray(cols["state"])
    DISABLED = 4
    # applied from 501; the next BenchSetpoint (period 510) carries Enable 0
    assert state[509] != DISABLED and state[510] == DISABLED
    assert (state[510:660] == DISABLED).all() and state[660] != DISABLED
    flux_ref = np.asarray(cols["flux_ref"])
    assert flux_ref[659] == 1.0 and flux_ref[660] == pytest.approx(0.9)
    speed_ref = np.asarray(cols["speed_ref"])
    assert speed_ref[760] == pytest.approx(50.0) and speed_ref[759] == pytest.approx(120.0)
    # released: the scenario's set-points again (120 rad/s, 1 Wb)
    assert speed_ref[810] == pytest.approx(120.0) and flux_ref[810] == 1.0
    kinds = [(e["kind"], e["text"]) for e in report["events"] if e["text"].startswith(
        ("operator", "speed reference 477"))]
    assert [k for k, _ in kinds] == ["operator", "operator", "operator", "speed_ref", "speed_ref"]
