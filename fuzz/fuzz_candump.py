"""atheris harness: the candump scanner on arbitrary bytes (see fuzz/README.md)."""

from __future__ import annotations

import sys

import atheris
import numpy as np

from controller import frame_table
from controller.frame_table import NotTabular, scan_candump

frame_table.warm_up()  # compile the kernel before its Python source is instrumented
COMPILED = frame_table._scan
PYTHON_SOURCE = atheris.instrument_func(COMPILED.py_func)
atheris.instrument_func(frame_table._python_can_row)
atheris.instrument_func(scan_candump)
FIELDS = ("timestamp", "arbitration_id", "is_extended", "is_remote", "is_error", "dlc", "data")


def _scan_with(kernel, chunk: bytes):
    frame_table._scan = kernel
    try:
        return scan_candump(chunk)
    except NotTabular as exc:
        return exc
    finally:
        frame_table._scan = COMPILED


def test_one_input(chunk: bytes) -> None:
    compiled = _scan_with(COMPILED, chunk)
    source = _scan_with(PYTHON_SOURCE, chunk)
    if isinstance(compiled, NotTabular) or isinstance(source, NotTabular):
        assert type(compiled) is type(source), (compiled, source)
        return
    t, line_no, refused, lines = compiled
    t2, line_no2, refused2, lines2 = source
    for name in FIELDS:
        a, b = getattr(t, name), getattr(t2, name)
        assert np.array_equal(a, b, equal_nan=name == "timestamp"), name
    assert np.array_equal(line_no, line_no2) and refused == refused2 and lines == lines2
    n = len(t)
    if n:
        assert np.all(np.diff(line_no) > 0)
        limit = np.where(t.is_extended, 1 << 29, 1 << 11)
        assert np.all((t.arbitration_id >= 0) & (t.arbitration_id < limit))
        data_rows = ~(t.is_remote | t.is_error)
        assert np.all((t.dlc[data_rows] >= 0) & (t.dlc[data_rows] <= 8))
        past = np.arange(8)[None, :] >= t.dlc[:, None]
        assert not np.any(t.data[data_rows][past[data_rows]])


if __name__ == "__main__":
    atheris.Setup(sys.argv, test_one_input)
    atheris.Fuzz()
