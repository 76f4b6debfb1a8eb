"""Cost of the live-bench control path on the in-process lockstep bench.

Runs ``short-noise`` (3.8 s simulated) three ways in one process, side by
side: no control hook (a plain bench), a hook that sends nothing (the
operator's bus end drained every period), and a hook that injects a fault and
clears it and steps the speed (5 operator frames). Prints each run loop's
real-time factor (as the bench measures it) and its ratio to the plain run.

Usage: python benchmarks/bench_live.py [--repeat N]
"""

from __future__ import annotations

import argparse
import io
import json
import sys
import tempfile
from pathlib import Path

from controller.preset import load_preset
from dbc import load_contract
from emulator.bench import run_bench
from emulator.control import OperatorTool
from emulator.scenario import load_scenario


def run_once(variant: str, out: Path) -> float:
    wc = load_contract()
    scenario = load_scenario("short-noise", wc)
    control = None
    if variant == "idle hook":
        def control(k, t):
            return None
    elif variant == "inject/clear/setpoint":
        tool = OperatorTool(wc)
        plan = {1500: [tool.inject("bias", "EncoderFeedback.Speed", {"offset": 5.0}, slot=0)],
                2000: [tool.clear(0)], 2500: tool.setpoint(speed=120.0), 2600: [tool.clear()]}

        def control(k, t):
            return plan.pop(k, None)
    run_bench(scenario, load_preset("default"), out=out, rerun="off", plots=False, contract=wc,
              control=control, stdout=io.StringIO(), err=io.StringIO())
    return json.loads((out / "report.json").read_text())["timing"]["real_time_factor"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=2, help="runs per variant (best is kept)")
    opts = ap.parse_args()
    variants = ("plain", "idle hook", "inject/clear/setpoint")
    best = {v: 0.0 for v in variants}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(opts.repeat):
            for v in variants:  # interleaved, so a busy machine weighs on all alike
                best[v] = max(best[v], run_once(v, Path(tmp) / f"{i}-{v.replace('/', '-')}"))
    for v in variants:
        print(f"{v:<24} real-time factor {best[v]:6.1f}x   ratio to plain {best[v] / best['plain']:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
