"""``drive-ecu replay --expect``: requirements on the replay's KPIs, pass, fail and refusal."""

from __future__ import annotations

import argparse
import json
import xml.etree.ElementTree as ET
from pathlib import Path

from controller import replay

GOLDEN = Path(__file__).resolve().parents[1] / "data" / "replay" / "golden-short-noise.log.gz"


def run(*argv: str) -> int:
    parser = argparse.ArgumentParser()
    replay.add_arguments(parser)
    return replay.main(parser.parse_args([str(GOLDEN), *map(str, argv)]))


def expect_file(tmp_path: Path, *checks: str) -> Path:
    path = tmp_path / "expect.toml"
    path.write_text('description = "golden log"\n' + "".join(
        f"\n[[expect]]\ncheck = {json.dumps(c)}\n" for c in checks))
    return path


def test_requirements_that_hold_keep_exit_0(tmp_path, capsys):
    path = expect_file(tmp_path, "frames_differing == 0", "frames_unpaired == 0",
                       'ecu_state == "RUN"', "periods == 3800", 'replay_status == "pass"')
    out = tmp_path / "r.json"
    assert run("--expect", path, "--json", out, "--junit", tmp_path / "j.xml") == 0
    result = json.loads(out.read_text())
    assert result["verdicts"]["passed"] and result["verdicts"]["total"] == 5
    # the measured values are the replay's own numbers, read back from its JSON
    by = {v["requirement"]["check"]: v for v in result["verdicts"]["verdicts"]}
    assert by["periods == 3800"]["measured"] == result["run"]["periods"] == 3800
    assert len(ET.parse(tmp_path / "j.xml").getroot().findall("./testsuite/testcase")) == 5
    assert "requirements: 5 passed, 0 failed of 5" in capsys.readouterr().out


def test_a_failed_or_missing_requirement_exits_1(tmp_path, capsys):
    # the golden log replays bit for bit: it has no divergence to time
    path = expect_file(tmp_path, "frames_differing == 0", "periods > 4000",
                       "first_divergence_time > 1")
    out = tmp_path / "r.json"
    assert run("--expect", path, "--json", out) == 1
    result = json.loads(out.read_text())
    assert result["status"] == "pass" and result["exit_status"] == 1
    passed = [v["passed"] for v in result["verdicts"]["verdicts"]]
    assert passed == [True, False, False]
    assert result["verdicts"]["verdicts"][2]["reason"].startswith("KPI missing")
    assert "2 of 3 requirements failed (exit 1)" in capsys.readouterr().out


def test_a_bad_requirement_file_is_refused_before_the_replay(tmp_path, capsys):
    path = expect_file(tmp_path, "frames_differing == 0", "frames_diffring == 0")
    assert run("--expect", path) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["drive-ecu replay: expect.toml: expect[1].check: unknown KPI "
                   "'frames_diffring' (closest: frames_differing)"]
    path = expect_file(tmp_path, "speed_std_rpm(1, 2) < 1")
    assert run("--expect", path) == 2
    assert "unknown KPI 'speed_std_rpm'" in capsys.readouterr().err
    assert run("--expect", tmp_path / "none.toml") == 2
    assert "none.toml: no such requirement file" in capsys.readouterr().err
    assert run("--junit", tmp_path / "j.xml") == 2
    assert "--junit needs --expect" in capsys.readouterr().err


def test_docs_list_every_replay_kpi():
    from controller.replay_expect import REPLAY_KPIS
    from dbc.verdicts import catalogue_markdown

    page = (Path(__file__).resolve().parents[2] / "docs" / "verdicts.md").read_text()
    assert catalogue_markdown(REPLAY_KPIS) in page
