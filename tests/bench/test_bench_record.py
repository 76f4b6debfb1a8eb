"""--record writes the same traffic as bus.log in any python-can format."""

from __future__ import annotations

import argparse

import can
import pytest

from emulator import bench
from emulator.trace import LOG_EPOCH


@pytest.mark.parametrize("suffix", [".asc", ".blf", ".csv"])
def test_record_matches_bus_log(tmp_path, suffix):
    record = tmp_path / f"traffic{suffix}"
    parser = argparse.ArgumentParser()
    bench.add_arguments(parser)
    args = parser.parse_args(["--scenario", "short-noise", "--out", str(tmp_path / "run"),
                              "--rerun", "off", "--quiet", "--record", str(record)])
    assert bench.main(args) == 0
    with can.LogReader(str(tmp_path / "run" / "bus.log")) as reader:
        logged = [(m.arbitration_id, bytes(m.data)) for m in reader]
    with can.LogReader(str(record)) as reader:
        recorded = list(reader)
    assert [(m.arbitration_id, bytes(m.data)) for m in recorded] == logged
    # the candump log carries simulated time on the trace's base, shifted by LOG_EPOCH
    with can.LogReader(str(tmp_path / "run" / "bus.log")) as reader:
        first = next(iter(reader))
    assert first.timestamp - LOG_EPOCH == pytest.approx(-0.3)
