"""A candump log read into columns: one numpy array per frame field.

The replay of a bench log costs more in reading than in the ECU: python-can's
``CanutilsLogReader`` builds a ``can.Message`` per line (about 3.3 us a frame,
18 us for the five frames of a 1 ms period). :func:`read_candump_table` reads
the same file into a :class:`FrameTable` with a compiled scanner, at a small
fraction of that, and hands every line the scanner does not accept in its
strict form to python-can's own parser, so the result is the frame sequence
python-can reads, field for field (``tests/controller/test_frame_table.py``
checks that on clean and damaged logs).

The strict form is what candump ``-L`` and python-can's writer produce for a
classic data frame::

    (1234.567890) vcan0 123#0011223344556677 T

a timestamp of at most 15 digits, a 3-digit (standard) or 8-digit (extended,
no error flag) identifier, 0 to 8 data bytes, an optional ``T``/``R``
direction. Anything else (remote frames, error frames, odd spacing, junk)
goes through python-can line by line: a line it parses becomes a row, a line
it refuses is skipped and counted. A CAN FD frame (up to 64 bytes) does not
fit the table's 8 data columns, and a carriage return inside a line makes it
two lines to python's text mode: then :class:`NotTabular` is raised and the
caller reads the log frame by frame instead.

Timestamps: the scanner keeps the digits as one integer ``m`` and the count
``d`` of decimals, and computes ``m / 10**d``. Both are exact doubles (``m <
2**53``) and IEEE division rounds correctly, so the result is the double
nearest to the decimal text, which is what ``float()`` returns.
"""

from __future__ import annotations

import gzip
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dbc.jit import compiled as _compiled

#: data bytes a row holds (classic CAN)
DATA_WIDTH = 8
#: bytes read from the file per chunk; a chunk ends at a line end
CHUNK_BYTES = 4 << 20
#: digits a strict timestamp may have, so that the digits fit a double exactly
_MAX_TS_DIGITS = 15


class NotTabular(Exception):
    """The log holds a frame the table cannot represent (CAN FD)."""


@dataclass
class FrameTable:
    """Frames as columns, in recorded order.

    Attributes
    ----------
    timestamp : ndarray of float64
        Seconds, as in the log.
    arbitration_id : ndarray of int64
    is_extended : ndarray of bool
    is_remote : ndarray of bool
    is_error : ndarray of bool
    dlc : ndarray of int64
        Data bytes of data frames (``len(msg.data)``, which the ECU checks); the
        requested length of remote frames.
    data : ndarray of uint8, shape (n, 8)
        Payload, zero beyond ``dlc`` (and for remote and error frames).
    """

    timestamp: np.ndarray
    arbitration_id: np.ndarray
    is_extended: np.ndarray
    is_remote: np.ndarray
    is_error: np.ndarray
    dlc: np.ndarray
    data: np.ndarray

    def __len__(self) -> int:
        return len(self.timestamp)

    @classmethod
    def empty(cls, n: int = 0) -> "FrameTable":
        return cls(np.zeros(n), np.zeros(n, np.int64), np.zeros(n, bool), np.zeros(n, bool),
                   np.zeros(n, bool), np.zeros(n, np.int64), np.zeros((n, DATA_WIDTH), np.uint8))

    def take(self, index) -> "FrameTable":
        """Rows by a slice, mask or index array."""
        return FrameTable(self.timestamp[index], self.arbitration_id[index],
                          self.is_extended[index], self.is_remote[index], self.is_error[index],
                          self.dlc[index], self.data[index])

    @classmethod
    def concat(cls, parts: list["FrameTable"]) -> "FrameTable":
        if len(parts) == 1:
            return parts[0]
        return cls(*(np.concatenate([getattr(p, f) for p in parts]) for f in _FIELDS))

    def message(self, i: int, channel=None):
        """Row *i* as a ``can.Message`` (for the frame-by-frame code paths)."""
        import can

        remote = bool(self.is_remote[i])
        error = bool(self.is_error[i])
        n = int(self.dlc[i])
        return can.Message(timestamp=float(self.timestamp[i]),
                           arbitration_id=int(self.arbitration_id[i]),
                           is_extended_id=bool(self.is_extended[i]), is_remote_frame=remote,
                           is_error_frame=error, dlc=n, channel=channel,
                           data=None if remote or error else bytes(self.data[i, :n]))


_FIELDS = ("timestamp", "arbitration_id", "is_extended", "is_remote", "is_error", "dlc", "data")


