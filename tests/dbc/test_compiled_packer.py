"""Transmitter.compiled: the generated packers against Transmitter.pack, frame for frame.

The reference is ``Transmitter.pack`` from a dict (itself held to cantools in
test_dbc_contract.py) and a bit-by-bit CRC-8 written here, independent of
the table both use. Values are drawn over and beyond each signal's range, so
that clamping happens, with exact half-LSB values (round half to even).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from dbc import EncodeError, load_contract
from controller.core import EcuCore

CONTRACT = load_contract()
SHIFT = [n for n in CONTRACT.message_names if CONTRACT.transmitter(n)._shift]


def bitwise_p01_crc(payload: bytes, data_id: int) -> int:
    """Profile 1 CRC bit by bit: poly 0x1D, start 0, over data ID (low, high) then bytes 1..."""
    crc = 0
    for byte in bytes([data_id & 0xFF, data_id >> 8]) + payload[1:]:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc


def _signals(name: str) -> list:
    return [s for s in CONTRACT.message(name).signals if s.name not in ("CRC", "Counter")]


def _draw(sig, rng) -> float:
    span = sig.maximum - sig.minimum + sig.scale
    v = float(rng.uniform(sig.minimum - 0.1 * span, sig.maximum + 0.1 * span))
    if rng.random() < 0.1:  # half-way between two LSBs
        v = sig.offset + sig.scale * (math.floor((v - sig.offset) / sig.scale) + 0.5)
    return v


def test_every_drive_message_has_a_compiled_packer():
    assert set(SHIFT) == set(CONTRACT.message_names)


@pytest.mark.parametrize("name", SHIFT)
@pytest.mark.parametrize("subset", ["all", "some"])
def test_compiled_equals_pack_with_the_counter_and_crc_sequence(name, subset):
    rng = np.random.default_rng(abs(hash((name, subset))) % 2**32)
    sigs = _signals(name)
    if subset == "some":  # the rest take their initial values
        sigs = sigs[::2]
    names = [s.name for s in sigs]
    rng.shuffle(names)  # the packer's argument order is the caller's
    by_name = {s.name: s for s in sigs}
    ref, fast = CONTRACT.transmitter(name), CONTRACT.transmitter(name)
    pack = fast.compiled(names)
    # 40 frames: the alive counter wraps 14 -> 0 at least twice
    for i in range(40):
        values = [_draw(by_name[n], rng) for n in names]
        t = 0.001 * i
        want = ref.pack(dict(zip(names, values)), timestamp=t)
        got = pack(*values, t)
        assert bytes(got.data) == bytes(want.data), (i, names, values)
        assert (got.arbitration_id, got.dlc, got.timestamp, got.is_extended_id) == (
            want.arbitration_id, want.dlc, want.timestamp, want.is_extended_id)
        if CONTRACT.is_protected(name):
            data = bytes(got.data)
            assert data[1] & 0x0F == i % 15
            assert data[0] == bitwise_p01_crc(data, CONTRACT.data_id(name))
    assert fast.clamped == ref.clamped
    assert fast.counter == ref.counter and fast.last_counter == ref.last_counter
    if sigs:
        assert ref.clamped > 0  # the draw reached beyond the limits


def test_compiled_and_pack_share_the_counter():
    tx = CONTRACT.transmitter("DriveCommand")
    pack = tx.compiled(["IsqRef"])
    counters = []
    for i in range(20):
        msg = pack(1.0, 0.0) if i % 2 else tx.pack({"IsqRef": 1.0})
        counters.append(msg.data[1] & 0x0F)
    assert counters == [i % 15 for i in range(20)]


def test_freshness_follows_the_sequence_as_in_pack():
    ref, fast = CONTRACT.transmitter("EncoderFeedback"), CONTRACT.transmitter("EncoderFeedback")
    pack = fast.compiled(["Speed", "Position"])
    for i in range(40):
        assert bytes(pack(1.5, i, 0.0).data) == bytes(
            ref.pack({"Speed": 1.5, "Position": i}).data)


def test_refusals():
    tx = CONTRACT.transmitter("DriveCommand")
    with pytest.raises(EncodeError, match="no signal"):
        tx.compiled(["Nope"])
    with pytest.raises(EncodeError, match="E2E"):
        tx.compiled(["CRC"])
    with pytest.raises(EncodeError, match="twice"):
        tx.compiled(["IsqRef", "IsqRef"])
    pack = tx.compiled(["IsqRef"])
    with pytest.raises(EncodeError, match="NaN"):
        pack(math.nan, 0.0)


def test_the_ecu_core_packs_the_same_frames_both_ways(monkeypatch):
    """EcuCore._frames compiled and through dicts, on the same random signals, every frame kind."""
    from controller import core as core_mod
    from controller.core import EcuSignals
    from controller.preset import load_preset

    preset = load_preset("default")
    fast, ref = EcuCore(preset, CONTRACT), EcuCore(preset, CONTRACT)
    rng = np.random.default_rng(7)
    for k in range(230):
        vals = rng.uniform(-80.0, 80.0, len(EcuSignals._fields))
        sig = EcuSignals(*vals)._replace(
            t=0.001 * k, active_controller=float(rng.integers(1, 3)),
            state=float(rng.integers(0, 5)), fault_code=float(rng.integers(0, 4)),
            switch_reason=float(rng.integers(0, 4)), alarm=float(rng.integers(0, 2)),
            enable=float(rng.integers(0, 2)), e2e_errors=float(rng.integers(0, 70000)),
            residual_level=float(rng.uniform(-5.0, 70.0)))
        due = bool(rng.integers(0, 2))
        fast.rejects.wrong_crc = ref.rejects.wrong_crc = int(rng.integers(0, 300))
        monkeypatch.setattr(core_mod, "COMPILED_FRAMES", True)
        got = fast._frames(sig, due, k)
        monkeypatch.setattr(core_mod, "COMPILED_FRAMES", False)
        want = ref._frames(sig, due, k)
        assert [(m.arbitration_id, bytes(m.data), m.timestamp) for m in got] == [
            (m.arbitration_id, bytes(m.data), m.timestamp) for m in want]
    for name in ("EcuStatus", "EcuFdi", "EcuDiagnostics", "DriveCommand", "DriveFrame"):
        assert fast.transmitter(name).clamped == ref.transmitter(name).clamped
    assert fast.transmitter("DriveCommand").clamped > 0


def test_forced_counter_equals_pack_with_a_counter():
    """The plant's packers: Freshness given, the counter forced (faults send 15), no advance."""
    rng = np.random.default_rng(11)
    for name in ("EncoderFeedback", "PhaseCurrents"):
        sigs = [s for s in _signals(name)]
        names = [s.name for s in sigs]
        ref, fast = CONTRACT.transmitter(name), CONTRACT.transmitter(name)
        pack = fast.compiled(names, forced_counter=True)
        for i in range(60):
            values = [_draw(s, rng) for s in sigs]
            counter = int(rng.integers(0, 16))
            want = ref.pack(dict(zip(names, values)), timestamp=0.5, counter=counter)
            assert bytes(pack(*values, counter, 0.5).data) == bytes(want.data)
        assert fast.clamped == ref.clamped > 0
        assert fast.counter == ref.counter == 0 and fast.last_counter == ref.last_counter
        with pytest.raises(EncodeError, match="0..15"):
            pack(*values, 16, 0.5)
    with pytest.raises(EncodeError, match="no alive counter"):
        CONTRACT.transmitter("SimSync").compiled(["Period"], forced_counter=True)
