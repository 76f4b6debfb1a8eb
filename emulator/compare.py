"""``drive-emulator compare RUN_DIR RUN_DIR ...``: bench runs over each other.

Reads each run folder's ``report.json`` and ``trace.parquet`` (as
``drive-emulator bench`` writes them), prints the runs' KPIs side by side
(one column per run, one row per KPI any of them has: load dip and recovery,
detection latency, false alarms, switch, bump, E2E errors, speed and torque
std per phase), and writes into ``--out DIR`` (default: the current folder,
created if missing):

* ``compare.png``: speed, torque and speed error (ref - true) of every run
  over the scenario time ``t`` (t = 0 is every scenario's start, so the runs
  line up), the runs' events labelled above;
* ``compare.md``: the KPI table and the plot.

An existing ``compare.png`` or ``compare.md`` in ``--out`` is not replaced
unless ``--force`` is given (the default folder is the current one, where a
second comparison would otherwise overwrite the first without a word).

Exit status: 0 written; 2 bad input, with one line on stderr and nothing
written: fewer than two folders, a folder that is not a run folder (no
``report.json`` or ``trace.parquet``), an unreadable one, an existing output
without ``--force``.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from emulator.report import RAD_S_TO_RPM, _events, event_marks, trace_columns

#: exit status of bad input (as ``drive-emulator bench``)
EXIT_BAD_INPUT = 2
#: trace columns the comparison reads (the rest of the trace is not loaded)
COLUMNS = ("t", "speed_ref", "speed_true", "torque_true", "torque_ref")


class RunFolderError(Exception):
    """A folder that cannot be compared; the message is the one line shown."""


@dataclass(frozen=True)
class Run:
    """One bench run folder, read.

    Attributes
    ----------
    path : Path
    name : str
        Label of its column and curves.
    report : dict
        Its ``report.json``.
    cols : dict[str, numpy.ndarray]
        Its trace columns (SI units) among :data:`COLUMNS`.
    """

    path: Path
    name: str
    report: dict
    cols: dict


def load_run(path: Path, name: str | None = None) -> Run:
    """Read a run folder.

    Raises
    ------
    RunFolderError
        No folder, no ``report.json`` or ``trace.parquet`` in it, or one of
        them unreadable or not a bench run's.
    """
    import pyarrow.parquet as pq

    if not path.is_dir():
        raise RunFolderError(f"{path}: no such folder")
    rj, tp = path / "report.json", path / "trace.parquet"
    missing = [p.name for p in (rj, tp) if not p.is_file()]
    if missing:
        raise RunFolderError(f"{path}: not a run folder (no {' and no '.join(missing)})")
    try:
        report = json.loads(rj.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise RunFolderError(f"{rj}: unreadable: {exc}") from None
    if not isinstance(report, dict) or not isinstance(report.get("run"), dict):
        raise RunFolderError(f"{rj}: not a bench report (no 'run' section)")
    try:
        names = pq.read_schema(tp).names
        table = pq.read_table(tp, columns=[c for c in COLUMNS if c in names])
        cols = trace_columns(table)
    except (OSError, ValueError) as exc:  # pyarrow's errors are both
        raise RunFolderError(f"{tp}: unreadable: {exc}") from None
    return Run(path, name or path.name, report, cols)


# --------------------------------------------------------------------------- KPIs


def _get(*keys: str) -> Callable[[dict], Any]:
    def get(r: dict) -> Any:
        for k in keys:
            if not isinstance(r, dict):
                return None
            r = r.get(k)
        return r
    return get


#: (KPI, unit, value of a report, digits shown; None: as is)
KPIS: tuple[tuple[str, str, Callable[[dict], Any], int | None], ...] = (
    ("scenario", "", _get("run", "scenario"), None),
    ("preset", "", _get("run", "preset"), None),
    ("status", "", _get("run", "status"), None),
    ("load-step dip", "rpm", _get("load_step", "dip_rpm"), 1),
    ("load-step recovery", "s", _get("load_step", "recovery_time_s"), 3),
    ("false alarms", "", _get("detection", "false_alarms"), None),
    ("detection latency", "s", _get("detection", "detection_delay_s"), 3),
    ("switch K1->K2", "s", _get("switch", "switch_time_s"), 3),
    ("bump at switch", "N·m", _get("switch", "bump_nm"), 3),
    ("safe state at", "s", _get("safe_state_t_s"), 3),
    ("E2E errors", "", _get("e2e_errors", "total"), None),
    ("real-time factor", "x", _get("timing", "real_time_factor"), 2),
)


@dataclass(frozen=True)
class KpiRow:
    """One row of the comparison: a KPI's value in each run (None: not in its report)."""

    name: str
    unit: str
    values: tuple
    digits: int | None


