"""Cost of one EcuCore.step per control period, including the dbc checks and packs.

Prints the median and the 99th percentile of the step time next to the
control period and the 5 % budget (50 us at 1 ms). The frames fed in are
pre-packed (their packing is the emulator's cost, not the ECU's) and follow
a steady run at rated speed and load, so the numbers are those of RUN.

A second table floods every period with ``--flood`` junk frames (random
payloads on the EncoderFeedback and PhaseCurrents identifiers, so that each
takes the whole CRC path) before the period's own frames, and times the step
twice in the same run: unbounded (every frame checked, the path before
controller.core.MAX_FRAMES_PER_PERIOD) and bounded (the newest
MAX_FRAMES_PER_PERIOD frames checked, the rest counted).

Usage: python benchmarks/bench_ecu_core.py [--preset default] [--periods 20000]
       [--flood 1000] [--flood-periods 500]
"""

from __future__ import annotations

import argparse
import math
import statistics
import time


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="default")
    parser.add_argument("--periods", type=int, default=20000)
    parser.add_argument("--ts", type=float, default=1e-3, help="control period (s)")
    parser.add_argument("--flood", type=int, default=1000, help="junk frames per flooded period")
    parser.add_argument("--flood-periods", type=int, default=500)
    args = parser.parse_args()

    from controller.core import EcuCore
    from controller.preset import load_preset
    from dbc import load_contract

    wc = load_contract()
    core = EcuCore(load_preset(args.preset), wc, args.ts)
    tx_enc = wc.transmitter("EncoderFeedback")
    tx_cur = wc.transmitter("PhaseCurrents")
    tx_set = wc.transmitter("BenchSetpoint")
    n = args.periods
    ts = args.ts
    # Pre-pack the input traffic: rated speed and load, rotating currents.
    inputs = []
    for k in range(n):
        t = k * ts
        w_e = 331.4 * t
        amp = 12.0 * math.sqrt(2.0 / 3.0)
        frames = [
            tx_enc.pack({"Position": (k * 198) % 65536, "Speed": 151.8 + 0.77 * (k % 2),
                         "Edges": 198}, timestamp=t),
            tx_cur.pack({"Ia": amp * math.cos(w_e), "Ib": amp * math.cos(w_e - 2.094),
                         "Ic": amp * math.cos(w_e + 2.094)}, timestamp=t),
        ]
        if k % 10 == 0:
            frames.append(tx_set.pack({"SpeedRef": 151.8, "FluxRef": 1.0, "Enable": 1,
                                       "ResetSafeState": 0, "ControllerMode": 0,
                                       "FdiEnable": 1}, timestamp=t))
        inputs.append((t, frames))
    times = []
    clock = time.perf_counter_ns
    for t, frames in inputs:
        t0 = clock()
        core.step(t, frames)
        times.append(clock() - t0)
    times_us = [x / 1000.0 for x in times[n // 10:]]  # skip the warm-up
    times_us.sort()
    med = statistics.median(times_us)
    p99 = times_us[int(0.99 * (len(times_us) - 1))]
    period_us = ts * 1e6
    print(f"EcuCore.step ({args.preset}), {len(times_us)} periods after warm-up")
    print(f"  control period   {period_us:8.1f} us   (5 % budget {0.05 * period_us:.1f} us)")
    print(f"  median           {med:8.1f} us   ({100 * med / period_us:.2f} % of the period)")
    print(f"  p99              {p99:8.1f} us   ({100 * p99 / period_us:.2f} % of the period)")
    print(f"  max              {times_us[-1]:8.1f} us")
    _flood(args, inputs)
    return 0


def _flood(args, inputs) -> None:
    """Step time with a flood of junk frames per period: unbounded and bounded, side by side."""
    import can
    import numpy as np

    import controller.core as core_module
    from controller.core import EcuCore
    from controller.preset import load_preset
    from dbc import load_contract

    wc = load_contract()
    rng = np.random.default_rng(3)
    ids = (wc.frame_id("EncoderFeedback"), wc.frame_id("PhaseCurrents"))
    m = min(args.flood_periods, len(inputs))
    flooded = []
    for k in range(m):
        t, frames = inputs[k]
        junk = [can.Message(timestamp=t, arbitration_id=ids[j % 2], is_extended_id=False,
                            data=rng.integers(0, 256, 8, dtype=np.uint8).tobytes())
                for j in range(args.flood)]
        flooded.append((t, junk + frames))
    bounded = core_module.MAX_FRAMES_PER_PERIOD
    rows = []
    for label, limit in (("unbounded (every frame checked)", 10**9),
                         (f"bounded ({bounded} frames a period)", bounded)):
        core_module.MAX_FRAMES_PER_PERIOD = limit
        try:
            core = EcuCore(load_preset(args.preset), wc, args.ts)
            clock = time.perf_counter_ns
            times = []
            for t, frames in flooded:
                t0 = clock()
                core.step(t, frames)
                times.append((clock() - t0) / 1000.0)
        finally:
            core_module.MAX_FRAMES_PER_PERIOD = bounded
        times = sorted(times[m // 10:])
        rows.append((label, statistics.median(times), times[int(0.99 * (len(times) - 1))],
                     core.rejects.overflow))
    period_us = args.ts * 1e6
    print(f"EcuCore.step with {args.flood} junk frames a period, {m} periods")
    for label, med, p99, over in rows:
        print(f"  {label:34s} median {med:8.1f} us  p99 {p99:8.1f} us  "
              f"({100 * med / period_us:.1f} % of the period; overflow counted {over})")


if __name__ == "__main__":
    raise SystemExit(main())
