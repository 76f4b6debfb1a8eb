"""``drive-ecu replay --expect FILE``: requirements on what a replay measured.

The same ``[[expect]]`` tables as a scenario's (grammar and outcomes:
:mod:`dbc.verdicts`, the contract both nodes share), against the KPIs a
replay can compute: :data:`REPLAY_KPIS`, read from the replay's result
(``replay.json``). A replay has no plant and keeps no trace, so there are no
windowed KPIs and no ``never`` checks here; those are refused when the file
is read, before the replay runs. The file holds ``[[expect]]`` tables and
optionally a ``description``::

    description = "regression: the fleet log still replays bit for bit"

    [[expect]]
    check = "frames_differing == 0"

    [[expect]]
    check = 'ecu_state == "RUN"'
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from dbc.verdicts import KpiCatalogue, KpiSpec, Requirement, RequirementError, parse_expect

__all__ = ["REPLAY_KPIS", "ExpectFileError", "load_expect"]


class ExpectFileError(ValueError):
    """A requirement file the replay cannot use; one line naming file and table."""


def _messages_sum(*fields: str):
    """Sum of *fields* over the compared messages (None when nothing was compared)."""

    def total(result: Mapping[str, Any]) -> Any:
        cmp_ = result["comparison"]
        if not cmp_["compared"]:
            return None
        return sum(m[f] for m in cmp_["messages"].values() for f in fields)

    return total


def _first_divergence(key: str):
    def read(result: Mapping[str, Any]) -> Any:
        fd = result["comparison"]["first_divergence"]
        return None if fd is None else fd[key]
    return read


def _get(*keys: str):
    def read(result: Mapping[str, Any]) -> Any:
        value: Any = result
        for k in keys:
            value = value[k]
        return value
    return read


#: the KPIs of a replay (keys of replay.json in parentheses)
REPLAY_KPIS = KpiCatalogue("replay", (
    KpiSpec("replay_status", "", '"pass", "fail" or "bad-input" of the comparison (status)',
            _get("status"), kind="text"),
    KpiSpec("frames", "count", "frames read from the log (input.frames)", _get("input", "frames")),
    KpiSpec("skipped_lines", "count", "log lines that could not be read (input.skipped_lines)",
            _get("input", "skipped_lines")),
    KpiSpec("backwards", "count", "timestamps going backwards (input.backwards)",
            _get("input", "backwards")),
    KpiSpec("periods", "count", "control periods the ECU core stepped (run.periods)",
            _get("run", "periods")),
    KpiSpec("empty_steps", "count", "steps over silences of the log (run.empty_steps)",
            _get("run", "empty_steps")),
    KpiSpec("unknown_ids", "count", "frames with identifiers the ECU does not know "
            "(run.unknown_ids)", _get("run", "unknown_ids")),
    KpiSpec("not_stepped", "count", "frames after the last SimSync (run.not_stepped)",
            _get("run", "not_stepped")),
    KpiSpec("ecu_rejects", "count", "frames the ECU core rejected, all classes "
            "(run.ecu_rejects)", lambda r: sum(r["run"]["ecu_rejects"].values())),
    KpiSpec("ecu_state", "", "the ECU's state at the end (run.ecu_state: INIT, MAGNETISING, "
            "RUN, SAFE_STATE, DISABLED)", _get("run", "ecu_state"), kind="text"),
    KpiSpec("ecu_fault", "", "the ECU's fault code at the end (run.ecu_fault)",
            _get("run", "ecu_fault"), kind="text"),
    KpiSpec("simulated_time", "s", "traffic replayed (run.simulated_time)",
            _get("run", "simulated_time")),
    KpiSpec("real_time_factor", "", "simulated / wall time (run.real_time_factor)",
            _get("run", "real_time_factor"), missing="no wall time measured"),
    KpiSpec("frames_recorded", "count", "recorded ECU frames compared, all messages "
            "(comparison.messages.*.recorded)", _messages_sum("recorded"),
            missing="the log holds no frames of this ECU: nothing compared"),
    KpiSpec("frames_replayed", "count", "frames the replayed ECU sent, all messages "
            "(comparison.messages.*.replayed)", _messages_sum("replayed"),
            missing="the log holds no frames of this ECU: nothing compared"),
    KpiSpec("frames_differing", "count", "paired frames out of tolerance "
            "(comparison.messages.*.out_of_tolerance)", _messages_sum("out_of_tolerance"),
            missing="the log holds no frames of this ECU: nothing compared"),
    KpiSpec("frames_unpaired", "count", "recorded or replayed frames without a partner "
            "(comparison.messages.*.unmatched_recorded + unmatched_replayed)",
            _messages_sum("unmatched_recorded", "unmatched_replayed"),
            missing="the log holds no frames of this ECU: nothing compared"),
    KpiSpec("first_divergence_time", "s", "scenario time of the first divergence "
            "(comparison.first_divergence.t)", _first_divergence("t"),
            missing="no divergence (or nothing compared)"),
))

_KEYS = ("description", "expect")


def load_expect(path: str | Path) -> tuple[Requirement, ...]:
    """Read a requirement file for the replay.

    Raises
    ------
    ExpectFileError
        Missing or unreadable file, bad TOML, an unknown key, or a requirement
        :mod:`dbc.verdicts` refuses (unknown KPI, operator, ...); one line.
    """
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ExpectFileError(f"{p.name}: no such requirement file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ExpectFileError(f"{p.name}: cannot read: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ExpectFileError(f"{p.name}: TOML syntax: {exc}") from None
    for key in data:
        if key not in _KEYS:
            raise ExpectFileError(f"{p.name}: {key}: unknown key (allowed: {', '.join(_KEYS)})")
    if "expect" not in data:
        raise ExpectFileError(f"{p.name}: no [[expect]] tables")
    try:
        return parse_expect(data["expect"], p.name, REPLAY_KPIS)
    except RequirementError as exc:
        raise ExpectFileError(str(exc)) from None
