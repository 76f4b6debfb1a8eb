"""drive-ecu replay outcomes: nothing compared is not a pass; a cut last line is said as
such and does not spoil a replay whose frames all compared; damaged lines are bad input
in both engines alike."""

from __future__ import annotations

import argparse
import gzip
import json
import math
from pathlib import Path

import pytest

from controller import replay

REPO = Path(__file__).resolve().parents[2]
DATA = REPO / "tests" / "data" / "replay"
GOLDEN = DATA / "golden-short-noise.log.gz"
ENGINES = [[], ["--stream"]]


def run(argv: list[str]) -> int:
    parser = argparse.ArgumentParser()
    replay.add_arguments(parser)
    return replay.main(parser.parse_args(argv))


@pytest.fixture(scope="module")
def head_lines() -> list[str]:
    """The golden log up to the ECU's answer to its 300th SimSync (fast to replay)."""
    with gzip.open(GOLDEN, "rt") as f:
        lines = f.read().splitlines(keepends=True)
    out, syncs = [], 0
    for line in lines:
        if " 7F0#" in line:
            syncs += 1
        if syncs == 300 and " 100#" in line:
            break
        out.append(line)
    return out


def _replay(tmp_path, text: str, engine: list[str], name="edited.log") -> tuple[int, dict, str]:
    path = tmp_path / name
    path.write_text(text)
    out = tmp_path / f"out{len(engine)}"
    code = run([str(path), "--json", str(out / "r.json"), *engine])
    return code, json.loads((out / "r.json").read_text()), path.name


def test_a_replay_that_compared_nothing_is_its_own_outcome(tmp_path, head_lines, capsys):
    # the ECU's inputs only: nothing of the ECU's to compare with
    ecu_ids = (" 090#", " 091#", " 200#", " 201#", " 202#")
    inputs = "".join(ln for ln in head_lines if not any(i in ln for i in ecu_ids))
    for engine in ENGINES:
        code, res, _ = _replay(tmp_path, inputs, engine)
        assert code == replay.EXIT_NOTHING_COMPARED
        assert res["status"] == "nothing-compared"
        assert "NOTHING-COMPARED" in capsys.readouterr().out


@pytest.mark.parametrize("engine", ENGINES, ids=["columnar", "stream"])
@pytest.mark.parametrize("cut", [5, 12, 19, 27])
def test_a_cut_last_line_is_reported_and_does_not_spoil_the_replay(tmp_path, head_lines,
                                                                   capsys, engine, cut):
    last = head_lines[-1]
    assert len(last) > 27
    text = "".join(head_lines[:-1]) + last[:cut]  # the file ends inside its last line
    code, res, name = _replay(tmp_path, text, engine)
    summary = capsys.readouterr().out
    assert code == 0, summary
    assert res["status"] == "pass"
    assert res["input"]["cut_last_line"].startswith(f"line {len(head_lines)}:")
    assert res["input"]["skipped_lines"] == 0
    assert "last line" in summary and "cut" in summary


@pytest.mark.parametrize("engine", ENGINES, ids=["columnar", "stream"])
def test_a_cut_line_is_not_read_at_all(tmp_path, head_lines, engine):
    """Cut after its identifier and '#', the last line would parse as an empty frame."""
    last = head_lines[-1]
    cut_after_hash = last[:last.index("#") + 1]
    without = _replay(tmp_path, "".join(head_lines[:-1]), engine, "without.log")[1]
    cut = _replay(tmp_path, "".join(head_lines[:-1]) + cut_after_hash, engine, "cut.log")[1]
    assert cut["status"] == "pass" and cut["input"]["frames"] == without["input"]["frames"]
    assert cut["comparison"]["messages"] == without["comparison"]["messages"]


def _frame_line(lines, frame_id: str) -> int:
    return next(i for i, ln in enumerate(lines) if f" {frame_id}#" in ln and i > 100)


@pytest.mark.parametrize("engine", ENGINES, ids=["columnar", "stream"])
@pytest.mark.parametrize("edit", ["odd-digits", "long-data", "nan", "inf", "no-parens",
                                  "underscore"])
def test_damaged_lines_are_bad_input_in_both_engines(tmp_path, head_lines, engine, edit):
    lines = list(head_lines)
    i = _frame_line(lines, "101")  # a PhaseCurrents frame of the ECU's input
    ts, channel, frame, *rest = lines[i].split(" ")
    head, data = frame.split("#")
    if edit == "odd-digits":
        frame = f"{head}#{data[:-1]}"
    elif edit == "long-data":
        frame = f"{head}#{'00' * 65}"
    elif edit == "nan":
        ts = "(nan)"
    elif edit == "inf":
        ts = "(inf)"
    elif edit == "no-parens":
        ts = ts.strip("()")
    elif edit == "underscore":
        value = ts.strip("()")
        ts = f"({value[0]}_{value[1:]})"
    lines[i] = " ".join([ts, channel, frame, *rest])
    code, res, _ = _replay(tmp_path, "".join(lines), engine)
    assert code == 2, res
    assert res["status"] == "bad-input"
    assert res["input"]["skipped_lines"] == 1
    assert res["input"]["bad_lines"][0].startswith(f"line {i + 1}:")
    assert math.isfinite(res["run"]["last_t"])


@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "NaN"])
def test_non_finite_timestamps_without_simsync_are_bad_lines(tmp_path, head_lines, value):
    lines = [ln for ln in head_lines if " 7F0#" not in ln]  # stepped once a period
    i = 200
    lines[i] = f"({value})" + lines[i][lines[i].index(")") + 1:]
    code, res, _ = _replay(tmp_path, "".join(lines), [])
    assert code == 2 and res["status"] == "bad-input"
    assert res["run"]["stepping"] == "period"
    assert res["input"]["bad_lines"][0].startswith(f"line {i + 1}:")
