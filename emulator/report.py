"""Run report: KPIs of a bench trace, a JSON/markdown report and its plots.

Everything here is a pure function of three inputs:

* a **trace**: one row per control period (``pyarrow.Table`` or a mapping of
  column name -> 1-D array), SI units: ``t`` (s), ``speed_ref``,
  ``speed_true``, ``speed_meas`` (rad/s), ``torque_ref``, ``torque_true``,
  ``load_torque`` (N·m), ``isd_ref``, ``isq_ref``, ``isd``, ``isq`` (A),
  ``flux_true``, ``flux_est`` (Wb), ``residual``, ``residual_level``,
  ``threshold`` (preset units), ``alarm`` (0/1), ``active_controller``
  (1 | 2), ``state`` (EcuState code of drive.dbc), ``v_limit_active``,
  ``i_limit_active`` (0/1), ``bump`` (N·m). Only ``t``, ``speed_ref`` and
  ``speed_true`` are required; a KPI whose columns are missing is ``None``.
* **events**: scenario events, any objects with attributes ``t`` (s),
  ``kind`` (``"load"``, ``"parameter_change"``, ``"fault_start"``,
  ``"fault_stop"``, ...) and ``text``.
* **meta**: a mapping with the run metadata (``scenario``, ``preset``,
  ``bus``, ``mode``, ``wall_time`` (s), ``sim_time`` (s), ``e2e_errors``
  (class -> count), ``bus_load`` (``{"500k": fraction, "1M": fraction}``),
  ``limit_counters`` (name -> count)); every key is optional.

Detection: the detection delay runs from the speed-fault onset to the first
rising edge of the alarm at or after it. An alarm raised before the onset and
still on at it (a false alarm that has not cleared) is no detection of the
fault: it is reported as ``alarm_on_at_onset_since_s`` ("alarm at fault onset:
already on" in the tables), and the delay waits for the next rising edge.
Limits: a period counts as voltage-limited when any of its inner steps was
(``v_limit_active`` > 0, the fraction of inner steps on the limit);
``inner_step_fraction`` is the share of inner steps.

Speeds are rad/s inside; the KPIs that a person reads (dips, errors,
ripple) are given in rpm, and their key says so (``..._rpm``).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

#: rad/s -> rpm
RAD_S_TO_RPM = 60.0 / (2.0 * math.pi)

#: EcuState code of the safe state (VAL_TABLE_ EcuState in dbc/drive.dbc)
SAFE_STATE_CODE = 3

#: words of a fault_start text that mark a fault on the speed measurement
SPEED_FAULT_WORDS = ("EncoderFeedback", "Speed", "encoder", "speed")

#: event kinds whose speed response is measured as a disturbance step
DISTURBANCE_KINDS = ("load", "parameter_change")


@dataclass(frozen=True)
class KpiSettings:
    """Evaluation windows and bands of the KPIs.

    Parameters
    ----------
    settling_time : float
        Time excluded after each phase boundary (event or switch) before the
        ripple of a phase is measured, s.
    steady_window : float
        Window before each event over which the steady-state speed error is
        averaged, s.
    recovery_fraction : float
        Recovery band as a fraction of the dip (dimensionless): the error is
        recovered once it stays within this fraction of the dip around its
        final value.
    recovery_floor_rpm : float
        Smallest recovery band, rpm (keeps the band meaningful for tiny dips).
    final_window : float
        Window at the end of a disturbance response over which the final
        (settled) error is averaged, s.
    max_intervals : int
        Most limit-activity intervals listed per limit.
    """

    settling_time: float = 0.5
    steady_window: float = 1.0
    recovery_fraction: float = 0.02
    recovery_floor_rpm: float = 0.1
    final_window: float = 0.5
    max_intervals: int = 20


# --------------------------------------------------------------------------- inputs


def trace_columns(trace: Any) -> dict[str, np.ndarray]:
    """Return the trace as a dict of float64 numpy arrays.

    Parameters
    ----------
    trace : pyarrow.Table or Mapping[str, array_like]
        One row per control period.

    Returns
    -------
    dict[str, numpy.ndarray]
        Column name -> 1-D float64 array, all of the length of ``t``.

    Raises
    ------
    ValueError
        If ``t``, ``speed_ref`` or ``speed_true`` is missing, or a column has
        another length than ``t``.
    """
    if hasattr(trace, "column_names") and hasattr(trace, "column"):
        names = list(trace.column_names)
        raw = {n: trace.column(n).to_numpy() for n in names}
    else:
        raw = {n: np.asarray(v) for n, v in trace.items()}
    for required in ("t", "speed_ref", "speed_true"):
        if required not in raw:
            raise ValueError(f"trace has no column {required!r}")
    n = len(raw["t"])
    cols: dict[str, np.ndarray] = {}
    for name, values in raw.items():
        arr = np.asarray(values, dtype=np.float64).reshape(-1)
        if len(arr) != n:
            raise ValueError(f"trace column {name!r} has {len(arr)} rows, t has {n}")
        cols[name] = arr
    return cols


def _events(events: Sequence[Any]) -> list[tuple[float, str, str]]:
    """(t, kind, text) of each event, sorted by time."""
    out = [(float(e.t), str(e.kind), str(getattr(e, "text", ""))) for e in events]
    return sorted(out, key=lambda e: e[0])


def _num(x: Any) -> float | None:
    """A JSON-safe float: NaN and inf become None."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


# --------------------------------------------------------------------------- helpers


def rising_edges(t: np.ndarray, flag: np.ndarray) -> np.ndarray:
    """Times at which a 0/1 flag goes from low to high.

    Parameters
    ----------
    t : numpy.ndarray
        Sample times, s.
    flag : numpy.ndarray
        Flag per sample; high means > 0.5.

    Returns
    -------
    numpy.ndarray
        Times of the rising edges, s; a flag already high at the first sample
        counts as an edge there.
    """
    high = flag > 0.5
    prev = np.concatenate(([False], high[:-1]))
    return t[high & ~prev]


def active_intervals(t: np.ndarray, flag: np.ndarray) -> list[tuple[float, float]]:
    """Intervals [start, end) over which a 0/1 flag is high, s.

    The end of an interval is the first sample at which the flag is low again
    (the last sample time if it stays high to the end).
    """
    high = np.concatenate(([False], flag > 0.5, [False]))
    d = np.diff(high.astype(np.int8))
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1)
    last = len(t) - 1
    return [(float(t[s]), float(t[min(e, last)])) for s, e in zip(starts, ends)]


