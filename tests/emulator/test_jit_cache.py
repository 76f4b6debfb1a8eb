"""A damaged numba cache entry is rebuilt, not fatal.

numba writes its cache files atomically (a temporary file, then a rename),
so concurrent writers are safe; but a machine killed before the data reached
the disk (a guest killed mid-run) can leave the renamed files empty. The
next process must recompile, not die with ``EOFError: Ran out of input``.
Each case runs in its own process: the first call of a compiled function
in a process is the only one that reads the cache.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from controller import frame_table
from emulator import exact_period

pytestmark = pytest.mark.skipif(not exact_period.COMPILED, reason="numba JIT not active")

WARM_UP = ("from emulator import exact_period; from controller import frame_table; "
           "exact_period.warm_up(); frame_table.warm_up(); print('ok')")


def _run(cache: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache))
    return subprocess.run([sys.executable, "-c", WARM_UP], env=env, capture_output=True,
                          text=True, timeout=600, cwd=Path(__file__).resolve().parents[2])


def test_an_empty_cache_file_is_rebuilt(tmp_path):
    first = _run(tmp_path)
    assert first.returncode == 0, first.stderr
    for damaged in (".nbi", ".nbc"):  # the index, then the machine code
        files = sorted(tmp_path.rglob(f"*{damaged}"))
        assert len(files) >= 3, "the warm-up must have cached the three compiled functions"
        for p in files:
            p.write_bytes(b"")  # what a machine killed before the write-back leaves
        again = _run(tmp_path)
        assert again.returncode == 0, again.stderr
        assert again.stdout.strip() == "ok"
        assert "rebuilt" in again.stderr  # one line says what happened
        assert "Traceback" not in again.stderr
        # the entries are written again, so the next process loads them
        assert all(p.stat().st_size > 0 for p in sorted(tmp_path.rglob(f"*{damaged}")))
    clean = _run(tmp_path)
    assert clean.returncode == 0 and "rebuilt" not in clean.stderr, clean.stderr
