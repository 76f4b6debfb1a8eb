"""What a command imports at start-up, and that a second replay loads numba's code from the cache.

Both are checked in fresh processes (a module once imported stays in
``sys.modules``; numba reads its cache only at the first call of a
function in a process) and without timing: the modules a command leaves in
``sys.modules``, and numba's own cache statistics of the scanner's
functions (``Dispatcher.stats``: the signatures loaded from the cache and
those compiled).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
GOLDEN = REPO / "tests" / "data" / "replay" / "golden-short-noise.log.gz"
#: libraries a plain replay (and any --help) has no use for; scipy's top package
#: alone is numba's version check, scipy.linalg/signal are the costly parts
HEAVY = ("matplotlib", "pyarrow", "dask", "distributed", "rerun", "control", "slycot",
         "pandas", "scipy.linalg", "scipy.signal")

# Run a command's main in this process, then say which modules it imported
# and what numba's cache did for the candump scanner.
PROBE = r"""
import contextlib, io, json, sys
prog, argv = sys.argv[1], sys.argv[2:]
if prog == "drive-ecu":
    from controller.cli import main
else:
    from emulator.cli import main
out = io.StringIO()
with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code
stats = {}
ft = sys.modules.get("controller.frame_table")
if ft is not None and hasattr(ft._scan, "stats"):
    for name in ("_scan", "_hex"):
        s = getattr(ft, name).stats
        stats[name] = {"hits": sum(s.cache_hits.values()), "misses": sum(s.cache_misses.values())}
print(json.dumps({"code": code, "modules": sorted(sys.modules), "cache": stats,
                  "out": out.getvalue()}))
"""


def probe(prog: str, *argv: str, cache: Path) -> dict:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache))
    proc = subprocess.run([sys.executable, "-c", PROBE, prog, *argv], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.splitlines()[-1])


def heavy_in(modules: list[str]) -> list[str]:
    return [m for m in HEAVY if m in modules]


@pytest.mark.parametrize("argv", [
    ("drive-ecu", "--help"), ("drive-ecu", "replay", "--help"),
    ("drive-emulator", "--help"), ("drive-emulator", "list", "presets")])
def test_help_and_list_import_no_heavy_library(argv, tmp_path):
    res = probe(*argv, cache=tmp_path)
    assert res["code"] == 0
    assert heavy_in(res["modules"]) == []
    # the other sub-commands' modules stay unimported (the design tools, the bench, ...)
    others = {"controller.design.analyze", "controller.design.synthesis", "controller.node",
              "emulator.bench", "emulator.campaign", "emulator.review", "emulator.node"}
    assert others.isdisjoint(res["modules"])
    if argv[1] == "--help":
        # every sub-command is still listed with its help line
        from controller.cli import COMMANDS as ECU
        from emulator.cli import COMMANDS as EMU

        commands = ECU if argv[0] == "drive-ecu" else EMU
        for name, (_, help_text) in commands.items():
            assert help_text in " ".join(res["out"].split()), name


def test_second_replay_loads_the_scanner_from_numba_cache(tmp_path):
    exact_period = pytest.importorskip("emulator.exact_period")
    if not exact_period.COMPILED:
        pytest.skip("numba JIT not active")
    cache = tmp_path / "numba-cache"
    cache.mkdir()
    argv = ("drive-ecu", "replay", str(GOLDEN), "--json", str(tmp_path / "r.json"))
    cold = probe(*argv, cache=cache)
    assert cold["code"] == 0
    assert json.loads((tmp_path / "r.json").read_text())["run"]["engine"] == "columnar"
    # the first process compiles (nothing to load from an empty folder) and saves
    assert cold["cache"]["_scan"] == {"hits": 0, "misses": 1}, cold["cache"]
    assert sorted(cache.rglob("*.nbi")), "numba wrote no cache index"
    warm = probe(*argv, cache=cache)
    assert warm["code"] == 0
    # the second loads it and compiles nothing: _hex, called only from _scan,
    # is inside _scan's cached machine code and not even looked up
    assert warm["cache"]["_scan"] == {"hits": 1, "misses": 0}, warm["cache"]
    assert warm["cache"]["_hex"]["misses"] == 0, warm["cache"]
    # and a plain replay imports none of the heavy libraries
    assert heavy_in(cold["modules"]) == [] and heavy_in(warm["modules"]) == []


BLAS_CHECK = r"""
import json, sys
import numpy as np
from dbc import jit
from numba import njit
assert "scipy.linalg" not in sys.modules
rng = np.random.default_rng(7)
a, b = rng.standard_normal(40), rng.standard_normal(9)
m = rng.standard_normal((5, 5))
dot = njit(lambda x, y: np.dot(x, y))
conv = njit(lambda x, y: np.convolve(x, y))
solve = njit(lambda x, y: np.linalg.solve(x, y))
print(json.dumps({"skipped": jit.BLAS_PROBE_SKIPPED,
                  "dot": abs(dot(a, a) - float(np.dot(a, a))),
                  "conv": float(np.max(np.abs(conv(a, b) - np.convolve(a, b)))),
                  "solve": float(np.max(np.abs(m @ solve(m, a[:5]) - a[:5])))}))
"""


def test_skipped_blas_probe_keeps_numba_linear_algebra(tmp_path):
    """np.dot and np.linalg still compile (they probe scipy themselves), np.convolve loops."""
    pytest.importorskip("numba")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    proc = subprocess.run([sys.executable, "-c", BLAS_CHECK], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr
    res = json.loads(proc.stdout.splitlines()[-1])
    assert res["skipped"] is True
    # against numpy's own results: sums of 40 (dot) and 9 (convolve) products of
    # unit normals, and a 5x5 solve's residual, each a few ulps of their size
    assert res["dot"] < 1e-12 and res["conv"] < 1e-13 and res["solve"] < 1e-12
