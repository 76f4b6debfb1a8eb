"""``drive-emulator campaign``: many bench runs over uncertainty x faults, on Dask.

The campaign file (:mod:`emulator.campaign_file`) becomes a list of runs, all
validated before the first one starts. Each run is one task on a
``dask.distributed`` cluster: a :class:`~distributed.LocalCluster` of worker
processes on this machine (``--workers N``), or an existing cluster
(``--scheduler tcp://HOST:8786``). A run is :func:`emulator.campaign_run.run_one`,
the bench in the worker's process; its row comes back as soon as it is done
and is written at once to its own part file (JSON: a parquet file of one row
costs its schema and footer for ~200 columns, 80 to 400 ms a row on a busy
2-core machine against 8 ms), so that Ctrl-C, a killed worker
or a crash of this process keeps every finished run; the parts are compacted
into ``results.parquet`` (also every :data:`COMPACT_EVERY` rows and at the end).
``--resume`` skips the runs whose key is already there. Dask retries the runs
of a worker that died (``retries``); a run that raises is a row with its error.

Outputs in ``--out`` (default ``campaigns/<name>-<time>/``): ``results.parquet``,
``runs/<key>.toml`` (each run's scenario: ``drive-emulator bench --scenario
runs/<key>.toml --preset P`` reproduces the row), ``campaign.json``,
``campaign.md`` and PNGs (:mod:`emulator.campaign_report`), ``--junit FILE``.

Exit status: 0 every run completed and passed its requirements, 1 a run
failed (error, incomplete run or a failed requirement), 2 bad input (nothing
ran), 130 interrupted (what finished is kept).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

__all__ = ["add_arguments", "main", "run_campaign", "CampaignResult", "read_results",
           "start_client", "write_run_files", "reproduce_command"]

#: parts written before they are merged into results.parquet
COMPACT_EVERY = 200
#: Dask retries of a run whose worker died (a run that raises is not retried: it is a row)
RETRIES = 3
PARTS = "results.parts"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("campaign", help="campaign name (emulator/campaigns/) or TOML file")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=2,
                       help="worker processes of the local Dask cluster (default 2)")
    where.add_argument("--scheduler", help="address of an existing Dask scheduler "
                       "(tcp://HOST:8786); its workers need this package and requirements.lock")
    parser.add_argument("--out", help="output folder (default campaigns/<name>-<time>/)")
    parser.add_argument("--resume", action="store_true",
                        help="skip the runs already in --out's results.parquet")
    parser.add_argument("--keep", choices=("none", "traces", "logs", "failed"), default="none",
                        help="per-run files kept under runs/<key>/ (default none)")
    parser.add_argument("--junit", help="write a JUnit XML file (one case per run and requirement)")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")


@dataclass(frozen=True)
class CampaignResult:
    """What a campaign ended with."""

    total: int
    ran: int
    skipped: int
    failed: int
    interrupted: bool
    out: Path
    wall_s: float


def main(args: argparse.Namespace) -> int:
    from emulator.campaign_file import CampaignError, load_campaign

    err = sys.stderr
    if args.scheduler is None and args.workers < 1:
        print(f"drive-emulator campaign: --workers: expected >= 1, not {args.workers}", file=err)
        return 2
    try:
        campaign = load_campaign(args.campaign)
    except CampaignError as exc:
        print(f"drive-emulator campaign: {exc}", file=err)
        return 2
    stamp = time.strftime("%Y%m%d-%H%M%S")
    out = Path(args.out) if args.out else Path("campaigns") / f"{campaign.name}-{stamp}"
    if out.exists() and any(out.iterdir()) and not args.resume:
        if (out / "results.parquet").exists() or (out / PARTS).exists():
            print(f"drive-emulator campaign: {out}/ already has results; give --resume to "
                  "continue it or another --out", file=err)
            return 2
    try:
        client = start_client(args.workers, args.scheduler)
    except OSError as exc:
        print(f"drive-emulator campaign: --scheduler {args.scheduler}: cannot connect: {exc}",
              file=err)
        return 2
    try:
        result = run_campaign(campaign, out, client, resume=args.resume, keep=args.keep,
                              progress=None if args.quiet else err)
    finally:
        _close(client)
    from emulator.campaign_report import write_outputs, write_junit

    table = read_results(out)
    summary = write_outputs(campaign, table, out)
    if args.junit:
        write_junit(campaign, table, Path(args.junit))
    print(summary, file=sys.stdout)
    print(f"campaign: {result.ran} runs in {result.wall_s:.0f} s"
          f"{f', {result.skipped} already done' if result.skipped else ''}; "
          f"{result.failed} failed; wrote {out}/ (results.parquet, campaign.md, campaign.json)",
          file=err)
    if result.interrupted:
        print("campaign: interrupted; what finished is in results.parquet (--resume continues)",
              file=err)
        return 130
    failed = _failed_count(table)
    return 1 if failed else 0


def start_client(workers: int, scheduler: str | None) -> Any:
    """A Dask client: on an existing scheduler, or on a new local cluster of *workers* processes.

    The local cluster listens on 127.0.0.1 only and has no dashboard, so a
    campaign sends nothing off this machine.
    """
    from distributed import Client, LocalCluster

    if scheduler:
        client = Client(scheduler, timeout="10s")
    else:
        import dask

        # The statistical profiler samples the task thread's stack every 10 ms
        # and the event loop ticks every 20 ms: both take the GIL from a
        # CPU-bound run. Measured (benchmarks/bench_campaign.py), the worker's
        # runs were 30-50 % slower than the same runs alone with them on.
        # The worker's memory monitor (every 100 ms) and system monitor (every
        # 500 ms, psutil) wake its event loop, which takes the GIL from the run
        # in the task thread each time; once a second and every 5 s are
        # enough for a campaign (a run uses ~200 MB and no dashboard reads them).
        # Measured effect not separable from the shared machine's load: a run
        # took 160 ms longer in the worker than in-process with these, 90 and
        # 263 ms in two passes without them.
        with dask.config.set({"distributed.worker.profile.enabled": False,
                              "distributed.admin.tick.interval": "1s",
                              "distributed.worker.memory.monitor-interval": "1s",
                              "distributed.admin.system-monitor.interval": "5s"}):
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   host="127.0.0.1", dashboard_address=None,
                                   worker_dashboard_address=None, silence_logs=logging.CRITICAL)
        client = Client(cluster)
    from distributed.diagnostics.plugin import WorkerPlugin

    class WarmUp(WorkerPlugin):
        """Compile numba and import the bench once per worker (also for restarted ones)."""

        def setup(self, worker):  # noqa: D401 - Dask's hook
            import gc

            from emulator.campaign_run import warm_up

            warm_up()
            # A worker holds ~160k objects of its own (tornado, distributed);
            # each full collection during a run walks them all. Frozen, the
            # collector only sees the run's objects, as in a bench process.
            gc.collect()
            gc.freeze()

    client.register_plugin(WarmUp(), name="campaign-warm-up")
    return client


def _close(client: Any) -> None:
    cluster = getattr(client, "cluster", None)
    client.close()
    if cluster is not None:
        cluster.close()


def run_campaign(campaign: Any, out: Path, client: Any, *, resume: bool = False,
                 keep: str = "none", progress: Any = None,
                 on_row: Callable[[dict], None] | None = None,
                 run: Callable | None = None) -> CampaignResult:
    """Run every run of *campaign* not yet in *out* on *client*; rows land as they finish.

    Parameters
    ----------
    on_row
        Called with each finished row, after it is on disk (tests interrupt here).
    run
        The task function (default :func:`emulator.campaign_run.run_one`).
    """
    from distributed import as_completed

    from emulator.campaign_run import run_one

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    done = _done_keys(out) if resume else set()
    if not resume:
        _clear_results(out)
    todo = [r for r in campaign.runs if r.key not in done]
    total = len(campaign.runs)
    t0 = time.perf_counter()
    fn = run or run_one
    futures = [client.submit(fn, spec, keep, key=f"run-{spec.key}", pure=False,
                             retries=RETRIES) for spec in todo]
    # the workers start on the runs while this process writes their files
    write_run_files(campaign, out)
    (out / "campaign.json").write_text(json.dumps(_spec(campaign), indent=2) + "\n")
    ticker = _Progress(total, len(done), len(todo), progress)
    failed = 0
    interrupted = False
    parts = out / PARTS
    parts.mkdir(exist_ok=True)
    pending = list(futures)
    try:
        for future in as_completed(futures):
            try:
                row = future.result()
            except Exception as exc:  # the task itself could not run (e.g. retries exhausted)
                spec = todo[futures.index(future)]
                row = {"key": spec.key, "index": spec.index, "preset": spec.preset,
                       "status": "error", "passed": False,
                       "error": f"{type(exc).__name__}: {exc}".splitlines()[0][:500]}
            _write_part(parts, row, out)
            pending.remove(future)
            if not row.get("passed"):
                failed += 1
            ticker.step(row)
            if on_row is not None:
                on_row(row)
            if len(_part_files(parts)) >= COMPACT_EVERY:
                compact(out)
    except KeyboardInterrupt:
        interrupted = True
        client.cancel(pending)
    finally:
        compact(out)
    ticker.close()
    return CampaignResult(total, len(todo) - len(pending), len(done), failed, interrupted, out,
                          time.perf_counter() - t0)


def write_run_files(campaign: Any, out: Path) -> None:
    """``runs/<key>.toml`` (and ``runs/<key>.preset.toml`` when an axis changed the preset)."""
    import tomli_w

    runs = out / "runs"
    runs.mkdir(parents=True, exist_ok=True)
    for spec in campaign.runs:
        path = runs / f"{spec.key}.toml"
        if not path.exists():
            header = (f"# campaign {campaign.name}, run {spec.index}: "
                      + ", ".join(f"{p} = {json.dumps(v)}" for p, v in spec.axes.items()) + "\n")
            path.write_text(header + tomli_w.dumps(spec.scenario), encoding="utf-8")
        if spec.preset_changed:
            (runs / f"{spec.key}.preset.toml").write_text(spec.preset_toml, encoding="utf-8")


def reproduce_command(campaign: Any, row: dict, out: Path | None = None) -> str:
    """The one command that gives this row alone."""
    key = row["key"]
    spec = next((r for r in campaign.runs if r.key == key), None)
    runs = Path(out) / "runs" if out is not None else Path("runs")
    preset = (str(runs / f"{key}.preset.toml") if spec is not None and spec.preset_changed
              else row["preset"])
    return f"drive-emulator bench --scenario {runs / f'{key}.toml'} --preset {preset} --rerun off"


def read_results(out: Path) -> Any:
    """Every row on disk (results.parquet plus parts not yet merged) as a pyarrow Table."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    tables = []
    main_file = Path(out) / "results.parquet"
    if main_file.exists():
        tables.append(pq.read_table(main_file))
    parts = Path(out) / PARTS
    # parquet parts: folders of an earlier version, which --resume still reads
    for p in sorted(parts.glob("*.parquet")) if parts.exists() else ():
        try:
            tables.append(pq.read_table(p))
        except (OSError, pa.ArrowInvalid):
            continue  # a part cut off by a kill while it was written: that run is redone
    rows = []
    for p in sorted(parts.glob("*.json")) if parts.exists() else ():
        try:
            rows.append(json.loads(p.read_text()))
        except (OSError, ValueError):
            continue  # as above (a part is written whole or not at all, but be safe)
    if rows:
        # every column of every row (Table.from_pylist takes the first row's keys only)
        names = list(dict.fromkeys(k for r in rows for k in r))
        tables.append(pa.table({k: pa.array([r.get(k) for r in rows]) for k in names}))
    if not tables:
        return pa.table({"key": pa.array([], pa.string())})
    table = pa.concat_tables(tables, promote_options="permissive")
    # a run retried after a resume may appear twice: keep its last row
    keys = table.column("key").to_pylist()
    last = {k: i for i, k in enumerate(keys)}
    if len(last) != len(keys):
        table = table.take(sorted(last.values()))
    return table


