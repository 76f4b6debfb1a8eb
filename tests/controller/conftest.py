"""Fixtures shared by the replay tests."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

DATA = Path(__file__).resolve().parents[1] / "data" / "replay"


@pytest.fixture(scope="session")
def frame_faults_run(tmp_path_factory) -> Path:
    """Output folder of a bench run of tests/data/replay/frame-faults.toml (1 s, every
    frame fault kind, ending in an encoder timeout): bus.log, report.json, ..."""
    from emulator import bench

    out = tmp_path_factory.mktemp("frame-faults")
    parser = argparse.ArgumentParser()
    bench.add_arguments(parser)
    assert bench.main(parser.parse_args([
        "--scenario", str(DATA / "frame-faults.toml"), "--out", str(out), "--rerun", "off",
        "--quiet"])) == 0
    return out
