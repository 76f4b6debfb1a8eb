"""drive-ecu replay over several logs or a folder: one Dask task per log, one exit status."""

from __future__ import annotations

import argparse
import gzip
import json
from pathlib import Path

import pytest

from controller import replay
from controller.replay_corpus import corpus_exit_status, expand_logs
from dbc import load_contract

GOLDEN = Path(__file__).resolve().parents[1] / "data" / "replay" / "golden-short-noise.log.gz"


def run(argv: list[str]) -> int:
    parser = argparse.ArgumentParser()
    replay.add_arguments(parser)
    return replay.main(parser.parse_args(argv))


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> dict[str, Path]:
    """A short good log (300 periods of the golden one), one with a changed ECU frame, and junk."""
    with gzip.open(GOLDEN, "rt") as f:
        lines = f.read().splitlines(keepends=True)
    out, syncs = [], 0
    for line in lines:
        out.append(line)
        syncs += " 7F0#" in line
        if syncs == 300 and " 100#" in line:
            out.pop()
            break
    folder = tmp_path_factory.mktemp("corpus")
    good = folder / "good.log"
    good.write_text("".join(out))
    # the recorded ECU's command of one period altered: the replayed ECU disagrees there
    cmd_id = f" {load_contract().frame_id('DriveCommand'):03X}#"
    idx = [i for i, ln in enumerate(out) if cmd_id in ln][250]
    head, data = out[idx].rstrip("\n").rsplit("#", 1)
    flipped = f"{int(data[0], 16) ^ 0x1:X}" + data[1:]
    changed = list(out)
    changed[idx] = f"{head}#{flipped}\n"
    differs = folder / "differs.log"
    differs.write_text("".join(changed))
    junk = folder / "junk.log"
    junk.write_text("this is not a CAN log\n")
    return {"good": good, "differs": differs, "junk": junk, "folder": folder}


def test_one_exit_status_for_the_corpus(logs, tmp_path, capsys):
    assert run([str(logs["good"]), str(logs["good"]), "--workers", "2"]) == 0
    assert run([str(logs["good"]), str(logs["differs"]), "--out", str(tmp_path / "a")]) == 1
    # the corpus row is what the log gives replayed alone
    assert run([str(logs["differs"]), "--out", str(tmp_path / "alone")]) == 1
    lone = json.loads((tmp_path / "alone" / "replay.json").read_text())["comparison"]
    in_corpus = json.loads((tmp_path / "a" / "differs.log" / "replay.json").read_text())
    assert in_corpus["comparison"] == lone
    summary = json.loads((tmp_path / "a" / "corpus.json").read_text())
    by_log = {Path(r["log"]).name: r for r in summary["logs"]}
    assert by_log["good.log"]["status"] == "pass"
    assert by_log["differs.log"]["status"] == "fail"
    assert "DriveCommand" in by_log["differs.log"]["differing"]
    # each log's own replay.json, as a lone replay writes it
    assert (tmp_path / "a" / "differs.log" / "replay.json").exists()
    # the folder: all three; the junk one could not run, which wins over "differs"
    assert run([str(logs["folder"])]) == 2
    text = capsys.readouterr().out
    assert "3 logs: 1 same, 1 differ, 1 could not run" in text


def test_exit_status_rules_and_bad_folders(tmp_path, capsys):
    assert corpus_exit_status([{"exit_status": 0}, {"exit_status": 1}]) == 1
    assert corpus_exit_status([{"exit_status": 1}, {"exit_status": 2}]) == 2
    assert corpus_exit_status([{"exit_status": 0}]) == 0
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(FileNotFoundError, match="no CAN logs"):
        expand_logs([str(empty)])
    assert run([str(empty)]) == 2
    assert "no CAN logs" in capsys.readouterr().err
