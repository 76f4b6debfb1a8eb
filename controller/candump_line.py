"""The strict candump line form both replay engines read; any other line is a bad line.

python-can's ``CanutilsLogReader`` is lenient: ``float()`` takes ``nan``,
``inf`` and ``1_000.5`` as timestamps and a missing parenthesis goes
unnoticed (it cuts the first and last character off), an odd number of hex
digits gives a frame one byte shorter than the line, and a data field of any
length is taken. In a replay each of these is a damaged file read as if it
were whole, so the replay refuses them before python-can's parser sees the
line: the frame-by-frame engine (:mod:`controller.replay`) and the columnar
one (:mod:`controller.frame_table`, whose compiled scanner accepts only a
subset of this form and hands every other line here) route the same lines
to the bad-line path.

The form is what ``candump -L`` and python-can's writer produce::

    (1436509052.249713) vcan0 123#DEADBEEF [T|R]
    (1436509052.249713) vcan0 1F334455#R[DLC]
    (1436509052.249713) vcan0 123##1<FD payload>

timestamp: decimal digits, optionally a point and more digits, in parentheses;
identifier: 3 hex digits (standard, at most 7FF) or 8 (extended, error
flag allowed); data: whole bytes, at most 8 (classic) or 64 (CAN FD); an
optional direction after the frame, as python-can writes it.
"""

from __future__ import annotations

import re

_FORM = re.compile(
    r"""\([0-9]+(?:\.[0-9]*)?\)\s+      # timestamp (the scanner takes "1." too)
        \S+\s+                           # channel
        (?:[0-7][0-9A-Fa-f]{2}|[0-9A-Fa-f]{8})
        \#(?:(?:[0-9A-Fa-f]{2}){0,8}     # classic data
            |[Rr][0-8]?                  # remote frame, its DLC
            |\#[0-9A-Fa-f](?:[0-9A-Fa-f]{2}){0,64})   # CAN FD: flags, data
        (?:\s+[RrTt])?""",
    re.VERBOSE,
)


def is_candump_line(text: str) -> bool:
    """True when *text* (one line, its line end included or not) has the strict form."""
    return _FORM.fullmatch(text.strip()) is not None


__all__ = ["is_candump_line"]
