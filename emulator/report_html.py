"""``report.html``: the bench run's report as one self-contained page.

Built from the same data as ``report.md`` (the KPI dict of
:func:`emulator.report.compute_kpis`, i.e. ``report.json``, and
``verdicts.json``), with every PNG plot inline as a base64 ``data:`` URI and
the commands that reproduce the run. Nothing is fetched: no external CSS,
JavaScript, fonts or images, so the page opens offline, from a mail
attachment or a CI artefact. Every text from the run goes through
:func:`html.escape`.

:func:`report_html` is pure (data in, string out); :func:`write_report_html`
is the file edge the bench calls.
"""

from __future__ import annotations

import base64
import html
import json
import shlex
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

__all__ = ["EXIT_MEANINGS", "flat_kpis", "report_html", "write_report_html", "reproduce_command"]

#: what ``drive-emulator bench``'s exit status means (emulator.bench.EXIT_CODES)
EXIT_MEANINGS = {
    0: "completed, every requirement passed",
    1: "incomplete (stopped early) or a requirement failed",
    2: "bad input",
    3: "invalid: foreign or out-of-period frames on the drive's identifiers",
    4: "incomplete: the ECU process exited during the run",
    5: "incomplete: the run ended before period 0",
    6: "completed, but an output was lost",
    130: "interrupted (Ctrl-C)",
}

#: the page may load nothing but its own inline style and data: images; a
#: browser refuses (and logs to its console) anything else
CSP = "default-src 'none'; img-src data:; style-src 'unsafe-inline'"

# Inline and small: the page must not fetch anything.
_CSS = """
body{font-family:sans-serif;margin:1.5em;max-width:1200px;color:#222}
table{border-collapse:collapse;margin:.5em 0 1.2em}
th,td{border:1px solid #bbb;padding:.2em .5em;text-align:left;vertical-align:top}
th{background:#eee}
tr.pass td.verdict{background:#d4f4d4;color:#064}
tr.fail td.verdict{background:#f8d0d0;color:#900;font-weight:bold}
.status-completed{color:#064}.status-invalid,.status-incomplete{color:#900}
pre{background:#f4f4f4;padding:.6em;overflow-x:auto}
img{max-width:100%;border:1px solid #ddd;margin:.3em 0}
figure{margin:0 0 1em}
"""


def _e(x: Any) -> str:
    return html.escape("-" if x is None else str(x))


def _td(cell: Any) -> str:
    """A cell: a value, or (value, CSS class) for one to be styled."""
    if isinstance(cell, tuple):
        return f'<td class="{cell[1]}">{_e(cell[0])}</td>'
    return f"<td>{_e(cell)}</td>"


def _table(header: Sequence[str], rows: Sequence[Sequence[Any]], cls: str,
           row_classes: Sequence[str] | None = None) -> str:
    out = [f'<table class="{cls}">', "<thead><tr>"
           + "".join(f"<th>{_e(h)}</th>" for h in header) + "</tr></thead>", "<tbody>"]
    for i, row in enumerate(rows):
        rc = f' class="{row_classes[i]}"' if row_classes else ""
        out.append(f"<tr{rc}>" + "".join(_td(c) for c in row) + "</tr>")
    out.append("</tbody></table>")
    return "\n".join(out)


def flat_kpis(kpis: Mapping[str, Any], prefix: str = "") -> list[tuple[str, str]]:
    """Every scalar of ``report.json`` as (dotted key, JSON text), lists of scalars joined.

    The JSON text of a number is exactly what ``report.json`` holds, so the
    page's table can be checked against the file value for value.
    ``events`` are left out (they have their own table).
    """
    rows: list[tuple[str, str]] = []
    for key, value in kpis.items():
        name = f"{prefix}{key}"
        if not prefix and key == "events":
            continue
        if isinstance(value, Mapping):
            rows += flat_kpis(value, f"{name}.")
        elif isinstance(value, list) and any(isinstance(v, (Mapping, list)) for v in value):
            for i, v in enumerate(value):
                if isinstance(v, Mapping):
                    rows += flat_kpis(v, f"{name}[{i}].")
                else:
                    rows.append((f"{name}[{i}]", json.dumps(v)))
        else:
            rows.append((name, json.dumps(value)))
    return rows


def reproduce_command(scenario: str, preset: str, bus: str | None, mode: str,
                      extra: Sequence[str] = ()) -> str:
    """The ``drive-emulator bench`` command line of a run (shell-quoted).

    *bus* None leaves ``--bus`` out (the bench then picks vcan0 or its
    in-process virtual bus, as the run did).
    """
    cmd = ["drive-emulator", "bench", "--scenario", scenario, "--preset", preset]
    if bus is not None:
        cmd += ["--bus", bus]
    cmd += ["--mode", mode, *extra]
    return shlex.join(cmd)


