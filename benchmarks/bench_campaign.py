"""Campaign engine throughput: runs per minute on 1 and 2 Dask workers against the bench alone.

The same runs (the first N of a campaign) three ways:

1. the reference: :func:`emulator.campaign_run.run_one` called directly, one
   after the other, in this process (warmed up first);
2. ``run_campaign`` on a LocalCluster of 1 worker process;
3. the same on 2 worker processes.

Printed: runs per minute of each, the scaling efficiency from 1 to 2 workers
(rate_2 / (2 rate_1)) and the engine's per-run overhead (1 worker against the
reference: scheduling, pickling, writing the row's part file, compaction).
Cluster start and worker warm-up are outside the timed part. The machine's
load average is printed too: on a shared machine the 2-worker figure is
bounded by the cores other processes leave free.

    python benchmarks/bench_campaign.py [--campaign paper-robustness] [--runs 16]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--campaign", default="paper-robustness")
    ap.add_argument("--runs", type=int, default=16, help="runs of the campaign to time")
    args = ap.parse_args()

    from emulator.campaign import _close, run_campaign, start_client
    from emulator.campaign_file import load_campaign
    from emulator.campaign_run import run_one, warm_up
    import dataclasses

    full = load_campaign(args.campaign)
    # every preset in turn, so that the subset has the campaign's mix of runs
    picked = full.runs[:: max(1, len(full.runs) // args.runs)][: args.runs]
    camp = dataclasses.replace(full, runs=tuple(picked))
    n = len(camp.runs)
    print(f"bench_campaign: {n} runs of {full.name} "
          f"({sum(1 for _ in picked)} picked evenly from {len(full.runs)}), "
          f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f} at start")

    warm_up()
    t0 = time.perf_counter()
    for spec in camp.runs:
        row = run_one(spec)
        if row["status"] == "error":
            print(f"bench_campaign: reference run failed: {row['error']}", file=sys.stderr)
            return 1
    direct = time.perf_counter() - t0

    results = {}
    for workers in (1, 2):
        client = start_client(workers, None)
        client.wait_for_workers(workers)
        try:
            with tempfile.TemporaryDirectory(prefix="bench-campaign-") as tmp:
                res = run_campaign(camp, Path(tmp), client)
                results[workers] = res.wall_s
        finally:
            _close(client)

    def rate(seconds: float) -> float:
        return n / seconds * 60.0

    print(f"{'how':38s} {'wall (s)':>9s} {'runs/min':>9s} {'s/run':>7s}")
    print(f"{'bench alone, this process (reference)':38s} {direct:9.1f} {rate(direct):9.1f} "
          f"{direct / n:7.2f}")
    for w, s in results.items():
        print(f"{f'campaign, {w} worker process(es)':38s} {s:9.1f} {rate(s):9.1f} {s / n:7.2f}")
    eff = rate(results[2]) / (2 * rate(results[1]))
    overhead = (results[1] - direct) / direct
    print(f"scaling efficiency 1 -> 2 workers: {100 * eff:.0f} % (aim >= 85 %)")
    print(f"engine overhead per run, 1 worker vs the bench alone: {100 * overhead:+.1f} % "
          f"({(results[1] - direct) / n * 1e3:+.0f} ms a run; aim < 5 %)")
    print(f"load average at the end: {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    return 0


if __name__ == "__main__":
    sys.exit(main())
