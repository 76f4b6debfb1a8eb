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
        np.testing.assert_array_equal(np.asarray(live_cols[c]), np.asarray(ref_cols[c]), err_msg=c)
    op = live_report["run"]["operator"]
    assert op["received"] == 3 and op["applied"] == 3 and op["refused"] == {}
    assert ref_report["run"]["operator"]["received"] == 0
    # the operator's frames are in bus.log; the ECU counted them apart, not as unknown ids
    assert op["ecu_operator_frames"] == 3
    assert live_report["run"]["status"] == "completed"