def _nanmean(x: np.ndarray) -> float | None:
    """Mean over the finite values, None if there are none."""
    x = x[np.isfinite(x)]
    return _num(np.mean(x)) if len(x) else None


def _nanstd(x: np.ndarray) -> float | None:
    """Standard deviation over the finite values, None if fewer than two."""
    x = x[np.isfinite(x)]
    return _num(np.std(x)) if len(x) >= 2 else None


def _window(t: np.ndarray, a: float, b: float) -> np.ndarray:
    """Boolean mask of a <= t < b."""
    return (t >= a) & (t < b)


# --------------------------------------------------------------------------- KPIs


def _detection(cols: dict[str, np.ndarray], evs: list[tuple[float, str, str]]) -> dict:
    t = cols["t"]
    faults = [e for e in evs if e[1] == "fault_start"]
    t_fault = faults[0][0] if faults else None
    # the FDI watches the speed sensor: its delay counts from the first fault
    # on the encoder's frames, or from the first fault if none names them
    speed_faults = [e for e in faults if any(w in e[2] for w in SPEED_FAULT_WORDS)]
    t_speed = (speed_faults or faults)[0][0] if faults else None
    out: dict[str, Any] = {
        "first_fault_start_s": t_fault,
        "speed_fault_start_s": t_speed,
        "fault_windows": _fault_windows(evs),
        "alarm_times_s": None,
        "false_alarms": None,
        "false_alarm_times_s": None,
        "first_alarm_after_fault_s": None,
        "detection_delay_s": None,
    }
    if "alarm" not in cols:
        return out
    edges = rising_edges(t, cols["alarm"])
    out["alarm_times_s"] = [float(x) for x in edges]
    false = edges if t_fault is None else edges[edges < t_fault]
    out["false_alarms"] = int(len(false))
    out["false_alarm_times_s"] = [float(x) for x in false]
    out["alarm_on_at_onset_since_s"] = None
    if t_speed is not None:
        # Detection is the first alarm *raised* at or after the onset. An alarm
        # raised before the onset and still on says nothing about the fault
        # (it is a false alarm that has not cleared): it is reported apart, and
        # taking it as the detection would read as a delay of zero.
        before_onset = np.flatnonzero(t < t_speed)
        if len(before_onset) and cols["alarm"][before_onset[-1]] > 0.5:
            before = edges[edges < t_speed]
            # raised before the first sample if no edge: the trace's start
            out["alarm_on_at_onset_since_s"] = float(before[-1]) if len(before) else float(t[0])
        after = edges[edges >= t_speed]
        if len(after):
            out["first_alarm_after_fault_s"] = float(after[0])
            out["detection_delay_s"] = float(after[0]) - t_speed
    return out



def _fault_windows(evs: list[tuple[float, str, str]]) -> list[dict]:
    windows = []
    open_faults: list[dict] = []
    for t_ev, kind, text in evs:
        if kind == "fault_start":
            w = {"start_s": t_ev, "stop_s": None, "text": text}
            windows.append(w)
            open_faults.append(w)
        elif kind == "fault_stop" and open_faults:
            open_faults.pop(0)["stop_s"] = t_ev
    return windows


def _switch(cols: dict[str, np.ndarray], detection: dict) -> dict:
    out: dict[str, Any] = {
        "switch_time_s": None,
        "switch_delay_after_alarm_s": None,
        "switch_reference_alarm_s": None,
        "switches": None,
        "torque_ref_step_nm": None,
        "bump_nm": None,
    }
    if "active_controller" not in cols:
        return out
    t = cols["t"]
    ac = np.rint(cols["active_controller"])
    k_sw = np.flatnonzero((ac[1:] == 2) & (ac[:-1] == 1)) + 1
    # periods without ECU signals (NaN: the ECU process died, or its trace
    # is shorter than the plant's) are no switch
    known = np.isfinite(ac)
    out["switches"] = [
        {"t_s": float(t[k]), "from": int(ac[k - 1]), "to": int(ac[k])}
        for k in np.flatnonzero((ac[1:] != ac[:-1]) & known[1:] & known[:-1]) + 1
    ]
    if len(k_sw) == 0:
        return out
    k = int(k_sw[0])
    t_sw = float(t[k])
    out["switch_time_s"] = t_sw
    # the delay is measured from the alarm that led to the switch: the
    # detection alarm if it came first, else the last alarm edge before
    t_ref = detection["first_alarm_after_fault_s"]
    if t_ref is None or t_ref > t_sw:
        edges = [x for x in (detection["alarm_times_s"] or []) if x <= t_sw]
        t_ref = edges[-1] if edges else None
    if t_ref is not None:
        out["switch_reference_alarm_s"] = t_ref
        out["switch_delay_after_alarm_s"] = t_sw - t_ref
    if "torque_ref" in cols:
        out["torque_ref_step_nm"] = _num(cols["torque_ref"][k] - cols["torque_ref"][k - 1])
    if "bump" in cols:
        out["bump_nm"] = _num(cols["bump"][k])
    return out


def _disturbance(
    cols: dict[str, np.ndarray],
    t_ev: float,
    t_next: float,
    kind: str,
    text: str,
    s: KpiSettings,
) -> dict:
    """Dip and recovery of the speed error after one event, rpm and s."""
    t = cols["t"]
    m = _window(t, t_ev, t_next)
    out: dict[str, Any] = {
        "t_s": t_ev,
        "kind": kind,
        "text": text,
        "dip_rpm": None,
        "dip_time_s": None,
        "final_error_rpm": None,
        "recovery_band_rpm": None,
        "recovery_time_s": None,
    }
    if not m.any():
        return out
    e = (cols["speed_ref"][m] - cols["speed_true"][m]) * RAD_S_TO_RPM
    # rows the bench has not filled (NaN) carry no information
    valid = np.isfinite(e)
    if not valid.any():
        return out
    tw, e = t[m][valid], e[valid]
    k_dip = int(np.argmax(e))
    dip = float(e[k_dip])
    out["dip_rpm"] = dip
    out["dip_time_s"] = float(tw[k_dip])
    final = float(np.mean(e[tw >= tw[-1] - s.final_window]))
    out["final_error_rpm"] = final
    band = max(s.recovery_fraction * abs(dip - final), s.recovery_floor_rpm)
    out["recovery_band_rpm"] = band
    outside = np.flatnonzero(np.abs(e - final) > band)
    if len(outside) == 0:
        out["recovery_time_s"] = 0.0
    elif outside[-1] + 1 < len(tw):
        out["recovery_time_s"] = float(tw[outside[-1] + 1] - t_ev)
    # else: never settled inside the window, recovery_time_s stays None
    return out