def _phase_key(p: dict) -> str:
    return f"{p['start_s']:.2f}-{p['end_s']:.2f} s {p['starts_with']}"


def kpi_rows(reports: Sequence[dict]) -> list[KpiRow]:
    """The KPIs of several ``report.json`` side by side.

    Parameters
    ----------
    reports : Sequence[dict]
        One ``report.json`` per run.

    Returns
    -------
    list[KpiRow]
        The rows of :data:`KPIS` that at least one report has, then the
        speed std (rpm) and torque std (N·m) of each phase (phases matched
        by their span and the event that starts them), in the order they
        first appear.
    """
    rows = []
    for name, unit, get, digits in KPIS:
        values = tuple(get(r) for r in reports)
        if any(v is not None for v in values):
            rows.append(KpiRow(name, unit, values, digits))
    keys: list[str] = []
    phases = []
    for r in reports:
        by_key = {_phase_key(p): p for p in r.get("phases") or []}
        phases.append(by_key)
        keys += [k for k in by_key if k not in keys]
    for field, label, unit, digits in (("speed_std_rpm", "speed std", "rpm", 2),
                                       ("torque_std_nm", "torque std", "N·m", 3)):
        for k in keys:
            values = tuple((ph.get(k) or {}).get(field) for ph in phases)
            if any(v is not None for v in values):
                rows.append(KpiRow(f"{label} {k}", unit, values, digits))
    return rows


def format_value(v: Any, digits: int | None) -> str:
    """A table cell: '-' for a missing value, *digits* decimals for a number."""
    if v is None:
        return "-"
    if digits is not None and isinstance(v, (int, float)) and not isinstance(v, bool):
        return f"{v:.{digits}f}"
    return str(v)


def _cells(rows: Sequence[KpiRow]) -> list[tuple[str, list[str]]]:
    return [(f"{r.name} ({r.unit})" if r.unit else r.name,
             [format_value(v, r.digits) for v in r.values]) for r in rows]


def kpi_table(names: Sequence[str], rows: Sequence[KpiRow]) -> str:
    """Plain-text table: one column per run, ``-`` where a run has no value."""
    cells = _cells(rows)
    w0 = max([len("KPI")] + [len(c[0]) for c in cells])
    ws = [max([len(n)] + [len(c[1][j]) for c in cells]) for j, n in enumerate(names)]
    lines = ["  ".join([f"{'KPI':<{w0}}"] + [f"{n:>{w}}" for n, w in zip(names, ws)])]
    for label, vals in cells:
        lines.append("  ".join([f"{label:<{w0}}"] + [f"{v:>{w}}" for v, w in zip(vals, ws)]))
    return "\n".join(lines)


def kpi_markdown(names: Sequence[str], rows: Sequence[KpiRow]) -> str:
    """The same table in markdown."""
    esc = [n.replace("|", "\\|") for n in names]
    md = ["| KPI | " + " | ".join(esc) + " |", "|---|" + "---|" * len(names)]
    md += [f"| {label} | " + " | ".join(vals) + " |" for label, vals in _cells(rows)]
    return "\n".join(md)


# --------------------------------------------------------------------------- plot


