"""Requirements ([[expect]]): parsing, refusals, outcomes on synthetic runs, the outputs.

The synthetic runs are built here with known answers (a speed error that is
0.5 rad/s in one window, a ripple of exactly ±a around a mean, a state that
is SAFE_STATE in one known period), so every measured value is checked
against a number worked out by hand, not against the code's own output.
"""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from dbc.verdicts import KpiRef, RequirementError
from emulator import verdicts as V
from emulator.report import compute_kpis
from emulator.scenario import Event, ScenarioError, load_scenario

REPO = Path(__file__).resolve().parents[2]
RPM = 60.0 / (2.0 * math.pi)
SCENARIO = (REPO / "emulator" / "scenarios" / "short-noise.toml").read_text()
# the shipped file with its own requirements left out, so each test states its own
BASE = SCENARIO[: SCENARIO.index("[[expect]]")] if "[[expect]]" in SCENARIO else SCENARIO


def scenario_with(tmp_path: Path, *checks: str, name: str = "case.toml"):
    text = BASE + "".join(f"\n[[expect]]\ncheck = {json.dumps(c, ensure_ascii=False)}\n"
                          for c in checks)
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return load_scenario(path)


def refusal(tmp_path: Path, *checks: str) -> str:
    with pytest.raises(ScenarioError) as info:
        scenario_with(tmp_path, *checks)
    text = str(info.value)
    assert "\n" not in text
    return text


# ---------------------------------------------------------------- parsing


def test_each_form_parses_to_its_parts(tmp_path):
    s = scenario_with(
        tmp_path,
        "detection_latency <= 0.050",
        "speed_error_mean_rpm(2.5, 3) <= 1",
        'never state == "SAFE_STATE"',
        "never alarm == 1 during (0, 1)",
        "switch_time - alarm_time == 2.0 ± 0.002",
        "switch_time - alarm_time == 2.0 +- 0.002",
        "speed_std_rpm(2, 3.5) < speed_std_rpm(1, 2)",
        'run_status == "completed"',
        "speed_error_mean_rpm(-0.3, 0) > -1e-3",
        "false_alarms != 0",
    )
    r = s.expect
    assert len(r) == 10
    assert (r[0].kpi, r[0].op, r[0].value, r[0].window, r[0].never) == (
        "detection_latency", "<=", 0.05, None, False)
    assert (r[1].kpi, r[1].window, r[1].value) == ("speed_error_mean_rpm", (2.5, 3.0), 1.0)
    assert (r[2].kpi, r[2].op, r[2].value, r[2].never, r[2].window) == (
        "state", "==", "SAFE_STATE", True, None)
    assert (r[3].kpi, r[3].value, r[3].window, r[3].never) == ("alarm", 1.0, (0.0, 1.0), True)
    for req in r[4:6]:
        assert (req.kpi, req.minus, req.op, req.value, req.tolerance) == (
            "switch_time", KpiRef("alarm_time"), "==", 2.0, 0.002)
    assert r[6].value == KpiRef("speed_std_rpm", (1.0, 2.0)) and r[6].window == (2.0, 3.5)
    assert r[7].value == "completed"
    assert r[8].window == (-0.3, 0.0) and r[8].value == -1e-3
    assert r[9].op == "!="
    assert r[4].expr == "switch_time - alarm_time == 2.0 ± 0.002"