def _steady_errors(
    cols: dict[str, np.ndarray], evs: list[tuple[float, str, str]], s: KpiSettings
) -> list[dict]:
    t = cols["t"]
    e = (cols["speed_ref"] - cols["speed_true"]) * RAD_S_TO_RPM
    marks = list(evs)
    if not len(t):
        return []
    if not any(kind == "end" for _, kind, _ in evs):
        marks.append((float(t[-1]) + (t[-1] - t[-2] if len(t) > 1 else 0.0), "end", "end of run"))
    out = []
    for t_ev, kind, text in marks:
        m = _window(t, t_ev - s.steady_window, t_ev)
        out.append(
            {
                "before_t_s": _num(t_ev),
                "kind": kind,
                "text": text,
                "mean_error_rpm": _nanmean(e[m]),
            }
        )
    return out


def _phases(
    cols: dict[str, np.ndarray],
    evs: list[tuple[float, str, str]],
    t_switch: float | None,
    s: KpiSettings,
) -> list[dict]:
    t = cols["t"]
    if not len(t):
        return []
    t0 = float(t[0])
    t_end = float(t[-1]) + (float(t[-1] - t[-2]) if len(t) > 1 else 0.0)
    # rows before t = 0 are the pre-magnetisation: a phase of their own
    bounds = [(t0, "premagnetisation"), (0.0, "start")] if t0 < 0.0 < t_end else [(t0, "start")]
    bounds += [(t_ev, kind) for t_ev, kind, _ in evs if max(t0, 0.0) < t_ev < t_end]
    if t_switch is not None:
        bounds.append((t_switch, "switch"))
    bounds.sort(key=lambda b: b[0])
    out = []
    for i, (a, label) in enumerate(bounds):
        b = bounds[i + 1][0] if i + 1 < len(bounds) else t_end
        if b <= a:
            continue  # two boundaries at the same instant: one phase
        # the first phase starts from rest or pre-magnetisation: no settling
        # excluded, the run's own start-up is what it shows
        a_eval = a + (s.settling_time if label not in ("start", "premagnetisation") else 0.0)
        m = _window(t, a_eval, b)
        phase: dict[str, Any] = {
            "start_s": a,
            "end_s": b,
            "starts_with": label,
            "evaluated_from_s": a_eval,
            "speed_std_rpm": None,
            "speed_error_mean_rpm": None,
            "torque_std_nm": None,
        }
        if m.sum() >= 2:
            std = _nanstd(cols["speed_true"][m])
            phase["speed_std_rpm"] = None if std is None else std * RAD_S_TO_RPM
            err = _nanmean(cols["speed_ref"][m] - cols["speed_true"][m])
            phase["speed_error_mean_rpm"] = None if err is None else err * RAD_S_TO_RPM
            if "torque_true" in cols:
                phase["torque_std_nm"] = _nanstd(cols["torque_true"][m])
        out.append(phase)
    return out


def _limits(cols: dict[str, np.ndarray], meta: Mapping[str, Any], s: KpiSettings) -> dict:
    t = cols["t"]
    out: dict[str, Any] = {"counters": dict(meta.get("limit_counters") or {})}
    for name, col in (("voltage", "v_limit_active"), ("current", "i_limit_active")):
        if col not in cols:
            out[name] = None
            continue
        # a period counts when any of its inner steps was on the limit
        # (v_limit_active is the fraction of them); the mean of the column is
        # the fraction of inner steps
        on = cols[col] > 0.0
        iv = active_intervals(t, on.astype(np.float64))
        out[name] = {
            "fraction": float(np.mean(on)) if len(t) else 0.0,
            "periods": int(np.count_nonzero(on)),
            "inner_step_fraction": float(np.mean(cols[col])) if len(t) else 0.0,
            "first_s": iv[0][0] if iv else None,
            "intervals": len(iv),
            "intervals_s": [list(x) for x in iv[: s.max_intervals]],
        }
    return out


def _safe_state(cols: dict[str, np.ndarray]) -> float | None:
    if "state" not in cols:
        return None
    hit = np.rint(cols["state"]) == SAFE_STATE_CODE
    return float(cols["t"][np.argmax(hit)]) if hit.any() else None


