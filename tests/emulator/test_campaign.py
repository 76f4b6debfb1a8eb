"""drive-emulator campaign: rows equal to separate bench runs, resume, errors, lost workers, bad axes.

One LocalCluster of 2 worker processes serves the module; the campaigns are
4 runs of 1.2 s (short-noise cut short, fault from 1.0 s).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import signal
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from emulator import bench, campaign as engine
from emulator.campaign_file import CampaignError, load_campaign
from emulator.campaign_run import flatten

CAMPAIGN = """
description = "test campaign"
scenario = "short-noise"
presets = ["default"]
samples = 2
seed = 4

[grid]
"duration" = [1.2]
"faults[0]" = ["none", {kind = "noise", sigma = 10.0}]
"expect" = [[{check = "false_alarms == 0"}]]

[sample]
"motor.j" = {dist = "uniform", low = 0.01, high = 0.012}
"""

#: report keys that depend on the machine or the bus channel, not on the run's inputs
MACHINE_KEYS = ("run.bus", "run.bus_choice", "timing.")


@pytest.fixture(scope="module")
def client():
    c = engine.start_client(2, None)
    yield c
    engine._close(c)


def write_campaign(folder: Path, text: str = CAMPAIGN) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "test-campaign.toml"
    path.write_text(text)
    return path


def rows_by_key(out: Path) -> dict[str, dict]:
    return {r["key"]: r for r in engine.read_results(out).to_pylist()}


@pytest.fixture(scope="module")
def smoke(tmp_path_factory, client):
    """The shipped smoke campaign, run once on the 2-worker cluster: (campaign, out folder)."""
    camp = load_campaign("smoke")
    out = tmp_path_factory.mktemp("smoke")
    result = engine.run_campaign(camp, out, client)
    assert result.ran == len(camp.runs) and not result.interrupted
    return camp, out


def test_rows_equal_separate_bench_runs(tmp_path, smoke):
    camp, out = smoke
    rows = rows_by_key(out)
    assert set(rows) == {r.key for r in camp.runs}
    # two of the runs (one healthy, one faulty) again, as the printed command runs them
    for spec in (camp.runs[0], camp.runs[3]):
        row = rows[spec.key]
        cmd = engine.reproduce_command(camp, row, out).split()
        parser = argparse.ArgumentParser()
        bench.add_arguments(parser)
        args = parser.parse_args(cmd[2:] + ["--out", str(tmp_path / spec.key), "--quiet"])
        assert bench.main(args) == 0
        report = flatten(json.loads((tmp_path / spec.key / "report.json").read_text()))
        kpis = {k: v for k, v in report.items() if not k.startswith(MACHINE_KEYS)}
        from_row = {k[4:]: v for k, v in row.items()
                    if k.startswith("kpi.") and not k[4:].startswith(MACHINE_KEYS)}
        # exactly: the same run (the table's other KPI columns, from other runs, are empty here)
        assert {k: from_row.get(k, "absent") for k in kpis} == kpis
        assert all(v is None for k, v in from_row.items() if k not in kpis)
    healthy = rows[camp.runs[0].key]
    faulty = rows[camp.runs[3].key]
    assert healthy["fault.kind"] == "none" and faulty["fault.kind"] == "noise"
    # the residual statistics separate the two
    assert faulty["fdi.level_max_fault"] > healthy["fdi.level_max_healthy"]


def test_resume_after_interrupt_runs_only_what_is_missing(tmp_path, client):
    camp = load_campaign(write_campaign(tmp_path))
    out = tmp_path / "out"
    seen = []

    def interrupt_after_two(row):
        seen.append(row["key"])
        if len(seen) == 2:
            raise KeyboardInterrupt

    first = engine.run_campaign(camp, out, client, on_row=interrupt_after_two)
    assert first.interrupted
    done = set(rows_by_key(out))
    assert done == set(seen)
    again = []
    second = engine.run_campaign(camp, out, client, resume=True,
                                 on_row=lambda r: again.append(r["key"]))
    assert second.skipped == 2 and not second.interrupted
    assert set(again) == {r.key for r in camp.runs} - done
    assert set(rows_by_key(out)) == {r.key for r in camp.runs}


def test_a_run_that_raises_is_a_row_with_its_error(tmp_path, client):
    camp = load_campaign(write_campaign(tmp_path))
    # a run whose scenario the worker cannot parse (as a worker with another
    # version of the package would): it raises inside the task
    broken = dataclasses.replace(camp.runs[1], scenario={**camp.runs[1].scenario,
                                                         "duration": "long"})
    camp = dataclasses.replace(camp, runs=(camp.runs[0], broken))
    result = engine.run_campaign(camp, tmp_path / "out", client)
    rows = rows_by_key(tmp_path / "out")
    assert result.ran == 2 and result.failed == 1
    assert rows[broken.key]["status"] == "error" and not rows[broken.key]["passed"]
    assert "ScenarioError" in rows[broken.key]["error"] and "duration" in rows[broken.key]["error"]
    assert rows[camp.runs[0].key]["status"] == "completed"


def test_a_killed_worker_loses_no_runs(tmp_path, client):
    camp = load_campaign(write_campaign(tmp_path))
    killed = []

    def kill_one_worker(row):
        if not killed:
            victim = sorted(client.scheduler_info()["workers"])[0]
            pid = client.run(os.getpid, workers=[victim])[victim]
            os.kill(pid, signal.SIGKILL)  # the worker process dies mid-run, as in an OOM kill
            killed.append(pid)

    result = engine.run_campaign(camp, tmp_path / "out", client, on_row=kill_one_worker)
    assert killed
    rows = rows_by_key(tmp_path / "out")
    assert set(rows) == {r.key for r in camp.runs}
    assert all(r["status"] == "completed" for r in rows.values())
    assert result.failed == 0


def test_bad_axis_is_refused_before_any_run(tmp_path, capsys):
    bad_path = CAMPAIGN.replace('"motor.j" = {', '"motor.jj[0]" = {')
    # the path and the value are checked against the scenario's model at load, named at the axis
    with pytest.raises(CampaignError, match=r"\"motor.jj\[0\]\": unknown key 'jj' of \[motor\] "
                                            r"\(did you mean 'j'\?\)"):
        load_campaign(write_campaign(tmp_path / "a", bad_path))
    wrong_type = CAMPAIGN.replace('"duration" = [1.2]', '"duration" = [1.2, "long"]')
    with pytest.raises(CampaignError, match=r"grid.duration\[1\]: must be a number, not a string"):
        load_campaign(write_campaign(tmp_path / "b", wrong_type))
    no_such_fault = CAMPAIGN.replace('"faults[0]"', '"faults[3]"')
    with pytest.raises(CampaignError, match=r"faults\[3\] does not exist"):
        load_campaign(write_campaign(tmp_path / "c", no_such_fault))
    # the command: exit 2, one line, nothing started or written
    parser = argparse.ArgumentParser()
    engine.add_arguments(parser)
    out = tmp_path / "out"
    args = parser.parse_args([str(write_campaign(tmp_path / "d", bad_path)), "--out", str(out)])
    assert engine.main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "test-campaign.toml" in err[0] and "motor.jj" in err[0]
    assert not out.exists()


def test_junit_parses_with_one_case_per_run(tmp_path, smoke):
    from emulator.campaign_report import write_junit, write_outputs

    camp, out = smoke
    table = engine.read_results(out)
    write_junit(camp, table, tmp_path / "junit.xml")
    suite = ET.parse(tmp_path / "junit.xml").getroot()
    cases = suite.findall("testcase")
    assert int(suite.get("tests")) == len(cases)
    run_cases = [c for c in cases if c.get("name").startswith("run ")]
    assert len(run_cases) == len(camp.runs)
    # and one per run and requirement (smoke has two)
    req_cases = [c for c in cases if c.get("name").startswith("requirement ")]
    assert len(req_cases) == 2 * len(camp.runs)
    rows = engine.read_results(out).to_pylist()
    assert all(r["verdict.false_alarms == 0"] is True for r in rows)
    assert int(suite.get("failures")) + int(suite.get("errors")) == sum(
        1 for c in cases if c.find("failure") is not None or c.find("error") is not None)
    write_outputs(camp, table, out)
    summary = json.loads((out / "campaign.json").read_text())
    assert summary["rows"] == len(camp.runs)
    assert (out / "roc-default.png").exists()
    # the healthy runs are the false-alarm trials, the noise runs the detections
    noise = summary["presets"]["default"]["smallest_detectable"]["noise"]
    assert noise["sizes"][0]["runs"] == 2


def test_results_read_json_parts_and_parquet_parts_of_an_earlier_version(tmp_path):
    """Rows are parts of JSON now; a folder written with parquet parts still resumes."""
    import math

    import pyarrow as pa
    import pyarrow.parquet as pq

    parts = tmp_path / engine.PARTS
    parts.mkdir()
    old = {"key": "a", "preset": "default", "status": "completed", "kpi.x": 1.5, "passed": True}
    pq.write_table(pa.Table.from_pylist([old]), parts / "a.parquet")
    new = {"key": "b", "preset": "default", "status": "error", "kpi.x": math.nan,
           "kpi.y": math.inf, "passed": False, "error": "ValueError: x"}
    engine._write_part(parts, dict(new), tmp_path)
    # a column the first part does not have is kept (rows differ in their KPIs)
    engine._write_part(parts, {"key": "b2", "kpi.z": "[]"}, tmp_path)
    (parts / "c.json").write_text('{"key": "c", "kpi')  # cut off: that run is redone
    rows = rows_by_key(tmp_path)
    assert set(rows) == {"a", "b", "b2"}
    assert rows["b2"]["kpi.z"] == "[]" and rows["b"]["kpi.z"] is None
    assert rows["a"]["kpi.x"] == 1.5 and rows["b"]["kpi.y"] == math.inf
    assert math.isnan(rows["b"]["kpi.x"]) and rows["b"]["error"] == "ValueError: x"
    engine.compact(tmp_path)
    assert not list(parts.glob("*.parquet")) and set(rows_by_key(tmp_path)) == {"a", "b", "b2"}
