"""The per-period trace of a run: truth from the plant, signals from the ECU.

One row per control period, SI units, written as ``trace.parquet``; the
report and the Rerun log read the same columns. During a run the bench only
appends the plant's rows and the ECU's signal tuples to lists (the cheapest
thing per period); the columns are built once, here.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import NamedTuple

import numpy as np

#: Offset of the bus-log timestamps from scenario time in lockstep runs, s.
#: The log's time base is the trace's (t = 0 at the scenario start), but
#: pre-magnetisation runs at t < 0 and the candump format (as cantools and
#: candump read it) has no negative times; so a lockstep ``bus.log`` stamps
#: each frame with ``LOG_EPOCH + t``: 1001.000000 is t = 1 s.
LOG_EPOCH = 1000.0

#: trace columns taken from the ECU's signals (the ECU's own t is the period's t)
ECU_COLUMNS = (
    "speed_ref", "speed_meas", "torque_ref", "torque_k1", "torque_k2", "isd_ref", "isq_ref",
    "isd_meas", "isq_meas", "flux_ref", "flux_est", "theta", "omega_frame", "residual",
    "residual_level", "threshold", "alarm", "active_controller", "state", "fault_code",
    "switch_reason", "bump", "e2e_errors", "enable",
)

#: trace names of the ECU's signals where they differ: one naming scheme for the
#: whole table, <quantity>_ref (sent), <quantity>_meas (what the ECU measured),
#: <quantity>_true (the plant's truth)
ECU_SIGNAL_NAMES = {"i_sd": "isd_meas", "i_sq": "isq_meas"}

#: columns stored as int32 in the parquet file (-1 where unknown)
INTEGER_COLUMNS = frozenset({"period", "alarm", "active_controller", "state", "fault_code",
                             "switch_reason", "enable", "i_limit_active", "runtime_faults"})


class TraceColumn(NamedTuple):
    """One column of ``trace.parquet``: what a user's tool is told about it.

    ``unit`` is SI (UTF-8: ``N·m``; the DBC's ASCII spelling is ``N.m``), ``-``
    for a dimensionless value, a flag or an enumeration; ``source`` the node
    that computed it (``plant``: the emulator's truth, never on the bus;
    ``ECU``: the drive's own signals).
    """

    name: str
    unit: str
    source: str
    meaning: str


_P, _E = "plant", "ECU"
#: every column the writer produces, in the file's order; the writer puts unit,
#: source and meaning into the parquet schema as field metadata, and
#: docs/trace-columns.md is generated from it (python -m emulator.trace)
COLUMNS: tuple[TraceColumn, ...] = (
    TraceColumn("period", "-", _P, "control period index k (int32)"),
    TraceColumn("t", "s", _P, "scenario time of the period start, k*Ts - premagnetisation; "
                "the ECU's measurements of period k were taken here"),
    TraceColumn("speed_wire", "rad/s", _P, "the encoder module's mechanical speed before the "
                "scenario's signal faults: what EncoderFeedback.Speed carries without them"),
    TraceColumn("j", "kg·m²", _P, "rotor inertia in force (after [[parameter_changes]])"),
    TraceColumn("f_v", "N·m·s/rad", _P, "viscous friction in force (after [[parameter_changes]])"),
    TraceColumn("t_end", "s", _P, "end of the period (t + Ts): the truth columns are the plant "
                "state then, the result of period k's command"),
    TraceColumn("speed_true", "rad/s", _P, "true mechanical speed"),
    TraceColumn("theta_mech", "rad", _P, "true mechanical angle, unwrapped"),
    TraceColumn("torque_true", "N·m", _P, "true electromagnetic torque"),
    TraceColumn("load_torque", "N·m", _P, "load torque held over the period"),
    TraceColumn("flux_true", "Wb", _P, "true rotor flux magnitude |psi_r|"),
    TraceColumn("flux_angle", "rad", _P, "true rotor flux angle, in (-pi, pi]"),
    TraceColumn("isd_true", "A", _P, "true stator d current in the commanded frame (power-invariant)"),
    TraceColumn("isq_true", "A", _P, "true stator q current in the commanded frame (power-invariant)"),
    TraceColumn("isd_ref_ps", "A", _P, "d current reference the power stage regulates, after "
                "its current limit"),
    TraceColumn("isq_ref_ps", "A", _P, "q current reference the power stage regulates, after "
                "its current limit"),
    TraceColumn("ia", "A", _P, "true phase a current"),
    TraceColumn("ib", "A", _P, "true phase b current"),
    TraceColumn("ic", "A", _P, "true phase c current"),
    TraceColumn("i_alpha", "A", _P, "true stator current, stationary alpha axis"),
    TraceColumn("i_beta", "A", _P, "true stator current, stationary beta axis"),
    TraceColumn("v_alpha", "V", _P, "stator voltage of the last inner step, alpha axis"),
    TraceColumn("v_beta", "V", _P, "stator voltage of the last inner step, beta axis"),
    TraceColumn("v_d", "V", _P, "stator voltage of the last inner step, commanded d axis"),
    TraceColumn("v_q", "V", _P, "stator voltage of the last inner step, commanded q axis"),
    TraceColumn("v_limit_active", "-", _P, "fraction of the period's inner steps with the "
                "voltage limit active, 0..1"),
    TraceColumn("i_limit_active", "-", _P, "1 when the power stage's current limit was active "
                "in the period (int32)"),
    TraceColumn("v_limit_count", "inner steps", _P, "inner steps with the voltage limit active "
                "since the start"),
    TraceColumn("i_limit_count", "periods", _P, "periods with the current limit active since "
                "the start"),
    TraceColumn("enable_applied", "-", _P, "1 when the inverter was enabled in the period (the "
                "plant's view of the ECU's enable)"),
    TraceColumn("runtime_faults", "-", _P, "bit mask of the operator's runtime fault slots "
                "acting in the period, bit N for slot N (BenchFault, docs/live-bench.md; int32)"),
    TraceColumn("speed_ref", "rad/s", _E, "mechanical speed reference in use"),
    TraceColumn("speed_meas", "rad/s", _E, "measured mechanical speed the ECU holds (from "
                "EncoderFeedback, faults included)"),
    TraceColumn("torque_ref", "N·m", _E, "applied torque reference (DriveFrame.TorqueRef)"),
    TraceColumn("torque_k1", "N·m", _E, "limited output of K1 this period"),
    TraceColumn("torque_k2", "N·m", _E, "limited output of K2 this period"),
    TraceColumn("isd_ref", "A", _E, "d current reference sent (DriveCommand.IsdRef)"),
    TraceColumn("isq_ref", "A", _E, "q current reference sent (DriveCommand.IsqRef)"),
    TraceColumn("isd_meas", "A", _E, "measured d current in the ECU's estimated frame"),
    TraceColumn("isq_meas", "A", _E, "measured q current in the ECU's estimated frame"),
    TraceColumn("flux_ref", "Wb", _E, "rotor flux reference"),
    TraceColumn("flux_est", "Wb", _E, "rotor flux of the ECU's current model"),
    TraceColumn("theta", "rad", _E, "electrical frame angle sent, at the period start "
                "(DriveCommand.Theta)"),
    TraceColumn("omega_frame", "rad/s", _E, "electrical frame rate sent (DriveFrame.OmegaFrame)"),
    TraceColumn("residual", "-", _E, "raw FDI residual (the preset's residual generator's unit)"),
    TraceColumn("residual_level", "-", _E, "evaluated residual level compared with the "
                "threshold (the preset's unit)"),
    TraceColumn("threshold", "-", _E, "alarm threshold (the preset's unit)"),
    TraceColumn("alarm", "-", _E, "1 while level >= threshold and FDI enabled (int32, "
                "EcuStatus.Alarm)"),
    TraceColumn("active_controller", "-", _E, "1 = K1, 2 = K2 (int32, value table "
                "ActiveController of drive.dbc)"),
    TraceColumn("state", "-", _E, "ECU state (int32, value table EcuState of drive.dbc)"),
    TraceColumn("fault_code", "-", _E, "cause of the safe state (int32, value table FaultCode)"),
    TraceColumn("switch_reason", "-", _E, "reason of the latest FTC decision (int32, value "
                "table SwitchReason)"),
    TraceColumn("bump", "N·m", _E, "torque step at the latest switch, T_new - T_old"),
    TraceColumn("e2e_errors", "frames", _E, "received frames dropped by E2E, length or range "
                "checks so far"),
    TraceColumn("enable", "-", _E, "DriveCommand.Enable sent (int32)"),
)
#: name -> :class:`TraceColumn`
COLUMN_INFO = {c.name: c for c in COLUMNS}


def join_columns(truth_rows: list[tuple], ecu_rows: dict[int, dict] | list[tuple]) -> dict[str, np.ndarray]:
    """Join the plant's truth rows and the ECU's signals by period.

    Parameters
    ----------
    truth_rows : list of tuple
        ``emulator.node.truth_row`` of each period, in order.
    ecu_rows : list of EcuSignals or dict
        The in-process ECU's signal tuples, one per period in the same order,
        or (from a child process's trace) a dict period -> {signal: value}.
    """
    from emulator.node import TRUTH_COLUMNS

    n = len(truth_rows)
    table = np.array(truth_rows, dtype=float).reshape(n, len(TRUTH_COLUMNS))
    cols = {name: table[:, j].copy() for j, name in enumerate(TRUTH_COLUMNS)}
    for name in ECU_COLUMNS:
        cols[name] = np.full(n, math.nan)
    if isinstance(ecu_rows, list):
        ecu = ecu_rows[:n]
        if ecu:
            fields = ecu[0]._fields
            signals = np.array(ecu, dtype=float)
            for j, name in enumerate(fields):
                name = ECU_SIGNAL_NAMES.get(name, name)
                if name in ECU_COLUMNS:
                    cols[name][: len(ecu)] = signals[:, j]
    else:
        for i, k in enumerate(cols["period"]):
            row = ecu_rows.get(int(k))
            if row is None:
                continue
            for signal, value in row.items():
                name = ECU_SIGNAL_NAMES.get(signal, signal)
                if name in cols and name in ECU_COLUMNS:
                    cols[name][i] = value
    return cols


def write_parquet(columns: dict[str, np.ndarray], path: Path) -> Path:
    """Write the trace: floats as float64, flags and enums as int32 (-1 where unknown)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    arrays, fields = [], []
    for name, a in columns.items():
        if name in INTEGER_COLUMNS:
            arr = pa.array(np.nan_to_num(a, nan=-1).astype(np.int32))
        else:
            arr = pa.array(np.asarray(a, dtype=float))
        arrays.append(arr)
        fields.append(pa.field(name, arr.type, metadata=field_metadata(name)))
    pq.write_table(pa.Table.from_arrays(arrays, schema=pa.schema(fields)), path)
    return path


def field_metadata(name: str) -> dict[bytes, bytes] | None:
    """Parquet field metadata of a column: ``b"unit"``, ``b"source"``, ``b"description"``.

    None for a column without an entry in :data:`COLUMNS` (written all the
    same: a run's trace is not lost for a missing description; a test holds
    the table complete).
    """
    c = COLUMN_INFO.get(name)
    if c is None:
        return None
    return {b"unit": c.unit.encode(), b"source": c.source.encode(),
            b"description": c.meaning.encode()}


def columns_markdown() -> str:
    """``docs/trace-columns.md``: the table of :data:`COLUMNS`, generated."""
    lines = [
        "# trace.parquet columns",
        "",
        "<!-- generated by `python -m emulator.trace` from emulator/trace.py COLUMNS; "
        "do not edit -->",
        "",
        "One row per control period. Every column carries its unit, source and meaning as "
        "parquet field metadata (`unit`, `source`, `description`): "
        "`pyarrow.parquet.read_schema(path).field(name).metadata`. Flags and enumerations "
        "are int32 (-1 where the ECU sent nothing that period), everything else float64. "
        "Units are SI, `-` for dimensionless values, flags and enumerations (their codes: "
        "the value tables of `dbc/drive.dbc`). `plant` columns are the emulator's truth "
        "and never go on the bus; `ECU` columns are the drive's own signals. One naming "
        "scheme: `<quantity>_ref` is what the ECU sent, `<quantity>_meas` what it measured, "
        "`<quantity>_true` the plant's truth (`speed_ref`, `speed_meas`, `speed_true`; "
        "`isd_ref`, `isd_meas`, `isd_true`; `enable`, `enable_applied`).",
        "",
        "| column | unit | source | meaning |",
        "|---|---|---|---|",
    ]
    lines += [f"| `{c.name}` | {c.unit} | {c.source} | {c.meaning} |" for c in COLUMNS]
    return "\n".join(lines) + "\n"


def read_trace(path: Path) -> dict[str, np.ndarray]:
    """Read a ``trace.parquet`` back as a dict of numpy arrays."""
    import pyarrow.parquet as pq

    table = pq.read_table(path)
    return {name: table.column(name).to_numpy() for name in table.column_names}


if __name__ == "__main__":
    # regenerate the doc: python -m emulator.trace > docs/trace-columns.md
    import sys

    sys.stdout.write(columns_markdown())
