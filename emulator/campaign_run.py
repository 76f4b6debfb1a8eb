"""One campaign run: (scenario, preset) -> one flat result row, on whichever worker runs it.

:func:`run_one` is what the engine submits. It runs exactly what
``drive-emulator bench --scenario runs/<key>.toml --preset <preset> --rerun off``
runs (the bench's :func:`emulator.bench.run_bench`, in process, virtual bus,
lockstep) into a temporary folder, and turns that folder into a row:

* ``kpi.<path>``: every scalar of ``report.json`` by its key path
  (``kpi.detection.detection_delay_s``, ``kpi.load_step.dip_rpm``,
  ``kpi.phases[3].speed_std_rpm``); lists of numbers as JSON text;
* ``fdi.*``: the residual level's statistics that let one campaign draw the
  whole ROC curve (:func:`residual_statistics`);
* ``mu.*``: K1's weighted performance gain measured on the run's trace, to set
  beside what its RP μ promises (:func:`emulator.campaign_mu.mu_columns`);
* ``verdict.<requirement>`` and ``passed`` from the run's ``verdicts.json``
  when the scenario has requirements;
* ``status`` (``completed``, ``incomplete``, ``error``) and ``error``.

The per-run plots are not drawn (``plots=False``): the same KPIs, half the
cost of a short run. A run that raises becomes a row with the error's text.
"""

from __future__ import annotations

import functools
import io
import json
import shutil
import tempfile
import time
import traceback
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["run_one", "residual_statistics", "flatten", "warm_up", "KEEP_CHOICES"]

#: what --keep keeps of a run's folder: nothing, traces (trace.parquet, report.json),
#: logs (bus.log too), or everything of the runs that did not pass
KEEP_CHOICES = ("none", "traces", "logs", "failed")

#: quantiles of the residual level after the onset stored per run
LEVEL_QUANTILES = (0.5, 0.9, 0.95, 0.99)


def run_one(spec: Any, keep: str = "none") -> dict[str, Any]:
    """Run one :class:`emulator.campaign_file.RunSpec` and return its row (never raises).

    Returns
    -------
    dict
        The row; ``files`` maps file names to bytes when *keep* asks for them
        (the client writes them, so workers need no access to its disk).
    """
    row: dict[str, Any] = {"key": spec.key, "index": spec.index, "preset": spec.preset,
                           "status": "error", "error": None, "passed": None}
    row.update({f"axis.{p}": _cell(v) for p, v in spec.axes.items()})
    row.update(_fault_columns(spec.scenario))
    t0 = time.perf_counter()
    tmp = Path(tempfile.mkdtemp(prefix=f"campaign-{spec.key}-"))
    try:
        outcome, preset = _bench(spec, tmp)
        report = json.loads(outcome.report_json.read_text())
        row["status"] = outcome.status
        row["error"] = outcome.error
        row.update({f"kpi.{k}": v for k, v in flatten(report).items()})
        row.update(residual_statistics(outcome.trace, spec.scenario))
        row.update(trace_mu_columns(outcome.trace, spec.scenario, preset))
        verdicts_path = tmp / "verdicts.json"
        if verdicts_path.exists():
            row.update(_verdict_columns(json.loads(verdicts_path.read_text())))
        if row["passed"] is None:
            row["passed"] = outcome.status == "completed"
        else:
            row["passed"] = bool(row["passed"]) and outcome.status == "completed"
        files = _kept(tmp, keep, row["passed"])
        if files:
            row["files"] = files
    except Exception as exc:  # a failing run is a row, not the end of the campaign
        row["status"] = "error"
        row["error"] = f"{type(exc).__name__}: {exc}".splitlines()[0][:500]
        row["traceback"] = traceback.format_exc()[-4000:]
        row["passed"] = False
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    row["run_wall_s"] = time.perf_counter() - t0
    return row


@functools.lru_cache(maxsize=1)
def _contract() -> Any:
    """The wire contract, parsed once per worker process.

    A parse of the DBC costs about 45 ms (3 % of a paper-robustness run), and
    the contract is read-only once built (a Transmitter, the one thing with a
    state, is made new for each run by ``transmitter()``).
    """
    from dbc import load_contract

    return load_contract()


def _bench(spec: Any, out: Path):
    import tomllib

    from controller.preset import parse_preset
    from emulator.bench import run_bench, virtual_bus
    from emulator.scenario import parse_scenario

    contract = _contract()
    # the same source name as the reproduce command's file, so the scenario's
    # name (the file stem) and every KPI come out as the bench gives them
    scenario = parse_scenario(json.loads(json.dumps(spec.scenario)),
                              source=Path(f"{spec.key}.toml"), contract=contract)
    preset = parse_preset(tomllib.loads(spec.preset_toml), source=f"{spec.preset}.toml")
    name = f"{spec.key}.preset.toml" if spec.preset_changed else spec.preset
    return run_bench(scenario, preset, out=out, preset_name=name, bus=virtual_bus(),
                     mode="lockstep", rerun="off", quiet=True, contract=contract,
                     stdout=io.StringIO(), err=io.StringIO(), plots=False), preset


