"""trace.parquet documents itself: every column the bench writes has a unit,
source and meaning in ``emulator.trace.COLUMNS``, in the file's schema and in
docs/trace-columns.md."""

from __future__ import annotations

import argparse
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from dbc import load_contract
from emulator import bench
from emulator.scenario import SCENARIO_DIR
from emulator.trace import COLUMN_INFO, COLUMNS, columns_markdown

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def trace_schema(tmp_path_factory):
    """Schema of the trace of a 0.2 s bench run (short-noise cut short, no requirements)."""
    out = tmp_path_factory.mktemp("trace")
    text = (SCENARIO_DIR / "short-noise.toml").read_text(encoding="utf-8")
    text = text[: text.index("[[expect]]")].replace("duration = 3.5", "duration = 0.2")
    # the load step and the noise inside the run (a time outside it is refused)
    text = text.replace("t = 0.5", "t = 0.05").replace("start = 1.0", "start = 0.1")
    scenario = out / "tiny.toml"
    scenario.write_text(text, encoding="utf-8")
    parser = argparse.ArgumentParser()
    bench.add_arguments(parser)
    code = bench.main(parser.parse_args(["--scenario", str(scenario), "--out", str(out / "run"),
                                         "--rerun", "off", "--quiet"]))
    assert code == 0
    return pq.read_schema(out / "run" / "trace.parquet")


def test_every_written_column_has_an_entry(trace_schema):
    written = list(trace_schema.names)
    assert [n for n in written if n not in COLUMN_INFO] == []
    assert set(COLUMN_INFO) == set(written)  # no entry for a column that is not written
    assert [c.name for c in COLUMNS] == written  # the table in the file's order


def test_schema_carries_unit_source_and_meaning(trace_schema):
    for field in trace_schema:
        c = COLUMN_INFO[field.name]
        meta = field.metadata
        assert meta[b"unit"].decode() == c.unit, field.name
        assert meta[b"source"].decode() == c.source in ("plant", "ECU"), field.name
        assert meta[b"description"].decode() == c.meaning and c.meaning, field.name


def test_doc_is_the_generated_table():
    doc = (REPO / "docs" / "trace-columns.md").read_text(encoding="utf-8")
    assert doc == columns_markdown(), "regenerate: python -m emulator.trace > docs/trace-columns.md"
    for c in COLUMNS:
        assert f"| `{c.name}` | {c.unit} | {c.source} |" in doc


@pytest.mark.parametrize("column, message, signal", [
    ("torque_ref", "DriveFrame", "TorqueRef"), ("omega_frame", "DriveFrame", "OmegaFrame"),
    ("flux_ref", "DriveFrame", "FluxRef"), ("isd_ref", "DriveCommand", "IsdRef"),
    ("isq_ref", "DriveCommand", "IsqRef"), ("theta", "DriveCommand", "Theta"),
    ("speed_ref", "BenchSetpoint", "SpeedRef"), ("speed_wire", "EncoderFeedback", "Speed"),
    ("speed_meas", "EncoderFeedback", "Speed"), ("ia", "PhaseCurrents", "Ia"),
    ("e2e_errors", "EcuStatus", "E2EErrors"), ("residual", "EcuFdi", "Residual"),
    ("threshold", "EcuFdi", "Threshold"),
])
def test_units_of_columns_on_the_wire_are_the_dbcs(column, message, signal):
    # the DBC spells N·m in ASCII (N.m): the same unit
    spec = next(s for s in load_contract().message(message).signals if s.name == signal)
    assert COLUMN_INFO[column].unit == spec.unit.replace("N.m", "N·m")


def test_ecu_child_trace_lands_under_the_trace_names(tmp_path):
    """A two-process bench reads the ECU child's trace (its signal names, i_sd/i_sq)
    and joins it under the table's one naming scheme (isd_meas/isq_meas)."""
    import io

    import pyarrow as pa

    from emulator.node import TRUTH_COLUMNS
    from emulator.trace import ECU_SIGNAL_NAMES, join_columns

    child = tmp_path / "ecu.parquet"
    pq.write_table(pa.table({"period": [0, 1], "i_sd": [1.5, 2.5], "i_sq": [-3.0, 4.0],
                             "speed_meas": [10.0, 11.0]}), child)
    rows = bench._read_ecu_trace(child, io.StringIO())
    assert rows[1]["i_sd"] == 2.5 and ECU_SIGNAL_NAMES["i_sd"] == "isd_meas"
    truth = [tuple(float(k) if name == "period" else 0.0 for name in TRUTH_COLUMNS) for k in (0, 1)]
    cols = join_columns(truth, rows)
    assert list(cols["isd_meas"]) == [1.5, 2.5] and list(cols["isq_meas"]) == [-3.0, 4.0]
    assert list(cols["speed_meas"]) == [10.0, 11.0]
    assert "i_sd" not in cols and "isd" not in cols and "enabled" not in cols
