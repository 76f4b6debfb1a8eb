"""dbc.columns: the codec over arrays against the frame-at-a-time codec, frame for frame.

The references are the Transmitter and Receiver (themselves tested against
cantools in test_dbc_contract.py) and a bit-by-bit CRC-8 written here,
independent of the table both codecs use.
"""

from __future__ import annotations

import can
import numpy as np
import pytest

from dbc import EncodeError, FrameStatus, load_contract
CONTRACT = load_contract()


def bitwise_p01_crc(payload: bytes, data_id: int) -> int:
    """Profile 1 CRC bit by bit: poly 0x1D, start 0, over data ID (low, high) then bytes 1..."""
    crc = 0
    for byte in bytes([data_id & 0xFF, data_id >> 8]) + payload[1:]:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc


def _random_values(spec, n: int, rng) -> dict[str, np.ndarray]:
    """Values over and beyond each signal's range (so that clamping happens), and exact halves."""
    out = {}
    for s in spec.signals:
        if s.name in ("CRC", "Counter"):
            continue
        span = s.maximum - s.minimum + s.scale
        v = rng.uniform(s.minimum - 0.1 * span, s.maximum + 0.1 * span, n)
        # raw values exactly half-way between two LSBs: round half to even both ways
        v[: n // 10] = s.offset + s.scale * (np.floor(v[: n // 10] / s.scale) + 0.5)
        out[s.name] = v
    return out


@pytest.mark.parametrize("name", CONTRACT.message_names)
def test_pack_equals_pack_data_and_counts_clamps(name):
    rng = np.random.default_rng(abs(hash(name)) % 2**32)
    spec = CONTRACT.message(name)
    n = 400
    values = _random_values(spec, n, rng)
    one = CONTRACT.transmitter(name)
    many = CONTRACT.transmitter(name)
    expected = np.array([list(one.pack_data({k: float(v[i]) for k, v in values.items()}))
                         for i in range(n)], dtype=np.uint8)
    got = many.pack_columns(values, n)
    assert got.shape == (n, spec.length)
    assert np.array_equal(got, expected)
    assert many.clamped == one.clamped > 0
    if CONTRACT.is_protected(name):
        assert many.counter == one.counter and many.last_counter == one.last_counter
        data_id = CONTRACT.data_id(name)
        assert all(row[0] == bitwise_p01_crc(bytes(row), data_id) for row in got)


def test_pack_columns_continues_the_alive_counter_sequence():
    tx = CONTRACT.transmitter("DriveFrame")
    for _ in range(13):
        tx.pack({"TorqueRef": 1.0})
    data = tx.pack_columns({"TorqueRef": np.ones(5)}, 5)
    assert [row[1] & 0x0F for row in data] == [13, 14, 0, 1, 2]
    assert tx.counter == 3 and tx.last_counter == 2


def test_nan_and_unknown_signals_are_refused():
    tx = CONTRACT.transmitter("DriveFrame")
    with pytest.raises(EncodeError, match="NaN"):
        tx.pack_columns({"TorqueRef": np.array([1.0, np.nan])}, 2)
    with pytest.raises(EncodeError, match="no signal"):
        tx.pack_columns({"Nope": np.zeros(2)}, 2)


@pytest.mark.parametrize("name", CONTRACT.message_names)
def test_unpack_and_range_check_equal_the_receivers(name):
    rng = np.random.default_rng(7)
    spec = CONTRACT.message(name)
    cols = CONTRACT.columns(name)
    n = 300
    data = np.zeros((n, 8), np.uint8)
    data[:, :spec.length] = rng.integers(0, 256, (n, spec.length))
    if cols.protected:
        data[:, 1] = (data[:, 1] & 0xF0) | rng.integers(0, 15, n)  # a valid counter
        data[:, 0] = cols.crc(data)
    values, in_range = cols.unpack(data)
    if name in ("EcuStatus", "BenchSetpoint"):  # value tables: random payloads leave them
        assert not in_range.all()
    for i in range(n):
        rx = CONTRACT.receiver()
        res = rx.check(can.Message(arbitration_id=spec.frame_id, is_extended_id=spec.is_extended_id,
                                   data=bytes(data[i, :spec.length])))
        assert res.status in (FrameStatus.OK, FrameStatus.OUT_OF_RANGE)
        assert (res.status is FrameStatus.OK) == bool(in_range[i])
        if res.status is FrameStatus.OK:
            assert {k: float(v[i]) for k, v in values.items()} == res.values


def test_crc_equals_the_bitwise_reference():
    rng = np.random.default_rng(3)
    cols = CONTRACT.columns("EncoderFeedback")
    data = rng.integers(0, 256, (200, 8)).astype(np.uint8)
    data_id = CONTRACT.data_id("EncoderFeedback")
    assert list(cols.crc(data)) == [bitwise_p01_crc(bytes(r), data_id) for r in data]
