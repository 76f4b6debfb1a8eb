"""The wire contract: drive.dbc loaded once, frames packed/checked by message name.

:func:`load_contract` parses the DBC once and prepares, per message, every
lookup the hot path needs (frame id, signal conversions in raw units, E2E
data ID and the CRC register after the data-ID bytes).  Packing and checking
then do no searching in the database: one dict lookup, cantools' compiled
bit codec (``Message.encode``/``decode`` with ``scaling=False``,
``strict=False``) and a 256-entry CRC table.

Sending side (:class:`Transmitter`)
    Values are given by short signal name (``"Speed"`` for
    ``EncoderFeedback_Speed``).  A missing signal takes the DBC initial value,
    or 0, moved into the signal's [min, max].  A value outside [min, max]
    (DBC physical limits, intersected with what the bit field can hold) is
    clamped to the nearer limit and counted in ``Transmitter.clamped``; it
    is not an error because a saturating sensor or actuator is normal
    operation and the receiver must see a valid frame.  NaN is an
    :class:`~dbc.errors.EncodeError` (no limit is nearer).  Protected
    messages get the alive counter and the Profile 1 CRC. A protected
    message with a ``Freshness`` signal (the plant's feedback,
    :mod:`dbc.freshness`) gets, unless the caller gives it, the index of the
    frame in the transmitter's own sequence mod 16, the same index as its
    alive counter's (mod 15): for a sender of one frame a period from
    period 0 that is the period index. A sender that may skip a period (the
    plant's fault injector) gives both from its period index.

Receiving side (:class:`Receiver`)
    :meth:`Receiver.check` never raises: every unusable frame comes back as
    a :class:`CheckResult` whose :class:`FrameStatus` says what is wrong.
"""

from __future__ import annotations

import enum
import math
import warnings
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, NamedTuple

import can
import cantools

from dbc.e2e import COUNTER_MAX, CRC8_TABLE, P01CheckState, P01Status
from dbc.errors import DbcError, DecodeError, EncodeError, UnknownMessageError

__all__ = [
    "FrameStatus",
    "CheckResult",
    "SignalSpec",
    "MessageSpec",
    "WireContract",
    "Transmitter",
    "Receiver",
    "load_contract",
    "default_dbc_path",
]

#: E2E profile name in the DBC attribute ``E2E_Profile`` that this package implements.
PROFILE_P01 = "P01"

# Tolerance (in raw LSB) when turning physical DBC limits into raw limits:
# DBC limits are written in decimal and rarely land exactly on an LSB.
_RAW_EPS = 1e-6


class FrameStatus(enum.Enum):
    """What a received frame is good for (E2E Profile 1 statuses plus decoding)."""

    OK = "ok"
    OK_SOME_LOST = "ok_some_lost"
    REPEATED = "repeated"
    WRONG_SEQUENCE = "wrong_sequence"
    NO_NEW_DATA = "no_new_data"
    WRONG_CRC = "wrong_crc"
    WRONG_LENGTH = "wrong_length"
    UNKNOWN_ID = "unknown_id"
    OUT_OF_RANGE = "out_of_range"
    DECODE_ERROR = "decode_error"
    #: a CAN FD frame: every drive message is classic CAN (an FD frame on a
    #: classic identifier is another transmitter, or a misconfigured one)
    FD_FRAME = "fd_frame"

    # Members are singletons, so identity hashing is correct; Enum's own
    # __hash__ is Python code and showed up in the per-frame profile.
    __hash__ = object.__hash__


_USABLE = frozenset((FrameStatus.OK, FrameStatus.OK_SOME_LOST))
# Module-level aliases of the statuses the check path returns per frame (an
# Enum attribute lookup costs several times a global lookup).
_OK = FrameStatus.OK
_OK_SOME_LOST = FrameStatus.OK_SOME_LOST
_REPEATED = FrameStatus.REPEATED
_WRONG_SEQUENCE = FrameStatus.WRONG_SEQUENCE
_OUT_OF_RANGE = FrameStatus.OUT_OF_RANGE
# The alive-counter bits (8..11) of a protected payload read as one
# little-endian int, cleared by this mask before the counter is written.
_NOT_COUNTER = ~0xF00
#: The receiver's FrameStatus for each Profile 1 sequence verdict.
FRAME_STATUS_OF_P01 = {
    P01Status.INITIAL: FrameStatus.OK,
    P01Status.OK: FrameStatus.OK,
    P01Status.OK_SOME_LOST: FrameStatus.OK_SOME_LOST,
    P01Status.REPEATED: FrameStatus.REPEATED,
    P01Status.WRONG_SEQUENCE: FrameStatus.WRONG_SEQUENCE,
    P01Status.NO_NEW_DATA: FrameStatus.NO_NEW_DATA,
}


