"""``drive-emulator bench`` gives its start-up (numba's share apart) beside the run time.

Two runs of the short scenario in fresh processes on one empty numba cache
folder: the first compiles the plant's kernel, the second loads it. The
numbers on the last line are checked against each other (start-up >=
numba's share, the real-time factor = simulated / run time), not against a
clock, so the test does not depend on the machine's speed.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from emulator import exact_period

REPO = Path(__file__).resolve().parents[2]
LINE = re.compile(
    r"bench: completed: (\d+) periods \(([\d.]+) s simulated\) in ([\d.]+) s wall, "
    r"real-time factor ([\d.]+)x; start-up ([\d.]+) s \(numba (compile|cache load) "
    r"([\d.]+) s\), run ([\d.]+) s$", re.M)


def bench_line(out: Path, cache: Path) -> re.Match:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache))
    proc = subprocess.run([sys.executable, "-m", "emulator", "bench", "--scenario", "short-noise",
                           "--out", str(out), "--rerun", "off", "--quiet"], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr
    match = LINE.search(proc.stderr)
    assert match, proc.stderr
    return match


@pytest.mark.skipif(not exact_period.COMPILED, reason="numba JIT not active")
def test_start_up_and_numba_apart_from_the_run(tmp_path):
    cache = tmp_path / "numba-cache"
    cache.mkdir()
    for out, how in ((tmp_path / "cold", "compile"), (tmp_path / "warm", "cache load")):
        m = bench_line(out, cache)
        periods, sim, wall, rtf, startup, numba_how, numba, run = m.groups()
        assert int(periods) == 3800  # 0.3 s pre-magnetisation + 3.5 s at 1 ms
        assert numba_how == how
        assert run == wall  # the run time is the loop's wall time of the old line
        assert float(startup) >= float(numba) > 0.0
        # the real-time factor is the run time's alone: both printed to 0.1, so
        # sim / run is off by up to 0.05 / run relative, the factor by 0.05
        expected = float(sim) / float(run)
        assert abs(float(rtf) - expected) <= 0.05 + expected * 0.05 / float(run) + 1e-9
