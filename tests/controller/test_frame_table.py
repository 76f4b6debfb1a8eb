"""controller.frame_table: the compiled candump scanner gives python-can's frames, field for field."""

from __future__ import annotations

import gzip
import io
from pathlib import Path

import can
import numpy as np
import pytest

from controller import frame_table
from controller.frame_table import NotTabular, iter_candump_chunks, scan_candump

GOLDEN = Path(__file__).resolve().parents[1] / "data" / "replay" / "golden-short-noise.log.gz"

#: lines python-can reads in ways the strict form does not cover, and lines it refuses
ODD_LINES = [
    "(1.5) can0 12345678#R",                  # remote, extended
    "(2.0) can0 1FF#R3 R",                    # remote with a length
    "(3.25)  can0 123#11",                    # two spaces
    "(4) 7 7FF#1122 t",                       # digit channel, lowercase direction
    "(5.0) can0 123#112",                     # odd number of hex digits
    "(6.0) can0 20000080#0000000000000000",   # error frame
    "(7.0) can0 1abcdef0#deadbeef",           # lowercase hex, extended
    "(8.000000) vcan0 100#",                  # no data
    "\t(9.0) can0 100#00",                    # leading tab
    "(10.0) can0 100#0011 T  ",               # trailing spaces
    "(1234567890.1234567) can0 100#00",       # 17 digits: python-can parses, not strict
    "(-1.0) can0 100#00",                     # negative time
    "(11.0) can0 0100#00",                    # 4-digit id: extended for python-can
    "garbage line",
    "(13.0) can0",
    "(x) can0 100#00",
    "(14.0) can0 100#0G",
    "",
    "   ",
]


#: lines python-can reads that the replay refuses as damaged (controller/candump_line.py):
#: an odd hex digit (a cut byte), a negative time, a 4-digit identifier (candump writes 3 or 8)
REFUSED_AS_DAMAGED = {"(5.0) can0 123#112", "(-1.0) can0 100#00", "(11.0) can0 0100#00"}


def python_can_frames(lines: list[str]) -> list[can.Message]:
    """python-can's reading, a line at a time as the replay's frame-by-frame reader does,
    without the lines the strict form refuses (:data:`REFUSED_AS_DAMAGED`)."""
    out = []
    for line in lines:
        if line in REFUSED_AS_DAMAGED:
            continue
        try:
            msg = next(iter(can.CanutilsLogReader([line])), None)
        except Exception:
            continue
        if msg is not None:
            out.append(msg)
    return out


def assert_same(table, msgs: list[can.Message]) -> None:
    assert len(table) == len(msgs)
    for i, m in enumerate(msgs):
        assert table.timestamp[i] == m.timestamp, i
        assert table.arbitration_id[i] == m.arbitration_id, i
        assert table.is_extended[i] == m.is_extended_id, i
        assert table.is_remote[i] == m.is_remote_frame, i
        assert table.is_error[i] == m.is_error_frame, i
        if m.is_remote_frame or m.is_error_frame:
            assert table.dlc[i] == m.dlc, i
        else:
            n = len(m.data)
            assert table.dlc[i] == n and bytes(table.data[i, :n]) == bytes(m.data), i
            assert not table.data[i, n:].any(), i


def test_golden_log_reads_as_python_can_reads_it():
    text = gzip.decompress(GOLDEN.read_bytes())
    table, line_no, refused, lines = scan_candump(text)
    msgs = list(can.CanutilsLogReader(io.StringIO(text.decode())))
    assert len(table) > 20000 and not refused
    assert_same(table, msgs)
    assert list(line_no[:3]) == [1, 2, 3] and lines == len(msgs)


def test_odd_and_bad_lines_go_through_python_can():
    rng = np.random.default_rng(4)
    body = gzip.decompress(GOLDEN.read_bytes()).decode().splitlines()[:300]
    lines = list(body)
    for odd in ODD_LINES:
        lines.insert(int(rng.integers(0, len(lines))), odd)
    text = "\n".join(lines) + "\n"
    table, line_no, refused, n_lines = scan_candump(text.encode())
    assert_same(table, python_can_frames(lines))
    expected_refused = [(i + 1, ln) for i, ln in enumerate(lines)
                        if ln.strip() and not python_can_frames([ln])]
    # garbage, "(13.0) can0", "(x) ...", "...#0G", and the three REFUSED_AS_DAMAGED
    assert refused == expected_refused and len(refused) == 7
    assert n_lines == len(lines)


