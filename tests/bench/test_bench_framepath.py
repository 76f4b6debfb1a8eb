"""The bench's frame path: bus.log byte for byte, the block writer against python-can's.

The compiled packers and the block-written bus.log (``emulator.framepath``)
must not change a byte: a bench run of the golden scenario writes the stored
golden log (tests/data/replay/make_golden.py) on the new path and on the old
one, and FrameLog's block lines equal python-can's CanutilsLogWriter's for
every frame kind, also when a run stops half-way.
"""

from __future__ import annotations

import argparse
import gzip
from pathlib import Path

import can
import pytest

from emulator import bench, framepath
from emulator.trace import LOG_EPOCH

GOLDEN = Path(__file__).resolve().parents[1] / "data" / "replay" / "golden-short-noise.log.gz"


def _bench(out: Path) -> int:
    parser = argparse.ArgumentParser()
    bench.add_arguments(parser)
    return bench.main(parser.parse_args(["--scenario", "short-noise", "--preset", "default",
                                         "--out", str(out), "--rerun", "off", "--quiet"]))


@pytest.mark.parametrize("old", [False, True], ids=["new", "old"])
def test_bench_bus_log_is_the_golden_log_byte_for_byte(tmp_path, old):
    with framepath.use_old_frame_path(old):
        assert _bench(tmp_path) == 0
    golden = gzip.decompress(GOLDEN.read_bytes())
    assert (tmp_path / "bus.log").read_bytes() == golden


def _frames() -> list[tuple[can.Message, float, bool]]:
    """Every kind a bus.log line has: data (both directions), extended, remote, error, FD, early."""

    def m(**kw):
        kw.setdefault("is_extended_id", False)  # python-can's default is extended
        return can.Message(**kw)

    return [
        (m(arbitration_id=0x101, data=bytes(range(8))), 0.5, False),
        (m(arbitration_id=0x7F0, data=b"\x01\x00\x00\x00"), 0.5, False),
        (m(arbitration_id=0x201, data=b""), 0.5, True),
        (m(arbitration_id=0x1ABCDE, is_extended_id=True, data=b"\xff"), 0.501, True),
        (m(arbitration_id=0x123, is_remote_frame=True, dlc=3), 0.502, True),
        (m(is_error_frame=True), 0.502, True),
        (m(arbitration_id=0x321, is_fd=True, bitrate_switch=True, data=bytes(12)), 0.503, True),
        # older than the first frame: python-can writes the first frame's time
        (m(arbitration_id=0x102, data=b"\xab\xcd"), 0.1, False),
        (m(arbitration_id=0x103, data=b"\x00"), 0.6, True),
    ] * 3


@pytest.mark.parametrize("lockstep", [True, False])
def test_block_lines_equal_python_cans(tmp_path, monkeypatch, lockstep):
    paths = {}
    for block in (True, False):
        monkeypatch.setattr(bench, "BLOCK_LOG", block)
        monkeypatch.setattr(bench, "LOG_BLOCK", 4)  # several blocks and a partial one
        path = paths[block] = tmp_path / f"{block}.log"
        log = bench.FrameLog([path], "virtual", lockstep)
        assert (log._block is not None) is block
        for msg, t, is_rx in _frames():
            log(msg, t, is_rx)
        log.close()
    text = paths[True].read_text()
    assert text == paths[False].read_text()
    first = f"({(0.5 + LOG_EPOCH) if lockstep else 0.5:f}) virtual 101#0001020304050607 T\n"
    assert text.startswith(first) and len(text.splitlines()) == 27


def test_pending_lines_reach_the_file_when_the_run_fails(tmp_path, monkeypatch):
    """A run that raises mid-way: run_bench closes the FrameLog, and no frame logged is lost."""
    calls = {"n": 0}
    real = bench.InProcessEcu.service

    def failing(self):
        calls["n"] += 1
        if calls["n"] == 250:
            raise bench.EcuFailure("stop here")
        real(self)

    monkeypatch.setattr(bench.InProcessEcu, "service", failing)
    logged = {"n": 0}
    real_call = bench.FrameLog.__call__

    def counting(self, msg, t, is_rx):
        logged["n"] += 1
        real_call(self, msg, t, is_rx)

    monkeypatch.setattr(bench.FrameLog, "__call__", counting)
    assert _bench(tmp_path) != 0
    lines = (tmp_path / "bus.log").read_text().splitlines()
    assert len(lines) == logged["n"] > 1000  # more than one block
    golden = gzip.decompress(GOLDEN.read_bytes()).decode().splitlines()
    assert lines == golden[:len(lines)]
