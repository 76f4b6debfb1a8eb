"""The paper's Test 2 end to end on the embedded default bus (virtual, lockstep).

What the ECU did is read from the frames on the bus (``bus.log`` decoded with
cantools and the DBC, independently of the ECU's own report); what the motor
did is read from the plant's truth columns of ``trace.parquet``, which the ECU
never sees.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
from pathlib import Path

import cantools
import can
import numpy as np
import pytest

from emulator import bench
from emulator.trace import LOG_EPOCH, read_trace

REPO = Path(__file__).resolve().parents[2]
DBC = REPO / "dbc" / "drive.dbc"
SCENARIOS = REPO / "emulator" / "scenarios"


def run_bench(out: Path, scenario: str, preset: str = "default", rerun: str = "off") -> int:
    parser = argparse.ArgumentParser()
    bench.add_arguments(parser)
    args = parser.parse_args(["--scenario", scenario, "--preset", preset, "--out", str(out),
                              "--rerun", rerun, "--quiet"])
    return bench.main(args)


def status_frames(log: Path) -> dict[str, np.ndarray]:
    """EcuStatus signals over time, decoded from the bus log with cantools."""
    db = cantools.database.load_file(str(DBC))
    msg = db.get_message_by_name("EcuStatus")
    t, alarm, active, state = [], [], [], []
    with can.LogReader(str(log)) as reader:
        for frame in reader:
            if frame.arbitration_id != msg.frame_id:
                continue
            v = msg.decode(frame.data, decode_choices=False)
            t.append(frame.timestamp - LOG_EPOCH)
            alarm.append(v["EcuStatus_Alarm"])
            active.append(v["EcuStatus_ActiveController"])
            state.append(v["EcuStatus_State"])
    return {"t": np.array(t), "alarm": np.array(alarm), "active": np.array(active),
            "state": np.array(state)}


def first(t: np.ndarray, flag: np.ndarray) -> float:
    idx = np.flatnonzero(flag)
    return float(t[idx[0]]) if len(idx) else np.inf


@pytest.fixture(scope="module")
def test2(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("paper-test2")
    assert run_bench(out, "paper-test2", rerun=f"save:{out / 'run.rrd'}") == 0
    return out


@pytest.fixture(scope="module")
def test2_no_switch(tmp_path_factory) -> Path:
    """The same run with the switching law disabled: K1 throughout."""
    out = tmp_path_factory.mktemp("paper-test2-no-switch")
    text = (SCENARIOS / "paper-test2.toml").read_text()
    text, n = re.subn(r'controller_mode\s*=\s*"FTC"', 'controller_mode = "FORCE_K1"', text)
    assert n == 1
    # Test 2's requirements are about the switch, which this variant turns off
    text = text[: text.index("[[expect]]")]
    path = out / "paper-test2-no-switch.toml"
    path.write_text(text)
    assert run_bench(out, str(path)) == 0
    return out


def test_outputs_are_written(test2):
    for name in ("bus.log", "trace.parquet", "report.json", "report.md", "run.rrd"):
        assert (test2 / name).stat().st_size > 0, name
    trace = read_trace(test2 / "trace.parquet")
    for column in ("t", "speed_ref", "speed_true", "speed_meas", "torque_ref", "torque_true",
                   "load_torque", "isd_ref", "isq_ref", "flux_true", "flux_est", "residual",
                   "threshold", "alarm", "active_controller"):
        assert column in trace, column
    # one row per control period from the start of pre-magnetisation to 18 s
    assert np.allclose(np.diff(trace["t"]), 1e-3)
    assert trace["t"][-1] == pytest.approx(18.0 - 1e-3)


def test_no_alarm_before_the_fault_and_fast_detection(test2):
    s = status_frames(test2 / "bus.log")
    assert not np.any(s["alarm"][s["t"] < 10.0]), "false alarm before the noise onset"
    assert first(s["t"], s["alarm"] == 1) <= 10.0 + 0.050


def test_k2_one_hold_delay_after_the_alarm(test2):
    s = status_frames(test2 / "bus.log")
    alarm = first(s["t"], s["alarm"] == 1)
    switch = first(s["t"], s["active"] == 2)
    assert np.all(s["active"][s["t"] < 10.0] == 1)
    # EcuStatus is also sent in the period a decision changes, so the frame
    # times are the decision times
    assert switch - alarm == pytest.approx(2.0, abs=1e-3 + 1e-9)
    assert 11.99 <= switch <= 12.06


def test_switch_reduces_speed_ripple(test2, test2_no_switch):
    """The paper's claim, on the motor's true speed. It holds with the default preset's
    encoder-angle orientation; with the paper's integrated-speed orientation it does
    not (tests/bench/test_orientation_diagnostic.py, docs/findings.md §5)."""
    ftc = read_trace(test2 / "trace.parquet")
    k1 = read_trace(test2_no_switch / "trace.parquet")

    def std(tr, a, b):
        w = (tr["t"] >= a) & (tr["t"] < b)
        return float(np.std(tr["speed_true"][w]))

    assert std(ftc, 12.0, 18.0) < std(ftc, 10.0, 12.0)
    assert std(ftc, 12.0, 18.0) < std(k1, 12.0, 18.0)


def test_designed_controllers_meet_the_load_targets(test2):
    """The μ-synthesis issue's bench targets, on the motor's true speed: dip under the rated
    load step at most 300 rpm (the published eq. 23 dips about 860), mean error over
    the last second before the J/fv change at most 1 rpm."""
    tr = read_trace(test2 / "trace.parquet")
    rpm = 60.0 / (2.0 * np.pi)
    err = (tr["speed_ref"] - tr["speed_true"]) * rpm
    after_step = (tr["t"] >= 1.0) & (tr["t"] < 3.0)
    assert 100.0 < err[after_step].max() <= 300.0
    before_change = (tr["t"] >= 5.0) & (tr["t"] < 6.0)
    assert abs(err[before_change].mean()) <= 1.0


def test_every_frame_decodes_with_cantools(test2):
    proc = subprocess.run(
        [sys.executable, "-m", "cantools", "decode", str(DBC)],
        stdin=open(test2 / "bus.log"), capture_output=True, text=True, check=True,
    )
    frames = [line for line in proc.stdout.splitlines() if line.startswith("(")]
    n_log = sum(1 for _ in open(test2 / "bus.log"))
    assert len(frames) == n_log
    undecoded = [line for line in frames if not line.rstrip().endswith("::")]
    assert undecoded == []


def test_rerun_recording_has_both_plots_and_events(test2):
    from emulator.rerun_log import APPLICATION_ID, read_recording

    rec = read_recording(str(test2 / "run.rrd"))
    assert rec.application_id == APPLICATION_ID
    assert rec.has_blueprint
    speed = rec.scalars["speed/true"]
    assert len(speed.t) == 18300
    trace = read_trace(test2 / "trace.parquet")
    # logged in rpm
    assert np.allclose(speed.values, trace["speed_true"] * 60 / (2 * np.pi))
    texts = " ".join(text for _, _, text in rec.events)
    assert "alarm" in texts.lower() and "K2" in texts
    # both nodes wrote into the one recording: the scenario events come from
    # the plant node, the decisions from the ECU
    assert "[emulator]" in texts and "[ecu]" in texts
    assert "residual/level" in rec.scalars and "controller/active" in rec.scalars


def test_default_preset_meets_every_shipped_requirement(test2):
    import json

    doc = json.loads((test2 / "verdicts.json").read_text())
    assert doc["total"] == 9
    assert [v["requirement"]["check"] for v in doc["verdicts"] if not v["passed"]] == []


def test_paper_preset_run_completes_and_fails_the_claims_the_findings_refute(tmp_path):
    """Exit 1 by design: the run completes, and the paper preset misses the claims
    docs/findings.md says it misses (a false alarm from the literal residual, finding 3;
    a dip and a steady error far above the targets, finding 2)."""
    assert run_bench(tmp_path, "paper-test2", preset="paper") == 1
    import json

    report = json.loads((tmp_path / "report.json").read_text())
    assert "detection" in report
    assert report["run"]["status"] == "completed"
    doc = json.loads((tmp_path / "verdicts.json").read_text())
    failed = {v["requirement"]["check"] for v in doc["verdicts"] if not v["passed"]}
    assert {"false_alarms == 0", "load_dip_rpm <= 300",
            "speed_error_mean_rpm(5, 6) <= 1"} <= failed
    assert report["detection"]["false_alarms"] >= 1 and report["load_step"]["dip_rpm"] > 300