def test_crlf_and_missing_last_newline():
    text = b"(1.000000) can0 100#0102 T\r\n(1.001000) can0 101#03\r\n(1.002000) can0 102#04"
    table, *_ = scan_candump(text)
    assert_same(table, python_can_frames(text.decode().replace("\r", "").split("\n")))


def test_timestamps_are_the_nearest_double_to_the_text():
    rng = np.random.default_rng(9)
    stamps = [f"{rng.uniform(0, 2e9):.{int(rng.integers(0, 7))}f}" for _ in range(2000)]
    stamps = [s for s in stamps if len(s.replace(".", "")) <= 15]
    text = "".join(f"({s}) can0 100#00\n" for s in stamps).encode()
    table, *_ = scan_candump(text)
    assert list(table.timestamp) == [float(s) for s in stamps]


def test_can_fd_and_a_carriage_return_inside_a_line_are_not_tabular():
    with pytest.raises(NotTabular, match="FD"):
        scan_candump(b"(1.0) can0 100##1001122\n")
    # 9 bytes in a classic frame: python-can takes it, the replay refuses it as damaged
    table, _, refused, _ = scan_candump(b"(1.0) can0 100#001122334455667788\n")
    assert len(table) == 0 and len(refused) == 1
    with pytest.raises(NotTabular, match="carriage return"):
        scan_candump(b"(1.0) can0 100#00\r(1.1) can0 100#01\n")


def test_chunks_end_at_line_ends(tmp_path):
    text = gzip.decompress(GOLDEN.read_bytes())[:50_000]
    path = tmp_path / "part.log.gz"
    path.write_bytes(gzip.compress(text))
    chunks = list(iter_candump_chunks(path, chunk_bytes=997))
    assert b"".join(chunks) == text
    assert all(c.endswith(b"\n") for c in chunks[:-1]) and len(chunks) > 40
    whole, *_ = scan_candump(text)
    parts = frame_table.FrameTable.concat([scan_candump(c)[0] for c in chunks])
    for f in ("timestamp", "arbitration_id", "dlc", "data"):
        assert np.array_equal(getattr(whole, f), getattr(parts, f))


def test_first_channel_is_python_cans():
    assert frame_table.first_channel(b"junk\n(1.0) 3 100#00\n") == 3
    assert frame_table.first_channel(b"(1.0) vcan0 100#00\n") == "vcan0"


def test_python_source_of_the_scanner_equals_the_compiled_kernel(monkeypatch):
    """Where numba is missing or disabled the kernel's Python source runs: same rows.

    Found by fuzz/fuzz_candump.py on its seed corpus: in CPython a byte read
    from the buffer is a numpy uint8, and ``m * 10 + (c - 48)`` stayed uint8,
    so every timestamp and identifier wrapped (999.7 s read as 3.2e-05 s).
    """
    kernel = frame_table._scan
    if not hasattr(kernel, "py_func"):
        pytest.skip("numba is not installed: the Python source is the only kernel")
    chunk = gzip.decompress(GOLDEN.read_bytes())[:200_000]
    chunk = chunk[:chunk.rindex(b"\n") + 1] + ("\n".join(ODD_LINES) + "\n").encode()
    compiled = scan_candump(chunk)
    monkeypatch.setattr(frame_table, "_scan", kernel.py_func)
    source = scan_candump(chunk)
    for name in ("timestamp", "arbitration_id", "is_extended", "is_remote", "is_error", "dlc", "data"):
        np.testing.assert_array_equal(getattr(source[0], name), getattr(compiled[0], name), err_msg=name)
    np.testing.assert_array_equal(source[1], compiled[1])
    assert source[2:] == compiled[2:]
    assert len(compiled[0]) > 1000
