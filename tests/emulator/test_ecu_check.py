"""emulator.ecu_check: the pure classifier, fed with made frames and made times (no bus, no clock)."""

from __future__ import annotations

import can
import pytest

from dbc import load_contract
from dbc.e2e import protect_p01
from emulator.ecu_check import CLASSES, VIOLATIONS, EcuChecker, contract_deadline

C = load_contract()
TS = 1e-3


def _cmd(counter: int, **over) -> can.Message:
    return C.transmitter("DriveCommand").pack(
        {"Enable": 1, "IsdRef": 3.0, "IsqRef": 0.0, "Theta": 0.0, **over}, counter=counter)


def _frame(counter: int) -> can.Message:
    return C.transmitter("DriveFrame").pack({"OmegaFrame": 0.0, "TorqueRef": 0.0,
                                             "FluxRef": 0.5}, counter=counter)


def _hello() -> can.Message:
    return C.transmitter("EcuStatus").pack({"ActiveController": 1, "Alarm": 0, "State": 0,
                                            "SwitchReason": 0, "FaultCode": 0,
                                            "ResidualLevel": 0.0, "E2EErrors": 0}, counter=0)


def _started(deadline: float | None = None) -> EcuChecker:
    ch = EcuChecker(C, deadline, t0=-0.3)
    assert ch.frame(_hello(), 0.0) == "startup"
    return ch


def _period(ch: EcuChecker, k: int, frames, response: float = 2e-4) -> list[str]:
    """Trigger period k at 10 k ms and deliver *frames*, the last at trigger + *response*."""
    when = 10.0 * k * TS
    ch.trigger(k, -0.3 + k * TS, when)
    return [ch.frame(f, when + response) for f in frames]


def _violations(ch: EcuChecker) -> dict[str, int]:
    return {c: n for c, n in ch.counts().items() if c in VIOLATIONS and n}


def test_the_deadline_is_the_command_pairs_cycle_time_in_the_dbc():
    assert contract_deadline(C) == pytest.approx(1e-3)
    assert C.cycle_time("DriveCommand") == C.cycle_time("DriveFrame") == pytest.approx(1e-3)


def test_a_clean_ecu_has_no_violation_and_its_response_percentiles():
    ch = _started()
    n = 100
    for k in range(n):
        # response (k + 1) * 5 us: 5 us .. 500 us, all inside the 1 ms deadline
        assert _period(ch, k, [_cmd(k % 15), _frame(k % 15)], (k + 1) * 5e-6) == ["valid"] * 2
    ch.finish()
    assert _violations(ch) == {} and ch.counts()["valid"] == 2 * n
    tm = ch.timing()
    # numpy's linear percentile of 5, 10, ..., 500 us: p50 between the 50th and 51st value
    assert tm["n"] == n and tm["max"] == pytest.approx(500e-6)
    assert tm["p50"] == pytest.approx(252.5e-6) and tm["p99"] == pytest.approx(495.05e-6)
    assert "ECU check: passed" in ch.table()


def test_frames_before_the_start_up_frame_are_not_violations():
    ch = EcuChecker(C)
    assert ch.frame(_cmd(0), 0.0) == "before_start"
    bad = _hello()
    bad.data = bytearray(bad.data)
    bad.data[0] ^= 1  # an EcuStatus that fails its CRC is not the start-up frame
    assert ch.frame(bad, 0.0) == "before_start" and not ch.started
    assert ch.frame(_hello(), 0.0) == "startup" and ch.started
    assert _violations(ch) == {}


def test_a_wrong_crc_in_place_of_the_command_is_a_crc_error_and_a_missing_command():
    ch = _started()
    _period(ch, 0, [_cmd(0), _frame(0)])
    bad = _cmd(1)
    bad.data = bytearray(bad.data)
    bad.data[0] ^= 0x5A
    assert _period(ch, 1, [bad, _frame(1)]) == ["wrong_crc", "valid"]
    # period 2: the command's counter steps by 2 after the period the checker saw without
    # it: a loss (counted as missing), not a sequence error too
    assert _period(ch, 2, [_cmd(2), _frame(2)]) == ["valid", "valid"]
    ch.finish()
    assert _violations(ch) == {"wrong_crc": 1, "missing_command": 1}
    o = ch.classes["missing_command"]
    assert (o.first_period, o.by_message) == (1, {"DriveCommand": 1})


