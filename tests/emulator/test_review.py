"""Tests of emulator.review: a small candump log -> .rrd, read back; bad input -> exit 2."""

from __future__ import annotations

import argparse
import math

import can
import numpy as np
import pytest

from dbc import load_contract
from emulator.rerun_log import read_recording
from emulator.review import add_arguments, main

RPM = 60.0 / (2.0 * math.pi)
N = 50  # encoder frames, 1 ms apart


def run(argv: list[str]) -> int:
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    return main(parser.parse_args(argv))


@pytest.fixture
def log_path(tmp_path):
    """Encoder speed 100 + k/100 rad/s at t = k ms; at k = 20 a CRC-corrupted frame;
    EcuStatus every 10 ms with controller 2 from 30 ms; one foreign id."""
    wc = load_contract()
    enc = wc.transmitter("EncoderFeedback")
    st = wc.transmitter("EcuStatus")
    path = tmp_path / "bench.log"
    with can.Logger(path) as w:
        for k in range(N):
            t = k * 1e-3
            msg = enc.pack({"Position": k, "Speed": 100.0 + k / 100, "Edges": 1}, timestamp=t)
            if k == 20:
                msg.data[0] ^= 0xFF  # CRC byte: the E2E check rejects it
            w.on_message_received(msg)
            if k % 10 == 0:
                w.on_message_received(st.pack(
                    {"ActiveController": 2 if k >= 30 else 1, "Alarm": 0, "State": 2, "SwitchReason": 0,
                     "FaultCode": 0, "ResidualLevel": 0.05, "E2EErrors": 0}, timestamp=t + 1e-4))
        w.on_message_received(can.Message(timestamp=0.0105, arbitration_id=0x123, data=b"\x01", is_extended_id=False))
    return path


def test_log_to_rrd(tmp_path, log_path, capsys):
    out = tmp_path / "review.rrd"
    assert run([str(log_path), "--out", str(out), "--quiet"]) == 0
    rec = read_recording(out)
    assert rec.application_id == "drive_hil_bench" and rec.has_blueprint
    k_ok = np.array([k for k in range(N) if k != 20])
    raw = rec.scalars["EncoderFeedback/Speed"]
    np.testing.assert_allclose(raw.t, k_ok * 1e-3, atol=1e-9)
    np.testing.assert_allclose(raw.values, 100.0 + k_ok / 100, atol=0.006)  # 0.01 rad/s resolution
    meas = rec.scalars["speed/meas"]
    np.testing.assert_allclose(meas.values, (100.0 + k_ok / 100) * RPM, atol=0.006 * RPM)
    ctrl = rec.scalars["controller/active"]
    assert list(ctrl.values) == [1, 1, 1, 2, 2]
    assert len(rec.scalars["EncoderFeedback/Position"].t) == N - 1
    # the rejected frame: one event and the running count
    crc = [e for e in rec.events if "wrong_crc" in e[2]]
    assert len(crc) == 1 and crc[0][0] == pytest.approx(0.020) and crc[0][1] == "WARN"
    assert list(rec.scalars["e2e/errors"].values) == [1.0]
    # k_ok above: the frame after the corrupted one is accepted (counter
    # jumped by 2 after a period without usable data: some lost, not a sequence error)
    assert not any("wrong_sequence" in e[2] for e in rec.events)
    assert [e[1] for e in rec.events if "0x123" in e[2]] == ["INFO"]
    switch = [e for e in rec.events if "switch" in e[2]]
    assert [(round(e[0], 4), e[2]) for e in switch] == [(0.0301, "[ecu] switch K1 -> K2")]
    assert capsys.readouterr().err == ""  # --quiet: no progress lines


def bad(tmp_path, name: str, text: str | None):
    path = tmp_path / name
    if text is not None:
        path.write_text(text)
    return path


@pytest.mark.parametrize(
    ("name", "text", "expect"),
    [
        ("missing.log", None, "no such log file"),
        ("bench.xyz", "(0.0) vcan0 100#00\n", "unknown log format"),
        ("bench.txt", "Timestamp: 5.000000 ID: 100 S Rx DL: 1 00\n", "cannot read it back"),
        ("bench.db.gz", "x", "gunzip it first"),
        ("garbage.log", "(0.000000) vcan0 100#0011223344556677\nthis is not candump\n", "after frame 1"),
        ("truncated.log", "(0.000000) vcan0 100#0011223344556677\n(0.001000) vcan0 10", "after frame 1"),
        ("empty.log", "", "no frames"),
    ],
)
def test_bad_input_exits_2_with_one_line(tmp_path, capsys, name, text, expect):
    path = bad(tmp_path, name, text)
    assert run([str(path), "--out", str(tmp_path / "x.rrd"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert expect in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x.rrd").exists()


@pytest.mark.parametrize("suffix", [".asc", ".asc.gz", ".blf", ".csv", ".csv.gz", ".db", ".log.gz",
                                    ".mf4", ".trc", ".trc.gz"])
def test_other_log_formats(tmp_path, request, suffix):
    if suffix == ".mf4":
        request.getfixturevalue("asammdf")  # skipped without it, unless the lock has it
    enc = load_contract().transmitter("EncoderFeedback")
    path = tmp_path / f"bench{suffix}"
    with can.Logger(path) as w:
        for k in range(5):
            w.on_message_received(enc.pack({"Position": k, "Speed": 10.0 + k, "Edges": 1}, timestamp=5.0 + k * 1e-3))
    out = tmp_path / "x.rrd"
    assert run([str(path), "--out", str(out), "--quiet"]) == 0
    s = read_recording(out).scalars["EncoderFeedback/Speed"]
    np.testing.assert_allclose(s.values, 10.0 + np.arange(5), atol=0.006)
    # some writers store times relative to the first frame: compare the spacing
    np.testing.assert_allclose(np.diff(s.t), 1e-3, atol=1e-5)
