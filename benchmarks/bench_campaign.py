"""Campaign engine throughput: runs per minute on 1 and 2 Dask workers against the bench alone.

The same runs (the first N of a campaign) three ways:

1. the reference: :func:`emulator.campaign_run.run_one` called directly, one
   after the other, in this process (warmed up first);
2. ``run_campaign`` on a LocalCluster of 1 worker process;
3. the same on 2 worker processes.

Printed: runs per minute of each, the scaling efficiency from 1 to 2 workers
(rate_2 / (2 rate_1)) and the engine's per-run overhead (1 worker against the
reference: scheduling, pickling, writing the row's part file, compaction),
split into the part inside the runs (the same run_one slower in a worker
process: its event loop, heartbeats, the other worker on the same cores) and
the part outside them (wall minus the runs' own times: dispatch, rows, files).
Then the cost of writing one row's part file as JSON (what the engine does) and
as a one-row parquet file (what it did before), on a row of this benchmark.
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

    from emulator.campaign import read_results

    warm_up()
    t0 = time.perf_counter()
    inside_ref = 0.0
    for spec in camp.runs:
        row = run_one(spec)
        inside_ref += row["run_wall_s"]
        if row["status"] == "error":
            print(f"bench_campaign: reference run failed: {row['error']}", file=sys.stderr)
            return 1
    direct = time.perf_counter() - t0

    results, inside = {}, {}
    for workers in (1, 2):
        client = start_client(workers, None)
        client.wait_for_workers(workers)
        try:
            with tempfile.TemporaryDirectory(prefix="bench-campaign-") as tmp:
                res = run_campaign(camp, Path(tmp), client)
                results[workers] = res.wall_s
                inside[workers] = sum(read_results(Path(tmp)).column("run_wall_s").to_pylist())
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
    print(f"  inside the runs (run_one in the worker vs in this process): "
          f"{(inside[1] - inside_ref) / n * 1e3:+.0f} ms a run; outside them (dispatch, rows, "
          f"files: wall - the runs' own times): {(results[1] - inside[1]) / n * 1e3:+.0f} ms a run")
    print(f"  the engine's own share, within one pass (immune to a load that changes between "
          f"passes): outside the runs / the runs' own times = "
          f"{100 * (results[1] - inside[1]) / inside[1]:.1f} % with 1 worker, "
          f"{100 * (results[2] - inside[2] / 2) / (inside[2] / 2):.1f} % with 2")
    print(f"  2 workers: the runs' own times {inside[2] / n:.2f} s a run against "
          f"{inside[1] / n:.2f} s with 1 (the second worker's share of the cores)")
    json_ms, parquet_ms = _part_costs(row)
    print(f"one row's part file: JSON {json_ms:.1f} ms, one-row parquet {parquet_ms:.1f} ms "
          f"({len(row)} columns)")
    print(f"load average at the end: {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    return 0


def _part_costs(row: dict, repeat: int = 10) -> tuple[float, float]:
    """ms to write one row as the engine's JSON part, and as a one-row parquet file."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from emulator.campaign import _plain, _write_part

    with tempfile.TemporaryDirectory(prefix="bench-campaign-parts-") as tmp:
        folder = Path(tmp)
        t0 = time.perf_counter()
        for i in range(repeat):
            _write_part(folder, dict(row, key=f"j{i}"), folder)
        t1 = time.perf_counter()
        for i in range(repeat):
            pq.write_table(pa.Table.from_pylist([_plain(dict(row, key=f"p{i}"))]),
                           folder / f"p{i}.parquet")
        t2 = time.perf_counter()
    return (t1 - t0) / repeat * 1e3, (t2 - t1) / repeat * 1e3


if __name__ == "__main__":
    sys.exit(main())