def compute_kpis(
    trace: Any,
    events: Sequence[Any],
    meta: Mapping[str, Any],
    settings: KpiSettings | None = None,
) -> dict[str, Any]:
    """Compute the run's KPIs.

    Parameters
    ----------
    trace : pyarrow.Table or Mapping[str, array_like]
        One row per control period, SI units (see the module docstring).
    events : Sequence
        Scenario events with attributes ``t`` (s), ``kind`` and ``text``.
    meta : Mapping[str, Any]
        Run metadata (see the module docstring); missing keys give ``None``.
    settings : KpiSettings, optional
        Windows and bands; the defaults of :class:`KpiSettings` if omitted.

    Returns
    -------
    dict
        JSON-serialisable: ``run``, ``settings``, ``detection`` (alarm times,
        false alarms before the first fault start, detection delay from the
        first speed-fault onset (a fault_start naming the encoder or the speed)
        to the first alarm, s),
        ``switch`` (first K1 -> K2 switch, its delay after the alarm, s, the
        torque-reference step and ``bump`` at it, N·m), ``disturbances``
        (dip, rpm, and recovery time, s, after each load/parameter event),
        ``load_step`` (the first ``load`` entry of ``disturbances``),
        ``steady_state`` (mean speed error, rpm, over ``steady_window``
        before each event and the end), ``phases`` (std of speed, rpm, and
        torque, N·m, per phase), ``e2e_errors``, ``bus_load``, ``limits``
        (fraction of periods and intervals with each limit active),
        ``safe_state_t_s``, ``timing`` (wall time, s, simulated time, s,
        real-time factor = simulated / wall time).
    """
    s = settings or KpiSettings()
    cols = trace_columns(trace)
    evs = _events(events)
    t = cols["t"]

    detection = _detection(cols, evs)
    switch = _switch(cols, detection)
    disturbances = []
    for i, (t_ev, kind, text) in enumerate(evs):
        # an event at the scenario start acts during the run-up: no dip to measure
        if kind in DISTURBANCE_KINDS and t_ev > 0.0:
            t_next = next((e[0] for e in evs[i + 1 :] if e[0] > t_ev), math.inf)
            # the switch also ends a response: after it another controller acts
            if switch["switch_time_s"] is not None and switch["switch_time_s"] > t_ev:
                t_next = min(t_next, switch["switch_time_s"])
            disturbances.append(_disturbance(cols, t_ev, t_next, kind, text, s))
    # a load that acts from t = 0 (friction, a table) is no step on a running drive
    loads = [d for d in disturbances if d["kind"] == "load"]
    load_step = next((d for d in loads if d["t_s"] > 0.0), loads[0] if loads else None)

    wall = _num(meta.get("wall_time"))
    sim = _num(meta.get("sim_time"))
    if sim is None and len(t):
        sim = float(t[-1] - t[0]) + (float(t[1] - t[0]) if len(t) > 1 else 0.0)
    e2e = {str(k): int(v) for k, v in dict(meta.get("e2e_errors") or {}).items()}
    kpis = {
        "run": {
            "scenario": meta.get("scenario"),
            "preset": meta.get("preset"),
            "bus": meta.get("bus"),
            "mode": meta.get("mode"),
            "bus_choice": meta.get("bus_choice"),
            "status": meta.get("status"),
            "error": meta.get("error"),
            "emulator_commands": meta.get("emulator_commands"),
            # the operator's requests (docs/live-bench.md): received, applied, refused by reason
            "operator": meta.get("operator"),
            "ecu_plausibility": meta.get("ecu_plausibility"),
            "periods": int(len(t)),
            # None for a run that ended before period 0 (its report says why)
            "t_start_s": float(t[0]) if len(t) else None,
            "t_end_s": float(t[-1]) if len(t) else None,
        },
        "settings": {
            "settling_time_s": s.settling_time,
            "steady_window_s": s.steady_window,
            "recovery_fraction": s.recovery_fraction,
            "recovery_floor_rpm": s.recovery_floor_rpm,
            "final_window_s": s.final_window,
        },
        "events": [{"t_s": a, "kind": b, "text": c} for a, b, c in evs],
        "detection": detection,
        "switch": switch,
        "disturbances": disturbances,
        "load_step": load_step,
        "steady_state": _steady_errors(cols, evs, s),
        "phases": _phases(cols, evs, switch["switch_time_s"], s),
        "e2e_errors": {"by_class": e2e, "total": int(sum(e2e.values()))},
        "bus_load": {str(k): _num(v) for k, v in dict(meta.get("bus_load") or {}).items()},
        "limits": _limits(cols, meta, s),
        "safe_state_t_s": _safe_state(cols),
        "timing": {
            "wall_time_s": wall,
            "sim_time_s": sim,
            "real_time_factor": (sim / wall) if (wall and sim is not None) else None,
            # realtime runs: the plant loop's figures (emulator.rt_timing.summarise);
            # None with the reason otherwise
            "realtime": meta.get("realtime_timing"),
            "realtime_reason": None if meta.get("realtime_timing") is not None else (
                meta.get("realtime_timing_reason") or "no realtime timing recorded"),
        },
    }
    # one pass through json proves the dict is serialisable (numpy scalars
    # would fail here rather than in the caller's json.dump)
    return json.loads(json.dumps(kpis, allow_nan=False))


# --------------------------------------------------------------------------- text


def _fmt(x: Any, unit: str = "", digits: int = 3) -> str:
    if x is None:
        return "-"
    if isinstance(x, float):
        return f"{x:.{digits}f}{(' ' + unit) if unit else ''}"
    return f"{x}{(' ' + unit) if unit else ''}"


def _foreign_counts(cmds: Mapping[str, Any] | None) -> str:
    if not cmds or "out_of_period" not in cmds:
        return "-"
    rejected = sum(dict(cmds.get("rejected") or {}).values())
    return f"{rejected} / {cmds['out_of_period']} / {cmds.get('foreign_own_id', 0)}"


def _summary_rows(k: Mapping[str, Any]) -> list[tuple[str, str]]:
    det, sw, tim = k["detection"], k["switch"], k["timing"]
    rows = [
        ("scenario / preset", f"{k['run']['scenario'] or '-'} / {k['run']['preset'] or '-'}"),
        ("bus / mode", f"{k['run']['bus'] or '-'} / {k['run']['mode'] or '-'}"),
        ("run", (k["run"].get("status") or "-")
         + (f": {k['run']['error']}" if k["run"].get("error") else "")),
        ("plant: frames not the ECU's (rejected / out of period / on its own ids)",
         _foreign_counts(k["run"].get("emulator_commands"))),
    ]
    op = k["run"].get("operator")
    if op and op.get("received"):
        # only when an operator sent something: a run without one reads as before
        refused = ", ".join(f"{r} {n}" for r, n in sorted(op["refused"].items())) or "none"
        rows.append(("operator requests: applied / refused",
                     f"{op['applied']} / {sum(op['refused'].values())} ({refused})"))
    rows += [
        ("first fault start", _fmt(det["first_fault_start_s"], "s")),
        ("speed-fault onset", _fmt(det["speed_fault_start_s"], "s")),
        ("alarms (rising edges)", _fmt(len(det["alarm_times_s"]) if det["alarm_times_s"] is not None else None)),
        ("false alarms", _fmt(det["false_alarms"])),
        ("first alarm after onset", _fmt(det["first_alarm_after_fault_s"], "s")),
        ("alarm at fault onset", "-" if det.get("alarm_on_at_onset_since_s") is None else
         f"already on (raised at {det['alarm_on_at_onset_since_s']:.3f} s)"),
        ("detection delay", _fmt(det["detection_delay_s"], "s")),
        ("switch K1->K2", _fmt(sw["switch_time_s"], "s")),
        ("switch delay after alarm", _fmt(sw["switch_delay_after_alarm_s"], "s")),
        ("torque_ref step at switch", _fmt(sw["torque_ref_step_nm"], "N·m")),
        ("bump at switch", _fmt(sw["bump_nm"], "N·m")),
    ]
    ls = k["load_step"]
    if ls is not None:
        rows += [
            ("load-step dip", _fmt(ls["dip_rpm"], "rpm", 1)),
            ("load-step recovery", _fmt(ls["recovery_time_s"], "s")),
        ]
    rows += [
        ("safe state at", _fmt(k["safe_state_t_s"], "s")),
        ("E2E errors (total)", _fmt(k["e2e_errors"]["total"])),
    ]
    for name, frac in k["bus_load"].items():
        rows.append((f"bus load @ {name}", "-" if frac is None else f"{100 * frac:.1f} %"))
    for name in ("voltage", "current"):
        lim = k["limits"][name]
        if lim is not None:
            rows.append(
                (f"{name} limit active", f"{100 * lim['fraction']:.2f} % (first {_fmt(lim['first_s'], 's')})")
            )
    rows += [
        ("wall / simulated time", f"{_fmt(tim['wall_time_s'], 's', 2)} / {_fmt(tim['sim_time_s'], 's', 2)}"),
        ("real-time factor", _fmt(tim["real_time_factor"], "x", 2)),
    ]
    return rows


