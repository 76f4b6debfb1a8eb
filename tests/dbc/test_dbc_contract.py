"""The wire contract: loading, packing, checking, every bad-frame class."""

from __future__ import annotations

import random
import re
import subprocess
import sys
import warnings

import can
import cantools
import e2e.p01
import pytest

from dbc import (
    DbcError,
    DecodeError,
    EncodeError,
    FrameStatus,
    UnknownMessageError,
    default_dbc_path,
    load_contract,
)
from dbc.e2e import protect_p01

PROTECTED = ("EncoderFeedback", "PhaseCurrents", "DriveCommand", "DriveFrame",
             "EcuStatus", "EcuFdi", "EcuDiagnostics", "BenchSetpoint", "BenchControl",
             "BenchFault")
PLAIN = ("SimSync",)


@pytest.fixture(scope="module")
def wc():
    return load_contract()


@pytest.fixture(scope="module")
def db():
    return cantools.database.load_file(str(default_dbc_path()))


def _payload(wc, name, counter=0):
    return wc.transmitter(name).pack({}, counter=counter)


# --- the DBC file itself ---------------------------------------------------------


def test_dbc_loads_without_warnings_in_cantools_and_contract() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        db = cantools.database.load_file(str(default_dbc_path()), strict=True)
        load_contract()
    assert {m.name for m in db.messages} == set(PROTECTED + PLAIN)


def test_cantools_dump_lists_every_message(wc) -> None:
    out = subprocess.run([sys.executable, "-m", "cantools", "dump", str(default_dbc_path())], capture_output=True,
                         text=True, check=True, timeout=60)
    assert out.stderr == ""
    for name in wc.message_names:
        assert re.search(rf"^  Name: +{name}$", out.stdout, re.M), name


def test_python_can_accepts_every_packed_frame(wc) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for name in wc.message_names:
            msg = wc.transmitter(name).pack({})
            # check=True makes python-can validate id, dlc and data
            can.Message(arbitration_id=msg.arbitration_id, is_extended_id=msg.is_extended_id,
                        data=msg.data, dlc=msg.dlc, check=True)


def test_simsync_message(wc) -> None:
    spec = wc.message("SimSync")
    assert spec.frame_id == 0x7F0 and spec.length == 4
    assert spec.senders == ("EMULATOR",) and spec.receivers == ("ECU",)
    assert spec.cycle_time == pytest.approx(0.001)
    assert not spec.protected
    assert "lockstep" in spec.comment.lower() and "not part of" in spec.comment
    msg = wc.transmitter("SimSync").pack({"Period": 123456789})
    assert msg.dlc == 4 and bytes(msg.data) == (123456789).to_bytes(4, "little")


def test_api_lookups(wc) -> None:
    assert wc.frame_id("EncoderFeedback") == 0x100
    assert wc.cycle_time("EcuStatus") == pytest.approx(0.010)
    assert wc.data_id("EncoderFeedback") == 4353
    assert wc.is_protected("DriveCommand") and not wc.is_protected("SimSync")
    # every message that can change the drive's state has its own data ID
    assert wc.data_id("BenchSetpoint") == 5121
    # the operator's requests (docs/live-bench.md): event-driven, no cycle time
    assert (wc.data_id("BenchControl"), wc.data_id("BenchFault")) == (5122, 5123)
    assert wc.cycle_time("BenchControl") is None and wc.cycle_time("BenchFault") is None
    assert set(wc.sent_by("OPERATOR")) == {"BenchControl", "BenchFault"}
    ids = [wc.data_id(n) for n in PROTECTED]
    assert len(set(ids)) == len(ids)
    assert wc.name_of(0x90) == "DriveCommand" and wc.name_of(0x90, True) is None
    assert set(wc.sent_by("ECU")) == {"DriveCommand", "DriveFrame", "EcuStatus", "EcuFdi",
                                      "EcuDiagnostics"}
    assert wc.signal_names("EncoderFeedback") == ("CRC", "Counter", "Freshness", "Position",
                                                  "Speed", "Edges")
    with pytest.raises(DbcError):
        wc.data_id("SimSync")
    with pytest.raises(UnknownMessageError):
        wc.frame_id("NoSuchMessage")
    with pytest.raises(KeyError):  # UnknownMessageError is a KeyError too
        wc.transmitter("NoSuchMessage")