#: trace columns the mu columns are computed from
MU_TRACE_COLUMNS = ("t", "speed_ref", "speed_true", "torque_ref", "load_torque",
                    "active_controller", "j", "f_v")
#: the power stage's limit flags, when the trace has them
MU_LIMIT_COLUMNS = ("i_limit_active", "v_limit_active")


def trace_mu_columns(trace_path: Path, scenario: dict, preset: Any) -> dict[str, Any]:
    """The ``mu.*`` columns of a run from its trace.parquet (also for a kept trace).

    A failure here is recorded as ``mu.error`` and leaves the run's other
    columns as they are: the measurement is a statistic of the run, not a
    condition of its completion.
    """
    import pyarrow.parquet as pq

    from emulator.campaign_mu import mu_columns

    try:
        names = set(pq.read_schema(trace_path).names)
        wanted = list(MU_TRACE_COLUMNS) + [c for c in MU_LIMIT_COLUMNS if c in names]
        cols = {k: np.asarray(v, dtype=float) for k, v in
                pq.read_table(trace_path, columns=wanted).to_pydict().items()}
        starts = [float(f["start"]) for f in scenario.get("faults", []) if "start" in f]
        Ts = float(scenario.get("control_period", 1e-3))
        out = mu_columns(cols, preset, min(starts) if starts else None, Ts)
        out["mu.error"] = None
        return out
    except Exception as exc:  # noqa: BLE001 - recorded in the row
        return {"mu.error": f"{type(exc).__name__}: {exc}".splitlines()[0][:300]}


def residual_statistics(trace_path: Path, scenario: dict) -> dict[str, float | None]:
    """The residual level's statistics that give the ROC curve for any threshold.

    The alarm is ``level >= threshold`` (controller/fdi.py), and until the
    first switch to K2 the closed loop does not depend on the threshold, so
    for a threshold ``h`` at or below the preset's the run would have raised a
    false alarm iff ``level_max_healthy >= h`` and detected the fault iff
    ``level_max_fault >= h``, exactly. Above the preset's threshold the
    recorded levels after the switch belong to K2's loop, which a higher
    threshold would not have switched to: ``level_max_fault`` (taken before
    the switch) is then a lower bound of what the run would have seen.

    Returns
    -------
    dict
        ``fdi.onset_s`` (first fault start, s, None when healthy),
        ``fdi.threshold`` (the preset's), ``fdi.level_max_healthy`` (max
        over t >= 0 before the onset), ``fdi.level_max_fault`` (max from the
        onset to the first switch), ``fdi.level_max_after_onset`` (to the end)
        and ``fdi.level_q50_after_onset`` ... quantiles, in the residual's unit.
    """
    import pyarrow.parquet as pq

    cols = pq.read_table(trace_path, columns=["t", "residual_level", "threshold",
                                              "active_controller"]).to_pydict()
    t = np.asarray(cols["t"], dtype=float)
    level = np.asarray(cols["residual_level"], dtype=float)
    active = np.asarray(cols["active_controller"], dtype=float)
    thr = np.asarray(cols["threshold"], dtype=float)
    starts = [float(f["start"]) for f in scenario.get("faults", []) if "start" in f]
    onset = min(starts) if starts else None
    out: dict[str, float | None] = {
        "fdi.onset_s": onset,
        "fdi.threshold": float(np.nanmax(thr)) if len(thr) and np.isfinite(thr).any() else None,
    }
    running = t >= 0.0
    healthy = running & ((t < onset) if onset is not None else True)
    out["fdi.level_max_healthy"] = _max(level[healthy])
    names = ["fdi.level_max_fault", "fdi.level_max_after_onset"]
    names += [f"fdi.level_q{round(q * 100)}_after_onset" for q in LEVEL_QUANTILES]
    out.update(dict.fromkeys(names))
    if onset is not None:
        after = t >= onset
        switched = np.flatnonzero((active > 1.5) & after)
        before_switch = after & (t < t[switched[0]]) if len(switched) else after
        out["fdi.level_max_fault"] = _max(level[before_switch])
        out["fdi.level_max_after_onset"] = _max(level[after])
        finite = level[after][np.isfinite(level[after])]
        if len(finite):
            for q in LEVEL_QUANTILES:
                out[f"fdi.level_q{round(q * 100)}_after_onset"] = float(np.quantile(finite, q))
    return out