def report_html(kpis: Mapping[str, Any], verdicts: Mapping[str, Any] | None,
                plots: Sequence[tuple[str, bytes]], commands: Sequence[str],
                exit_code: int | None = None) -> str:
    """The report page.

    Parameters
    ----------
    kpis : Mapping
        ``report.json`` (:func:`emulator.report.compute_kpis`).
    verdicts : Mapping or None
        ``verdicts.json`` (:func:`dbc.verdicts.verdicts_to_json`); None: not evaluated.
    plots : sequence of (str, bytes)
        (name, PNG bytes) of each plot, in report order.
    commands : sequence of str
        Shell commands that reproduce the run, in order.
    exit_code : int, optional
        The bench's exit status, shown with its meaning.

    Returns
    -------
    str
        A complete HTML5 document.
    """
    from emulator.report import _fmt, _summary_rows

    run = kpis.get("run", {})
    title = f"Bench run report: {run.get('scenario') or 'unnamed scenario'}"
    status = str(run.get("status") or "-")
    body = [f"<h1>{_e(title)}</h1>"]
    head_rows = [("scenario", run.get("scenario")), ("preset", run.get("preset")),
                 ("bus", run.get("bus")), ("mode", run.get("mode"))]
    body.append('<table class="header"><tbody>'
                + "".join(f"<tr><th>{_e(a)}</th><td>{_e(b)}</td></tr>" for a, b in head_rows)
                + f'<tr><th>status</th><td class="status-{_e(status)}">{_e(status)}'
                + (f": {_e(run['error'])}" if run.get("error") else "") + "</td></tr>"
                + ("" if exit_code is None else
                   f"<tr><th>exit status</th><td>{exit_code}: "
                   f"{_e(EXIT_MEANINGS.get(exit_code, 'unknown'))}</td></tr>")
                + "</tbody></table>")

    body.append("<h2>Summary</h2>")
    body.append(_table(("KPI", "value"), _summary_rows(kpis), "kpi"))

    body.append("<h2>Requirements</h2>")
    vs = (verdicts or {}).get("verdicts") or []
    if verdicts is None:
        body.append("<p>Not evaluated.</p>")
    elif not vs:
        body.append("<p>The scenario states none (<code>[[expect]]</code> tables).</p>")
    else:
        body.append(f"<p>{verdicts['total'] - verdicts['failed']} passed, {verdicts['failed']} "
                    f"failed of {verdicts['total']} (<code>verdicts.json</code>).</p>")
        rows, classes = [], []
        for i, v in enumerate(vs):
            m = v["measured"]
            # as report.md writes it
            measured = "-" if m is None else f"{m:.6g}" if isinstance(m, float) else str(m)
            if m is not None and v.get("unit"):
                measured += f" {v['unit']}"
            rows.append((i, ("PASS" if v["passed"] else "FAIL", "verdict"), v["requirement"]["check"],
                         measured, v["reason"], v["requirement"].get("comment") or ""))
            classes.append("pass" if v["passed"] else "fail")
        # the verdict cell is the one coloured (CSS tr.pass td.verdict)
        body.append(_table(("#", "verdict", "requirement", "measured", "why", "comment"), rows,
                           "verdicts", classes))

    body.append("<h2>Events</h2>")
    body.append(_table(("t (s)", "kind", "text"),
                       [(f"{ev['t_s']:.3f}", ev["kind"], ev["text"])
                        for ev in kpis.get("events", [])], "events"))

    body.append("<h2>Ripple per phase</h2>")
    body.append(_table(("phase (s)", "starts with", "std speed_true (rpm)",
                        "std torque_true (N·m)", "mean error (rpm)"),
                       [(f"{p['start_s']:.3f}-{p['end_s']:.3f}", p["starts_with"],
                         _fmt(p["speed_std_rpm"], "", 2), _fmt(p["torque_std_nm"]),
                         _fmt(p["speed_error_mean_rpm"], "", 2))
                        for p in kpis.get("phases", [])], "phases"))

    body.append("<h2>Plots</h2>")
    for name, png in plots:
        data = base64.b64encode(png).decode("ascii")
        body.append(f'<figure><img alt="{_e(name)}" src="data:image/png;base64,{data}">'
                    f"<figcaption>{_e(name)}</figcaption></figure>")
    if not plots:
        body.append("<p>No plots drawn.</p>")

    body.append("<h2>Reproduce</h2>")
    body.append("<pre>" + "\n".join(_e(c) for c in commands) + "</pre>")

    body.append("<h2>Every KPI (report.json)</h2>")
    body.append("<details><summary>all values, as report.json holds them</summary>")
    body.append(_table(("key", "value"), flat_kpis(kpis), "kpi-all"))
    body.append("</details>")

    return ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
            f'<meta http-equiv="Content-Security-Policy" content="{CSP}">\n'
            f"<title>{_e(title)}</title>\n<style>{_CSS}</style>\n</head>\n<body>\n"
            + "\n".join(body) + "\n</body>\n</html>\n")


def write_report_html(out_dir: str | Path, commands: Sequence[str],
                      exit_code: int | None = None) -> Path:
    """Write ``report.html`` from the run folder's report.json, verdicts.json and PNGs.

    The PNGs are taken in the order ``report.md`` links them.

    Returns
    -------
    Path
        The written file.
    """
    out = Path(out_dir)
    kpis = json.loads((out / "report.json").read_text(encoding="utf-8"))
    vpath = out / "verdicts.json"
    verdicts = json.loads(vpath.read_text(encoding="utf-8")) if vpath.is_file() else None
    plots = [(p.stem, p.read_bytes()) for p in _plot_order(out)]
    path = out / "report.html"
    path.write_text(report_html(kpis, verdicts, plots, commands, exit_code), encoding="utf-8")
    return path


def _plot_order(out: Path) -> list[Path]:
    """The PNGs this run wrote: those report.md links, in its order, then report.json's timing figure.

    Not every PNG of the folder: ``--out`` may name a folder an earlier run
    wrote into, and its plots (a realtime run's timing.png under a later
    lockstep run) are not this run's.
    """
    import re

    md = out / "report.md"
    linked = re.findall(r"!\[[^\]]*\]\(([^)]+\.png)\)", md.read_text(encoding="utf-8")) \
        if md.is_file() else []
    try:
        timing = (json.loads((out / "report.json").read_text(encoding="utf-8")).get("timing") or {})
        figure = (timing.get("realtime") or {}).get("figure")
    except (OSError, ValueError, AttributeError):
        figure = None
    if figure and figure not in linked:
        linked.append(figure)
    order = []
    for name in linked:
        p = out / name
        if p.is_file() and p not in order:
            order.append(p)
    return order