def kpi_table(kpis: Mapping[str, Any]) -> str:
    """Plain-text KPI table for the terminal.

    Parameters
    ----------
    kpis : Mapping
        The result of :func:`compute_kpis`.

    Returns
    -------
    str
        Aligned ``name  value`` lines, then one line per phase.
    """
    rows = _summary_rows(kpis)
    w = max(len(r[0]) for r in rows)
    lines = [f"{name:<{w}}  {value}" for name, value in rows]
    lines.append("")
    lines.append(f"{'phase':<30}  {'speed std':>10}  {'torque std':>10}  {'mean err':>9}")
    for p in kpis["phases"]:
        label = f"{p['start_s']:.2f}-{p['end_s']:.2f} s {p['starts_with']}"
        lines.append(
            f"{label:<30}  {_fmt(p['speed_std_rpm'], '', 2):>6} rpm  "
            f"{_fmt(p['torque_std_nm'], '', 3):>6} N·m  {_fmt(p['speed_error_mean_rpm'], '', 2):>5} rpm"
        )
    return "\n".join(lines)


def _cell(text: str) -> str:
    """Text safe inside a markdown table cell."""
    return text.replace("|", "\\|").replace("\n", " ")


def _markdown(kpis: Mapping[str, Any], plots: Sequence[Path]) -> str:
    k = kpis
    s = k["settings"]
    md = [f"# Bench run report: {k['run']['scenario'] or 'unnamed scenario'}", ""]
    md += ["## Summary", "", "| KPI | value |", "|---|---|"]
    md += [f"| {a} | {b} |" for a, b in _summary_rows(k)]
    md += ["", "## Events", "", "| t (s) | kind | text |", "|---|---|---|"]
    md += [f"| {e['t_s']:.3f} | {e['kind']} | {_cell(e['text'])} |" for e in k["events"]]
    if k["detection"]["alarm_times_s"]:
        md += ["", "Alarm rising edges (s): " + ", ".join(f"{x:.3f}" for x in k["detection"]["alarm_times_s"][:50])]
    md += ["", "## Disturbance responses", ""]
    md += [
        f"Dip = max(speed_ref - speed_true) between the event and the next event or the switch. "
        f"Recovery = time until the error stays within max({100 * s['recovery_fraction']:g} % of "
        f"|dip - final|, {s['recovery_floor_rpm']:g} rpm) of its final value (mean of the last "
        f"{s['final_window_s']:g} s of the window).",
        "",
        "| t (s) | kind | dip (rpm) | at (s) | final error (rpm) | band (rpm) | recovery (s) |",
        "|---|---|---|---|---|---|---|",
    ]
    for d in k["disturbances"]:
        md.append(
            f"| {d['t_s']:.3f} | {d['kind']} | {_fmt(d['dip_rpm'], '', 1)} | {_fmt(d['dip_time_s'])} | "
            f"{_fmt(d['final_error_rpm'], '', 2)} | {_fmt(d['recovery_band_rpm'], '', 2)} | "
            f"{_fmt(d['recovery_time_s'])} |"
        )
    md += ["", f"## Steady-state speed error (mean over {s['steady_window_s']:g} s before)", ""]
    md += ["| before t (s) | kind | mean speed_ref - speed_true (rpm) |", "|---|---|---|"]
    md += [f"| {_fmt(e['before_t_s'])} | {e['kind']} | {_fmt(e['mean_error_rpm'], '', 2)} |" for e in k["steady_state"]]
    md += ["", f"## Ripple per phase (first {s['settling_time_s']:g} s after each boundary excluded)", ""]
    md += ["| phase (s) | starts with | std speed_true (rpm) | std torque_true (N·m) | mean error (rpm) |"]
    md += ["|---|---|---|---|---|"]
    for p in k["phases"]:
        md.append(
            f"| {p['start_s']:.3f}-{p['end_s']:.3f} | {p['starts_with']} | {_fmt(p['speed_std_rpm'], '', 2)} | "
            f"{_fmt(p['torque_std_nm'])} | {_fmt(p['speed_error_mean_rpm'], '', 2)} |"
        )
    md += ["", "## E2E errors by class", ""]
    if k["e2e_errors"]["by_class"]:
        md += ["| class | count |", "|---|---|"]
        md += [f"| {c} | {n} |" for c, n in k["e2e_errors"]["by_class"].items()]
    else:
        md.append("none reported")
    md += ["", "## Limit activity", ""]
    for name in ("voltage", "current"):
        lim = k["limits"][name]
        if lim is None:
            md.append(f"- {name} limit: not in the trace")
            continue
        iv = ", ".join(f"{a:.3f}-{b:.3f}" for a, b in lim["intervals_s"])
        more = " ..." if lim["intervals"] > len(lim["intervals_s"]) else ""
        md.append(
            f"- {name} limit: active in {lim['periods']} periods ({100 * lim['fraction']:.2f} %), "
            f"{lim['intervals']} intervals{': ' + iv + more if iv else ''}"
        )
    for name, n in k["limits"]["counters"].items():
        md.append(f"- counter {name}: {n}")
    from emulator.rt_timing import markdown as timing_markdown

    md += [""] + timing_markdown(k["timing"].get("realtime"), k["timing"].get("realtime_reason"))
    md += ["", "## Plots", ""]
    md += [f"![{p.stem}]({p.name})" for p in plots]
    md.append("")
    return "\n".join(md)


# --------------------------------------------------------------------------- plots
# Pure functions from trace columns to matplotlib figures (emulator.plots has
# the layout); write_report saves them. Plotted units: rpm, N·m, A, Wb, s.

#: label and colour of each event kind on the plots; kinds not here (``end``,
#: ``alarm_clear``) get no label
EVENT_LABELS = {
    "speed_ref": ("speed ref", "dimgrey"),
    "load": ("load step", "tab:brown"),
    "parameter_change": ("J/fv change", "tab:purple"),
    "fault_start": ("fault onset", "tab:red"),
    "fault_stop": ("fault end", "tab:red"),
    "alarm": ("alarm", "darkorange"),
    "switch": ("switch", "tab:green"),
    "safe_state": ("safe state", "black"),
}
#: alarm edges labelled; a flickering alarm would fill the band (the rest
#: are counted in the last label, and all are in report.md)
MAX_ALARM_LABELS = 3
#: kinds that get a zoom panel on the speed figure (the first of each)
ZOOM_KINDS = ("load", "fault_start", "switch")