class CheckResult(NamedTuple):
    """Outcome of checking one received frame (or one period without it).

    A named tuple (immutable): building one is a fraction of the cost of a
    frozen dataclass, and one is built per received frame.

    Attributes
    ----------
    name : str or None
        Message name; None for an unknown identifier.
    status : FrameStatus
        What the frame is good for.
    values : dict of str to float
        Physical values by short signal name (SI units as in the DBC),
        including ``CRC`` and ``Counter`` of protected messages; empty unless
        the frame decoded (always filled for OK, OK_SOME_LOST, OUT_OF_RANGE).
    timestamp : float
        Timestamp of the frame (s), or the time given to ``no_new_data``.
    detail : str
        Human-readable reason; empty for a plain OK.
    """

    name: str | None
    status: FrameStatus
    values: dict[str, float]
    timestamp: float
    detail: str = ""

    @property
    def usable(self) -> bool:
        """True if the values may drive control (OK or OK_SOME_LOST)."""
        return self.status in _USABLE


@dataclass(frozen=True, slots=True)
class SignalSpec:
    """One signal with its conversion prepared for the hot path.

    Physical value = ``raw * scale + offset``.

    Attributes
    ----------
    name : str
        Short name (``"Speed"``).
    full_name : str
        DBC name (``"EncoderFeedback_Speed"``).
    scale, offset : float
        Linear conversion raw -> physical.
    minimum, maximum : float
        Physical limits (DBC [min|max], or what the bit field holds).
    raw_min, raw_max : int
        The same limits in raw units, inside the bit field.
    unit : str
        DBC unit string.
    choices : frozenset of int
        Raw values that have a name in a value table (empty if none).
    initial : float
        Physical value used when a caller leaves the signal out.
    """

    name: str
    full_name: str
    scale: float
    offset: float
    minimum: float
    maximum: float
    raw_min: int
    raw_max: int
    unit: str
    choices: frozenset[int]
    initial: float


@dataclass(frozen=True, slots=True)
class MessageSpec:
    """One message of the contract.

    Attributes
    ----------
    name : str
    frame_id : int
        Arbitration identifier.
    is_extended_id : bool
    length : int
        Payload length (bytes), the DLC of classic CAN.
    senders, receivers : tuple of str
        Node names.
    cycle_time : float or None
        GenMsgCycleTime in seconds; None if the DBC gives none (or 0).
    data_id : int or None
        E2E data ID, or None when the message is not E2E protected.
    signals : tuple of SignalSpec
        In DBC order.
    comment : str
    """

    name: str
    frame_id: int
    is_extended_id: bool
    length: int
    senders: tuple[str, ...]
    receivers: tuple[str, ...]
    cycle_time: float | None
    data_id: int | None
    signals: tuple[SignalSpec, ...]
    comment: str

    @property
    def protected(self) -> bool:
        """True if the message carries the Profile 1 CRC and alive counter."""
        return self.data_id is not None


@dataclass(frozen=True, slots=True)
class _Codec:
    """Everything the hot path needs for one message, prepared at load time."""

    spec: MessageSpec
    message: Any  # cantools Message; its compiled codec is used
    crc_start: int  # CRC register after the two data-ID bytes, -1 if unprotected
    crc_name: str
    counter_name: str
    # True if every signal is a little-endian integer and nothing is
    # multiplexed: then the payload is one little-endian int and a signal is
    # a shift and a mask, which is several times cheaper than a call into
    # cantools.  Otherwise cantools' codec packs the raw values.
    shift_codec: bool
    # short name -> (full name, scale, offset, raw_min, raw_max, start, mask, clear)
    pack_table: Mapping[str, tuple[str, float, float, float, float, int, int, int]]
    # (short name, scale, offset, raw_min, raw_max, choices, start, mask, sign bit)
    unpack_table: tuple[tuple[str, float, float, int, int, frozenset[int], int, int, int], ...]
    full_names: tuple[str, ...]  # DBC names in unpack_table order
    raw_defaults: Mapping[str, int]
    default_word: int  # raw_defaults packed (shift codec only)


def default_dbc_path() -> Path:
    """Path of the drive.dbc shipped inside the package."""
    return Path(str(resources.files("dbc").joinpath("drive.dbc")))


def _attribute(db: Any, message: Any, name: str) -> Any:
    """Message attribute *name*, falling back to the DBC's BA_DEF_DEF_ default."""
    if message.dbc is not None and name in message.dbc.attributes:
        return message.dbc.attributes[name].value
    definition = db.dbc.attribute_definitions.get(name) if db.dbc is not None else None
    return None if definition is None else definition.default_value


def _signal_spec(message_name: str, signal: Any) -> SignalSpec:
    if signal.is_float:
        raise DbcError(f"{signal.name}: float signals are not used by this contract")
    prefix = message_name + "_"
    short = signal.name[len(prefix):] if signal.name.startswith(prefix) else signal.name
    scale = float(signal.scale)
    offset = float(signal.offset)
    if scale <= 0.0:
        raise DbcError(f"{signal.name}: scale must be positive, got {scale}")
    if signal.is_signed:
        bit_lo, bit_hi = -(1 << (signal.length - 1)), (1 << (signal.length - 1)) - 1
    else:
        bit_lo, bit_hi = 0, (1 << signal.length) - 1
    raw_lo, raw_hi = bit_lo, bit_hi
    if signal.minimum is not None:
        raw_lo = max(bit_lo, math.ceil((signal.minimum - offset) / scale - _RAW_EPS))
    if signal.maximum is not None:
        raw_hi = min(bit_hi, math.floor((signal.maximum - offset) / scale + _RAW_EPS))
    if raw_lo > raw_hi:
        raise DbcError(f"{signal.name}: [min|max] holds no raw value")
    minimum = raw_lo * scale + offset
    maximum = raw_hi * scale + offset
    initial = float(signal.initial) if signal.initial is not None else 0.0
    initial = min(max(initial, minimum), maximum)
    choices = frozenset(int(k) for k in signal.choices) if signal.choices else frozenset()
    return SignalSpec(
        name=short,
        full_name=signal.name,
        scale=scale,
        offset=offset,
        minimum=minimum,
        maximum=maximum,
        raw_min=raw_lo,
        raw_max=raw_hi,
        unit=signal.unit or "",
        choices=choices,
        initial=initial,
    )


