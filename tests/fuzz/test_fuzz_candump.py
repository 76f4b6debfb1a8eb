"""The candump scanner (compiled, reading untrusted text) against python-can and the
frame-by-frame reader: random lines give the same frames in both engines, each
python-can's reading of the line, or are refused as bad lines by both."""

from __future__ import annotations

import io

import can
import numpy as np
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from controller.frame_table import NotTabular, scan_candump
from controller.replay import LogRead, _candump_frames

HEX = "0123456789abcdefABCDEF"
timestamps = st.one_of(
    st.from_regex(r"[0-9]{1,12}\.[0-9]{1,9}", fullmatch=True),
    st.from_regex(r"[0-9]{1,10}", fullmatch=True),
    st.sampled_from(["nan", "inf", "-inf", "1_000.5", "-1.0", "1e3", "0x10", "", "1.", ".5",
                     "+3.0", "१२३.४"]),
)
frames = st.builds(
    lambda ts, parens, channel, ident, sep, data, direction, tail: (
        (f"({ts})" if parens else ts) + " " + channel + " " + ident + sep + data
        + direction + tail),
    timestamps, st.booleans(), st.sampled_from(["vcan0", "can0", "7", "virtual", ""]),
    st.one_of(st.text(HEX, min_size=1, max_size=9), st.sampled_from(["100", "101", "7F0", "20000080"])),
    st.sampled_from(["#", "##", "", "#R", "#r"]),
    st.text(HEX, max_size=20),
    st.sampled_from(["", " T", " R", " t", " X", "  T"]),
    st.sampled_from(["", " ", "\t", " junk"]),
)
lines = st.one_of(frames, st.text(st.characters(blacklist_categories=("Cs",), blacklist_characters="\r\n\x0b\x0c\x1c\x1d\x1e\x85\u2028\u2029"), max_size=40))


def _python_can(line: str):
    try:
        return next(iter(can.CanutilsLogReader([line])), None)
    except Exception:
        return None


def _fields(msg):
    return (msg.timestamp, msg.arbitration_id, msg.is_extended_id, msg.is_remote_frame,
            msg.is_error_frame, bytes(msg.data) if not msg.is_remote_frame else b"")


@settings(max_examples=150, deadline=None)
@given(st.lists(lines, min_size=1, max_size=12))
@example(["(1000.5) vcan0 100#0A1 T"])   # odd digits: a cut byte, not a shorter frame
@example(["(nan) vcan0 100#00 T"])
@example(["1000.5 vcan0 100#00 T"])       # no parentheses
@example(["(1_000.5) vcan0 100#00 T"])
@example(["nan vcan0 0#", "(1.) vcan0 000#"])  # found: the scanner took "1.", the reader did not
@example(["(.5) vcan0 000#"])  # found: the scanner took ".5", the reader did not
@example(["(999.7) virtual A00#A3 T"])  # found by make fuzz: the scanner took a 12-bit standard id
def test_both_engines_agree_and_follow_python_can(text_lines):
    text = "".join(ln + "\n" for ln in text_lines)
    try:
        table, line_no, refused, n_lines = scan_candump(text.encode())
    except NotTabular:
        assume(False)  # CAN FD or a lone CR: the frame-by-frame engine reads such logs
    stream_log = LogRead()
    stream = list(_candump_frames(io.StringIO(text), stream_log))
    assert len(table) == len(stream)
    assert [n for n, _ in refused] == [int(b.split(":")[0].split()[1]) for b in
                                       stream_log.bad_lines] or len(refused) > 5
    assert len(refused) == stream_log.skipped_lines
    for r, msg in enumerate(stream):
        row = (float(table.timestamp[r]), int(table.arbitration_id[r]), bool(table.is_extended[r]),
               bool(table.is_remote[r]), bool(table.is_error[r]),
               b"" if table.is_remote[r] else table.data[r, :table.dlc[r]].tobytes())
        assert row == _fields(msg)
        # every frame read is python-can's reading of its line, and finite
        ref = _python_can(text_lines[int(line_no[r]) - 1 - 0])
        assert ref is not None and _fields(ref) == _fields(msg)
        assert np.isfinite(msg.timestamp)