def compact(out: Path) -> None:
    """Merge the part files into results.parquet (atomically replaced), then remove them."""
    import pyarrow.parquet as pq

    parts_dir = Path(out) / PARTS
    parts = _part_files(parts_dir)
    if not parts:
        return
    table = read_results(out)
    tmp = Path(out) / "results.parquet.tmp"
    pq.write_table(table, tmp)
    os.replace(tmp, Path(out) / "results.parquet")
    for p in parts:
        p.unlink(missing_ok=True)


def _part_files(parts: Path) -> list[Path]:
    if not parts.exists():
        return []
    return sorted(list(parts.glob("*.parquet")) + list(parts.glob("*.json")))


def _write_part(parts: Path, row: dict, out: Path) -> None:
    files = row.pop("files", None)
    if files:
        folder = out / "runs" / row["key"]
        folder.mkdir(parents=True, exist_ok=True)
        for name, data in files.items():
            (folder / name).write_bytes(data)
    tmp = parts / f".{row['key']}.tmp"
    # NaN and infinities as JSON's extensions (json reads them back), numpy scalars as numbers
    tmp.write_text(json.dumps(_plain(row), default=_json_scalar))
    os.replace(tmp, parts / f"{row['key']}.json")  # a part is whole or absent


def _json_scalar(v: Any) -> Any:
    item = getattr(v, "item", None)
    if item is None:
        raise TypeError(f"a row cell of type {type(v).__name__} cannot be stored")
    return item()


