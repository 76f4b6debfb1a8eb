"""Cost of one EcuCore.step per control period, including the dbc checks and packs.

Prints, for the object path (``law="python"``) beside the compiled kernel
(``law="kernel"``, controller/law_kernel.py) in the same run, the median and
the 99th percentile of ``EcuCore.step`` (frame checks, the law, packing) and
of ``EcuCore.step_checked`` (plausibility and the law on checked inputs, what
the columnar replay calls), next to the control period and the 5 % budget
(50 us at 1 ms). The frames fed in are pre-packed (their packing is the
emulator's cost, not the ECU's) and follow a steady run at rated speed and
load, so the numbers are those of RUN. For the kernel it also splits
step_checked into the kernel call alone and the building of the period's
EcuSignals from the kernel's output array.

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

LAWS = ("python", "kernel")


def _stats(times_ns: list[int], skip: int) -> tuple[float, float, float]:
    """Median, p99 and max (us) of *times_ns* after the first *skip* (warm-up)."""
    us = sorted(x / 1000.0 for x in times_ns[skip:])
    return statistics.median(us), us[int(0.99 * (len(us) - 1))], us[-1]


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
    from dbc.jit import jit_time

    wc = load_contract()
    preset = load_preset(args.preset)
    tx_enc = wc.transmitter("EncoderFeedback")
    tx_cur = wc.transmitter("PhaseCurrents")
    tx_set = wc.transmitter("BenchSetpoint")
    n = args.periods
    ts = args.ts
    # Pre-pack the input traffic: rated speed and load, rotating currents;
    # and the same inputs as checked values (what step_checked takes).
    inputs = []
    checked = []
    for k in range(n):
        t = k * ts
        w_e = 331.4 * t
        amp = 12.0 * math.sqrt(2.0 / 3.0)
        enc = {"Position": (k * 198) % 65536, "Speed": 151.8 + 0.77 * (k % 2), "Edges": 198}
        cur = {"Ia": amp * math.cos(w_e), "Ib": amp * math.cos(w_e - 2.094),
               "Ic": amp * math.cos(w_e + 2.094)}
        frames = [tx_enc.pack(enc, timestamp=t), tx_cur.pack(cur, timestamp=t)]
        setpoints = ()
        if k % 10 == 0:
            sp = {"SpeedRef": 151.8, "FluxRef": 1.0, "Enable": 1, "ResetSafeState": 0,
                  "ControllerMode": 0, "FdiEnable": 1}
            frames.append(tx_set.pack(sp, timestamp=t))
            setpoints = ((151.8, 1.0, 1.0, 0.0, 1.0, 0.0),)
        inputs.append((t, frames))
        # the values as the receiver decodes them (quantised to the DBC's scale)
        d_enc = wc.decode(frames[0])
        d_cur = wc.decode(frames[1])
        checked.append((t, (d_enc["Speed"], d_enc["Position"], k % 15, k % 16),
                        (d_cur["Ia"], d_cur["Ib"], d_cur["Ic"], k % 15, k % 16), setpoints, ()))
    clock = time.perf_counter_ns
    skip = n // 10
    # The two laws are timed interleaved, period by period (the order swapped
    # every period), so that a load on the machine falls on both alike.
    cores = {law: EcuCore(preset, wc, ts, law=law) for law in LAWS}
    checked_cores = {law: EcuCore(preset, wc, ts, law=law) for law in LAWS}
    for core in cores.values():
        core.step(-1.0, [])  # the kernel's first call loads it (numba's cache) or compiles it
    times = {law: [] for law in LAWS}
    times_c = {law: [] for law in LAWS}
    for k in range(n):
        t, frames = inputs[k]
        a = checked[k]
        for law in (LAWS if k % 2 else LAWS[::-1]):
            step = cores[law].step
            t0 = clock()
            step(t, frames)
            t1 = clock()
            times[law].append(t1 - t0)
            step_checked = checked_cores[law].step_checked
            t0 = clock()
            step_checked(*a)
            t1 = clock()
            times_c[law].append(t1 - t0)
    rows = {law: (_stats(times[law], skip), _stats(times_c[law], skip), cores[law].state.name,
                  checked_cores[law].state.name) for law in LAWS}
    period_us = ts * 1e6
    print(f"EcuCore ({args.preset}), {n - skip} periods after warm-up; control period "
          f"{period_us:.1f} us (5 % budget {0.05 * period_us:.1f} us)")
    print(f"  {'us':26s} {'python':>9s} {'kernel':>9s} {'ratio':>7s}")
    for i, what in enumerate(("step", "step_checked")):
        for j, stat in enumerate(("median", "p99", "max")):
            old = rows["python"][i][j]
            new = rows["kernel"][i][j]
            print(f"  {what + ' ' + stat:26s} {old:9.2f} {new:9.2f} {old / new:6.2f}x")
    print(f"  final state (step, step_checked): python {rows['python'][2]}, "
          f"{rows['python'][3]}; kernel {rows['kernel'][2]}, {rows['kernel'][3]}")
    _split(preset, wc, ts, checked, skip)
    _flood(args, inputs)
    seconds, compiled, loaded = jit_time()
    print(f"numba: {seconds:.2f} s making kernels ready ({compiled} compiled, {loaded} from cache)")
    return 0


def _split(preset, wc, ts, checked, skip) -> None:
    """step_checked in its parts for both laws, and the kernel's call in its parts (medians, us).

    The parts: the freshness check (``_fresh``), the plausibility checks
    (``_take_feedback``), the law (``_period``: for the kernel, the call,
    of which numba's dispatch is an empty compiled function of the same
    arguments, and EcuSignals from the output array).
    """
    from numba import njit

    from controller import law_kernel
    from controller.core import EcuCore, EcuSignals

    clock = time.perf_counter_ns
    print("  step_checked in parts, median us: _fresh, _take_feedback, _period")
    for law in LAWS:
        core = EcuCore(preset, wc, ts, law=law)
        parts = []
        for t, enc, cur, setpoints, _ in checked:
            t0 = clock()
            e, c = core._fresh(enc, cur)
            t1 = clock()
            e, c = core._take_feedback(e, c)
            t2 = clock()
            reset = False
            for v in setpoints:
                reset |= core._apply_setpoint(*v)
            t3 = clock()
            core._period(t, e, c, reset)
            t4 = clock()
            parts.append((t1 - t0, t2 - t1, t4 - t3))
        meds = [_stats(list(x), skip)[0] for x in zip(*parts)]
        print(f"    {law:8s} {meds[0]:6.2f} {meds[1]:6.2f} {meds[2]:6.2f}")

    core = EcuCore(preset, wc, ts, law="kernel")
    for a in checked[:skip]:
        core.step_checked(*a)
    P, S, out = core._P, core._S, core._out
    kernel = law_kernel.law_period

    @njit
    def empty(P, S, out, t, flags, ia, ib, ic, speed, pos, mode, sref, fref, e2e, k):
        return True

    flags = (law_kernel.F_ENCODER | law_kernel.F_CURRENTS | law_kernel.F_ENABLE
             | law_kernel.F_FDI_ENABLE)
    ia, ib, ic = core.i_abc
    args = (core.speed_meas, core.position, int(core.mode), core.speed_ref, core.flux_ref, 0)
    empty(P, S, out, 0.0, flags, ia, ib, ic, *args, 0)
    make = EcuSignals._make
    t_kernel = []
    t_empty = []
    t_sig = []
    for k, a in enumerate(checked):
        t0 = clock()
        kernel(P, S, out, a[0], flags, ia, ib, ic, *args, k)
        t1 = clock()
        make(out.tolist())
        t2 = clock()
        empty(P, S, out, a[0], flags, ia, ib, ic, *args, k)
        t3 = clock()
        t_kernel.append(t1 - t0)
        t_sig.append(t2 - t1)
        t_empty.append(t3 - t2)
    k_med = _stats(t_kernel, skip)[0]
    e_med = _stats(t_empty, skip)[0]
    s_med = _stats(t_sig, skip)[0]
    print(f"  kernel _period in parts, median us: law_period call {k_med:.2f} (numba's dispatch "
          f"of its 15 arguments {e_med:.2f}), EcuSignals from its output {s_med:.2f}")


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