@_compiled
def _hex(c: int) -> int:
    if 48 <= c <= 57:
        return c - 48
    if 65 <= c <= 70:
        return c - 55
    if 97 <= c <= 102:
        return c - 87
    return -1


@_compiled
def _scan(buf, ts_digits, ts_decimals, ids, ext, dlc, data, strict, line_no, line_start,
          line_end):
    """Scan the complete lines of *buf* (uint8) into the preallocated columns.

    Every line that is not blank gives a row: ``strict[row]`` is True when
    the line had the strict form and its fields are filled, False when
    python-can must parse it (``line_start``/``line_end`` locate its text).
    Returns the number of rows and of lines.
    """
    n = len(buf)
    row = 0
    line = 0
    pos = 0
    while pos < n:
        end = pos
        while end < n and buf[end] != 10:
            end += 1
        line += 1
        stop = end
        if stop > pos and buf[stop - 1] == 13:
            stop -= 1
        blank = True
        printable = True  # only then may the strict form apply (python-can splits on more)
        for j in range(pos, stop):
            c = buf[j]
            if c != 32 and c != 9 and c != 13 and c != 11 and c != 12:
                blank = False
            if c < 32 or c > 126:
                printable = False
        if not blank:
            line_no[row] = line
            line_start[row] = pos
            line_end[row] = end
            strict[row] = False
            ok = printable
            i = pos
            # (digits[.digits])
            if buf[i] != 40:
                ok = False
            i += 1
            m = 0
            digits = 0
            decimals = -1
            while ok and i < stop and buf[i] != 41:
                # int(): in CPython (numba missing or disabled) a uint8 byte
                # would keep the sum in uint8 and wrap; compiled it is a no-op
                c = int(buf[i])
                if 48 <= c <= 57:
                    m = m * 10 + (c - 48)
                    digits += 1
                    if decimals >= 0:
                        decimals += 1
                elif c == 46 and decimals < 0 and digits > 0:
                    # a point needs a digit before it ("(.5)" is not candump's
                    # form; the frame-by-frame reader refuses it too)
                    decimals = 0
                else:
                    ok = False
                i += 1
            if ok and (i >= stop or digits == 0 or digits > _MAX_TS_DIGITS):
                ok = False
            i += 1
            # one space, a channel without blanks, one space
            if ok and (i >= stop or buf[i] != 32):
                ok = False
            i += 1
            c0 = i
            while ok and i < stop and buf[i] != 32:
                i += 1
            if ok and (i == c0 or i >= stop):
                ok = False
            i += 1
            # identifier: 3 or 8 hex digits, then '#'
            ident = 0
            nid = 0
            while ok and i < stop and buf[i] != 35:
                h = _hex(int(buf[i]))
                if h < 0:
                    ok = False
                ident = ident * 16 + h
                nid += 1
                i += 1
            # a 3-digit identifier is an 11-bit one: at most 7FF (A00 is no CAN frame)
            if ok and (i >= stop or not ((nid == 3 and ident <= 0x7FF) or (nid == 8 and ident < 0x20000000))):
                ok = False
            i += 1
            # data: 0..16 hex digits in pairs; '#' (FD) or 'R' (remote) go to python-can
            nbytes = 0
            while ok and i < stop and buf[i] != 32:
                if nbytes >= 8 or i + 1 >= stop:
                    ok = False
                    break
                hi = _hex(int(buf[i]))
                lo = _hex(int(buf[i + 1]))
                if hi < 0 or lo < 0:
                    ok = False
                    break
                data[row, nbytes] = hi * 16 + lo
                nbytes += 1
                i += 2
            # optional " T" / " R" (either case), then the end of the line
            if ok and i < stop:
                if not (i + 2 == stop and buf[i] == 32
                        and (buf[i + 1] | 32) in (116, 114)):
                    ok = False
            if ok:
                strict[row] = True
                ts_digits[row] = m
                ts_decimals[row] = decimals if decimals > 0 else 0
                ids[row] = ident
                ext[row] = nid == 8
                dlc[row] = nbytes
            else:
                for j in range(DATA_WIDTH):
                    data[row, j] = 0
            row += 1
        pos = end + 1
    return row, line


def _python_can_row(text: str):
    """python-can's parse of one line: a ``can.Message``, or None when it refuses the line."""
    import can

    from controller.candump_line import is_candump_line

    if not is_candump_line(text):
        return None  # damaged or lenient forms python-can would misread (see candump_line)
    try:
        return next(iter(can.CanutilsLogReader([text])), None)
    except (OSError, EOFError):
        raise
    except Exception:  # the parser raises ValueError/IndexError on junk
        return None


