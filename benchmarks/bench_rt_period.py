"""Which control period a machine holds: the two-process realtime bench at several Ts.

For each control period the bench runs short-noise (its fault and
requirements removed, ``--seconds`` long) as two processes in realtime over a
real bus (default ``socketcan:vcan0``): the plant node here, the ECU as its
``drive-ecu run`` child. The table gives, per Ts, the share of overrun
periods, the period start jitter and the ECU response (p50/p99, us) from each
run's ``report.json`` (``timing.realtime``), and whether the run was
realtime-valid (at most 1 % overruns).

The reference, measured in the same run on the same bus: the lockstep bench
at 1 ms, whose wall time per period is what one period of both processes and
the bus costs here when nobody waits for the clock. A Ts well above it can be
held; a Ts near or below it cannot.

Usage: python benchmarks/bench_rt_period.py [--bus socketcan:vcan0] [--periods-ms 1,2,5,10]
       [--seconds 3] [--out DIR]
In this project's QEMU guest: bash tools/run-with-vcan.sh .venv/bin/python benchmarks/bench_rt_period.py
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def scenario_text(period_s: float, seconds: float) -> str:
    text = (REPO / "emulator" / "scenarios" / "short-noise.toml").read_text(encoding="utf-8")
    text = text[: text.index("[[faults]]")]
    return (text.replace("duration = 3.5", f"duration = {seconds:g}")
            .replace("control_period = 1e-3", f"control_period = {period_s:g}"))


def run_bench(bus: str, mode: str, scenario: Path, out: Path) -> dict:
    proc = subprocess.run(
        [sys.executable, "-m", "emulator", "bench", "--scenario", str(scenario), "--bus", bus,
         "--mode", mode, "--rerun", "off", "--out", str(out), "--startup-timeout", "900", "--quiet"],
        capture_output=True, text=True, timeout=3600)
    report = out / "report.json"
    if not report.exists():
        raise SystemExit(f"bench_rt_period: the {mode} run at {scenario.name} wrote no report:\n"
                         f"{proc.stderr[-2000:]}")
    return json.loads(report.read_text())


def us(x) -> str:
    return "-" if x is None else f"{x * 1e6:.0f}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bus", default="socketcan:vcan0")
    ap.add_argument("--periods-ms", default="1,2,5,10")
    ap.add_argument("--seconds", type=float, default=3.0, help="scenario duration per run, s")
    ap.add_argument("--out", type=Path, default=None, help="keep the runs here (default: a temp folder)")
    args = ap.parse_args()
    periods = [float(p) * 1e-3 for p in args.periods_ms.split(",")]
    work = args.out or Path(tempfile.mkdtemp(prefix="rt-period-"))
    work.mkdir(parents=True, exist_ok=True)

    ref_scenario = work / "lockstep-1ms.toml"
    ref_scenario.write_text(scenario_text(1e-3, args.seconds), encoding="utf-8")
    ref = run_bench(args.bus, "lockstep", ref_scenario, work / "lockstep-1ms")
    ref_per_period = ref["timing"]["wall_time_s"] / max(ref["run"]["periods"], 1)
    print(f"reference: lockstep at 1 ms over {args.bus}: {ref_per_period * 1e6:.0f} us of wall time "
          f"a period (both processes and the bus, nobody waiting for the clock)")
    print()
    print("| Ts (ms) | periods | overruns | jitter p50 / p99 (us) | response p50 / p99 (us) "
          "| realtime-valid | Ts / lockstep period cost |")
    print("|---|---|---|---|---|---|---|")
    for ts in periods:
        scenario = work / f"rt-{ts * 1e3:g}ms.toml"
        scenario.write_text(scenario_text(ts, args.seconds), encoding="utf-8")
        rt = run_bench(args.bus, "realtime", scenario, work / scenario.stem)["timing"]["realtime"]
        if rt is None:
            print(f"| {ts * 1e3:g} | - | no realtime timing recorded | | | | |")
            continue
        j, r = rt["start_jitter_s"], rt["response_s"]
        print(f"| {ts * 1e3:g} | {rt['periods']} | {100 * rt['overrun_fraction']:.1f} % "
              f"| {us(j['p50'])} / {us(j['p99'])} | {us(r['p50'])} / {us(r['p99'])} "
              f"| {'yes' if rt['realtime_valid'] else 'no'} | {ts / ref_per_period:.2f} |")
    print(f"\nruns kept in {work}" if args.out else "")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