def test_unsupported_profile_is_rejected(tmp_path) -> None:
    text = default_dbc_path().read_text().replace('BO_ 256 "P01"', 'BO_ 256 "P02"')
    path = tmp_path / "p02.dbc"
    path.write_text(text)
    with pytest.raises(DbcError, match="P02"):
        load_contract(path)
    with pytest.raises(DbcError):
        load_contract(tmp_path / "missing.dbc")


# --- packing ---------------------------------------------------------------------


@pytest.mark.parametrize("name", PROTECTED)
def test_protected_frames_pass_independent_p01_check(wc, name) -> None:
    tx = wc.transmitter(name)
    data_id = wc.data_id(name)
    for k in range(20):
        msg = tx.pack({}, timestamp=k * 1e-3)
        assert msg.dlc == 8 and not msg.is_extended_id
        assert msg.data[1] & 0x0F == k % 15
        assert e2e.p01.e2e_p01_check(bytearray(msg.data), data_id,
                                     data_id_mode=e2e.p01.E2E_P01_DATAID_BOTH)


def test_frames_protected_by_reference_are_accepted(wc) -> None:
    rx = wc.receiver()
    data_id = wc.data_id("PhaseCurrents")
    raw = bytearray((1000).to_bytes(2, "little", signed=True) * 0 + bytes(8))
    raw[2:4] = (1500).to_bytes(2, "little", signed=True)
    for k in range(16):
        raw[1] = (raw[1] & 0xF0) | (k % 15)
        e2e.p01.e2e_p01_protect(raw, data_id, increment_counter=False)
        res = rx.check(can.Message(arbitration_id=0x101, is_extended_id=False, data=raw))
        assert res.status is FrameStatus.OK, res
        assert res.values["Ia"] == pytest.approx(1.5)


def test_values_round_trip_against_cantools_scaling(wc, db) -> None:
    rng = random.Random(3)
    for name in wc.message_names:
        tx = wc.transmitter(name)
        ref = db.get_message_by_name(name)
        for _ in range(30):
            values = {}
            for s in wc.message(name).signals:
                if s.name in ("CRC", "Counter"):
                    continue
                values[s.name] = rng.uniform(s.minimum, s.maximum)
            msg = tx.pack(values)
            decoded = ref.decode(bytes(msg.data), decode_choices=False)  # cantools' own scaling
            for s in wc.message(name).signals:
                if s.name in values:
                    assert decoded[s.full_name] == pytest.approx(values[s.name], abs=s.scale / 2 + 1e-9)
            assert tx.clamped == 0


def test_clamping_is_counted_and_saturates(wc) -> None:
    tx = wc.transmitter("EncoderFeedback")
    msg = tx.pack({"Speed": 1000.0, "Position": -5})
    values = wc.decode(msg)
    assert values["Speed"] == pytest.approx(327.67)
    assert values["Position"] == 0
    assert tx.clamped == 2
    tx.pack({"Speed": float("-inf")})
    assert wc.decode(tx.pack({"Speed": -1e9}))["Speed"] == pytest.approx(-327.68)
    assert tx.clamped == 4
    # a clamped frame is a valid frame for the receiver
    assert wc.receiver().check(tx.pack({"Speed": 999.0})).status is FrameStatus.OK


def test_missing_signals_take_initial_inside_range(wc) -> None:
    values = wc.decode(wc.transmitter("EcuStatus").pack({}))
    assert values["ActiveController"] == 1  # [1|2]: 0 is moved into range
    assert values["State"] == 0


def test_pack_errors(wc) -> None:
    tx = wc.transmitter("EncoderFeedback")
    with pytest.raises(EncodeError, match="no signal"):
        tx.pack({"Sped": 1.0})
    with pytest.raises(EncodeError, match="counter="):
        tx.pack({"Counter": 3})
    with pytest.raises(EncodeError, match="NaN"):
        tx.pack({"Speed": float("nan")})
    with pytest.raises(EncodeError):
        tx.pack({}, counter=16)
    with pytest.raises(EncodeError):
        wc.transmitter("SimSync").pack({}, counter=1)
    with pytest.raises(ValueError):  # EncodeError is a ValueError
        tx.pack({"Speed": float("nan")})