def compare_figure(runs: Sequence[Run]):
    """Speed, torque and speed error of the runs over the scenario time.

    Returns
    -------
    emulator.plots.EventFigure
    """
    from emulator.plots import envelope, event_figure, legend_outside

    t0 = min(float(r.cols["t"][0]) for r in runs if len(r.cols["t"]))
    t1 = max(float(r.cols["t"][-1]) for r in runs if len(r.cols["t"]))
    marks, seen = [], set()
    for r in runs:
        evs = [(e["t_s"], e["kind"], e["text"]) for e in r.report.get("events") or []]
        for m in event_marks(_events([_Ev(*e) for e in evs])):
            if (round(m.t, 6), m.label) not in seen:
                seen.add((round(m.t, 6), m.label))
                marks.append(m)
    ef = event_figure("Runs compared", (t0, t1), marks, [2.2, 1.8, 1.6])
    ax_w, ax_tq, ax_e = ef.panels
    bins = ef.panel_width_px
    colors = [f"C{k % 10}" for k in range(len(runs))]
    ref0 = None
    for r, color in zip(runs, colors):
        c = r.cols
        t = c["t"]
        label = r.name if len(r.name) <= 24 else r.name[:23] + "…"
        ax_w.plot(*envelope(t, c["speed_true"] * RAD_S_TO_RPM, bins), color=color, linewidth=0.8,
                  label=label, zorder=3)
        # one reference line when the runs share it, each run's own otherwise
        same = ref0 is not None and len(ref0[0]) == len(t) and np.array_equal(ref0[1], c["speed_ref"])
        if ref0 is None or not same:
            ax_w.plot(*envelope(t, c["speed_ref"] * RAD_S_TO_RPM, bins), linestyle="--",
                      linewidth=1.1, zorder=4, color="black" if ref0 is None else color,
                      label="ref" if ref0 is None else f"ref {label}")
            if ref0 is None:
                ref0 = (t, c["speed_ref"])
        if "torque_true" in c:
            ax_tq.plot(*envelope(t, c["torque_true"], bins), color=color, linewidth=0.8,
                       label=label, zorder=3)
        err = (c["speed_ref"] - c["speed_true"]) * RAD_S_TO_RPM
        ax_e.plot(*envelope(t, err, bins), color=color, linewidth=0.8, label=label, zorder=3)
    ax_e.axhline(0.0, color="black", linewidth=0.6, zorder=2)
    ax_w.set_ylabel("speed (rpm)")
    ax_tq.set_ylabel("torque (N·m)")
    ax_e.set_ylabel("ref - true (rpm)")
    # the error's range after the run-up (which is the whole speed)
    later = [m.t for m in marks if m.t > 0.0]
    if later:
        vals = []
        for r in runs:
            sel = r.cols["t"] >= later[0]
            e = (r.cols["speed_ref"][sel] - r.cols["speed_true"][sel]) * RAD_S_TO_RPM
            vals.append(e[np.isfinite(e)])
        vals = np.concatenate(vals) if vals else np.array([])
        if len(vals):
            lo, hi = float(vals.min()), float(vals.max())
            span = max(hi - lo, 1e-9)
            ax_e.set_ylim(lo - 0.08 * span, hi + 0.08 * span)
    for ax in ef.panels:
        legend_outside(ax)
    return ef


@dataclass(frozen=True)
class _Ev:
    t: float
    kind: str
    text: str


# --------------------------------------------------------------------------- CLI


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("runs", nargs="+", metavar="RUN_DIR", type=Path,
                        help="run folders written by drive-emulator bench (two or more)")
    parser.add_argument("--out", type=Path, default=Path("."), metavar="DIR",
                        help="where compare.png and compare.md go (default: the current folder)")
    parser.add_argument("--force", action="store_true",
                        help="replace an existing compare.png / compare.md in --out")


def _names(paths: Sequence[Path]) -> list[str]:
    """Folder names, or the paths as given where two runs share a name."""
    names = [p.name or str(p) for p in paths]
    return [str(p) if names.count(n) > 1 else n for p, n in zip(paths, names)]


def main(args: argparse.Namespace, stdout=None, stderr=None) -> int:
    out_f = stdout or sys.stdout
    err = stderr or sys.stderr

    def refuse(msg: str) -> int:
        print(f"compare: {msg}", file=err)
        return EXIT_BAD_INPUT

    if len(args.runs) < 2:
        return refuse("give two or more run folders")
    runs = []
    for path, name in zip(args.runs, _names(args.runs)):
        try:
            runs.append(load_run(path, name))
        except RunFolderError as exc:
            return refuse(str(exc))
    out: Path = args.out
    if out.exists() and not out.is_dir():
        return refuse(f"--out {out}: is a file, not a folder")
    png, md = out / "compare.png", out / "compare.md"
    existing = [p for p in (png, md) if p.exists()]
    if existing and not args.force:
        return refuse(f"{existing[0]} exists (--force replaces it)")
    names = [r.name for r in runs]
    rows = kpi_rows([r.report for r in runs])
    table = kpi_table(names, rows)
    try:
        out.mkdir(parents=True, exist_ok=True)
        compare_figure(runs).fig.savefig(png)
        md.write_text("\n".join([
            "# Runs compared", "",
            "| run | folder |", "|---|---|",
            *[f"| {r.name} | {r.path} |" for r in runs], "",
            kpi_markdown(names, rows), "",
            "Speed, torque and speed error over the scenario time (t = 0: the scenario start).", "",
            f"![compare]({png.name})", "",
        ]), encoding="utf-8")
    except OSError as exc:
        return refuse(f"--out {out}: {exc}")
    print(table, file=out_f)
    print(f"compare: wrote {png} and {md}", file=err)
    return 0
