"""Time the report's PNG plots of one bench run, now and at another revision.

Reads a run folder written by ``drive-emulator bench`` (its ``trace.parquet``
and the events of its ``report.json``), and times
``emulator.report.write_report`` with plots minus without them: the cost of
the plots alone, as the bench pays it after the run. With ``--against REV`` the
same is timed for ``emulator/report.py`` as it is in git revision ``REV``
(loaded from ``git show``), and both are printed side by side with their
ratio. Make the folder with
``drive-emulator bench --scenario paper-test2 --rerun off``.

Usage: python benchmarks/bench_plots.py RUN_DIR [--against REV] [--repeat N]
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import pyarrow.parquet as pq

REPO = Path(__file__).resolve().parents[1]


@dataclass
class Ev:
    t: float
    kind: str
    text: str


def _module_at(rev: str, tmp: Path):
    """emulator/report.py of git revision *rev*, imported under another name."""
    src = subprocess.run(["git", "-C", str(REPO), "show", f"{rev}:emulator/report.py"],
                         check=True, capture_output=True, text=True).stdout
    path = tmp / "report_at_rev.py"
    path.write_text(src, encoding="utf-8")
    spec = importlib.util.spec_from_file_location("report_at_rev", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


def plot_seconds(mod, trace, events, meta, out: Path, repeat: int) -> float:
    """Best-of-*repeat* wall time of the plots alone (with minus without), s."""
    best = float("inf")
    for i in range(repeat):
        t0 = time.perf_counter()
        mod.write_report(out / f"with{i}", trace, events, meta, plots=True)
        t1 = time.perf_counter()
        mod.write_report(out / f"without{i}", trace, events, meta, plots=False)
        t2 = time.perf_counter()
        best = min(best, (t1 - t0) - (t2 - t1))
    return best


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("--against", metavar="REV", help="git revision to compare with (e.g. HEAD~3)")
    ap.add_argument("--repeat", type=int, default=3, help="timings per variant (best is kept)")
    opts = ap.parse_args()
    report = json.loads((opts.run_dir / "report.json").read_text(encoding="utf-8"))
    trace = pq.read_table(opts.run_dir / "trace.parquet")
    events = [Ev(e["t_s"], e["kind"], e["text"]) for e in report["events"]]
    meta = {"scenario": report["run"]["scenario"], "preset": report["run"]["preset"]}
    sys.path.insert(0, str(REPO))
    from emulator import report as current

    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        rows = [("working tree", plot_seconds(current, trace, events, meta, tmp / "now", opts.repeat))]
        if opts.against:
            old = _module_at(opts.against, tmp)
            rows.append((opts.against, plot_seconds(old, trace, events, meta, tmp / "old", opts.repeat)))
    print(f"plots of {trace.num_rows} trace rows, best of {opts.repeat}:")
    for name, sec in rows:
        print(f"  {name:<14} {sec:7.3f} s")
    if len(rows) == 2:
        print(f"  ratio working tree / {opts.against}: {rows[0][1] / rows[1][1]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