def test_a_counter_jump_counts_once_and_a_repeat_once():
    ch = _started()
    _period(ch, 0, [_cmd(0), _frame(0)])
    # the command's counter jumps 0 -> 2 while every period had its command: one jump
    # (a receiver keeps its old reference and would refuse the next frames too)
    assert _period(ch, 1, [_cmd(2), _frame(1)]) == ["counter_skipped", "valid"]
    assert _period(ch, 2, [_cmd(3), _frame(2)]) == ["valid", "valid"]
    assert _period(ch, 3, [_cmd(4), _cmd(4), _frame(3)]) == ["valid", "counter_repeated", "valid"]
    ch.finish()
    # period 1's only command failed its check: the plant had none, so missing too
    assert _violations(ch) == {"counter_skipped": 1, "counter_repeated": 1, "missing_command": 1}


def test_late_second_wrong_length_range_identifiers_and_frame_kinds():
    ch = _started(deadline=1e-3)
    # the frames are valid; the period is late (its DriveFrame after the deadline)
    assert _period(ch, 0, [_cmd(0), _frame(0)], response=1.5e-3) == ["valid", "valid"]
    assert ch.counts()["late_response"] == 1
    short = can.Message(arbitration_id=0x90, data=bytes(_cmd(1).data)[:6], is_extended_id=False)
    # counter 15 under a valid CRC: outside the counter's range 0..14
    c15 = can.Message(arbitration_id=0x90, is_extended_id=False,
                      data=protect_p01(bytes(_cmd(1).data), C.data_id("DriveCommand"), 15))
    foreign = can.Message(arbitration_id=0x123, data=bytes(8), is_extended_id=False)
    extended = can.Message(arbitration_id=0x90, data=bytes(_cmd(1).data), is_extended_id=True)
    fd = can.Message(arbitration_id=0x90, data=bytes(_cmd(1).data), is_fd=True,
                     is_extended_id=False)
    plant = C.transmitter("EncoderFeedback").pack({"Position": 0, "Speed": 0.0, "Edges": 0})
    operator = C.transmitter("BenchControl").pack({"Enable": 0, "ResetSafeState": 0,
                                                   "Release": 0, "SpeedRef": 0.0,
                                                   "FluxRef": 0.0, "SetSpeed": 0, "SetFlux": 0})
    got = _period(ch, 1, [short, c15, foreign, extended, fd, plant, operator,
                          _cmd(1), _frame(1), _frame(2)])
    assert got == ["wrong_length", "out_of_range", "unknown_id", "unknown_id", "not_data",
                   "plant_id", "operator", "valid", "valid", "extra_command"]
    ch.finish()
    assert _violations(ch) == {"late_response": 1, "wrong_length": 1, "out_of_range": 1,
                               "unknown_id": 2, "not_data": 1, "plant_id": 1,
                               "extra_command": 1}
    table = ch.table()
    assert "ECU check: FAILED, 8 violation(s)" in table
    for c in _violations(ch):
        assert f"!{c}" in table
    assert set(CLASSES) >= set(ch.counts())


def test_a_missing_drive_frame_is_one_missing_period():
    ch = _started()
    _period(ch, 0, [_cmd(0), _frame(0)])
    _period(ch, 1, [])  # nothing at all
    _period(ch, 2, [_cmd(2), _frame(2)])  # both counters step by 2: losses, not jumps
    ch.finish()
    assert _violations(ch) == {"missing_command": 1}
    assert ch.classes["missing_command"].by_message == {"DriveCommand+DriveFrame": 1}