#: (column, label, scale, colour, is_reference) of a plotted line; the scale
#: converts SI to the plotted unit
REF, LINE = True, False

#: (file stem, title, y label, lines) of the single-panel plots
PLOTS = (
    ("torque", "Torque", "torque (N·m)",
     [("torque_true", "true", 1.0, "tab:blue", LINE), ("load_torque", "load", 1.0, "tab:green", LINE),
      ("torque_ref", "ref", 1.0, "black", REF)]),
    ("currents", "Stator currents (d, q)", "current (A)",
     [("isd_true", "isd", 1.0, "tab:blue", LINE), ("isq_true", "isq", 1.0, "tab:orange", LINE),
      ("isd_ref", "isd ref", 1.0, "black", REF), ("isq_ref", "isq ref", 1.0, "dimgrey", REF)]),
    ("flux", "Rotor flux", "flux (Wb)",
     [("flux_true", "true", 1.0, "tab:blue", LINE), ("flux_est", "estimated", 1.0, "tab:orange", LINE)]),
    ("residual", "FDI residual", "residual (preset units)",
     [("residual", "residual", 1.0, "tab:blue", LINE), ("residual_level", "level", 1.0, "tab:orange", LINE),
      ("threshold", "threshold", 1.0, "black", REF)]),
    ("controller", "Active controller", "controller",
     [("active_controller", "active", 1.0, "tab:blue", LINE)]),
)


def event_marks(evs: Sequence[tuple[float, str, str]]) -> list:
    """The labelled times of the plots from (t, kind, text) events.

    Returns
    -------
    list[emulator.plots.Mark]
        One per event of a kind in :data:`EVENT_LABELS`, the alarm edges
        after the :data:`MAX_ALARM_LABELS`-th counted in its label.
    """
    from emulator.plots import Mark

    n_alarms = sum(1 for e in evs if e[1] == "alarm")
    marks, seen_alarms = [], 0
    for t_ev, kind, text in evs:
        if kind not in EVENT_LABELS:
            continue
        label, color = EVENT_LABELS[kind]
        if kind == "load" and not text.startswith("load step"):
            label = "load"
        elif kind == "switch":
            # "switch K1 -> K2" -> "switch K1->K2"
            label = "switch " + text.replace("switch", "").replace(" ", "") if "K" in text else label
        elif kind == "alarm":
            seen_alarms += 1
            if seen_alarms > MAX_ALARM_LABELS:
                continue
            if seen_alarms == MAX_ALARM_LABELS and n_alarms > MAX_ALARM_LABELS:
                label = f"alarm (+{n_alarms - MAX_ALARM_LABELS} more)"
        marks.append(Mark(t_ev, label, color))
    return marks


def _line(ax, t, y, bins, label, color, ref) -> None:
    """One trace line; references dashed, black and on top, so noise cannot hide them."""
    from emulator.plots import envelope

    tt, yy = envelope(t, y, bins)
    if ref:
        ax.plot(tt, yy, label=label, color=color, linewidth=1.1, linestyle="--", zorder=4)
    else:
        ax.plot(tt, yy, label=label, color=color, linewidth=0.8, zorder=3)


def _xlim(t: np.ndarray) -> tuple[float, float]:
    return (float(t[0]), float(t[-1])) if len(t) else (0.0, 1.0)


def _zoom_events(marks) -> list:
    """The first mark of each :data:`ZOOM_KINDS` kind after t = 0, in time order."""
    wanted = {EVENT_LABELS[k][0] for k in ZOOM_KINDS}
    out, done = [], set()
    for m in marks:
        head = "switch" if m.label.startswith("switch") else m.label
        if head in wanted and head not in done and m.t > 0.0:
            out.append(m)
            done.add(head)
    return out


def _speed_limits(cols: dict[str, np.ndarray], m: np.ndarray | slice) -> list[np.ndarray]:
    """Arrays that set a speed panel's y range (rpm): ref, true, and the
    measured speed without its noise's tails (they would flatten the rest)."""
    arrs = [cols["speed_ref"][m] * RAD_S_TO_RPM, cols["speed_true"][m] * RAD_S_TO_RPM]
    if "speed_meas" in cols:
        meas = cols["speed_meas"][m]
        meas = meas[np.isfinite(meas)]
        if len(meas):
            arrs.append(np.percentile(meas, [1.0, 99.0]) * RAD_S_TO_RPM)
    return arrs


def speed_figure(cols: dict[str, np.ndarray], evs: Sequence[tuple[float, str, str]]):
    """Speed (rpm): ref, measured and true; the error ref - true; a zoom per event.

    Parameters
    ----------
    cols : dict[str, numpy.ndarray]
        Trace columns (SI): ``t``, ``speed_ref``, ``speed_true``, optional
        ``speed_meas``.
    evs : Sequence[tuple[float, str, str]]
        (t s, kind, text) events.

    Returns
    -------
    emulator.plots.EventFigure
    """
    from emulator.plots import event_figure, legend_outside, set_ylim_from, zoom_window

    t = cols["t"]
    marks = event_marks(evs)
    zooms = _zoom_events(marks)
    ef = event_figure("Speed", _xlim(t), marks, [2.5, 1.3], zoom_count=len(zooms))
    ax, ax_e = ef.panels
    bins = ef.panel_width_px
    if "speed_meas" in cols:
        tt, yy = _envelope_rpm(t, cols["speed_meas"], bins)
        ax.plot(tt, yy, label="measured", color="tab:orange", linewidth=0.6, alpha=0.7, zorder=2)
    _line(ax, t, cols["speed_true"] * RAD_S_TO_RPM, bins, "true", "tab:blue", LINE)
    _line(ax, t, cols["speed_ref"] * RAD_S_TO_RPM, bins, "ref", "black", REF)
    set_ylim_from(ax, _speed_limits(cols, slice(None)))
    ax.set_ylabel("speed (rpm)")
    legend_outside(ax)
    err = (cols["speed_ref"] - cols["speed_true"]) * RAD_S_TO_RPM
    _line(ax_e, t, err, bins, "ref - true", "tab:blue", LINE)
    ax_e.axhline(0.0, color="black", linewidth=0.6, zorder=2)
    # the run-up's error (the whole speed) would flatten the rest: the range
    # is that after the first event on the running drive
    later = [m.t for m in marks if m.t > 0.0]
    sel = t >= later[0] if later and (t >= later[0]).sum() > 1 else slice(None)
    set_ylim_from(ax_e, [err[sel]])
    ax_e.set_ylabel("error (rpm)")
    legend_outside(ax_e)
    for k, (zax, m) in enumerate(zip(ef.zooms, zooms)):
        w = zoom_window(t, m.t)
        if "speed_meas" in cols:
            zax.plot(t[w], cols["speed_meas"][w] * RAD_S_TO_RPM, color="tab:orange",
                     linewidth=0.6, alpha=0.7, zorder=2)
        zax.plot(t[w], cols["speed_true"][w] * RAD_S_TO_RPM, color="tab:blue", linewidth=0.9, zorder=3)
        zax.plot(t[w], cols["speed_ref"][w] * RAD_S_TO_RPM, color="black", linewidth=1.1,
                 linestyle="--", zorder=4)
        zax.axvline(m.t, color=m.color, linestyle="--", linewidth=0.7, zorder=1)
        if w.any():
            zax.set_xlim(float(t[w][0]), float(t[w][-1]))
            set_ylim_from(zax, _speed_limits(cols, w))
        zax.set_title(f"{m.label} at {m.t:.3f} s", fontsize=8)
        zax.set_xlabel("t (s)", fontsize=7)
        if k == 0:
            zax.set_ylabel("speed (rpm)", fontsize=7)
    return ef