def _codec(db: Any, message: Any) -> _Codec:
    name = message.name
    profile = _attribute(db, message, "E2E_Profile") or ""
    data_id: int | None = None
    crc_start = -1
    if profile:
        if profile != PROFILE_P01:
            raise DbcError(f"{name}: E2E_Profile {profile!r} is not supported (only {PROFILE_P01!r})")
        data_id = int(_attribute(db, message, "E2E_DataID") or 0)
        if not 0 <= data_id <= 0xFFFF:
            raise DbcError(f"{name}: E2E_DataID {data_id} does not fit 16 bits")
        if message.length < 2:
            raise DbcError(f"{name}: Profile 1 needs at least 2 bytes")
        crc_start = CRC8_TABLE[CRC8_TABLE[data_id & 0xFF] ^ (data_id >> 8)]
    signals = tuple(_signal_spec(name, s) for s in message.signals)
    by_short = {s.name: s for s in signals}
    crc_name = counter_name = ""
    if data_id is not None:
        crc = by_short.get("CRC")
        counter = by_short.get("Counter")
        sig = {s.name: s for s in message.signals}
        if crc is None or sig[crc.full_name].start != 0 or sig[crc.full_name].length != 8:
            raise DbcError(f"{name}: Profile 1 needs {name}_CRC at bits 0..7")
        if counter is None or sig[counter.full_name].start != 8 or sig[counter.full_name].length != 4:
            raise DbcError(f"{name}: Profile 1 needs {name}_Counter at bits 8..11")
        crc_name, counter_name = crc.full_name, counter.full_name
    cycle_ms = _attribute(db, message, "GenMsgCycleTime")
    spec = MessageSpec(
        name=name,
        frame_id=message.frame_id,
        is_extended_id=bool(message.is_extended_frame),
        length=message.length,
        senders=tuple(message.senders),
        receivers=tuple(sorted(message.receivers)),
        cycle_time=float(cycle_ms) / 1000.0 if cycle_ms else None,
        data_id=data_id,
        signals=signals,
        comment=message.comment or "",
    )
    # The E2E fields are written by the transmitter itself, never by callers.
    layout = {s.name: s for s in message.signals}
    shift_codec = not message.is_multiplexed() and all(
        sig.byte_order == "little_endian" for sig in message.signals)
    pack_table = {}
    unpack_rows = []
    raw_defaults = {}
    default_word = 0
    for s in signals:
        sig = layout[s.full_name]
        mask = (1 << sig.length) - 1
        start = sig.start if shift_codec else 0
        sign = 1 << (sig.length - 1) if sig.is_signed else 0
        raw_default = round((s.initial - s.offset) / s.scale)
        raw_defaults[s.full_name] = raw_default
        default_word |= (raw_default & mask) << start
        if s.full_name not in (crc_name, counter_name):
            clear = ((1 << (8 * message.length)) - 1) ^ (mask << start)
            pack_table[s.name] = (s.full_name, s.scale, s.offset, float(s.raw_min),
                                  float(s.raw_max), start, mask, clear)
        unpack_rows.append((s.name, s.scale, s.offset, s.raw_min, s.raw_max, s.choices,
                            start, mask, sign))
    return _Codec(
        spec=spec,
        message=message,
        crc_start=crc_start,
        crc_name=crc_name,
        counter_name=counter_name,
        shift_codec=shift_codec,
        pack_table=pack_table,
        unpack_table=tuple(unpack_rows),
        full_names=tuple(s.full_name for s in signals),
        raw_defaults=raw_defaults,
        default_word=default_word if shift_codec else 0,
    )


def _unpack_raw(codec: _Codec, data: bytes) -> list[int]:
    """Raw signal values of a payload of the right length, in DBC signal order."""
    if codec.shift_codec:
        word = int.from_bytes(data, "little")
        out = []
        for row in codec.unpack_table:
            r = (word >> row[6]) & row[7]
            sign = row[8]
            if sign and r & sign:
                r -= row[7] + 1
            out.append(r)
        return out
    raw = codec.message.decode(data, decode_choices=False, scaling=False)
    return [raw[full] for full in codec.full_names]


def _id_key(frame_id: int, is_extended: bool) -> int:
    # One int key for both id spaces: bit 31 marks a 29-bit identifier.
    return frame_id | (0x8000_0000 if is_extended else 0)


