"""Diagnostic of docs/findings.md §5: does the noise raise the speed ripple under K2 through the field orientation?

Runs paper-test2 (lockstep, embedded virtual bus, Rerun off) with the
switching law (``FTC``) and with K1 throughout (``FORCE_K1``), for several
noise seeds, twice: once as built (the ECU's current-model flux observer
takes the measured, noisy speed) and once with the observer fed the plant's
true speed at the period start. The second variant is a bench-only
experiment that no ECU can build (it has no access to the true speed): it
removes the noise from the orientation and leaves it in the speed loop, so
the difference between the two isolates the orientation path.

The true speed is passed by wrapping two methods for the duration of the
run (``PlantNode.outgoing`` to see the plant, ``CurrentModelFluxObserver.update``
to replace its speed argument); nothing in the package changes.

Usage: .venv/bin/python tools/orientation_diagnostic.py [--preset designed] [--seeds 2 3 4]

With ``--preset default`` (frame angle from the encoder position) the "as
built" rows are the seed sweep of docs/findings.md §5 for that preset.
"""

from __future__ import annotations

import argparse
import contextlib
import re
import sys
import tempfile
from pathlib import Path

import numpy as np

import reproduction_kpis  # tools/, beside this script
from controller import foc
from emulator import node as plant_node

RPM = 30.0 / np.pi
REPO = Path(__file__).resolve().parents[1]


@contextlib.contextmanager
def true_speed_orientation():
    """Feed the in-process ECU's flux observer the plant's true speed (diagnostic only).

    The observer's Python object is wrapped, so the ECU runs its law on the
    objects (``law="python"``) inside the block: the compiled kernel has no
    such hook.
    """
    from controller import core

    seen = {}
    outgoing, update = plant_node.PlantNode.outgoing, foc.CurrentModelFluxObserver.update
    law = core.DEFAULT_LAW

    def outgoing_seen(self):
        seen["plant"] = self.plant  # the plant is at t_k while the ECU steps period k
        return outgoing(self)

    def update_true(self, i_sd, i_sq, omega_mech):
        plant = seen.get("plant")
        return update(self, i_sd, i_sq, plant.motor.omega_m if plant is not None else omega_mech)

    plant_node.PlantNode.outgoing = outgoing_seen
    foc.CurrentModelFluxObserver.update = update_true
    core.DEFAULT_LAW = "python"
    try:
        yield
    finally:
        plant_node.PlantNode.outgoing = outgoing
        foc.CurrentModelFluxObserver.update = update
        core.DEFAULT_LAW = law


def run(scenario: Path, preset: str, out: Path) -> dict:
    """The trace of one quiet bench run (the runner of tools/reproduction_kpis.py)."""
    return reproduction_kpis.run(str(scenario), preset, out)[1]


def window(trace: dict, column: str, a: float, b: float) -> np.ndarray:
    m = (trace["t"] >= a) & (trace["t"] < b)
    return trace[column][m]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="designed")
    ap.add_argument("--seeds", type=int, nargs="+", default=[2, 3, 4])
    opts = ap.parse_args()
    text = (REPO / "emulator" / "scenarios" / "paper-test2.toml").read_text()
    print(f"paper-test2, preset {opts.preset}; true speed std (rpm), mean error 12-18 s (rpm)")
    print(f"{'orientation':12} {'seed':>4} {'10-12 s':>8} {'12-18 s':>8} {'K1 only':>8} "
          f"{'mean err':>9}")
    with tempfile.TemporaryDirectory() as tmp:
        for label in ("as built", "true"):
            for seed in opts.seeds:
                traces = {}
                for mode in ("FTC", "FORCE_K1"):
                    t = re.sub(r"seed = \d+", f"seed = {seed}", text)
                    t = re.sub(r'controller_mode\s*=\s*"FTC"', f'controller_mode = "{mode}"', t)
                    scenario = Path(tmp) / f"paper-test2-{seed}-{mode}.toml"
                    scenario.write_text(t)
                    out = Path(tmp) / f"{label}-{seed}-{mode}"
                    ctx = true_speed_orientation() if label == "true" else contextlib.nullcontext()
                    with ctx:
                        traces[mode] = run(scenario, opts.preset, out)
                ftc, k1 = traces["FTC"], traces["FORCE_K1"]
                err = window(ftc, "speed_ref", 12, 18) - window(ftc, "speed_true", 12, 18)
                print(f"{label:12} {seed:4d} {np.std(window(ftc, 'speed_true', 10, 12)) * RPM:8.1f} "
                      f"{np.std(window(ftc, 'speed_true', 12, 18)) * RPM:8.1f} "
                      f"{np.std(window(k1, 'speed_true', 12, 18)) * RPM:8.1f} "
                      f"{np.mean(err) * RPM:9.1f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