def _plain(row: dict) -> dict:
    """Cells parquet takes: ints of KPI columns as floats, so a column has one type."""
    out = {}
    for k, v in row.items():
        if k.startswith(("kpi.", "fdi.", "fault.size", "measured.")) and isinstance(v, int) \
                and not isinstance(v, bool):
            v = float(v)
        out[k] = v
    return out


def _done_keys(out: Path) -> set[str]:
    table = read_results(out)
    return set(table.column("key").to_pylist()) if table.num_rows else set()


def _clear_results(out: Path) -> None:
    (Path(out) / "results.parquet").unlink(missing_ok=True)
    parts = Path(out) / PARTS
    if parts.exists():
        for p in parts.iterdir():
            p.unlink()


def _failed_count(table: Any) -> int:
    if not table.num_rows or "passed" not in table.column_names:
        return 0
    return sum(1 for p in table.column("passed").to_pylist() if not p)


def _spec(campaign: Any) -> dict:
    from emulator.campaign_file import project_version

    return {
        "campaign": campaign.name, "description": campaign.description,
        "scenario": Path(campaign.scenario).name, "presets": list(campaign.presets),
        "grid": {p: list(v) for p, v in campaign.grid},
        "sample": {p: {"dist": d.dist, "params": [d.a, d.b]} for p, d in campaign.sample},
        "samples": campaign.samples, "sampler": campaign.sampler, "seed": campaign.seed,
        "runs": len(campaign.runs), "version": project_version(),
    }