def flatten(report: Any, prefix: str = "") -> dict[str, Any]:
    """Scalars of a nested JSON value by key path; lists of scalars as JSON text."""
    out: dict[str, Any] = {}
    if isinstance(report, dict):
        for k, v in report.items():
            out.update(flatten(v, f"{prefix}.{k}" if prefix else str(k)))
    elif isinstance(report, list):
        if all(not isinstance(v, (dict, list)) for v in report):
            out[prefix] = json.dumps(report)
        else:
            for i, v in enumerate(report):
                out.update(flatten(v, f"{prefix}[{i}]"))
    else:
        out[prefix] = report
    return out


def warm_up() -> float:
    """Compile and import everything a run needs, once per worker process; seconds taken.

    numba compiles the plant's kernel on first use (``cache=True`` keeps the
    machine code in ``__pycache__``, so only the first worker on a fresh
    install pays the full compile); the imports of the ECU, pyarrow and the
    report cost about a second more. A 50 ms run does both.
    """
    from controller.preset import load_preset
    from emulator.bench import run_bench, virtual_bus
    from emulator.scenario import parse_scenario

    t0 = time.perf_counter()
    data = {"duration": 0.05, "premagnetisation": 0.01, "seed": 0,
            "setpoints": {"speed_ref_rpm": 100.0, "flux_ref": 1.0}}
    contract = _contract()
    scenario = parse_scenario(data, source=Path("warm-up.toml"), contract=contract)
    preset = load_preset("default")
    with tempfile.TemporaryDirectory(prefix="campaign-warm-up-") as tmp:
        outcome = run_bench(scenario, preset, out=Path(tmp), bus=virtual_bus(),
                            contract=contract, stdout=io.StringIO(), err=io.StringIO(), plots=False)
        # what run_one does with the trace after the bench (scipy.signal, the design weights)
        residual_statistics(outcome.trace, data)
        trace_mu_columns(outcome.trace, data, preset)
    return time.perf_counter() - t0


def _fault_columns(scenario: dict) -> dict[str, Any]:
    """``fault.kind``, ``fault.size`` (its size parameter) and ``fault.start_s`` of the first fault."""
    from emulator.fault_injection import FAULT_KINDS

    faults = scenario.get("faults", [])
    if not faults:
        return {"fault.kind": "none", "fault.size": None, "fault.start_s": None}
    f = faults[0]
    kind = f.get("kind", "?")
    size = None
    for p in FAULT_KINDS.get(kind).params if kind in FAULT_KINDS else ():
        if isinstance(f.get(p), (int, float)) and not isinstance(f.get(p), bool):
            size = float(f[p])
            break
    if size is None and kind == "dropout" and "stop" in f:
        size = float(f["stop"]) - float(f["start"])  # the dropout's length, s
    return {"fault.kind": kind, "fault.size": size, "fault.start_s": f.get("start")}


def _verdict_columns(verdicts: Any) -> dict[str, Any]:
    """``verdict.<requirement>`` (bool) and ``passed`` from a run's verdicts.json."""
    items = verdicts.get("verdicts", verdicts) if isinstance(verdicts, dict) else verdicts
    out: dict[str, Any] = {}
    if not isinstance(items, list):
        return out
    for v in items:
        if not isinstance(v, dict):
            continue
        req = v.get("requirement")
        expr = (req.get("check") or req.get("expr")) if isinstance(req, dict) else req
        out[f"verdict.{expr}"] = bool(v.get("passed"))
        if v.get("measured") is not None and isinstance(v.get("measured"), (int, float)):
            out[f"measured.{expr}"] = float(v["measured"])
    if isinstance(verdicts, dict) and "passed" in verdicts:
        out["passed"] = bool(verdicts["passed"])
    elif out:
        out["passed"] = all(x for k, x in out.items() if k.startswith("verdict."))
    return out


def _kept(folder: Path, keep: str, passed: bool) -> dict[str, bytes]:
    names = {"none": (), "traces": ("trace.parquet", "report.json"),
             "logs": ("trace.parquet", "report.json", "bus.log")}.get(keep)
    if keep == "failed":
        names = () if passed else ("trace.parquet", "report.json", "report.md", "bus.log",
                                   "verdicts.json")
    return {n: (folder / n).read_bytes() for n in names or () if (folder / n).exists()}


def _max(x: np.ndarray) -> float | None:
    x = x[np.isfinite(x)]
    return float(np.max(x)) if len(x) else None


def _cell(v: Any) -> Any:
    """An axis value as a parquet cell: numbers and strings as they are, tables as JSON."""
    if isinstance(v, (dict, list)):
        return json.dumps(v, sort_keys=True)
    return v