class WireContract:
    """The parsed DBC with per-message codecs prepared; create with :func:`load_contract`.

    Immutable after construction; share one instance between nodes.
    """

    def __init__(self, path: Path, codecs: Iterable[_Codec]) -> None:
        self._path = path
        self._codecs: dict[str, _Codec] = {c.spec.name: c for c in codecs}
        self._by_id: dict[int, _Codec] = {
            _id_key(c.spec.frame_id, c.spec.is_extended_id): c for c in self._codecs.values()
        }
        self._names = tuple(self._codecs)

    def __repr__(self) -> str:
        return f"WireContract({self._path.name!r}, {len(self._names)} messages)"

    @property
    def path(self) -> Path:
        """The DBC file this contract was loaded from."""
        return self._path

    @property
    def message_names(self) -> tuple[str, ...]:
        """Message names in DBC order."""
        return self._names

    def _get(self, name: str) -> _Codec:
        try:
            return self._codecs[name]
        except KeyError:
            raise UnknownMessageError(
                f"no message {name!r} in {self._path.name} (have: {', '.join(self._names)})"
            ) from None

    def message(self, name: str) -> MessageSpec:
        """The :class:`MessageSpec` of *name*."""
        return self._get(name).spec

    @property
    def messages(self) -> tuple[MessageSpec, ...]:
        """All message specs in DBC order."""
        return tuple(c.spec for c in self._codecs.values())

    def frame_id(self, name: str) -> int:
        """Arbitration identifier of *name*."""
        return self._get(name).spec.frame_id

    def cycle_time(self, name: str) -> float | None:
        """GenMsgCycleTime of *name* in seconds (None if the DBC gives none)."""
        return self._get(name).spec.cycle_time

    def is_protected(self, name: str) -> bool:
        """True if *name* carries E2E Profile 1 protection."""
        return self._get(name).spec.data_id is not None

    def data_id(self, name: str) -> int:
        """E2E data ID of *name*; raises :class:`DbcError` if it is not protected."""
        data_id = self._get(name).spec.data_id
        if data_id is None:
            raise DbcError(f"message {name!r} is not E2E protected")
        return data_id

    def signal_names(self, name: str) -> tuple[str, ...]:
        """Short signal names of *name* in DBC order (CRC and Counter included)."""
        return tuple(s.name for s in self._get(name).spec.signals)

    def sent_by(self, node: str) -> tuple[str, ...]:
        """Names of the messages whose sender is *node*."""
        return tuple(n for n, c in self._codecs.items() if node in c.spec.senders)

    def name_of(self, frame_id: int, is_extended_id: bool = False) -> str | None:
        """Message name of an identifier, or None if the contract has none."""
        codec = self._by_id.get(_id_key(frame_id, is_extended_id))
        return None if codec is None else codec.spec.name

    def transmitter(self, name: str) -> Transmitter:
        """A new :class:`Transmitter` of *name* (alive counter starting at 0)."""
        return Transmitter(self._get(name))

    def columns(self, name: str):
        """The :class:`dbc.columns.MessageColumns` of *name*: its codec over arrays of frames."""
        from dbc.columns import MessageColumns

        return MessageColumns(self._get(name))

    def receiver(
        self, max_delta_counter: int = 1, names: Iterable[str] | None = None
    ) -> Receiver:
        """A new :class:`Receiver` with fresh Profile 1 check state per message.

        Parameters
        ----------
        max_delta_counter : int
            Largest alive-counter jump accepted as OK_SOME_LOST (1..14).
        names : iterable of str, optional
            Messages this receiver accepts; any other identifier is
            UNKNOWN_ID.  Default: every message of the contract.
        """
        chosen = self._names if names is None else tuple(names)
        return Receiver([self._get(n) for n in chosen], max_delta_counter)

    def decode(self, msg: can.Message) -> dict[str, float]:
        """Physical values of *msg* by short signal name, with no E2E state.

        For analysis and reports: neither the CRC nor the range is checked.

        Raises
        ------
        DecodeError
            Unknown identifier, wrong length, or undecodable payload.
        """
        codec = self._by_id.get(_id_key(msg.arbitration_id, msg.is_extended_id))
        if codec is None:
            raise DecodeError(f"unknown identifier 0x{msg.arbitration_id:X}")
        data = msg.data
        if len(data) != codec.spec.length:
            raise DecodeError(
                f"{codec.spec.name}: {len(data)} data bytes instead of {codec.spec.length}"
            )
        try:
            raw = _unpack_raw(codec, bytes(data))
        except Exception as exc:  # cantools/bitstruct raise several types for junk
            raise DecodeError(f"{codec.spec.name}: {exc}") from exc
        return {row[0]: r * row[1] + row[2] for r, row in zip(raw, codec.unpack_table)}