def test_comment_is_kept(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text(BASE + '\n[[expect]]\ncheck = "false_alarms == 0"\ncomment = "why"\n')
    assert load_scenario(path).expect[0].comment == "why"


def test_a_scenario_without_requirements_has_none(tmp_path):
    path = tmp_path / "none.toml"
    path.write_text(BASE)
    assert load_scenario(path).expect == ()


@pytest.mark.parametrize("check, words", [
    ("detection_latncy <= 0.05", "unknown KPI 'detection_latncy' (closest: detection_latency)"),
    ("detection_latency =< 0.05", "unknown operator '=<'"),
    ("detection_latency = 0.05", "unknown operator '='"),
    ("detection_latency 0.05", "unknown operator '0.05'"),
    ("speed_std_rpm <= 1", "speed_std_rpm needs a window"),
    ("false_alarms(0, 1) == 0", "false_alarms takes no window"),
    ("load_dip_rpm <= 300 ± 1", "a tolerance (±) goes with == or !=, not <="),
    ("speed_std_rpm(3, 2) < 1", "t1 must be after t0"),
    ("speed_std_rpm(1, 60) < 1", "outside the run [-0.3, 3.5] s"),
    ('false_alarms == "none"', "false_alarms is a number"),
    ('run_status < "x"', "only == and != apply"),
    ('run_status == "completed" ± 1', "a tolerance needs numbers"),
    ('never state == "SAFE"', "'SAFE' is not a value of state"),
    ("never speed_true > 1", "unknown trace column 'speed_true'"),
    ("false_alarms == 0 extra", "unexpected 'extra'"),
    ("", "empty check"),
    ("load_dip_rpm <= 1e999", "1e999 is not a finite number"),
])
def test_bad_requirements_are_refused_in_one_line_naming_file_and_table(tmp_path, check, words):
    text = refusal(tmp_path, "false_alarms == 0", check)
    assert text.startswith("case.toml: expect[1].check: "), text
    assert words in text, text


def test_unknown_key_and_missing_check_are_refused(tmp_path):
    path = tmp_path / "k.toml"
    path.write_text(BASE + '\n[[expect]]\ncheck = "false_alarms == 0"\nwindow = [0, 1]\n')
    with pytest.raises(ScenarioError, match=r"k\.toml: expect\[0\]\.window: unknown key"):
        load_scenario(path)
    path.write_text(BASE + '\n[[expect]]\ncomment = "x"\n')
    with pytest.raises(ScenarioError, match=r"k\.toml: expect\[0\]\.check: missing"):
        load_scenario(path)


def test_bench_cli_refuses_a_bad_requirement_with_exit_2_before_the_run(tmp_path, capsys):
    import argparse

    from emulator import bench

    path = tmp_path / "bad.toml"
    path.write_text(BASE + '\n[[expect]]\ncheck = "detection_latncy <= 0.05"\n')
    parser = argparse.ArgumentParser()
    bench.add_arguments(parser)
    out = tmp_path / "out"
    code = bench.main(parser.parse_args(["--scenario", str(path), "--out", str(out),
                                         "--rerun", "off", "--quiet"]))
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert err == ["drive-emulator bench: bad.toml: expect[0].check: unknown KPI "
                   "'detection_latncy' (closest: detection_latency)"]
    assert not out.exists()


# ---------------------------------------------------------------- outcomes


def synthetic_run():
    """A 10 s trace at 10 ms with answers known by construction.

    speed_ref = 150 rad/s; speed_true = 150 except: 149.5 over [2, 4) (error
    0.5 rad/s), 150 ± 0.2 alternating over [6, 8) (std 0.2 rad/s, mean
    error 0). state is RUN (2) except SAFE_STATE (3) at t = 7.5 s; one row
    of state is NaN (not filled) at t = 1 s.
    """
    t = np.round(np.arange(0, 1000) * 0.01, 9)
    ref = np.full_like(t, 150.0)
    true = ref.copy()
    true[(t >= 2) & (t < 4)] = 149.5
    ripple = (t >= 6) & (t < 8)
    true[ripple] = 150.0 + 0.2 * np.where(np.arange(ripple.sum()) % 2 == 0, 1.0, -1.0)
    state = np.full_like(t, 2.0)
    state[np.isclose(t, 7.5)] = 3.0
    state[np.isclose(t, 1.0)] = np.nan
    alarm = np.zeros_like(t)
    alarm[(t >= 5.0) & (t < 5.5)] = 1.0   # one alarm, 5.0 s
    alarm[(t >= 8.0)] = 1.0               # a second one, 8.0 s, on to the end
    return {"t": t, "speed_ref": ref, "speed_true": true, "state": state, "alarm": alarm}


REPORT = {
    "detection": {"detection_delay_s": 0.003, "first_alarm_after_fault_s": 10.003,
                  "speed_fault_start_s": 10.0, "false_alarms": 0, "alarm_times_s": [10.003]},
    "switch": {"switch_time_s": 12.004, "switch_delay_after_alarm_s": 2.001, "switches": [{}]},
    "load_step": {"dip_rpm": 296.8},
    "run": {"status": "completed", "periods": 18300},
}


def check(*texts: str, report=REPORT, cols=None):
    reqs = [V.parse_check(t, V.BENCH_KPIS) for t in texts]
    return V.evaluate(reqs, report, synthetic_run() if cols is None else cols)


def test_plain_kpis_pass_and_fail_on_their_values():
    v = check("detection_latency <= 0.050", "load_dip_rpm <= 250", "false_alarms == 0",
              'run_status == "completed"', "alarms == 1", "switches > 1")
    assert [x.passed for x in v] == [True, False, True, True, True, False]
    assert v[0].measured == 0.003 and v[1].measured == 296.8
    assert "296.8 > 250" in v[1].reason


def test_a_missing_kpi_fails_and_says_so():
    report = {**REPORT, "detection": {**REPORT["detection"], "detection_delay_s": None},
              "load_step": None}
    v = check("detection_latency <= 0.050", "load_dip_rpm <= 300", report=report)
    assert [x.passed for x in v] == [False, False]
    assert [x.measured for x in v] == [None, None]
    assert v[0].reason.startswith("KPI missing: detection_latency: no alarm")
    assert v[1].reason.startswith("KPI missing: load_dip_rpm: no load step")


def test_difference_with_tolerance():
    # 12.004 - 10.003 = 2.001
    ok, far = check("switch_time - alarm_time == 2.0 ± 0.002",
                    "switch_time - alarm_time == 2.0 ± 0.0005")
    assert ok.passed and ok.measured == pytest.approx(2.001, abs=1e-12)
    assert not far.passed and "beyond ± 0.0005" in far.reason
    missing = check("switch_time - alarm_time == 2.0 ± 0.002",
                    report={**REPORT, "switch": {"switch_time_s": None}})[0]
    assert not missing.passed and "switch_time" in missing.reason


def test_window_kpis_against_the_hand_computation():
    v = check("speed_error_mean_rpm(2, 4) <= 4.8", "speed_error_mean_rpm(1, 3) <= 1",
              "speed_std_rpm(6, 8) < 2", "speed_error_max_rpm(0, 10) >= 4.7",
              "speed_mean_rpm(2, 4) < 1430")
    # 0.5 rad/s over the whole of [2, 4)
    assert v[0].measured == pytest.approx(0.5 * RPM, rel=1e-12) and v[0].passed
    # [1, 3): half the rows at 0, half at 0.5 rad/s
    assert v[1].measured == pytest.approx(0.25 * RPM, rel=1e-12) and not v[1].passed
    # ±0.2 rad/s alternating, an even count of rows: the population std is 0.2
    assert v[2].measured == pytest.approx(0.2 * RPM, rel=1e-12) and v[2].passed
    assert v[3].measured == pytest.approx(0.5 * RPM, rel=1e-12)
    assert v[4].measured == pytest.approx(149.5 * RPM, rel=1e-12) and v[4].passed


def test_kpi_against_kpi():
    quiet, noisy = check("speed_std_rpm(2, 4) < speed_std_rpm(6, 8)",
                         "speed_std_rpm(6, 8) < speed_std_rpm(2, 4)")
    assert quiet.passed and quiet.measured == pytest.approx(0.0, abs=1e-9)
    assert quiet.reference == pytest.approx(0.2 * RPM, rel=1e-12)
    assert not noisy.passed


def test_window_without_rows_is_missing():
    cols = synthetic_run()
    cols["speed_true"] = np.where(cols["t"] >= 9.0, np.nan, cols["speed_true"])
    v = check("speed_std_rpm(9, 10) < 1", cols=cols)[0]
    assert not v.passed and v.reason.startswith("KPI missing")


def test_never_over_a_column():
    whole, before, after, alarm_early, alarm_late = check(
        'never state == "SAFE_STATE"', 'never state == "SAFE_STATE" during (0, 7.5)',
        'never state == "SAFE_STATE" during (7.6, 10)',
        "never alarm == 1 during (0, 5)", "never alarm == true during (0, 6)")
    assert not whole.passed and whole.measured == 1.0 and "t = 7.5 s" in whole.reason
    assert before.passed and after.passed
    assert alarm_early.passed
    assert not alarm_late.passed and alarm_late.measured == 50.0  # 0.5 s at 10 ms


def test_never_ignores_unfilled_rows_and_fails_without_the_column():
    cols = synthetic_run()
    # NaN at t = 1 s: "never state != RUN" holds over [0, 7)
    assert check('never state != "RUN" during (0, 7)', cols=cols)[0].passed
    del cols["state"]
    v = check('never state == "SAFE_STATE"', cols=cols)[0]
    assert not v.passed and v.reason.startswith("KPI missing")


def test_alarm_edges_counts_new_alarms_only():
    a, b, c = check("alarm_edges(0, 10) == 2", "alarm_edges(5.2, 10) == 1",
                    "alarm_edges(8.5, 10) == 0")
    assert a.passed and b.passed and c.passed


def test_every_plain_kpi_reads_a_real_report():
    """The catalogue's report.json paths exist in what compute_kpis writes (a wrong key
    would otherwise read as a missing KPI and fail every run)."""
    cols = synthetic_run()
    cols["active_controller"] = np.where(cols["t"] >= 7.0, 2.0, 1.0)
    for name in ("v_limit_active", "i_limit_active"):
        cols[name] = np.zeros_like(cols["t"])
    events = [Event(1.0, "load", "load step"), Event(4.9, "fault_start", "noise on Speed")]
    report = compute_kpis(cols, events, {"bus_load": {"500k": 1.1, "1M": 0.58},
                                         "wall_time": 2.0, "status": "completed"})
    for spec in V.KPIS:
        if not spec.windowed:
            spec.measure(report)  # raises KeyError on a wrong path
    v = check("alarm_time == 5.0 ± 1e-9", "detection_latency == 0.1 ± 1e-9",
              "switch_time == 7.0 ± 1e-9", "false_alarms == 0", "alarms == 2",
              # the error is 0.5 rad/s over [2, 4), inside the load step's window [1, 4.9)
              f"load_dip_rpm == {0.5 * RPM!r} ± 1e-9", "bus_load_1M == 0.58", "voltage_limit_periods == 0",
              "real_time_factor == 5 ± 1e-9", report=report, cols=cols)
    assert [x.reason for x in v if not x.passed] == []


def test_value_tables_match_drive_dbc():
    import cantools

    db = cantools.database.load_file(str(REPO / "dbc" / "drive.dbc"))
    status = db.get_message_by_name("EcuStatus")
    for column, signal in (("state", "EcuStatus_State"),
                           ("active_controller", "EcuStatus_ActiveController"),
                           ("fault_code", "EcuStatus_FaultCode"),
                           ("switch_reason", "EcuStatus_SwitchReason")):
        names = {str(v): float(k) for k, v in status.get_signal_by_name(signal).choices.items()}
        spec = next(c for c in V.COLUMNS if c.name == column)
        assert dict(spec.names) == names, column


# ---------------------------------------------------------------- outputs


def test_json_table_and_junit_agree_with_the_verdicts():
    v = check("detection_latency <= 0.050", "load_dip_rpm <= 250", 'never state == "SAFE_STATE"')
    doc = json.loads(json.dumps(V.verdicts_to_json(v), allow_nan=False))
    assert (doc["passed"], doc["total"], doc["failed"]) == (False, 3, 2)
    assert [e["passed"] for e in doc["verdicts"]] == [True, False, False]
    assert doc["verdicts"][1]["requirement"]["check"] == "load_dip_rpm <= 250"
    table = V.verdicts_table(v)
    assert table.count("FAIL") == 2 and table.count("PASS") == 1
    assert "1 passed, 2 failed of 3" in table
    root = ET.fromstring(V.junit_xml(v, "synthetic"))
    cases = root.findall("./testsuite/testcase")
    assert len(cases) == 3
    assert [c.find("failure") is not None for c in cases] == [False, True, True]
    assert root.find("testsuite").get("failures") == "2"
    assert "296.8 > 250" in cases[1].find("failure").get("message")


def test_docs_list_every_kpi():
    page = (REPO / "docs" / "verdicts.md").read_text()
    assert V.kpi_doc_table() in page


def test_parse_check_without_a_file_raises_requirement_error():
    with pytest.raises(RequirementError, match="unknown KPI"):
        V.parse_check("nope == 1", V.BENCH_KPIS)
