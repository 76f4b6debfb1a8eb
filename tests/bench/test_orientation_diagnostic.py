"""docs/findings.md §5: the orientation is the path by which the noise defeats K2.

With the flux observer fed the plant's true speed (tools/orientation_diagnostic.py,
a bench-only experiment), the switch to K2 must lower the true speed ripple
below both the pre-switch window and the K1-only run; as built (measured
speed) it raises it. Both halves are asserted on the plant's truth, so the
finding in the docs is checked, not just stated.
"""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import numpy as np

from controller import foc
from emulator import node as plant_node

REPO = Path(__file__).resolve().parents[2]


def _tool(monkeypatch):
    # the tool imports its neighbour tools/reproduction_kpis.py, as it does run as a script
    monkeypatch.syspath_prepend(str(REPO / "tools"))
    spec = importlib.util.spec_from_file_location(
        "orientation_diagnostic", REPO / "tools" / "orientation_diagnostic.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _std(trace, a, b):
    m = (trace["t"] >= a) & (trace["t"] < b)
    return float(np.std(trace["speed_true"][m]))


def test_true_speed_orientation_lets_k2_reduce_the_ripple(tmp_path, monkeypatch):
    tool = _tool(monkeypatch)
    text = (REPO / "emulator" / "scenarios" / "paper-test2.toml").read_text()
    k1_only = tmp_path / "k1-only.toml"
    k1_only.write_text(re.sub(r'controller_mode\s*=\s*"FTC"', 'controller_mode = "FORCE_K1"', text))
    ftc = tmp_path / "ftc.toml"
    ftc.write_text(text)
    update, outgoing = foc.CurrentModelFluxObserver.update, plant_node.PlantNode.outgoing

    # designed: the paper's orientation (the frame angle integrates the measured speed)
    measured = tool.run(ftc, "designed", tmp_path / "measured")
    with tool.true_speed_orientation():
        true = tool.run(ftc, "designed", tmp_path / "true")
        true_k1 = tool.run(k1_only, "designed", tmp_path / "true-k1")
    # the wrapping is undone
    assert foc.CurrentModelFluxObserver.update is update
    assert plant_node.PlantNode.outgoing is outgoing

    assert _std(true, 12, 18) < 0.85 * _std(true, 10, 12)
    assert _std(true, 12, 18) < 0.85 * _std(true_k1, 12, 18)
    # with the measured speed in the orientation the switch does the opposite; the
    # default preset's encoder angle keeps the noise out (test_bench_paper_test2.py)
    assert _std(measured, 12, 18) > _std(measured, 10, 12)