def _envelope_rpm(t, speed, bins):
    from emulator.plots import envelope

    return envelope(t, speed * RAD_S_TO_RPM, bins)


def line_figure(cols: dict[str, np.ndarray], evs: Sequence[tuple[float, str, str]], spec):
    """One of :data:`PLOTS`: its lines over time under the event labels.

    Returns
    -------
    emulator.plots.EventFigure or None
        None if none of the plot's columns is in the trace.
    """
    from emulator.plots import event_figure, legend_outside

    stem, title, ylabel, lines = spec
    present = [line for line in lines if line[0] in cols]
    if not present:
        return None
    t = cols["t"]
    ef = event_figure(title, _xlim(t), event_marks(evs), [2.4])
    ax = ef.panels[0]
    for c, lab, sc, color, ref in present:
        _line(ax, t, cols[c] * sc, ef.panel_width_px, lab, color, ref)
    if stem == "residual" and "alarm" in cols:
        # the alarm as a band over the panel's height (x data, y axes fraction)
        ax.fill_between(t, 0, np.nan_to_num(cols["alarm"]), step="post", color="tab:red", alpha=0.15,
                        label="alarm", transform=ax.get_xaxis_transform(), zorder=1)
    if stem == "controller":
        ax.set_yticks([1, 2], ["K1", "K2"])
        ax.set_ylim(0.8, 2.2)
    ax.set_ylabel(ylabel)
    legend_outside(ax)
    return ef


def phase_currents_figure(cols: dict[str, np.ndarray], evs: Sequence[tuple[float, str, str]]):
    """Phase currents ia, ib, ic (A) over the run, and their waveforms at each event.

    Returns
    -------
    emulator.plots.EventFigure or None
        None if the trace has no ``ia``, ``ib``, ``ic``.
    """
    from emulator.plots import event_figure, legend_outside

    if not all(c in cols for c in ("ia", "ib", "ic")):
        return None
    t = cols["t"]
    marks = event_marks(evs)
    zooms = _zoom_events(marks)
    ef = event_figure("Phase currents", _xlim(t), marks, [2.2], zoom_count=len(zooms))
    ax = ef.panels[0]
    colors = {"ia": "tab:blue", "ib": "tab:orange", "ic": "tab:green"}
    for c, color in colors.items():
        _line(ax, t, cols[c], ef.panel_width_px, c, color, LINE)
    ax.set_ylabel("current (A)")
    legend_outside(ax)
    for k, (zax, m) in enumerate(zip(ef.zooms, zooms)):
        # a few electrical periods (20 ms at 50 Hz) around the event
        w = (t >= m.t - 0.02) & (t <= m.t + 0.06)
        for c, color in colors.items():
            zax.plot(t[w], cols[c][w], color=color, linewidth=0.8)
        zax.axvline(m.t, color=m.color, linestyle="--", linewidth=0.7, zorder=1)
        if w.any():
            zax.set_xlim(float(t[w][0]), float(t[w][-1]))
        zax.set_title(f"{m.label} at {m.t:.3f} s", fontsize=8)
        zax.set_xlabel("t (s)", fontsize=7)
        if k == 0:
            zax.set_ylabel("current (A)", fontsize=7)
    return ef


#: shortest phase whose spectrum is drawn, s (a Welch segment of 0.5 s
#: resolves 2 Hz)
MIN_SPECTRUM_PHASE_S = 0.5


def welch_psd(x: np.ndarray, fs: float, nperseg: int) -> tuple[np.ndarray, np.ndarray]:
    """One-sided Welch PSD: Hann window, half overlap, linear trend removed per segment.

    What ``scipy.signal.welch(x, fs, nperseg=nperseg, detrend="linear")``
    computes (the tests hold the two equal); written out because importing
    ``scipy.signal`` costs 2-5 s, more than all the plots.

    Parameters
    ----------
    x : numpy.ndarray
        Samples (any unit U), at least *nperseg* of them.
    fs : float
        Sampling rate, Hz.
    nperseg : int
        Segment length, samples.

    Returns
    -------
    (numpy.ndarray, numpy.ndarray)
        Frequencies, Hz (0 to fs/2), and the PSD, U²/Hz.
    """
    step = nperseg - nperseg // 2
    count = (len(x) - nperseg) // step + 1
    idx = np.arange(nperseg)[None, :] + step * np.arange(count)[:, None]
    seg = x[idx]
    # least-squares line of each segment, removed
    u = np.arange(nperseg) - (nperseg - 1) / 2.0
    seg = seg - seg.mean(axis=1, keepdims=True) - np.outer(seg @ u / (u @ u), u)
    win = 0.5 - 0.5 * np.cos(2.0 * np.pi * np.arange(nperseg) / nperseg)  # periodic Hann
    spec = np.abs(np.fft.rfft(seg * win, axis=1)) ** 2 / (fs * (win @ win))
    # one-sided: the negative frequencies folded onto the positive ones
    if nperseg % 2:
        spec[:, 1:] *= 2.0
    else:
        spec[:, 1:-1] *= 2.0
    return np.fft.rfftfreq(nperseg, 1.0 / fs), spec.mean(axis=0)


