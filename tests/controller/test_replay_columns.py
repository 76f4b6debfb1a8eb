"""The columnar replay gives the frame-by-frame replay's report and replay.log, on clean and damaged logs.

``drive-ecu replay LOG`` takes the columnar path for candump logs with
SimSync; ``--stream`` forces the frame-by-frame one, whose behaviour the
tests in test_replay.py pin against the log files. Here both run on the
same logs, including every kind of damage those tests use, and must agree
on everything but the timing.
"""

from __future__ import annotations

import argparse
import gzip
import json
from pathlib import Path

import can
import pytest

from controller import frame_table, replay
from dbc import load_contract

REPO = Path(__file__).resolve().parents[2]
DATA = REPO / "tests" / "data" / "replay"
GOLDEN = DATA / "golden-short-noise.log.gz"
CONTRACT = load_contract()


def replay_both(log: Path, tmp: Path, extra: tuple[str, ...] = ()) -> tuple[dict, dict]:
    """Reports of both engines (timing left out) after checking their replay.log files agree."""
    results = []
    for engine, flag in (("columnar", ()), ("stream", ("--stream",))):
        out = tmp / engine
        parser = argparse.ArgumentParser()
        replay.add_arguments(parser)
        code = replay.main(parser.parse_args([str(log), "--out", str(out), *extra, *flag]))
        res = json.loads((out / "replay.json").read_text())
        assert res["exit_status"] == code
        for key in ("wall_time", "startup_time", "real_time_factor"):
            res["run"].pop(key)
        results.append(res)
    assert (tmp / "columnar" / "replay.log").read_bytes() == \
        (tmp / "stream" / "replay.log").read_bytes()
    col, stream = results
    assert col["run"].pop("engine") == "columnar"
    assert stream["run"].pop("engine") == "frame-by-frame"
    return col, stream


def golden_lines() -> list[str]:
    return gzip.decompress(GOLDEN.read_bytes()).decode().splitlines(keepends=True)


def first_periods(n: int) -> list[str]:
    """The golden log up to the ECU's answer to its n-th SimSync."""
    out, syncs = [], 0
    for line in golden_lines():
        if syncs == n and " 100#" in line:
            break
        out.append(line)
        syncs += " 7F0#" in line
    return out


def write(path: Path, lines: list[str]) -> Path:
    path.write_text("".join(lines))
    return path


def _garbage(lines):
    lines.insert(100, "this is not candump\n")
    lines.insert(200, "(1000.1) virtual 100#ZZ\n")
    lines.insert(300, "\x00\x01garbage\n")
    return lines


def _unknown(lines):
    for i in (50, 60, 70):
        lines.insert(i, f"{lines[i].split()[0]} virtual 123#0011 T\n")
    return lines


def _odd_frames(lines):
    """Remote, error, extended and foreign frames among the inputs."""
    ts = lines[500].split()[0]
    lines[500:500] = [f"{ts} virtual 100#R T\n", f"{ts} virtual 20000080#0000000000000000 T\n",
                      f"{ts} virtual 00000100#00 T\n", f"{ts} virtual 7F0#R T\n",
                      f"{ts} virtual 100#0011 T\n", f"{ts} virtual 090#00 T\n"]
    return lines


def _lost(lines):
    del lines[[i for i, ln in enumerate(lines) if " 090#" in ln][200]]
    return lines


def _backwards(lines):
    lines[500] = "(999.000000) " + lines[500].split(" ", 1)[1]
    return lines


def _cut_tail(lines):
    assert " 091#" in lines[-1]
    return lines[:-1]


def _plant_only(lines):
    return [ln for ln in lines if not ln.rstrip().endswith(" R")]


def _bad_crc_and_counters(lines):
    """Flipped payload bits, a repeated and a skipped encoder frame, counter 15."""
    enc = [i for i, ln in enumerate(lines) if " 100#" in ln]
    i = enc[150]
    ts, ch, frame, d = lines[i].split()
    lines[i] = f"{ts} {ch} 100#{frame[4:6]}{frame[6:8]}FF{frame[10:]} {d}\n"  # CRC now wrong
    lines[enc[160]] = lines[enc[159]].replace(lines[enc[159]].split()[0], lines[enc[160]].split()[0])
    del lines[enc[170]]
    j = [i for i, ln in enumerate(lines) if " 101#" in ln][180]
    ts, ch, frame, d = lines[j].split()
    lines[j] = f"{ts} {ch} 101#{frame[4:6]}{'F'}{frame[7:]} {d}\n"
    return lines


