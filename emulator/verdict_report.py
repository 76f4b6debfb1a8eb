"""The verdicts of a bench run on disk and on the console: verdicts.json, report.md, JUnit XML.

The file edge of :mod:`emulator.verdicts` (which stays pure): the bench calls
:func:`write_verdicts` once, after ``write_report``.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, TextIO

import numpy as np

__all__ = ["write_verdicts", "verdicts_markdown"]


def verdicts_markdown(verdicts: Sequence[Any]) -> str:
    """The verdicts as a markdown section (appended to report.md)."""
    md = ["", "## Requirements", ""]
    if not verdicts:
        md += ["The scenario states none (`[[expect]]` tables).", ""]
        return "\n".join(md)
    failed = sum(not v.passed for v in verdicts)
    md += [f"{len(verdicts) - failed} passed, {failed} failed of {len(verdicts)} "
           "(`verdicts.json`).", "",
           "| # | verdict | requirement | measured | why | comment |", "|---|---|---|---|---|---|"]
    for i, v in enumerate(verdicts):
        measured = "-" if v.measured is None else f"{v.measured:.6g}" if isinstance(
            v.measured, float) else str(v.measured)
        if v.measured is not None and v.unit:
            measured += f" {v.unit}"
        cells = (str(i), "PASS" if v.passed else "**FAIL**", f"`{v.requirement.expr}`", measured,
                 v.reason, v.requirement.comment)
        md.append("| " + " | ".join(c.replace("|", "\\|").replace("\n", " ") for c in cells) + " |")
    md.append("")
    return "\n".join(md)


def write_verdicts(out_dir: str | Path, requirements: Sequence[Any], report: Mapping[str, Any],
                   cols: Mapping[str, np.ndarray], junit: str | Path | None, suite_name: str,
                   stream: TextIO) -> bool:
    """Evaluate, print the table, write ``verdicts.json`` (and *junit*), add them to report.md.

    Parameters
    ----------
    out_dir : str or Path
        The run folder (holds report.md).
    requirements : sequence of Requirement
        ``Scenario.expect``.
    report : Mapping
        report.json as a dict.
    cols : Mapping[str, numpy.ndarray]
        The run's trace columns.
    junit : str or Path or None
        Where to write the JUnit XML, if anywhere.
    suite_name : str
        The JUnit test suite's name (the scenario's).
    stream : TextIO
        Where the table goes (stdout).

    Returns
    -------
    bool
        True when every requirement passed (also when there are none).
    """
    from emulator.verdicts import evaluate, junit_xml, verdicts_table, verdicts_to_json

    out = Path(out_dir)
    verdicts = evaluate(requirements, report, cols)
    if verdicts:
        print("", file=stream)
        print(verdicts_table(verdicts), file=stream)
    (out / "verdicts.json").write_text(
        json.dumps(verdicts_to_json(verdicts), indent=2, allow_nan=False) + "\n", encoding="utf-8")
    md = out / "report.md"
    if md.exists():
        with md.open("a", encoding="utf-8") as f:
            f.write(verdicts_markdown(verdicts))
    if junit:
        path = Path(junit)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(junit_xml(verdicts, suite_name), encoding="utf-8")
        except OSError as exc:
            # after the run: the verdicts are in verdicts.json, the CI's file is not
            print(f"bench: cannot write --junit {path}: {exc.strerror}", file=sys.stderr)
            return False
    return all(v.passed for v in verdicts)