def load_contract(path: str | Path | None = None) -> WireContract:
    """Parse a DBC once and prepare its codecs.

    Parameters
    ----------
    path : str or Path, optional
        DBC file; default the drive.dbc shipped in this package.

    Raises
    ------
    DbcError
        The file cannot be parsed or uses something this package does not
        support (an E2E profile other than P01, float signals, ...).
    """
    dbc_path = default_dbc_path() if path is None else Path(path)
    try:
        # cantools reports doubtful content (e.g. overlapping signals) as a
        # UserWarning: for a contract that is an error.  Deprecation notices
        # of the libraries are not about the file and stay warnings.
        with warnings.catch_warnings():
            warnings.simplefilter("error", UserWarning)
            db = cantools.database.load_file(str(dbc_path), strict=True)
    except (OSError, cantools.database.errors.Error, UserWarning, ValueError) as exc:
        raise DbcError(f"cannot load {dbc_path}: {exc}") from exc
    return WireContract(dbc_path, [_codec(db, m) for m in db.messages])


class Transmitter:
    """Packs one message and owns its alive counter (0..14, wrapping).

    Attributes
    ----------
    name : str
        Message name.
    clamped : int
        Number of signal values clamped to their [min, max] so far.
    """

    def __init__(self, codec: _Codec) -> None:
        self._codec = codec
        self._encode = codec.message.encode
        self._arbitration_id = codec.spec.frame_id
        self._is_extended = codec.spec.is_extended_id
        self._length = codec.spec.length
        self._pack_table = codec.pack_table
        self._shift = codec.shift_codec
        self._default_word = codec.default_word
        self._crc_start = codec.crc_start
        self.name = codec.spec.name
        self.clamped = 0
        self._next = 0
        self._last: int | None = None
        self._columns = None  # dbc.columns.MessageColumns, made on first pack_columns
        # frames sent with the internal counter (its index: counter = n mod 15)
        self._sequence = 0
        fresh = codec.pack_table.get("Freshness") if codec.crc_start >= 0 else None
        # (modulus, start, mask, clear) of the Freshness field, or None
        self._fresh = None if fresh is None else (fresh[6] + 1, fresh[5], fresh[6], fresh[7])

    def __repr__(self) -> str:
        return f"Transmitter({self.name!r}, next counter {self._next}, clamped {self.clamped})"

    @property
    def counter(self) -> int:
        """Alive counter the next ``pack(counter=None)`` will use."""
        return self._next

    @property
    def last_counter(self) -> int | None:
        """Counter written into the last packed frame (forced or not); None before any."""
        return self._last

    def pack_data(self, values: Mapping[str, float], counter: int | None = None) -> bytearray:
        """Payload bytes of :meth:`pack` (same rules), without a ``can.Message``."""
        if not self._shift:
            return self._pack_data_cantools(values, counter)
        # Shift codec (every message of drive.dbc): the payload is one
        # little-endian int; this loop runs per signal of every sent frame.
        table = self._pack_table
        word = self._default_word
        for short, value in values.items():
            try:
                _, scale, offset, lo, hi, start, mask, clear = table[short]
            except KeyError:
                raise EncodeError(self._unknown(short)) from None
            r = (value - offset) / scale
            if not lo <= r <= hi:  # one test on the common path
                if r != r:  # NaN: no nearer limit to clamp to
                    raise EncodeError(f"{self.name}.{short}: value is NaN")
                r = lo if r < lo else hi
                self.clamped += 1
            word = (word & clear) | ((round(r) & mask) << start)
        if self._crc_start < 0:
            if counter is not None:
                raise EncodeError(f"{self.name} has no alive counter (not E2E protected)")
            return bytearray(word.to_bytes(self._length, "little"))
        fresh = self._fresh
        if fresh is not None and "Freshness" not in values:
            modulus, start, mask, clear = fresh
            word = (word & clear) | ((self._sequence % modulus) << start)
        counter = self._take_counter(counter)
        raw = ((word & _NOT_COUNTER) | (counter << 8)).to_bytes(self._length, "little")
        crc = self._crc_start
        table_crc = CRC8_TABLE
        for byte in raw[1:]:
            crc = table_crc[crc ^ byte]
        data = bytearray(raw)
        data[0] = crc
        return data

    def _pack_data_cantools(self, values: Mapping[str, float], counter: int | None) -> bytearray:
        """:meth:`pack_data` of a message cantools' codec packs (big-endian or multiplexed)."""
        codec = self._codec
        table = codec.pack_table
        raw = dict(codec.raw_defaults)
        for short, value in values.items():
            try:
                full, scale, offset, lo, hi, start, mask, clear = table[short]
            except KeyError:
                raise EncodeError(self._unknown(short)) from None
            r = (value - offset) / scale
            if r < lo:
                r = lo
                self.clamped += 1
            elif r > hi:
                r = hi
                self.clamped += 1
            elif r != r:  # NaN: no nearer limit to clamp to
                raise EncodeError(f"{self.name}.{short}: value is NaN")
            raw[full] = round(r)
        if codec.crc_start < 0:
            if counter is not None:
                raise EncodeError(f"{self.name} has no alive counter (not E2E protected)")
            return bytearray(self._encode(raw, scaling=False, strict=False))
        if self._fresh is not None and "Freshness" not in values:
            raw[table["Freshness"][0]] = self._sequence % self._fresh[0]
        counter = self._take_counter(counter)
        data = bytearray(self._encode(raw, scaling=False, strict=False))
        data[1] = (data[1] & 0xF0) | counter
        crc = codec.crc_start
        table_crc = CRC8_TABLE
        for i in range(1, self._length):
            crc = table_crc[crc ^ data[i]]
        data[0] = crc
        return data

    def _take_counter(self, counter: int | None) -> int:
        """The alive counter of the frame being packed (the next one, or the forced one)."""
        if counter is None:
            counter = self._next
            # Only the internal sequence advances the internal counter; a
            # forced counter (fault injection) leaves it alone so that the
            # next normal frame continues the sequence the receiver expects.
            self._next = 0 if counter == COUNTER_MAX else counter + 1
            self._sequence += 1
        elif not 0 <= counter <= 15:
            raise EncodeError(f"{self.name}: forced counter must be 0..15, got {counter}")
        self._last = counter
        return counter

    def pack(
        self,
        values: Mapping[str, float],
        timestamp: float = 0.0,
        counter: int | None = None,
    ) -> can.Message:
        """Pack *values* into a frame, with E2E protection if the message has it.

        Parameters
        ----------
        values : mapping of str to float
            Physical values by short signal name; missing signals take their
            initial value.  ``CRC`` and ``Counter`` are not accepted.
        timestamp : float
            Frame timestamp (s), simulated time in lockstep.
        counter : int or None
            None: the next alive counter (then it advances, 14 -> 0).
            0..15: forced value for fault injection (15 is invalid in
            Profile 1 on purpose); the internal counter does not advance.

        Returns
        -------
        can.Message
            Classic CAN data frame, ``dlc`` = message length.

        Raises
        ------
        EncodeError
            Unknown signal name, NaN value, a counter outside 0..15, or a
            counter for an unprotected message.
        """
        # Positional arguments (timestamp, arbitration_id, is_extended_id,
        # is_remote_frame, is_error_frame, channel, dlc, data): python-can's
        # constructor costs half as much called so, and it runs per frame.
        return can.Message(timestamp, self._arbitration_id, self._is_extended, False, False, None,
                           self._length, self.pack_data(values, counter))

    def compiled(self, names: Iterable[str], forced_counter: bool = False):
        """A packer of this message for a fixed signal list: ``pack(*values, timestamp)``.

        Gives the frame :meth:`pack` gives for ``dict(zip(names, values))``
        with the next alive counter, byte for byte (same clamping and
        ``clamped`` count, same NaN refusal, same Freshness rule), and
        advances this transmitter's counter as :meth:`pack` does, so that
        the two may be mixed. It is Python source generated for the
        message's layout (the shift codec's start, mask and limits as
        constants, the CRC over the payload unrolled): no dict is built,
        no table is searched, per frame. Only for shift-codec messages.

        Parameters
        ----------
        names : iterable of str
            Short signal names, in the order the packer takes the values
            (physical units of the DBC). Missing signals take their
            initial value.
        forced_counter : bool
            The packer takes the alive counter (0..15) before the timestamp,
            as ``pack(counter=N)`` (the counter sequence does not advance).

        Returns
        -------
        callable
            ``pack(v0, v1, ..., timestamp) -> can.Message``, or
            ``pack(v0, v1, ..., counter, timestamp)`` with *forced_counter*.

        Raises
        ------
        EncodeError
            An unknown or E2E-owned signal name, a repeated one, or a
            message the shift codec cannot pack.
        """
        names = tuple(names)
        if not self._shift:
            raise EncodeError(f"{self.name}: only shift-codec messages have a compiled packer")
        if len(set(names)) != len(names):
            raise EncodeError(f"{self.name}: a signal named twice in {names}")
        table = self._pack_table
        env: dict[str, Any] = {"Message": can.Message, "EncodeError": EncodeError,
                               "round": round, "tx": self}
        if forced_counter and self._crc_start < 0:
            raise EncodeError(f"{self.name} has no alive counter (not E2E protected)")
        args = [f"v{i}" for i in range(len(names))] + (["counter"] if forced_counter else [])
        lines = [f"def pack({', '.join(args + ['timestamp'])}):", f"    word = {self._default_word}"]
        for i, short in enumerate(names):
            if short not in table:
                raise EncodeError(self._unknown(short))
            _, scale, offset, lo, hi, start, mask, clear = table[short]
            env[f"S{i}"], env[f"O{i}"], env[f"LO{i}"], env[f"HI{i}"] = scale, offset, lo, hi
            lines += [
                f"    r = (v{i} - O{i}) / S{i}",
                f"    if not LO{i} <= r <= HI{i}:",
                "        if r != r:",
                f"            raise EncodeError({self.name + '.' + short + ': value is NaN'!r})",
                f"        r = LO{i} if r < LO{i} else HI{i}",
                "        tx.clamped += 1",
                f"    word = (word & {clear}) | ((round(r) & {mask}) << {start})",
            ]
        if self._crc_start < 0:
            lines.append(f"    data = bytearray(word.to_bytes({self._length}, 'little'))")
        else:
            if self._fresh is not None and "Freshness" not in names:
                modulus, start, mask, clear = self._fresh
                lines.append(f"    word = (word & {clear}) | ((tx._sequence % {modulus}) << {start})")
            env["T"] = CRC8_TABLE
            # _take_counter inlined
            if forced_counter:
                lines += [
                    "    if not 0 <= counter <= 15:",
                    f"        raise EncodeError({self.name + ': forced counter must be 0..15, got '!r}"
                    " + str(counter))",
                    "    c = tx._last = counter",
                ]
            else:
                lines += [
                    "    c = tx._next",
                    f"    tx._next = 0 if c == {COUNTER_MAX} else c + 1",
                    "    tx._sequence += 1",
                    "    tx._last = c",
                ]
            lines.append(
                f"    word = (word & {_NOT_COUNTER & ((1 << (8 * self._length)) - 1)}) | (c << 8)")
            crc = str(self._crc_start)
            for j in range(1, self._length):
                crc = f"T[{crc} ^ ((word >> {8 * j}) & 255)]" if j < self._length - 1 \
                    else f"T[{crc} ^ (word >> {8 * j})]"
            lines += [f"    word = (word & {~0xFF & ((1 << (8 * self._length)) - 1)}) | {crc}",
                      f"    data = bytearray(word.to_bytes({self._length}, 'little'))"]
        # positional, as in pack: python-can's constructor costs half as much so
        lines.append(f"    return Message(timestamp, {self._arbitration_id}, {self._is_extended}, "
                     f"False, False, None, {self._length}, data)")
        exec(compile("\n".join(lines), f"<packer {self.name}>", "exec"), env)
        return env["pack"]

    def pack_columns(self, values: Mapping[str, Any], n: int):
        """Payloads of the next *n* frames at once, as *n* calls of :meth:`pack_data` give them.

        *values* maps short signal names to arrays of length *n*. The alive
        counters continue this transmitter's sequence and it advances past
        them; ``clamped`` counts as one by one. Returns a uint8 array of
        shape (n, length) (:meth:`dbc.columns.MessageColumns.pack`).
        """
        import numpy as np

        from dbc.columns import MessageColumns

        columns = self._columns
        if columns is None:
            columns = self._columns = MessageColumns(self._codec)
        counters = None
        if columns.protected:
            counters = (self._next + np.arange(n)) % (COUNTER_MAX + 1)
            if self._fresh is not None and "Freshness" not in values:
                values = {**values,
                          "Freshness": (self._sequence + np.arange(n)) % self._fresh[0]}
        data, clamped = columns.pack(values, counters, n)
        self.clamped += clamped
        if counters is not None and n:
            self._last = int(counters[-1])
            self._next = (self._last + 1) % (COUNTER_MAX + 1)
            self._sequence += n
        return data

    def _unknown(self, short: str) -> str:
        codec = self._codec
        if short in ("CRC", "Counter") and codec.crc_start >= 0:
            return f"{self.name}.{short} is written by the E2E protection; pass counter= to force it"
        return f"{self.name} has no signal {short!r} (have: {', '.join(codec.pack_table)})"