def test_forced_counter_does_not_advance_sequence(wc) -> None:
    tx = wc.transmitter("DriveCommand")
    assert tx.pack({}).data[1] & 0x0F == 0
    assert tx.pack({}, counter=9).data[1] & 0x0F == 9
    assert tx.last_counter == 9 and tx.counter == 1
    assert tx.pack({}).data[1] & 0x0F == 1


def test_counter_wraps_after_14(wc) -> None:
    tx = wc.transmitter("DriveFrame")
    counters = [tx.pack({}).data[1] & 0x0F for _ in range(32)]
    assert counters == [k % 15 for k in range(32)]


def test_enable_bit_shares_byte_with_counter(wc) -> None:
    tx = wc.transmitter("DriveCommand")
    rx = wc.receiver()
    for k in range(30):
        res = rx.check(tx.pack({"Enable": k % 2, "IsqRef": 1.234}))
        assert res.status is FrameStatus.OK
        assert res.values["Enable"] == k % 2 and res.values["Counter"] == k % 15


# --- receiving -------------------------------------------------------------------


@pytest.mark.parametrize("name", PROTECTED)
def test_every_single_bit_flip_is_detected(wc, name) -> None:
    rx = wc.receiver()
    tx = wc.transmitter(name)
    rng = random.Random(name)
    for trial in range(4):
        values = {s.name: rng.uniform(s.minimum, s.maximum)
                  for s in wc.message(name).signals if s.name not in ("CRC", "Counter")}
        good = tx.pack(values)
        for bit in range(8 * len(good.data)):
            bad = bytearray(good.data)
            bad[bit // 8] ^= 1 << (bit % 8)
            res = rx.check(can.Message(arbitration_id=good.arbitration_id,
                                       is_extended_id=False, data=bad))
            assert res.status is FrameStatus.WRONG_CRC, (trial, bit)
            assert not res.usable and res.values == {}
        # the flips did not disturb the sequence state
        assert rx.check(good).usable


def test_counter_repeat_skip_wrap(wc) -> None:
    tx = wc.transmitter("EncoderFeedback")
    rx = wc.receiver(max_delta_counter=2)
    statuses = [rx.check(tx.pack({}, counter=c)).status for c in (13, 14, 14, 0, 2, 7, 8, 3)]
    assert statuses == [
        FrameStatus.OK,              # first frame (initial)
        FrameStatus.OK,
        FrameStatus.REPEATED,
        FrameStatus.OK,              # wrap 14 -> 0
        FrameStatus.OK_SOME_LOST,    # delta 2 <= max 2
        FrameStatus.WRONG_SEQUENCE,  # delta 5 > 2
        FrameStatus.WRONG_SEQUENCE,  # 7 did not become the reference (AUTOSAR: no resync) ...
        FrameStatus.OK,              # ... 2 still is
    ]
    assert rx.counts[FrameStatus.REPEATED] == 1


def test_result_details(wc) -> None:
    tx = wc.transmitter("EncoderFeedback")
    rx = wc.receiver(max_delta_counter=3)
    first = rx.check(tx.pack({}, timestamp=0.5, counter=0))
    assert first.detail == "initial" and first.timestamp == 0.5 and first.name == "EncoderFeedback"
    lost = rx.check(tx.pack({}, counter=3))
    assert lost.status is FrameStatus.OK_SOME_LOST and lost.usable and "2 frame" in lost.detail
    rep = rx.check(tx.pack({}, counter=3))
    assert not rep.usable and "repeated" in rep.detail


def test_no_new_data(wc) -> None:
    tx = wc.transmitter("PhaseCurrents")
    rx = wc.receiver(max_delta_counter=1)
    rx.check(tx.pack({}))
    tx.pack({})  # dropped on the bus
    res = rx.no_new_data("PhaseCurrents", timestamp=0.002)
    assert res.status is FrameStatus.NO_NEW_DATA and not res.usable and res.timestamp == 0.002
    assert rx.check(tx.pack({})).status is FrameStatus.OK_SOME_LOST
    tx.pack({})  # dropped, unnoticed
    assert rx.check(tx.pack({})).status is FrameStatus.WRONG_SEQUENCE
    with pytest.raises(UnknownMessageError):
        rx.no_new_data("Nope")
    # unprotected messages accept the call too
    assert rx.no_new_data("SimSync").status is FrameStatus.NO_NEW_DATA


def test_receivers_are_independent(wc) -> None:
    tx = wc.transmitter("EncoderFeedback")
    msg = tx.pack({})
    a, b = wc.receiver(), wc.receiver()
    assert a.check(msg).status is FrameStatus.OK
    assert a.check(msg).status is FrameStatus.REPEATED
    assert b.check(msg).status is FrameStatus.OK


def _reprotect(wc, name, data):
    return can.Message(arbitration_id=wc.frame_id(name), is_extended_id=False,
                       data=protect_p01(data, wc.data_id(name)))


def test_each_bad_frame_class_yields_its_result(wc) -> None:
    rx = wc.receiver(names=PROTECTED + PLAIN)
    good = _payload(wc, "EcuStatus")
    cases = []
    cases.append((can.Message(arbitration_id=0x555, is_extended_id=False, data=bytes(8)),
                  FrameStatus.UNKNOWN_ID))
    cases.append((can.Message(arbitration_id=0x100, is_extended_id=True, data=good.data),
                  FrameStatus.UNKNOWN_ID))
    cases.append((can.Message(arbitration_id=0x200, is_extended_id=False, data=good.data[:7]),
                  FrameStatus.WRONG_LENGTH))
    cases.append((can.Message(arbitration_id=0x200, is_extended_id=False,
                              data=bytes(good.data) + b"\x00"), FrameStatus.WRONG_LENGTH))
    cases.append((can.Message(arbitration_id=0x200, is_extended_id=False, data=b""),
                  FrameStatus.WRONG_LENGTH))
    corrupt = bytearray(good.data)
    corrupt[0] ^= 0xFF
    cases.append((can.Message(arbitration_id=0x200, is_extended_id=False, data=corrupt),
                  FrameStatus.WRONG_CRC))
    # counter 15 with a valid CRC
    cases.append((wc.transmitter("EcuStatus").pack({}, counter=15), FrameStatus.OUT_OF_RANGE))
    # EcuStatus_State = 7 (4-bit field, table 0..4) with a valid CRC
    data = bytearray(good.data)
    data[1] = (data[1] & 0xF0) | 3
    data[2] = (data[2] & 0xF0) | 7
    cases.append((_reprotect(wc, "EcuStatus", data), FrameStatus.OUT_OF_RANGE))
    # ActiveController = 0 (range [1|2]) with a valid CRC
    data = bytearray(good.data)
    data[1] = 4
    cases.append((_reprotect(wc, "EcuStatus", data), FrameStatus.OUT_OF_RANGE))
    # BenchSetpoint (E2E protected) out of range: ControllerMode = 3 (bits 50..51) with a
    # valid CRC; the same payload without its CRC is WRONG_CRC
    data = bytearray(8)
    data[6] = 0x0C
    cases.append((_reprotect(wc, "BenchSetpoint", data), FrameStatus.OUT_OF_RANGE))
    cases.append((can.Message(arbitration_id=0x300, is_extended_id=False, data=bytes(data)),
                  FrameStatus.WRONG_CRC))
    cases.append((can.Message(arbitration_id=0x200, is_extended_id=False, is_remote_frame=True,
                              dlc=8), FrameStatus.DECODE_ERROR))
    cases.append((can.Message(arbitration_id=0x200, is_error_frame=True), FrameStatus.DECODE_ERROR))
    cases.append((object(), FrameStatus.DECODE_ERROR))  # not a message at all
    for msg, expected in cases:
        res = rx.check(msg)
        assert res.status is expected, (msg, res)
        assert not res.usable and isinstance(res.detail, str) and res.detail
    out = wc.receiver().check(cases[7][0])
    assert out.values["State"] == 7  # out-of-range results still carry the values


def test_names_restrict_the_receiver(wc) -> None:
    rx = wc.receiver(names=("DriveCommand",))
    assert rx.check(_payload(wc, "EncoderFeedback")).status is FrameStatus.UNKNOWN_ID
    assert rx.check(_payload(wc, "DriveCommand")).status is FrameStatus.OK


def test_decode_for_analysis(wc) -> None:
    msg = wc.transmitter("DriveFrame").pack({"TorqueRef": -12.34, "FluxRef": 0.9})
    values = wc.decode(msg)
    assert values["TorqueRef"] == pytest.approx(-12.34) and values["FluxRef"] == pytest.approx(0.9)
    with pytest.raises(DecodeError):
        wc.decode(can.Message(arbitration_id=0x555, data=bytes(8), is_extended_id=False))
    with pytest.raises(DecodeError):
        wc.decode(can.Message(arbitration_id=0x91, data=bytes(3), is_extended_id=False))
    with pytest.raises(ValueError):
        wc.decode(can.Message(arbitration_id=0x91, data=bytes(9), is_extended_id=False))


# --- the shift/mask codec against cantools' own bit layout ------------------------


def test_decode_matches_cantools_on_random_payloads(wc, db) -> None:
    rng = random.Random(4)
    for name in wc.message_names:
        ref = db.get_message_by_name(name)
        for _ in range(200):
            data = bytes(rng.randrange(256) for _ in range(ref.length))
            ours = wc.decode(can.Message(arbitration_id=ref.frame_id, is_extended_id=False,
                                         data=data))
            theirs = ref.decode(data, decode_choices=False)
            assert ours == pytest.approx({k[len(name) + 1:]: v for k, v in theirs.items()})


BIG_ENDIAN_DBC = """VERSION ""
NS_ :
BS_:
BU_: A B
BO_ 291 Motorola: 8 A
 SG_ Motorola_CRC : 0|8@1+ (1,0) [0|255] "" B
 SG_ Motorola_Counter : 8|4@1+ (1,0) [0|14] "" B
 SG_ Motorola_Value : 23|16@0- (0.5,-10) [-100|100] "V" B
BA_DEF_ BO_ "E2E_DataID" INT 0 65535;
BA_DEF_ BO_ "E2E_Profile" STRING ;
BA_DEF_DEF_ "E2E_DataID" 0;
BA_DEF_DEF_ "E2E_Profile" "";
BA_ "E2E_DataID" BO_ 291 77;
BA_ "E2E_Profile" BO_ 291 "P01";
"""


def test_big_endian_messages_use_the_cantools_codec(tmp_path) -> None:
    path = tmp_path / "motorola.dbc"
    path.write_text(BIG_ENDIAN_DBC)
    wc = load_contract(path)
    ref = cantools.database.load_file(str(path)).get_message_by_name("Motorola")
    tx = wc.transmitter("Motorola")
    rx = wc.receiver()
    for k, value in enumerate((-100.0, -10.0, 0.5, 42.0, 99.5, 150.0)):
        msg = tx.pack({"Value": value})
        assert e2e.p01.e2e_p01_check(bytearray(msg.data), 77)
        expected = min(value, 100.0)
        assert ref.decode(bytes(msg.data))["Motorola_Value"] == pytest.approx(expected)
        res = rx.check(msg)
        assert res.status is FrameStatus.OK and res.values["Value"] == pytest.approx(expected)
        assert res.values["Counter"] == k
    assert tx.clamped == 1


def test_numpy_scalars_pack_like_floats(wc) -> None:
    np = pytest.importorskip("numpy")
    tx = wc.transmitter("PhaseCurrents")
    values = wc.decode(tx.pack({"Ia": np.float64(1.234), "Ib": np.float32(-2.5), "Ic": np.int64(3)}))
    assert values["Ia"] == pytest.approx(1.234) and values["Ib"] == -2.5 and values["Ic"] == 3
    with pytest.raises(EncodeError):
        tx.pack({"Ia": np.float64("nan")})


def test_masquerade_under_another_id_fails_crc(wc) -> None:
    # same payload layout and length, different data ID: E2E must catch it
    good = wc.transmitter("EncoderFeedback").pack({"Speed": 10.0})
    fake = can.Message(arbitration_id=wc.frame_id("PhaseCurrents"), is_extended_id=False,
                       data=good.data)
    assert wc.receiver().check(fake).status is FrameStatus.WRONG_CRC


def test_invalid_counter_leaves_sequence_state_alone(wc) -> None:
    tx = wc.transmitter("EncoderFeedback")
    rx = wc.receiver()
    assert rx.check(tx.pack({})).status is FrameStatus.OK          # counter 0
    assert rx.check(tx.pack({}, counter=15)).status is FrameStatus.OUT_OF_RANGE
    assert rx.check(tx.pack({})).status is FrameStatus.OK          # counter 1 follows 0
