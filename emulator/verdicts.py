"""Requirements of a bench run: the KPIs a scenario's ``[[expect]]`` tables can name.

A scenario states what a run must show as ``[[expect]]`` tables (grammar and
outcomes: :mod:`dbc.verdicts`, shared with ``drive-ecu replay --expect``)::

    [[expect]]
    check = "detection_latency <= 0.050"
    comment = "the paper: the FDI detects within 50 ms of the onset"

    [[expect]]
    check = "speed_std_rpm(12, 18) < speed_std_rpm(10, 12)"
    comment = "K2 lowers the speed ripple"

    [[expect]]
    check = 'never state == "SAFE_STATE"'

This module is the bench's side of that contract: :data:`KPIS`, every name a
requirement can use, with its unit and meaning. Plain KPIs are read from
``report.json`` (:func:`emulator.report.compute_kpis`); windowed KPIs
(``name(t0, t1)``) are computed here from the trace columns over
``t0 <= t < t1`` (s), the same columns ``trace.parquet`` holds; ``never``
checks look at the trace columns of :data:`COLUMNS`. Pure: dicts and arrays
in, verdicts out. ``docs/verdicts.md`` lists every KPI with its unit and
meaning (the table is :func:`kpi_doc_table`'s output; a test holds the two
equal).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from dbc.verdicts import (
    ColumnSpec,
    KpiCatalogue,
    catalogue_markdown,
    KpiRef,
    KpiSpec,
    Requirement,
    RequirementError,
    Verdict,
    junit_xml,
    parse_check,
    verdicts_table,
    verdicts_to_json,
)
from dbc.verdicts import evaluate as _evaluate
from dbc.verdicts import parse_expect as _parse_expect

__all__ = [
    "BENCH_KPIS",
    "COLUMNS",
    "KPIS",
    "KpiRef",
    "Requirement",
    "RequirementError",
    "Verdict",
    "evaluate",
    "junit_xml",
    "parse_check",
    "parse_expect",
    "verdicts_table",
    "verdicts_to_json",
]

#: rad/s -> rpm
RAD_S_TO_RPM = 60.0 / (2.0 * np.pi)


def _path(*keys: Any):
    """A reader of one report.json value: ``_path("detection", "false_alarms")``."""

    def read(report: Mapping[str, Any]) -> Any:
        value: Any = report
        for k in keys:
            if value is None:
                return None
            value = value[k]
        return value

    return read


def _count(*keys: Any):
    """A reader of the length of one report.json list (None when the list is)."""
    read = _path(*keys)

    def count(report: Mapping[str, Any]) -> Any:
        value = read(report)
        return None if value is None else len(value)

    return count


def _bus_load(label: str):
    return lambda report: report["bus_load"].get(label)


# ---------------------------------------------------------------- windowed KPIs


def _rows(cols: Mapping[str, np.ndarray], names: Sequence[str], t0: float, t1: float):
    """The columns *names* over t0 <= t < t1, rows with any NaN dropped; None if absent or empty."""
    if "t" not in cols or any(n not in cols for n in names):
        return None
    t = np.asarray(cols["t"], dtype=float)
    w = (t >= t0) & (t < t1)
    xs = [np.asarray(cols[n], dtype=float)[w] for n in names]
    ok = np.ones(int(w.sum()), dtype=bool)
    for x in xs:
        ok &= np.isfinite(x)
    if not ok.any():
        return None
    return [x[ok] for x in xs]


def _speed_error(cols, t0, t1):
    rows = _rows(cols, ("speed_ref", "speed_true"), t0, t1)
    return None if rows is None else (rows[0] - rows[1]) * RAD_S_TO_RPM


def _speed_error_mean(cols, t0, t1):
    e = _speed_error(cols, t0, t1)
    return None if e is None else float(np.mean(e))


def _speed_error_max(cols, t0, t1):
    e = _speed_error(cols, t0, t1)
    return None if e is None else float(np.max(e))


def _speed_error_abs_max(cols, t0, t1):
    e = _speed_error(cols, t0, t1)
    return None if e is None else float(np.max(np.abs(e)))


def _std(column: str, scale: float):
    def std(cols, t0, t1):
        rows = _rows(cols, (column,), t0, t1)
        # a standard deviation needs two samples
        return None if rows is None or len(rows[0]) < 2 else float(np.std(rows[0]) * scale)
    return std


def _mean(column: str, scale: float):
    def mean(cols, t0, t1):
        rows = _rows(cols, (column,), t0, t1)
        return None if rows is None else float(np.mean(rows[0]) * scale)
    return mean


def _max(column: str):
    def top(cols, t0, t1):
        rows = _rows(cols, (column,), t0, t1)
        return None if rows is None else float(np.max(rows[0]))
    return top


def _alarm_edges(cols, t0, t1):
    """Rising edges of the alarm in [t0, t1); an alarm already high at t0 is not a new one."""
    if "t" not in cols or "alarm" not in cols:
        return None
    t = np.asarray(cols["t"], dtype=float)
    a = np.asarray(cols["alarm"], dtype=float)
    w = (t >= t0) & (t < t1) & np.isfinite(a)
    if not w.any():
        return None
    high = a > 0.5
    rising = high & ~np.concatenate(([False], high[:-1]))
    return float(np.count_nonzero(rising & w))


#: every KPI a bench requirement can name
KPIS: tuple[KpiSpec, ...] = (
    # -- detection (report.json "detection")
    KpiSpec("detection_latency", "s", "first alarm at or after the speed-fault onset minus the "
            "onset (detection.detection_delay_s)", _path("detection", "detection_delay_s"),
            missing="no alarm at or after the speed-fault onset (or no fault in the scenario)"),
    KpiSpec("alarm_time", "s", "first alarm at or after the speed-fault onset "
            "(detection.first_alarm_after_fault_s)", _path("detection", "first_alarm_after_fault_s"),
            missing="no alarm at or after the speed-fault onset (or no fault in the scenario)"),
    KpiSpec("fault_onset", "s", "start of the first fault on the speed measurement "
            "(detection.speed_fault_start_s)", _path("detection", "speed_fault_start_s"),
            missing="no fault in the scenario"),
    KpiSpec("false_alarms", "count", "alarm rising edges before the first fault start "
            "(detection.false_alarms)", _path("detection", "false_alarms"),
            missing="the trace has no alarm column"),
    KpiSpec("alarms", "count", "alarm rising edges in the whole run (detection.alarm_times_s)",
            _count("detection", "alarm_times_s"), missing="the trace has no alarm column"),
    # -- switching (report.json "switch")
    KpiSpec("switch_time", "s", "first K1 -> K2 switch (switch.switch_time_s)",
            _path("switch", "switch_time_s"), missing="no K1 -> K2 switch in the run"),
    KpiSpec("switch_delay", "s", "switch time minus the alarm that led to it "
            "(switch.switch_delay_after_alarm_s)", _path("switch", "switch_delay_after_alarm_s"),
            missing="no K1 -> K2 switch after an alarm"),
    KpiSpec("switches", "count", "changes of the active controller (switch.switches)",
            _count("switch", "switches"), missing="the trace has no active_controller column"),
    KpiSpec("switch_torque_step_nm", "N·m", "torque reference step at the switch "
            "(switch.torque_ref_step_nm)", _path("switch", "torque_ref_step_nm"),
            missing="no K1 -> K2 switch in the run"),
    KpiSpec("switch_bump_nm", "N·m", "the ECU's bump signal at the switch (switch.bump_nm)",
            _path("switch", "bump_nm"), missing="no K1 -> K2 switch in the run"),
    # -- the rated-load step (report.json "load_step")
    KpiSpec("load_dip_rpm", "rpm", "largest speed_ref - speed_true after the first load step "
            "after t = 0 (load_step.dip_rpm)", _path("load_step", "dip_rpm"),
            missing="no load step after t = 0"),
    KpiSpec("load_dip_time", "s", "time of that largest error (load_step.dip_time_s)",
            _path("load_step", "dip_time_s"), missing="no load step after t = 0"),
    KpiSpec("load_recovery_time", "s", "time from the load step until the error stays in its "
            "recovery band (load_step.recovery_time_s)", _path("load_step", "recovery_time_s"),
            missing="no load step after t = 0, or the error never settled before the next event"),
    KpiSpec("load_final_error_rpm", "rpm", "settled error at the end of the load-step response "
            "(load_step.final_error_rpm)", _path("load_step", "final_error_rpm"),
            missing="no load step after t = 0"),
    # -- safety, wire, limits, run
    KpiSpec("safe_state_time", "s", "first period in SAFE_STATE (safe_state_t_s)",
            _path("safe_state_t_s"), missing="the ECU never entered SAFE_STATE"),
    KpiSpec("e2e_errors", "count", "frames the ECU rejected, all classes (e2e_errors.total)",
            _path("e2e_errors", "total")),
    KpiSpec("bus_load_500k", "fraction", "drive message set's bus load at 500 kbit/s "
            "(bus_load.500k)", _bus_load("500k"), missing="no bus load in the report"),
    KpiSpec("bus_load_1M", "fraction", "drive message set's bus load at 1 Mbit/s (bus_load.1M)",
            _bus_load("1M"), missing="no bus load in the report"),
    KpiSpec("voltage_limit_fraction", "fraction", "periods with the voltage limit active "
            "(limits.voltage.fraction)", _path("limits", "voltage", "fraction"),
            missing="the trace has no v_limit_active column"),
    KpiSpec("voltage_limit_periods", "count", "periods with the voltage limit active "
            "(limits.voltage.periods)", _path("limits", "voltage", "periods"),
            missing="the trace has no v_limit_active column"),
    KpiSpec("current_limit_fraction", "fraction", "periods with the current limit active "
            "(limits.current.fraction)", _path("limits", "current", "fraction"),
            missing="the trace has no i_limit_active column"),
    KpiSpec("current_limit_periods", "count", "periods with the current limit active "
            "(limits.current.periods)", _path("limits", "current", "periods"),
            missing="the trace has no i_limit_active column"),
    KpiSpec("run_status", "", "\"completed\" or \"incomplete\" (run.status)",
            _path("run", "status"), kind="text", missing="no run status in the report"),
    KpiSpec("periods", "count", "control periods in the trace (run.periods)",
            _path("run", "periods")),
    KpiSpec("real_time_factor", "", "simulated time / wall time (timing.real_time_factor)",
            _path("timing", "real_time_factor"), missing="no wall time in the report"),
    # -- windowed, from the trace columns over t0 <= t < t1
    KpiSpec("speed_error_mean_rpm", "rpm", "mean of speed_ref - speed_true (true speed)",
            _speed_error_mean, windowed=True, missing="no speed rows in the window"),
    KpiSpec("speed_error_max_rpm", "rpm", "largest speed_ref - speed_true (a dip is positive)",
            _speed_error_max, windowed=True, missing="no speed rows in the window"),
    KpiSpec("speed_error_abs_max_rpm", "rpm", "largest |speed_ref - speed_true|",
            _speed_error_abs_max, windowed=True, missing="no speed rows in the window"),
    KpiSpec("speed_std_rpm", "rpm", "standard deviation of speed_true (the ripple)",
            _std("speed_true", RAD_S_TO_RPM), windowed=True,
            missing="fewer than two speed rows in the window"),
    KpiSpec("speed_mean_rpm", "rpm", "mean of speed_true", _mean("speed_true", RAD_S_TO_RPM),
            windowed=True, missing="no speed rows in the window"),
    KpiSpec("speed_meas_std_rpm", "rpm", "standard deviation of speed_meas (what the ECU saw)",
            _std("speed_meas", RAD_S_TO_RPM), windowed=True,
            missing="fewer than two speed_meas rows in the window"),
    KpiSpec("torque_std_nm", "N·m", "standard deviation of torque_true",
            _std("torque_true", 1.0), windowed=True,
            missing="fewer than two torque rows in the window"),
    KpiSpec("torque_ref_std_nm", "N·m", "standard deviation of torque_ref (noise into the "
            "torque command)", _std("torque_ref", 1.0), windowed=True,
            missing="fewer than two torque_ref rows in the window"),
    KpiSpec("residual_level_max", "", "largest residual_level (preset units; compare with the "
            "threshold)", _max("residual_level"), windowed=True,
            missing="no residual_level rows in the window"),
    KpiSpec("alarm_edges", "count", "alarm rising edges in the window (an alarm already on at "
            "t0 is not counted)", _alarm_edges, windowed=True,
            missing="no alarm rows in the window"),
)

#: EcuState of drive.dbc (VAL_TABLE_ EcuState; tests/emulator/test_verdicts.py checks it)
ECU_STATES = {"INIT": 0, "MAGNETISING": 1, "RUN": 2, "SAFE_STATE": 3, "DISABLED": 4}
#: ActiveController of drive.dbc
ACTIVE_CONTROLLERS = {"K1": 1, "K2": 2}
#: FaultCode of drive.dbc
FAULT_CODES = {"NONE": 0, "ENCODER_TIMEOUT": 1, "CURRENT_TIMEOUT": 2, "OVERSPEED": 3,
               "OVERCURRENT": 4, "E2E_PERSISTENT": 5}
#: SwitchReason of drive.dbc
SWITCH_REASONS = {"NONE": 0, "RESIDUAL_BELOW_THRESHOLD": 1, "RESIDUAL_ABOVE_THRESHOLD_HOLDING": 2,
                  "ALARM_HOLD_ELAPSED": 3, "CLEAR_TIME_ELAPSED": 4, "FORCED_BY_BENCH": 5,
                  "SAFE_STATE": 6}

#: trace columns a ``never`` check can look at
COLUMNS: tuple[ColumnSpec, ...] = (
    ColumnSpec("state", "", "the ECU's state (EcuState of drive.dbc)", ECU_STATES),
    ColumnSpec("alarm", "0/1", "the FDI alarm"),
    ColumnSpec("active_controller", "", "the active speed controller (1 = K1, 2 = K2)",
               ACTIVE_CONTROLLERS),
    ColumnSpec("fault_code", "", "the ECU's fault code (FaultCode of drive.dbc)", FAULT_CODES),
    ColumnSpec("switch_reason", "", "why the active controller is what it is "
               "(SwitchReason of drive.dbc)", SWITCH_REASONS),
    ColumnSpec("v_limit_active", "0/1", "the power stage's voltage limit"),
    ColumnSpec("i_limit_active", "0/1", "the power stage's current limit"),
    ColumnSpec("e2e_errors", "count", "the ECU's rejected-frame counter"),
)

#: the bench's catalogue for :mod:`dbc.verdicts`
BENCH_KPIS = KpiCatalogue("bench run", KPIS, COLUMNS)


def parse_expect(tables: Any, file: str,
                 span: tuple[float, float] | None = None) -> tuple[Requirement, ...]:
    """A scenario's ``[[expect]]`` tables against the bench's KPIs.

    Parameters
    ----------
    tables : list of dict
        The ``expect`` array as ``tomllib`` read it.
    file : str
        File name, for the one-line errors.
    span : tuple of float, optional
        ``(-premagnetisation, duration)`` of the scenario, s: windows outside
        it are refused.

    Raises
    ------
    RequirementError
        ``FILE: expect[i].check: problem`` (the scenario loader turns it into
        a ``ScenarioError``).
    """
    return _parse_expect(tables, file, BENCH_KPIS, span)


def evaluate(requirements: Sequence[Requirement], report: Mapping[str, Any],
             cols: Mapping[str, np.ndarray]) -> list[Verdict]:
    """Check *requirements* against one bench run.

    Parameters
    ----------
    requirements : sequence of Requirement
        ``Scenario.expect``.
    report : Mapping
        ``report.json`` as a dict (:func:`emulator.report.compute_kpis`).
    cols : Mapping[str, numpy.ndarray]
        The trace columns (``t`` in s, SI units), as the bench has them
        before ``write_report`` or as ``emulator.trace.read_trace`` reads them.

    Returns
    -------
    list of Verdict
        One per requirement; a missing KPI is a failure.
    """
    return _evaluate(requirements, BENCH_KPIS, report, cols)


def kpi_doc_table() -> str:
    """:data:`KPIS` and :data:`COLUMNS` as markdown tables (for docs/verdicts.md)."""
    return catalogue_markdown(BENCH_KPIS)
