"""The per-period trace of a run: truth from the plant, signals from the ECU.

One row per control period, SI units, written as ``trace.parquet``; the
report and the Rerun log read the same columns. During a run the bench only
appends the plant's rows and the ECU's signal tuples to lists (the cheapest
thing per period); the columns are built once, here.
"""

from __future__ import annotations

import math
from pathlib import Path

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
    "i_sd", "i_sq", "flux_ref", "flux_est", "theta", "omega_frame", "residual",
    "residual_level", "threshold", "alarm", "active_controller", "state", "fault_code",
    "switch_reason", "bump", "e2e_errors", "enable",
)

#: columns stored as int32 in the parquet file (-1 where unknown)
INTEGER_COLUMNS = frozenset({"period", "alarm", "active_controller", "state", "fault_code",
                             "switch_reason", "enable", "i_limit_active"})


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
                if name in ECU_COLUMNS:
                    cols[name][: len(ecu)] = signals[:, j]
    else:
        for i, k in enumerate(cols["period"]):
            row = ecu_rows.get(int(k))
            if row is None:
                continue
            for name in ECU_COLUMNS:
                if name in row:
                    cols[name][i] = row[name]
    return cols


def write_parquet(columns: dict[str, np.ndarray], path: Path) -> Path:
    """Write the trace: floats as float64, flags and enums as int32 (-1 where unknown)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    arrays = {}
    for name, a in columns.items():
        if name in INTEGER_COLUMNS:
            arrays[name] = pa.array(np.nan_to_num(a, nan=-1).astype(np.int32))
        else:
            arrays[name] = pa.array(np.asarray(a, dtype=float))
    pq.write_table(pa.table(arrays), path)
    return path


def read_trace(path: Path) -> dict[str, np.ndarray]:
    """Read a ``trace.parquet`` back as a dict of numpy arrays."""
    import pyarrow.parquet as pq

    table = pq.read_table(path)
    return {name: table.column(name).to_numpy() for name in table.column_names}
