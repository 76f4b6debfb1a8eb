"""One message's codec and E2E Profile 1 arithmetic over arrays of frames.

:class:`~dbc.contract.Transmitter` and :class:`~dbc.contract.Receiver` work a
frame at a time, as a live node must. A replay has the whole log at hand;
:class:`MessageColumns` does the same bit arithmetic for n frames at once
with numpy: payload words, signal fields, range checks, CRC, packing. It
reuses the contract's prepared tables (the shift codec: every signal a
little-endian integer field), so the two cannot disagree on a layout, and
the tests compare them frame for frame (``tests/dbc/test_columns.py``).
What stays per frame is the alive-counter sequence
(:class:`~dbc.e2e.P01CheckState`), whose verdict depends on the frames
before.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from dbc.e2e import CRC8_TABLE
from dbc.errors import DbcError, EncodeError

_CRC8 = np.asarray(CRC8_TABLE, dtype=np.uint8)
_NOT_COUNTER = np.uint64(~0xF00 & 0xFFFF_FFFF_FFFF_FFFF)


class MessageColumns:
    """Codec of one shift-codec message over arrays (use ``WireContract.columns``).

    Attributes
    ----------
    name : str
    length : int
        Payload bytes.
    protected : bool
        E2E Profile 1 (CRC in byte 0, alive counter in bits 8..11).
    """

    def __init__(self, codec) -> None:
        if not codec.shift_codec:
            raise DbcError(f"{codec.spec.name}: only little-endian, unmultiplexed messages "
                           "have a column codec")
        self.name = codec.spec.name
        self.length = codec.spec.length
        self._crc_start = codec.crc_start
        self.protected = codec.crc_start >= 0
        self._unpack = codec.unpack_table
        self._pack = codec.pack_table
        self._default_word = np.uint64(codec.default_word)

    def crc(self, data: np.ndarray) -> np.ndarray:
        """Profile 1 CRC of each row (bytes 1..length-1 after the data ID), uint8."""
        crc = np.full(len(data), self._crc_start, dtype=np.uint8)
        for j in range(1, self.length):
            crc = _CRC8[crc ^ data[:, j]]
        return crc

    def words(self, data: np.ndarray) -> np.ndarray:
        """The payload of each row as one little-endian uint64 (bytes beyond ``length`` ignored)."""
        word = np.zeros(len(data), dtype=np.uint64)
        for j in range(self.length):
            word |= data[:, j].astype(np.uint64) << np.uint64(8 * j)
        return word

    def unpack(self, data: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """Physical values by short name, and whether every signal of the row is in range.

        In range: raw value within the DBC [min, max] and in the value table
        if the signal has one, as :meth:`Receiver.check` tests it.
        """
        word = self.words(data)
        values: dict[str, np.ndarray] = {}
        ok = np.ones(len(data), dtype=bool)
        for short, k, o, lo, hi, choices, start, mask, sign in self._unpack:
            r = ((word >> np.uint64(start)) & np.uint64(mask)).astype(np.int64)
            if sign:
                r = np.where(r & sign, r - (mask + 1), r)
            ok &= (r >= lo) & (r <= hi)
            if choices:
                ok &= np.isin(r, sorted(choices))
            values[short] = r * k + o
        return values, ok

    def pack(self, values: Mapping[str, np.ndarray], counters: np.ndarray | None,
             n: int) -> tuple[np.ndarray, int]:
        """Payloads of *n* frames, as ``Transmitter.pack_data`` makes them one by one.

        Parameters
        ----------
        values : mapping of str to array
            Physical values by short signal name (length *n*); missing
            signals take their initial value.
        counters : int array or None
            Alive counter of each frame (protected messages).
        n : int
            Number of frames.

        Returns
        -------
        data : ndarray of uint8, shape (n, length)
        clamped : int
            Values clamped to their [min, max] (the transmitter's ``clamped``).

        Raises
        ------
        EncodeError
            Unknown signal, NaN value.
        """
        word = np.full(n, self._default_word, dtype=np.uint64)
        clamped = 0
        for short, value in values.items():
            try:
                _, scale, offset, lo, hi, start, mask, clear = self._pack[short]
            except KeyError:
                raise EncodeError(f"{self.name} has no signal {short!r}") from None
            r = (np.asarray(value, dtype=np.float64) - offset) / scale
            if np.isnan(r).any():
                raise EncodeError(f"{self.name}.{short}: value is NaN")
            outside = (r < lo) | (r > hi)
            clamped += int(np.count_nonzero(outside))
            raw = np.rint(np.clip(r, lo, hi)).astype(np.int64) & mask
            word = (word & np.uint64(clear & 0xFFFF_FFFF_FFFF_FFFF)) | (
                raw.astype(np.uint64) << np.uint64(start))
        if self.protected:
            if counters is None:
                raise EncodeError(f"{self.name}: a protected message needs its alive counters")
            word = (word & _NOT_COUNTER) | (np.asarray(counters, dtype=np.uint64) << np.uint64(8))
        elif counters is not None:
            raise EncodeError(f"{self.name} has no alive counter (not E2E protected)")
        data = word.astype("<u8").view(np.uint8).reshape(n, 8)[:, :self.length].copy()
        if self.protected:
            data[:, 0] = self.crc(data)
        return data, clamped


__all__ = ["MessageColumns"]