def speed_psd(t: np.ndarray, speed: np.ndarray, a: float, b: float) -> tuple[np.ndarray, np.ndarray] | None:
    """Welch PSD of the speed over ``a <= t < b`` (:func:`welch_psd`, 1024-sample segments).

    Parameters
    ----------
    t : numpy.ndarray
        Sample times, s, equally spaced.
    speed : numpy.ndarray
        Speed, rad/s.
    a, b : float
        Window, s.

    Returns
    -------
    (numpy.ndarray, numpy.ndarray) or None
        Frequencies, Hz, and the one-sided PSD, rpm²/Hz; None for a window
        of fewer than 64 finite samples.
    """
    m = _window(t, a, b) & np.isfinite(speed)
    if m.sum() < 64 or len(t) < 2:
        return None
    fs = 1.0 / float(np.median(np.diff(t)))
    x = speed[m] * RAD_S_TO_RPM
    return welch_psd(x, fs, min(1024, len(x)))


def spectrum_figure(cols: dict[str, np.ndarray], phases: Sequence[Mapping[str, Any]]):
    """Ripple spectrum: the PSD of the true speed in each phase of the run.

    Parameters
    ----------
    cols : dict[str, numpy.ndarray]
        Trace columns (SI).
    phases : Sequence[Mapping]
        ``compute_kpis(...)["phases"]``: each phase from ``evaluated_from_s``
        to ``end_s`` (its settling excluded); the run-up and the
        pre-magnetisation are left out, and phases shorter than
        :data:`MIN_SPECTRUM_PHASE_S`.

    Returns
    -------
    matplotlib.figure.Figure or None
        None when no phase qualifies.
    """
    from matplotlib.figure import Figure

    t = cols["t"]
    curves = []
    for p in phases:
        if p["starts_with"] in ("premagnetisation", "start"):
            continue
        a, b = p["evaluated_from_s"], p["end_s"]
        if b - a < MIN_SPECTRUM_PHASE_S:
            continue
        psd = speed_psd(t, cols["speed_true"], a, b)
        if psd is None:
            continue
        ctrl = ""
        if "active_controller" in cols:
            ac = cols["active_controller"][_window(t, a, b)]
            ac = ac[np.isfinite(ac)]
            if len(ac):
                ctrl = f", K{int(np.rint(np.median(ac)))}"
        after = EVENT_LABELS.get(p["starts_with"], (p["starts_with"],))[0]
        curves.append((f"{a:.1f}-{b:.1f} s, {after}{ctrl}", psd))
    if not curves:
        return None
    from matplotlib.ticker import FuncFormatter

    # fixed margins (in figure fractions of 9 x 3.6 in): no layout pass at save
    fig = Figure(figsize=(9.0, 3.6), dpi=100)
    ax = fig.add_axes((0.85 / 9.0, 0.5 / 3.6, (9.0 - 0.85 - 2.3) / 9.0, (3.6 - 0.5 - 0.4) / 3.6))
    for label, (f, p) in curves:
        ok = f > 0
        ax.loglog(f[ok], p[ok], label=label, linewidth=0.9)
    # plain tick labels ("0.01", "1e-05"): mathtext 10^k costs a parser pass per label
    plain = FuncFormatter(lambda v, _pos: f"{v:g}")
    ax.xaxis.set_major_formatter(plain)
    ax.yaxis.set_major_formatter(plain)
    ax.set_title("Ripple spectrum of the true speed per phase (Welch)", loc="left", fontsize=11)
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("PSD (rpm²/Hz)")
    ax.grid(True, which="both", linewidth=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    return fig


def report_figures(cols: dict[str, np.ndarray], evs: Sequence[tuple[float, str, str]],
                   kpis: Mapping[str, Any]) -> list[tuple[str, Any]]:
    """Every plot of the report, as (file stem, Figure), nothing written.

    Parameters
    ----------
    cols : dict[str, numpy.ndarray]
        :func:`trace_columns` of the trace.
    evs : Sequence[tuple[float, str, str]]
        (t s, kind, text) events, the switch included.
    kpis : Mapping
        :func:`compute_kpis` of the same trace (its phases give the spectrum's windows).
    """
    out: list[tuple[str, Any]] = [("speed", speed_figure(cols, evs).fig)]
    for spec in PLOTS:
        ef = line_figure(cols, evs, spec)
        if ef is not None:
            out.append((spec[0], ef.fig))
    ef = phase_currents_figure(cols, evs)
    if ef is not None:
        out.append(("phase_currents", ef.fig))
    fig = spectrum_figure(cols, kpis["phases"])
    if fig is not None:
        out.append(("spectrum", fig))
    return out


@dataclass(frozen=True)
class ReportFiles:
    """Paths written by :func:`write_report`."""

    json: Path
    markdown: Path
    plots: tuple[Path, ...]


def write_report(
    out_dir: str | Path,
    trace: Any,
    events: Sequence[Any],
    meta: Mapping[str, Any],
    settings: KpiSettings | None = None,
    plots: bool = True,
) -> ReportFiles:
    """Write ``report.json``, ``report.md`` and its PNG plots into *out_dir*.

    Parameters
    ----------
    out_dir : str or Path
        Output folder, created if missing.
    trace, events, meta, settings
        As for :func:`compute_kpis`.
    plots : bool
        Draw the PNG plots (half the cost of a short run's report; a
        campaign of many runs leaves them out, the KPIs are the same).

    Returns
    -------
    ReportFiles
        The written paths.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    kpis = compute_kpis(trace, events, meta, settings)
    cols = trace_columns(trace)
    # the switch is drawn like an event: the paper's figures mark it too
    evs = _events(events)
    t_sw = kpis["switch"]["switch_time_s"]
    # the bench's events have the switch already (from the trace); others may not
    if t_sw is not None and not any(k == "switch" and abs(te - t_sw) < 1e-6 for te, k, _ in evs):
        evs = sorted([*evs, (t_sw, "switch", "switch K1 -> K2")], key=lambda e: e[0])
    drawn = []
    for stem, fig in report_figures(cols, evs, kpis) if plots else ():
        path = out / f"{stem}.png"
        fig.savefig(path)
        drawn.append(path)
    json_path = out / "report.json"
    json_path.write_text(json.dumps(kpis, indent=2) + "\n", encoding="utf-8")
    md_path = out / "report.md"
    md_path.write_text(_markdown(kpis, drawn), encoding="utf-8")
    return ReportFiles(json=json_path, markdown=md_path, plots=tuple(drawn))
