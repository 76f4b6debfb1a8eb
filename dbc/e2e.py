"""AUTOSAR E2E Profile 1 over bytes: CRC-8 SAE J1850, compute/protect/check, check state.

Layout used by every protected message of drive.dbc (AUTOSAR E2E Profile 1,
"E2E_P01", data-ID mode BOTH, CRC in byte 0, counter in the low nibble of
byte 1):

========  =========================================================
byte 0    CRC over ``data_id & 0xFF``, ``data_id >> 8``, bytes 1..n-1
byte 1    low nibble: alive counter 0..14 (15 is invalid in Profile 1)
========  =========================================================

The CRC is the SAE J1850 polynomial 0x1D (MSB first).  Profile 1 calls
``Crc_CalculateCRC8`` with start value 0xFF and ``IsFirstCall = FALSE`` and
inverts the result, which cancels the library's 0xFF pre- and post-XOR: the
register effectively starts at 0x00 and the result is not inverted.  The
plain SAE J1850 CRC (start 0xFF, final XOR 0xFF) is :func:`crc8_sae_j1850`;
its published check value for ``b"123456789"`` is 0x4B.

The pure functions mirror cantools' ``autosar/end_to_end.py`` (one
compute/protect/check triple); :class:`P01CheckState` holds the receiver's
sequence state of one message.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

__all__ = [
    "CRC8_TABLE",
    "COUNTER_MAX",
    "COUNTER_MODULUS",
    "crc8_sae_j1850",
    "crc8_update",
    "compute_p01_crc",
    "protect_p01",
    "check_p01_crc",
    "P01Status",
    "P01CheckState",
]

#: SAE J1850 generator polynomial x^8 + x^4 + x^3 + x^2 + 1 (normal form).
POLYNOMIAL = 0x1D
#: Largest valid alive counter in Profile 1; 15 is reserved (invalid).
COUNTER_MAX = 14
#: The counter wraps 14 -> 0, so sequence arithmetic is modulo 15.
COUNTER_MODULUS = COUNTER_MAX + 1


def _make_table(poly: int) -> tuple[int, ...]:
    """Return the 256-entry MSB-first CRC-8 table of *poly*."""
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


#: CRC-8 SAE J1850 lookup table, a tuple so that it cannot be changed.
CRC8_TABLE: tuple[int, ...] = _make_table(POLYNOMIAL)


def crc8_update(crc: int, data: bytes | bytearray | memoryview) -> int:
    """Feed *data* into the CRC-8 (poly 0x1D) register *crc*, no pre/post XOR.

    Parameters
    ----------
    crc : int
        Register value 0..255 before *data*.
    data : bytes-like
        Bytes to feed, in transmission order.

    Returns
    -------
    int
        Register value 0..255 after *data*.
    """
    table = CRC8_TABLE
    for byte in data:
        crc = table[crc ^ byte]
    return crc


def crc8_sae_j1850(data: bytes | bytearray | memoryview) -> int:
    """Plain CRC-8 SAE J1850: start value 0xFF, final XOR 0xFF.

    >>> hex(crc8_sae_j1850(b"123456789"))
    '0x4b'
    """
    return crc8_update(0xFF, data) ^ 0xFF


def _data_id_start(data_id: int) -> int:
    """Register after the two data-ID bytes (mode BOTH: low byte, then high byte)."""
    return CRC8_TABLE[CRC8_TABLE[data_id & 0xFF] ^ ((data_id >> 8) & 0xFF)]


def compute_p01_crc(payload: bytes | bytearray, data_id: int) -> int:
    """Profile 1 CRC of *payload* (byte 0 is ignored) with data-ID mode BOTH.

    Parameters
    ----------
    payload : bytes-like
        The whole frame payload, at least 2 bytes; byte 0 is the CRC slot.
    data_id : int
        16-bit data ID of the message (DBC attribute ``E2E_DataID``).

    Returns
    -------
    int
        CRC value 0..255 for byte 0.
    """
    if len(payload) < 2:
        raise ValueError(f"E2E Profile 1 needs at least 2 bytes, got {len(payload)}")
    if not 0 <= data_id <= 0xFFFF:
        raise ValueError(f"E2E data ID must be 0..65535, got {data_id}")
    return crc8_update(_data_id_start(data_id), memoryview(payload)[1:])


def protect_p01(payload: bytes | bytearray, data_id: int, counter: int | None = None) -> bytearray:
    """Return a copy of *payload* with the counter (if given) and the CRC written.

    Parameters
    ----------
    payload : bytes-like
        Frame payload, at least 2 bytes.
    data_id : int
        16-bit data ID.
    counter : int or None
        Alive counter 0..15 for the low nibble of byte 1 (15 only for fault
        injection); None keeps the nibble that *payload* has.

    Returns
    -------
    bytearray
        The protected payload.
    """
    out = bytearray(payload)
    if counter is not None:
        if not 0 <= counter <= 15:
            raise ValueError(f"alive counter must fit a nibble (0..15), got {counter}")
        out[1] = (out[1] & 0xF0) | counter
    out[0] = compute_p01_crc(out, data_id)
    return out


def check_p01_crc(payload: bytes | bytearray, data_id: int) -> bool:
    """True if byte 0 of *payload* is the Profile 1 CRC of the rest."""
    return len(payload) >= 2 and payload[0] == compute_p01_crc(payload, data_id)


class P01Status(enum.Enum):
    """Outcome of one Profile 1 sequence evaluation (the E2E_P01CheckStatus values)."""

    INITIAL = "initial"
    OK = "ok"
    OK_SOME_LOST = "ok_some_lost"
    REPEATED = "repeated"
    WRONG_SEQUENCE = "wrong_sequence"
    NO_NEW_DATA = "no_new_data"

    # Members are singletons, so identity hashing is correct; Enum's own
    # __hash__ is Python code, and the receiver maps a status per frame.
    __hash__ = object.__hash__


# Module-level aliases of the statuses P01CheckState.update returns per frame
# (an Enum attribute lookup costs several times a global lookup).
_INITIAL = P01Status.INITIAL
_OK = P01Status.OK
_OK_SOME_LOST = P01Status.OK_SOME_LOST
_REPEATED = P01Status.REPEATED
_WRONG_SEQUENCE = P01Status.WRONG_SEQUENCE


@dataclass(slots=True)
class P01CheckState:
    """Receiver sequence state of one Profile 1 protected message.

    The CRC is checked before this state is touched (a frame with a wrong CRC
    never updates it).  Semantics, with ``delta = (received - last) mod 15``:

    - first frame: ``INITIAL`` (the caller reports it as OK);
    - delta 0: ``REPEATED`` (state kept);
    - delta 1: ``OK``;
    - 2 <= delta <= allowed: ``OK_SOME_LOST``;
    - delta > allowed: ``WRONG_SEQUENCE``, state kept (no resynchronisation):
      the reference stays the last accepted frame, so a CRC-passing frame
      with a wrong counter (a collision, a replay, a foreign sender) cannot
      make the next genuine frame look out of sequence. This is AUTOSAR
      E2E_P01Check (R4.0.3): on WRONGSEQUENCE LastValidCounter is not updated.
      A sender that really restarted its counter is taken again once the
      jump falls inside ``allowed`` or wraps round (at most 14 frames later,
      the periods in between being missing data for the watchdog).

    ``allowed`` is ``max_delta_counter`` plus one for every period reported
    through :meth:`no_new_data` since the last accepted frame (at most 14),
    which is AUTOSAR's growing ``MaxDeltaCounter``: a frame that went missing
    in a period the receiver noticed is a loss, not a sequence error.

    Attributes
    ----------
    max_delta_counter : int
        Largest counter jump accepted without a reported gap, 1..14.
    last_counter : int
        Counter of the last accepted frame; -1 before the first frame.
    missed_periods : int
        Periods reported without new data since the last accepted frame.
    """

    max_delta_counter: int = 1
    last_counter: int = -1
    missed_periods: int = 0

    def __post_init__(self) -> None:
        if not 1 <= self.max_delta_counter <= COUNTER_MAX:
            raise ValueError(f"max_delta_counter must be 1..14, got {self.max_delta_counter}")

    def update(self, counter: int) -> tuple[P01Status, int]:
        """Evaluate a CRC-valid frame's *counter* (0..14).

        Returns
        -------
        tuple of (P01Status, int)
            The status and the counter delta (0 for the first frame).
        """
        last = self.last_counter
        if last < 0:
            self.last_counter = counter
            self.missed_periods = 0
            return _INITIAL, 0
        delta = (counter - last) % COUNTER_MODULUS
        if delta == 0:
            return _REPEATED, 0
        allowed = self.max_delta_counter + self.missed_periods
        if allowed > COUNTER_MAX:
            allowed = COUNTER_MAX
        if delta > allowed:
            return _WRONG_SEQUENCE, delta
        self.last_counter = counter
        self.missed_periods = 0
        if delta == 1:
            return _OK, 1
        return _OK_SOME_LOST, delta

    def no_new_data(self) -> P01Status:
        """Record one period in which no frame of this message arrived."""
        if self.missed_periods < COUNTER_MAX:
            self.missed_periods += 1
        return P01Status.NO_NEW_DATA

    def reset(self) -> None:
        """Forget the sequence: the next frame is the first again."""
        self.last_counter = -1
        self.missed_periods = 0
