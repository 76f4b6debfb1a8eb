"""Real-time factor of the paper's Test 2 on the embedded default bus, with and without Rerun.

Runs ``drive-emulator bench --scenario paper-test2`` (18 s simulated plus 0.3 s
pre-magnetisation, lockstep, both nodes in this process on the virtual bus)
twice in one process, once with ``--rerun off`` and once saving ``run.rrd``,
and prints both real-time factors (simulated time / wall time of the run loop,
as the bench itself measures it; the report and plots written afterwards are
not in it) and the Rerun overhead. Targets: at least 10x without Rerun (aim
30x); Rerun costing less than 50 % extra wall time.

Usage: python benchmarks/bench_bench.py [--repeat N]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

from emulator import bench


def run_once(rerun: str, out: Path) -> dict:
    parser = argparse.ArgumentParser()
    bench.add_arguments(parser)
    args = parser.parse_args(["--scenario", "paper-test2", "--preset", "default",
                              "--out", str(out), "--rerun", rerun, "--quiet"])
    status = bench.main(args)
    if status != 0:
        raise SystemExit(f"bench run failed with status {status}")
    return json.loads((out / "report.json").read_text())["timing"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=2, help="runs per variant (best is kept)")
    opts = ap.parse_args()
    best: dict[str, dict] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(opts.repeat):
            # interleaved, so that a change in machine load hits both variants
            for label, sink in (("rerun off", "off"), ("rerun save", "save")):
                timing = run_once(sink, Path(tmp) / f"{label.replace(' ', '-')}-{i}")
                if label not in best or timing["wall_time_s"] < best[label]["wall_time_s"]:
                    best[label] = timing
    sys.stdout.flush()
    print("\npaper-test2, lockstep, virtual bus, both nodes in one process")
    print(f"{'variant':<12} {'simulated':>10} {'wall':>8} {'real-time factor':>17}")
    for label, timing in best.items():
        print(f"{label:<12} {timing['sim_time_s']:>9.2f}s {timing['wall_time_s']:>7.2f}s "
              f"{timing['real_time_factor']:>16.1f}x")
    off, on = best["rerun off"]["wall_time_s"], best["rerun save"]["wall_time_s"]
    print(f"Rerun saving to a file costs {100 * (on - off) / off:+.0f} % wall time")
    return 0


if __name__ == "__main__":
    sys.exit(main())
