"""Realtime timing of the plant's loop with each realtime option, side by side.

The plant node runs ``run_realtime`` on the wall clock in this process's main
thread against the ECU's realtime loop (``controller.node.run_realtime``) in a
second thread, over python-can's ``virtual`` bus: the only realtime pair that
runs on a host without SocketCAN. Both share the GIL, so the ECU response
includes the plant thread's hold on the interpreter; on a host with vcan0 the
bench's own ``drive-emulator bench --mode realtime --bus socketcan:vcan0``
measures the real thing (docs/live-bench.md, "Realtime timing"). Each
configuration runs the same periods; the table gives p50/p99/p99.9/max of the
period start jitter and of the ECU response (us), the counts, and each p99
as a ratio to the default's.

Usage: python benchmarks/bench_rt_timing.py [--periods N] [--cpu N] [--rt-priority N]
"""

from __future__ import annotations

import argparse
import threading

from controller import node as ecu_node
from controller.core import EcuCore
from controller.preset import load_preset
from dbc import load_contract
from emulator.bench import LockstepVirtualBus
from emulator.node import PlantNode, run_realtime
from dbc.rt_options import RtOptions, RtSetupError, check
from emulator.rt_timing import TimingRecorder, summarise


def run_once(opts: RtOptions, periods: int, channel: str) -> dict:
    from emulator.scenario import load_scenario

    contract = load_contract()
    scenario = load_scenario("short-noise", contract)
    emu = LockstepVirtualBus(channel=channel)
    ecu_bus = LockstepVirtualBus(channel=channel)
    core = EcuCore(load_preset("default"), contract, scenario.control_period)
    stop = ecu_node._Stop()
    ecu = threading.Thread(target=ecu_node.run_realtime,
                           args=(core, ecu_bus, scenario.time_of(0), scenario.control_period,
                                 stop, [], None))
    ecu.start()
    node = PlantNode(scenario, contract)
    rec = TimingRecorder()
    try:
        run_realtime(node, emu, timing=rec, rt=opts,
                     should_stop=lambda: node.k >= min(periods, node.n_periods))
    finally:
        stop.flag = True
        ecu.join(timeout=10)
        emu.shutdown()
        ecu_bus.shutdown()
    return summarise(rec.arrays(), scenario.control_period, options=opts.as_dict())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--periods", type=int, default=1000)
    ap.add_argument("--cpu", type=int, default=0)
    ap.add_argument("--rt-priority", type=int, default=50)
    a = ap.parse_args()
    configs = [("default", RtOptions()), ("busy-wait 200 us", RtOptions(busy_wait_us=200.0)),
               ("gc frozen", RtOptions(gc_freeze=True)), (f"cpu {a.cpu}", RtOptions(cpu=a.cpu)),
               (f"SCHED_FIFO {a.rt_priority}", RtOptions(rt_priority=a.rt_priority)),
               ("all", RtOptions(a.rt_priority, a.cpu, 200.0, True))]
    us = lambda x: "-" if x is None else f"{x * 1e6:8.1f}"  # noqa: E731
    print(f"{'configuration':<20} {'jitter p50/p99/p99.9/max (us)':>38} "
          f"{'response p50/p99/p99.9/max (us)':>38} {'overruns':>8} {'missing':>7} "
          f"{'jit p99 / default':>17} {'resp p99 / default':>18}")
    base = None
    for i, (label, opts) in enumerate(configs):
        try:
            check(opts)
        except RtSetupError as exc:
            print(f"{label:<20} refused: {exc}")  # e.g. SCHED_FIFO without CAP_SYS_NICE
            continue
        s = run_once(opts, a.periods, f"rt-bench-{i}")
        j, r = s["start_jitter_s"], s["response_s"]
        if base is None:
            base = s
        ratio = lambda x, y: "-" if not (x and y) else f"{x / y:.2f}"  # noqa: E731
        print(f"{label:<20} {' '.join(us(j[k]) for k in ('p50', 'p99', 'p99_9', 'max')):>38} "
              f"{' '.join(us(r[k]) for k in ('p50', 'p99', 'p99_9', 'max')):>38} "
              f"{s['overruns']:>8} {s['missing_commands']:>7} "
              f"{ratio(j['p99'], base['start_jitter_s']['p99']):>17} "
              f"{ratio(r['p99'], base['response_s']['p99']):>18}")


if __name__ == "__main__":
    main()
