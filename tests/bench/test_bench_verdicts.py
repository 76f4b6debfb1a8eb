"""``drive-emulator bench`` with requirements: exit 1 on a failed one, verdicts.json, JUnit XML.

One short-noise run (3.5 s) with the shipped requirements plus one that cannot
hold (a detection before the fault onset); the verdict of each is checked
against the run's own report.json and trace, read back from disk.
"""

from __future__ import annotations

import argparse
import json
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from emulator import bench
from emulator.trace import read_trace

REPO = Path(__file__).resolve().parents[2]
IMPOSSIBLE = "detection_latency < 0"


@pytest.fixture(scope="module")
def failing_run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("verdicts")
    text = (REPO / "emulator" / "scenarios" / "short-noise.toml").read_text()
    path = folder / "short-noise-impossible.toml"
    path.write_text(text + f'\n[[expect]]\ncheck = "{IMPOSSIBLE}"\ncomment = "cannot hold"\n')
    parser = argparse.ArgumentParser()
    bench.add_arguments(parser)
    out, junit = folder / "run", folder / "ci" / "junit.xml"
    code = bench.main(parser.parse_args(["--scenario", str(path), "--out", str(out),
                                         "--rerun", "off", "--quiet", "--junit", str(junit)]))
    return code, out, junit


def test_a_failed_requirement_exits_1_after_a_completed_run(failing_run):
    code, out, _ = failing_run
    assert code == 1
    report = json.loads((out / "report.json").read_text())
    assert report["run"]["status"] == "completed"


def test_verdicts_json_has_every_requirement_with_its_outcome(failing_run):
    _, out, _ = failing_run
    doc = json.loads((out / "verdicts.json").read_text())
    checks = [v["requirement"]["check"] for v in doc["verdicts"]]
    assert len(checks) == 6 and checks[-1] == IMPOSSIBLE
    assert (doc["passed"], doc["failed"]) == (False, 1)
    by_check = {v["requirement"]["check"]: v for v in doc["verdicts"]}
    assert not by_check[IMPOSSIBLE]["passed"]
    # the shipped ones hold on the default preset; their measured values are the run's
    report = json.loads((out / "report.json").read_text())
    assert by_check["detection_latency <= 0.050"]["measured"] == pytest.approx(
        report["detection"]["detection_delay_s"], abs=1e-12)
    assert by_check["load_dip_rpm <= 300"]["measured"] == pytest.approx(
        report["load_step"]["dip_rpm"], abs=1e-9)
    trace = read_trace(out / "trace.parquet")
    alarm_t = trace["t"][np.flatnonzero(trace["alarm"] == 1)[0]]
    switch_t = trace["t"][np.flatnonzero(trace["active_controller"] == 2)[0]]
    assert by_check["switch_time - alarm_time == 2.0 ± 0.002"]["measured"] == pytest.approx(
        switch_t - alarm_t, abs=1e-9)
    assert all(v["passed"] for c, v in by_check.items() if c != IMPOSSIBLE)


def test_junit_xml_has_one_case_per_requirement(failing_run):
    _, out, junit = failing_run
    root = ET.parse(junit).getroot()
    cases = root.findall("./testsuite/testcase")
    assert len(cases) == 6
    failed = [c.get("name") for c in cases if c.find("failure") is not None]
    assert failed == [f"[5] {IMPOSSIBLE}"]
    assert root.find("testsuite").get("name") == "short-noise-impossible"


def test_report_md_shows_the_verdicts(failing_run):
    _, out, _ = failing_run
    md = (out / "report.md").read_text()
    section = md[md.index("## Requirements"):]
    assert "5 passed, 1 failed of 6" in section
    assert section.count("**FAIL**") == 1 and f"`{IMPOSSIBLE}`" in section