def _check_rows(codec: _Codec) -> tuple[tuple, ...]:
    """``codec.unpack_table`` rows with a flag ``free`` appended.

    ``free`` is True when every raw value the bit field can hold is inside
    [raw_min, raw_max] and in the value table if there is one (a 1-bit flag
    with both values named): such a signal cannot be out of range, and
    :meth:`Receiver.check` skips its test.
    """
    rows = []
    for row in codec.unpack_table:
        lo, hi, choices, mask, sign = row[3], row[4], row[5], row[7], row[8]
        bit_lo, bit_hi = (-sign, sign - 1) if sign else (0, mask)
        # a table that names every raw value cannot refuse one; sized checks
        # first, so a wide field never builds its range
        named_all = not choices or (len(choices) == bit_hi - bit_lo + 1
                                    and choices == frozenset(range(bit_lo, bit_hi + 1)))
        rows.append(row + (named_all and lo <= bit_lo and hi >= bit_hi,))
    return tuple(rows)


class Receiver:
    """E2E Profile 1 check state per message; :meth:`check` never raises.

    Attributes
    ----------
    counts : dict of FrameStatus to int
        Number of results per status since construction (read it, do not
        write it).
    """

    def __init__(self, codecs: Iterable[_Codec], max_delta_counter: int = 1) -> None:
        if not 1 <= max_delta_counter <= COUNTER_MAX:
            raise ValueError(f"max_delta_counter must be 1..14, got {max_delta_counter}")
        self.max_delta_counter = max_delta_counter
        # id key -> (codec, state, check rows); state is None for unprotected
        # messages, see _check_rows for the rows.
        self._by_id: dict[int, tuple[_Codec, P01CheckState | None, tuple]] = {}
        self._states: dict[str, P01CheckState | None] = {}
        for codec in codecs:
            state = P01CheckState(max_delta_counter) if codec.crc_start >= 0 else None
            self._by_id[_id_key(codec.spec.frame_id, codec.spec.is_extended_id)] = (
                codec, state, _check_rows(codec))
            self._states[codec.spec.name] = state
        self.counts: dict[FrameStatus, int] = {s: 0 for s in FrameStatus}

    def _result(self, name: str | None, status: FrameStatus, ts: float, detail: str,
                values: dict[str, float] | None = None) -> CheckResult:
        self.counts[status] += 1
        return CheckResult(name, status, {} if values is None else values, ts, detail)

    def check(self, msg: can.Message) -> CheckResult:
        """Classify and decode one received frame.

        Order of the checks: frame type (error, remote, CAN FD), identifier, length, CRC, counter
        value (15 is OUT_OF_RANGE and leaves the state alone), counter
        sequence (updates the state), then the signal ranges.  A frame that
        passes E2E but has a signal outside its DBC [min, max] or outside
        its value table is OUT_OF_RANGE; its counter has been consumed.
        """
        try:
            ts = float(msg.timestamp)
            if msg.is_error_frame or msg.is_remote_frame:
                name = self.name_of_msg(msg)
                return self._result(name, FrameStatus.DECODE_ERROR, ts, "error or remote frame")
            if msg.is_fd:
                return self._result(self.name_of_msg(msg), FrameStatus.FD_FRAME, ts,
                                    "CAN FD frame; the drive's messages are classic CAN")
            entry = self._by_id.get(
                msg.arbitration_id | (0x8000_0000 if msg.is_extended_id else 0))
            if entry is None:
                kind = "extended" if msg.is_extended_id else "standard"
                return self._result(None, FrameStatus.UNKNOWN_ID, ts,
                                    f"{kind} identifier 0x{msg.arbitration_id:X} not received here")
            codec, state, rows = entry
            spec = codec.spec
            name = spec.name
            data = bytes(msg.data)
            length = spec.length
            if len(data) != length:
                return self._result(name, FrameStatus.WRONG_LENGTH, ts,
                                    f"{len(data)} data bytes instead of {length}")
            status = _OK
            detail = ""
            if state is not None:
                crc = codec.crc_start
                table = CRC8_TABLE
                for byte in data[1:]:
                    crc = table[crc ^ byte]
                if crc != data[0]:
                    return self._result(name, FrameStatus.WRONG_CRC, ts,
                                        f"CRC 0x{data[0]:02X}, expected 0x{crc:02X}")
                counter = data[1] & 0x0F
                if counter > COUNTER_MAX:
                    return self._result(name, _OUT_OF_RANGE, ts,
                                        f"alive counter {counter} (valid 0..14)")
                p01, delta = state.update(counter)
                status = FRAME_STATUS_OF_P01[p01]
                if status is not _OK:
                    if status is _OK_SOME_LOST:
                        detail = f"counter {counter}: {delta - 1} frame(s) lost"
                    elif status is _REPEATED:
                        return self._result(name, status, ts, f"counter {counter} repeated")
                    elif status is _WRONG_SEQUENCE:
                        return self._result(name, status, ts,
                                            f"counter {counter} jumped by {delta} (not taken as the new reference)")
                elif p01 is P01Status.INITIAL:
                    detail = "initial"
            values = {}
            bad = None
            if codec.shift_codec:
                # fused unpack + range check: this is the per-frame hot path
                word = int.from_bytes(data, "little")
                for short, k, o, lo, hi, choices, start, mask, sign, free in rows:
                    r = (word >> start) & mask
                    if sign and r & sign:
                        r -= mask + 1
                    if not free and (r < lo or r > hi or (choices and r not in choices)):
                        bad = bad or f"{short} raw {r} outside [{lo}, {hi}] or its value table"
                    values[short] = r * k + o
            else:
                raw = _unpack_raw(codec, data)
                for r, (short, k, o, lo, hi, choices, _, _, _) in zip(raw, codec.unpack_table):
                    if r < lo or r > hi or (choices and r not in choices):
                        bad = bad or f"{short} raw {r} outside [{lo}, {hi}] or its value table"
                    values[short] = r * k + o
            if bad is not None:
                status = _OUT_OF_RANGE
                detail = bad
            # _result inlined, and _make skips the keyword-capable __new__:
            # this is the return of every frame received
            self.counts[status] += 1
            return CheckResult._make((name, status, values, ts, detail))
        except Exception as exc:  # the receive loop must never see an exception
            return self._result(None, FrameStatus.DECODE_ERROR, 0.0, f"{type(exc).__name__}: {exc}")

    def name_of_msg(self, msg: can.Message) -> str | None:
        """Name of the message *msg* claims to be, if this receiver accepts it."""
        entry = self._by_id.get(_id_key(msg.arbitration_id, msg.is_extended_id))
        return None if entry is None else entry[0].spec.name

    def no_new_data(self, name: str, timestamp: float = 0.0) -> CheckResult:
        """Record that a period passed without a frame of *name*.

        Widens the counter jump the next frame may make by one (AUTOSAR's
        growing MaxDeltaCounter), so a noticed dropout is OK_SOME_LOST
        rather than WRONG_SEQUENCE.

        Raises
        ------
        UnknownMessageError
            *name* is not received by this receiver (a programming error).
        """
        try:
            state = self._states[name]
        except KeyError:
            raise UnknownMessageError(f"receiver does not accept {name!r}") from None
        if state is not None:
            state.no_new_data()
        return self._result(name, FrameStatus.NO_NEW_DATA, timestamp, "no frame this period")

    def reset(self, name: str | None = None) -> None:
        """Forget the sequence of *name* (all messages if None)."""
        for key, state in self._states.items():
            if state is not None and (name is None or key == name):
                state.reset()