class _Progress:
    """Progress lines on stderr: runs done/total, failures, runs per minute, ETA."""

    def __init__(self, total: int, skipped: int, todo: int, stream: Any,
                 every_s: float = 2.0) -> None:
        self.total, self.skipped, self.todo = total, skipped, todo
        self.stream = stream
        self.every = every_s
        self.t0 = time.perf_counter()
        self.last = 0.0
        self.done = 0
        self.failed = 0
        self.sim_s = 0.0
        self.run_s = 0.0
        if stream is not None:
            print(f"campaign: {total} runs, {skipped} already done, {todo} to run", file=stream,
                  flush=True)

    def step(self, row: dict) -> None:
        self.done += 1
        self.failed += 0 if row.get("passed") else 1
        self.sim_s += float(row.get("kpi.timing.sim_time_s") or 0.0)
        self.run_s += float(row.get("run_wall_s") or 0.0)
        now = time.perf_counter()
        if self.stream is not None and (now - self.last >= self.every or self.done == self.todo):
            self.last = now
            self.line(now)

    def line(self, now: float) -> None:
        wall = now - self.t0
        rate = self.done / wall * 60.0 if wall > 0 else 0.0
        left = self.todo - self.done
        eta = left / (rate / 60.0) if rate > 0 else float("inf")
        rtf = self.sim_s / self.run_s if self.run_s > 0 else 0.0
        print(f"campaign: {self.skipped + self.done}/{self.total} runs, {self.failed} failed, "
              f"{rate:.1f} runs/min, ETA {_duration(eta)} (each run at {rtf:.1f}x real time)",
              file=self.stream, flush=True)

    def close(self) -> None:
        pass


def _duration(s: float) -> str:
    if s == float("inf"):
        return "?"
    m, sec = divmod(int(round(s)), 60)
    return f"{m}m{sec:02d}s" if m else f"{sec}s"
