"""``drive-ecu replay`` over a corpus: several logs or a folder, one Dask task per log.

Regression testing of ECU logic against a fleet's recorded traffic: every log
is replayed exactly as ``drive-ecu replay LOG`` replays it alone (the same
:func:`controller.replay.run_replay`, the same options), each as one task of a
``dask.distributed`` cluster (a local cluster of worker processes,
``--workers N``, or ``--scheduler tcp://HOST:8786``). The result is one
summary table and one exit status: 0 every log replays the same, 1 any log
differs, 2 any log could not be replayed (bad input), which wins over 1.

With ``--out DIR`` each log's outputs go to ``DIR/<log name>/`` and the
corpus summary to ``DIR/corpus.json``.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path
from typing import Any

__all__ = ["LOG_SUFFIXES", "expand_logs", "replay_one", "replay_corpus", "corpus_main"]

#: log formats a folder is searched for (python-can's readers; ``.gz`` of each too)
LOG_SUFFIXES = (".log", ".asc", ".blf", ".trc", ".csv", ".db", ".mf4")


def expand_logs(items: list[str]) -> list[Path]:
    """Files and folders -> the log files, folders searched (not recursively), sorted.

    Raises
    ------
    FileNotFoundError
        An item is neither a file nor a folder, or a folder has no log.
    """
    logs: list[Path] = []
    for item in items:
        p = Path(item)
        if p.is_dir():
            found = sorted(q for q in p.iterdir() if q.is_file() and _is_log(q))
            if not found:
                raise FileNotFoundError(f"{p}: no CAN logs in this folder "
                                        f"({', '.join(LOG_SUFFIXES)}, or .gz of them)")
            logs.extend(found)
        elif p.is_file():
            logs.append(p)
        else:
            raise FileNotFoundError(f"{p}: no such log file or folder")
    return logs


def _is_log(p: Path) -> bool:
    name = p.name.lower()
    if name.endswith(".gz"):
        name = name[:-3]
    return name.endswith(LOG_SUFFIXES)


def replay_one(args: argparse.Namespace, log: str, out: str | None) -> dict[str, Any]:
    """Replay one log as ``drive-ecu replay`` would alone; a summary dict (never raises)."""
    from controller.replay import ReplayInputError, _check, _requirements, run_replay

    # progress=False: a worker's own bar would be drawn over the other workers'
    # on the same terminal; the corpus shows the logs done instead
    one = argparse.Namespace(**{**vars(args), "log": log, "out": out, "json": None,
                                "progress": False})
    try:
        requirements = _requirements(one)
        result = run_replay(one)
        _check(requirements, result)  # --expect: a failed requirement makes the log's status 1
    except ReplayInputError as exc:
        return {"log": log, "status": "bad-input", "exit_status": 2, "error": str(exc)}
    except Exception as exc:  # noqa: BLE001 - a crash on one log is that log's row
        return {"log": log, "status": "bad-input", "exit_status": 2,
                "error": f"{type(exc).__name__}: {exc}"}
    if out:
        from controller.replay import _finite

        Path(out).mkdir(parents=True, exist_ok=True)
        (Path(out) / "replay.json").write_text(
            json.dumps(_finite(result), indent=2, allow_nan=False, default=str) + "\n")
    cmp_ = result.get("comparison", {})
    return {"log": log, "status": result["status"], "exit_status": result["exit_status"],
            "periods": result.get("run", {}).get("periods"),
            "first_divergence": cmp_.get("first_divergence"),
            "differing": sorted(n for n, m in cmp_.get("messages", {}).items() if not m["ok"]),
            "requirements_passed": (result["verdicts"]["passed"] if "verdicts" in result
                                    else None),
            "error": None}


def replay_corpus(args: argparse.Namespace, logs: list[Path], client: Any) -> list[dict]:
    """Every log as one task on *client*; the rows in the order of *logs*."""
    from distributed import as_completed

    out = Path(args.out) if args.out else None
    names = _unique_names(logs)
    futures = {client.submit(replay_one, args, str(log),
                             str(out / name) if out else None, pure=False, retries=2): i
               for i, (log, name) in enumerate(zip(logs, names))}
    from dbc.progress import Progress

    rows: list[dict | None] = [None] * len(logs)
    with Progress("replay corpus", len(logs), "logs") as shown:
        for done, fut in enumerate(as_completed(futures), 1):
            i = futures[fut]
            try:
                rows[i] = fut.result()
            except Exception as exc:  # the task could not run at all (worker lost for good)
                rows[i] = {"log": str(logs[i]), "status": "bad-input", "exit_status": 2,
                           "error": f"{type(exc).__name__}: {exc}"}
            shown(done)
    return [r for r in rows if r is not None]


def corpus_exit_status(rows: list[dict]) -> int:
    """2 if any log could not be replayed, else 1 if any differs, else 0."""
    codes = {r["exit_status"] for r in rows}
    return 2 if 2 in codes else (1 if 1 in codes else 0)


def summary_table(rows: list[dict]) -> list[str]:
    """The corpus summary: one line per log, then the totals."""
    width = max((len(Path(r["log"]).name) for r in rows), default=3)
    lines = [f"{'log':{width}s}  {'result':9s}  {'periods':>8s}  first divergence / error"]
    for r in rows:
        if r["status"] == "bad-input":
            detail = r["error"]
        elif r["status"] == "fail":
            fd = r.get("first_divergence")
            where = (f"t = {fd['t']:.6f} s, {fd['message']}"
                     + (f".{fd['signal']}" if fd.get("signal") else "")
                     if isinstance(fd, dict) else str(fd))
            detail = (f"{where} ({', '.join(r['differing'])} differ)" if r.get("differing")
                      else "a requirement failed")
        else:
            detail = ""
        lines.append(f"{Path(r['log']).name:{width}s}  {r['status']:9s}  "
                     f"{r.get('periods') if r.get('periods') is not None else '-':>8}  {detail}")
    n = {s: sum(1 for r in rows if r["status"] == s) for s in ("pass", "fail", "bad-input")}
    lines.append(f"replay corpus: {len(rows)} logs: {n['pass']} same, {n['fail']} differ, "
                 f"{n['bad-input']} could not run")
    return lines


def corpus_main(args: argparse.Namespace) -> int:
    """``drive-ecu replay LOG LOG ...`` or ``drive-ecu replay FOLDER``."""
    err = sys.stderr
    try:
        logs = expand_logs(args.log)
    except FileNotFoundError as exc:
        print(f"drive-ecu replay: {exc}", file=err)
        return 2
    if args.scheduler is None and args.workers < 1:
        print(f"drive-ecu replay: --workers: expected >= 1, not {args.workers}", file=err)
        return 2
    from distributed import Client, LocalCluster

    try:
        if args.scheduler:
            client = Client(args.scheduler, timeout="10s")
        else:
            # loopback only, no dashboard: nothing leaves this machine
            cluster = LocalCluster(n_workers=min(args.workers, len(logs)), threads_per_worker=1,
                                   processes=True, host="127.0.0.1", dashboard_address=None,
                                   worker_dashboard_address=None, silence_logs=logging.CRITICAL)
            client = Client(cluster)
    except OSError as exc:
        print(f"drive-ecu replay: --scheduler {args.scheduler}: cannot connect: {exc}", file=err)
        return 2
    try:
        rows = replay_corpus(args, logs, client)
    finally:
        cluster = getattr(client, "cluster", None)
        client.close()
        if cluster is not None:
            cluster.close()
    status = corpus_exit_status(rows)
    if args.out:
        Path(args.out).mkdir(parents=True, exist_ok=True)
        (Path(args.out) / "corpus.json").write_text(json.dumps(
            {"exit_status": status, "logs": rows}, indent=2, default=str) + "\n")
    if args.json:
        Path(args.json).write_text(json.dumps({"exit_status": status, "logs": rows}, indent=2,
                                              default=str) + "\n")
    if args.junit:
        _write_junit(rows, Path(args.junit))
    for line in summary_table(rows):
        print(line)
    return status


def _write_junit(rows: list[dict], path: Path) -> None:
    """One test case per log: failure when it differs or fails a requirement, error when bad."""
    import xml.etree.ElementTree as ET

    suite = ET.Element("testsuite", name="replay corpus", tests=str(len(rows)),
                       failures=str(sum(r["exit_status"] == 1 for r in rows)),
                       errors=str(sum(r["exit_status"] == 2 for r in rows)))
    for r in rows:
        case = ET.SubElement(suite, "testcase", classname="replay", name=Path(r["log"]).name)
        if r["exit_status"] == 2:
            ET.SubElement(case, "error", message=str(r["error"]))
        elif r["exit_status"] == 1:
            why = (f"{', '.join(r['differing'])} differ" if r.get("differing")
                   else "a requirement failed")
            ET.SubElement(case, "failure", message=why)
    path.parent.mkdir(parents=True, exist_ok=True)
    ET.ElementTree(suite).write(path, encoding="utf-8", xml_declaration=True)


def _unique_names(logs: list[Path]) -> list[str]:
    """An output folder name per log: its file name, numbered where two logs share one."""
    seen: dict[str, int] = {}
    out = []
    for log in logs:
        name = log.name
        seen[name] = seen.get(name, 0) + 1
        out.append(name if seen[name] == 1 else f"{name}-{seen[name]}")
    return out