def _operator_frames(lines):
    """BenchControl/BenchFault requests among the inputs: for the plant; the ECU counts them apart."""
    ids = [CONTRACT.frame_id(n) for n in CONTRACT.sent_by("OPERATOR")]
    assert ids
    for k, i in enumerate((300, 420, 560)):
        lines.insert(i, f"{lines[i].split()[0]} virtual {ids[k % len(ids)]:03X}#0011223344556677 T\n")
    return lines


def _tail_unknown(lines):
    """An unknown identifier after the last SimSync: counted, though not stepped."""
    return lines + [f"{lines[-1].split()[0]} virtual 123#00 T\n"]


def _unicode_blank_lines(lines):
    """Lines python-can strips to nothing (a no-break space, a file separator)."""
    lines.insert(100, "\u00a0\n")
    lines.insert(200, "\x1c\n")
    return lines


def _remote_simsync_first(lines):
    """A remote SimSync before the first: no period index, so not used to infer Ts."""
    return ["(999.690000) virtual 7F0#R4 T\n"] + lines


def _lost_answer(lines):
    """The whole recorded answer of one period lost: which unpaired frame is first."""
    syncs = [i for i, ln in enumerate(lines) if " 7F0#" in ln]
    j = s = syncs[20]
    while lines[j + 1].rstrip().endswith(" R"):
        j += 1
    del lines[s + 1:j + 1]
    return lines


#: each case edits the golden log's first 400 periods
CASES = {
    "clean": lambda lines: lines,
    "garbage": _garbage,
    "unknown-ids": _unknown,
    "odd-frames": _odd_frames,
    "lost-frame": _lost,
    "backwards": _backwards,
    "cut-tail": _cut_tail,
    "plant-only": _plant_only,
    "bad-crc-and-counters": _bad_crc_and_counters,
    "tail-unknown": _tail_unknown,
    "operator-frames": _operator_frames,
    "unicode-blank-lines": _unicode_blank_lines,
    "remote-simsync-first": _remote_simsync_first,
    "lost-answer": _lost_answer,
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_both_engines_agree(tmp_path, case):
    log = write(tmp_path / f"{case}.log", CASES[case](first_periods(400)))
    col, stream = replay_both(log, tmp_path)
    assert col == stream
    assert col["run"]["periods"] >= 399


@pytest.mark.parametrize("case", ["clean", "odd-frames", "lost-frame", "cut-tail",
                                  "lost-answer"])
def test_both_engines_agree_across_small_chunks(tmp_path, monkeypatch, case):
    """Chunks of a few kB: periods, carried inputs and pairs cross chunk boundaries."""
    monkeypatch.setattr(frame_table, "CHUNK_BYTES", 3001)
    log = write(tmp_path / f"{case}.log", CASES[case](first_periods(400)))
    col, stream = replay_both(log, tmp_path)
    assert col == stream


def test_golden_log_gz_and_a_tolerance(tmp_path):
    col, stream = replay_both(GOLDEN, tmp_path, ("--tolerance", "EcuFdi=0"))
    assert col == stream and col["status"] == "pass" and col["run"]["periods"] == 3800


def test_frame_faults_and_a_reset_out_of_the_safe_state(tmp_path, frame_faults_run):
    """Every frame fault kind, the safe state, then set-points with the reset bit edited in."""
    log = frame_faults_run / "bus.log"
    col, stream = replay_both(log, tmp_path / "as-recorded")
    assert col == stream and col["run"]["ecu_state"] == "SAFE_STATE"
    assert sum(col["run"]["ecu_rejects"].values()) > 40
    # the last 100 ms of set-points ask for a reset (an edge at the first)
    tx = CONTRACT.transmitter("BenchSetpoint")
    sp_id = CONTRACT.frame_id("BenchSetpoint")
    edited = tmp_path / "reset.log"
    with can.LogReader(str(log)) as reader, can.Logger(str(edited)) as writer:
        for msg in reader:
            if msg.arbitration_id == sp_id and msg.timestamp > 1000.9:
                v = CONTRACT.decode(msg)
                v["ResetSafeState"] = 1.0
                # BenchSetpoint is E2E protected: the edit keeps the frame's counter
                # and writes a valid CRC (an edited frame without it is never acted on)
                counter = int(v.pop("Counter"))
                del v["CRC"]
                msg = can.Message(timestamp=msg.timestamp, arbitration_id=sp_id,
                                  is_extended_id=False, data=tx.pack_data(v, counter=counter),
                                  is_rx=msg.is_rx, channel=msg.channel)
            writer.on_message_received(msg)
    col, stream = replay_both(edited, tmp_path / "edited")
    assert col == stream and col["status"] == "fail"