def scan_candump(chunk: bytes, first_line: int = 0):
    """Rows of the complete lines in *chunk*.

    Returns
    -------
    table : FrameTable
        The frames, in order.
    line_no : ndarray of int64
        File line number of each row (counting from ``first_line + 1``).
    refused : list of (int, str)
        Lines python-can refused too (line number, text): skipped.
    lines : int
        Lines in *chunk*.

    Raises
    ------
    NotTabular
        A CAN FD frame, or a carriage return inside a line.
    """
    buf = np.frombuffer(chunk, np.uint8)
    cap = int(np.count_nonzero(buf == 10)) + 1
    t = FrameTable.empty(cap)
    ts_digits = np.zeros(cap, np.int64)
    ts_decimals = np.zeros(cap, np.int64)
    strict = np.zeros(cap, bool)
    line_no = np.zeros(cap, np.int64)
    start = np.zeros(cap, np.int64)
    end = np.zeros(cap, np.int64)
    rows, lines = _scan(buf, ts_digits, ts_decimals, t.arbitration_id, t.is_extended, t.dlc,
                        t.data, strict, line_no, start, end)
    t = t.take(slice(0, rows))
    t.timestamp = ts_digits[:rows] / 10.0 ** ts_decimals[:rows]
    strict = strict[:rows]
    line_no = line_no[:rows] + first_line
    refused = []
    if not strict.all():
        keep = np.ones(rows, bool)
        for r in np.flatnonzero(~strict):
            text = chunk[start[r]:end[r]].decode("utf-8", errors="replace")
            if "\r" in text.removesuffix("\r"):
                # python's text mode also ends a line at a lone CR, so the
                # frame-by-frame reader sees several lines here
                raise NotTabular(f"line {line_no[r]}: a carriage return inside the line")
            if not text.strip():
                # blank to python (Unicode spaces, separators): skipped, not refused
                keep[r] = False
                continue
            msg = _python_can_row(text)
            if msg is None:
                keep[r] = False
                refused.append((int(line_no[r]), text))
                continue
            if msg.is_fd or len(msg.data) > DATA_WIDTH:
                raise NotTabular(f"line {line_no[r]}: a CAN FD frame")
            t.timestamp[r] = msg.timestamp
            t.arbitration_id[r] = msg.arbitration_id
            t.is_extended[r] = msg.is_extended_id
            t.is_remote[r] = msg.is_remote_frame
            t.is_error[r] = msg.is_error_frame
            # python-can may give a data frame fewer dlc than data bytes (odd
            # hex digits); the ECU's checks see len(data), so the table does
            t.dlc[r] = msg.dlc if msg.is_remote_frame or msg.is_error_frame else len(msg.data)
            t.data[r, :len(msg.data)] = np.frombuffer(bytes(msg.data), np.uint8)
        if not keep.all():
            t = t.take(keep)
            line_no = line_no[keep]
    return t, line_no, refused, lines


def first_channel(chunk: bytes):
    """The channel of the first frame line of *chunk*, as python-can gives it (int if digits)."""
    for raw in chunk.split(b"\n"):
        msg = _python_can_row(raw.decode("utf-8", errors="replace"))
        if msg is not None:
            return msg.channel
    return None


def iter_candump_chunks(path: str | Path, chunk_bytes: int | None = None):
    """Yield the file's bytes in chunks that end at a line end (the last may not).

    ``.gz`` files are decompressed as they are read; a truncated gzip
    stream raises ``EOFError`` after the chunks that could be read.
    *chunk_bytes* defaults to :data:`CHUNK_BYTES`.
    """
    path = Path(path)
    chunk_bytes = chunk_bytes or CHUNK_BYTES
    opener = gzip.open if path.suffix.lower() == ".gz" else open
    with opener(path, "rb") as f:
        rest = b""
        while True:
            block = f.read(chunk_bytes)
            if not block:
                if rest:
                    yield rest
                return
            block = rest + block
            cut = block.rfind(b"\n")
            if cut < 0:
                rest = block
                continue
            rest = block[cut + 1:]
            yield block[:cut + 1]


def warm_up() -> None:
    """Compile (or load from the cache) the scanner now, outside any timed loop."""
    scan_candump(b"(0.000000) can0 123#00 T\n")


__all__ = ["DATA_WIDTH", "FrameTable", "NotTabular", "first_channel", "iter_candump_chunks",
           "scan_candump", "warm_up"]
