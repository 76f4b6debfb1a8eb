"""Foreign, replayed and malformed frames on the bus: detected, counted, and never a clean pass.

Each attack runs the in-process lockstep bench path (the plant node, the
bench's InProcessEcu, python-can virtual buses) with a third bus end on the
same channel as the intruder, and is compared against the same run without
it. The plant's trajectory must be the clean run's wherever the attack can
be ignored, and the run must be marked corrupted wherever someone else was
on the drive's identifiers.
"""

from __future__ import annotations

import argparse
import json
import threading
import time

import can
import numpy as np
import pytest

from controller.core import EcuCore
from controller.preset import load_preset
from dbc import load_contract
from emulator import bench
from emulator.bench import InProcessEcu, LockstepVirtualBus
from emulator.node import PlantNode, run_lockstep
from emulator.scenario import load_scenario

PERIODS = 400


def _run(channel: str, attack=None, periods: int = PERIODS):
    """Run *periods* lockstep periods; ``attack(k, intruder, ecu)`` before the ECU answers period k."""
    contract = load_contract()
    scenario = load_scenario("short-noise", contract)
    emu = LockstepVirtualBus(channel=channel, preserve_timestamps=True)
    ecu_bus = LockstepVirtualBus(channel=channel, preserve_timestamps=True)
    intruder = LockstepVirtualBus(channel=channel, preserve_timestamps=True)
    ecu = InProcessEcu(EcuCore(load_preset("default"), contract, scenario.control_period),
                       ecu_bus, contract)
    node = PlantNode(scenario, contract)
    records = []

    def service():
        if attack is not None:
            attack(node.k, intruder, ecu)
        intruder.drain()  # the intruder does not listen
        ecu.service()

    try:
        run_lockstep(node, emu, ecu_service=service, on_period=records.append,
                     timeout=0.5, should_stop=lambda: node.k >= periods)
    finally:
        for b in (emu, ecu_bus, intruder):
            b.shutdown()
    speed = np.array([r.truth.speed for r in records])
    return node, ecu, speed


@pytest.fixture(scope="module")
def clean():
    node, _, speed = _run("attack-clean")
    assert not node.stats.corrupted and node.stats.held == 0
    return speed


def _random_frames(rng, arbitration_id: int, n: int, **kw) -> list[can.Message]:
    return [can.Message(arbitration_id=arbitration_id, is_extended_id=False,
                        data=bytes(rng.integers(0, 256, 8, dtype=np.uint8)), **kw)
            for _ in range(n)]


def test_foreign_drive_frames_do_not_close_periods_and_mark_the_run(clean):
    """D08: 20 foreign frames on DriveFrame's identifier used to close 20 periods early."""
    rng = np.random.default_rng(8)
    foreign = _random_frames(rng, 0x091, 20)

    def attack(k, intruder, _ecu):
        if k == 100:
            for m in foreign:
                intruder.send(m)

    node, _, speed = _run("attack-d08", attack)
    s = node.stats
    assert s.corrupted
    assert sum(s.rejected.values()) + s.out_of_period == 20
    assert s.held == 0 and s.received == 2 * PERIODS
    # the plant ran on the ECU's own commands of each period: the clean trajectory
    np.testing.assert_array_equal(speed, clean)


def test_replayed_commands_are_out_of_period_and_do_not_desynchronise(clean):
    """A genuine command pair replayed 157 periods later: refused, and the next genuine pair is taken."""
    captured: list[can.Message] = []

    def attack(k, intruder, ecu):
        # the ECU's answer of period 50, captured on send, resent before period 207's
        if k == 207:
            for m in captured:
                intruder.send(m)

    contract = load_contract()
    ids = {contract.frame_id("DriveCommand"), contract.frame_id("DriveFrame")}
    original_send = LockstepVirtualBus.send

    def spy(self, msg, timeout=None):
        if (msg.arbitration_id in ids and len(captured) < 2 and spy.period == 50
                and self.channel_id == "attack-replay"):
            captured.append(msg)
        return original_send(self, msg, timeout)

    def attack_with_period(k, intruder, ecu):
        spy.period = k
        attack(k, intruder, ecu)

    spy.period = -1
    LockstepVirtualBus.send = spy
    try:
        node, ecu, speed = _run("attack-replay", attack_with_period)
    finally:
        LockstepVirtualBus.send = original_send
    assert len(captured) == 2
    s = node.stats
    assert s.corrupted
    assert s.held == 0, "the genuine pair after the replay must still be taken"
    np.testing.assert_array_equal(speed, clean)


def test_a_replay_one_counter_cycle_old_is_detected_the_period_after():
    """A replay exactly 15 periods old has the expected counter; the genuine pair then is out of period."""
    contract = load_contract()
    ids = {contract.frame_id("DriveCommand"), contract.frame_id("DriveFrame")}
    captured: list[can.Message] = []
    original_send = LockstepVirtualBus.send
    period = {"k": -1}

    def spy(self, msg, timeout=None):
        if msg.arbitration_id in ids and period["k"] == 60 and len(captured) < 2:
            captured.append(msg)
        return original_send(self, msg, timeout)

    def attack(k, intruder, _ecu):
        period["k"] = k
        if k == 75:
            for m in captured:
                intruder.send(m)

    LockstepVirtualBus.send = spy
    try:
        node, _, _ = _run("attack-replay15", attack, periods=120)
    finally:
        LockstepVirtualBus.send = original_send
    assert len(captured) == 2
    # the replay took period 75's place; the genuine pair then repeats its counter
    assert node.stats.rejected == {"REPEATED": 2} and node.stats.corrupted


def test_fd_extended_remote_and_error_frames_on_drive_ids_are_ignored_and_counted(clean):
    def attack(k, intruder, _ecu):
        if k == 120:
            for arb in (0x090, 0x091):
                intruder.send(can.Message(arbitration_id=arb, is_extended_id=False, is_fd=True,
                                          data=bytes(8)))
                intruder.send(can.Message(arbitration_id=arb, is_extended_id=True, data=bytes(8)))
                intruder.send(can.Message(arbitration_id=arb, is_extended_id=False,
                                          is_remote_frame=True, dlc=8))
                intruder.send(can.Message(arbitration_id=arb, is_error_frame=True))
            intruder.send(can.Message(arbitration_id=0x555, is_extended_id=False, data=bytes(8)))

    node, ecu, speed = _run("attack-kinds", attack)
    s = node.stats
    assert s.ignored == {"fd": 2, "extended": 2, "remote": 2, "error": 2, "unknown_id": 1}
    assert not s.corrupted
    np.testing.assert_array_equal(speed, clean)
    # the ECU saw them too and dropped every one, by class
    assert ecu.core.rejects.fd_frame == 2


def test_a_frame_on_an_identifier_only_the_plant_sends_marks_the_run():
    """A second transmitter of EncoderFeedback (e.g. a replay of the plant's own frames)."""
    contract = load_contract()

    def attack(k, intruder, _ecu):
        if k == 30:
            intruder.send(can.Message(arbitration_id=contract.frame_id("EncoderFeedback"),
                                      is_extended_id=False, data=bytes(8)))

    node, _, _ = _run("attack-own-id", attack, periods=60)
    assert node.stats.foreign_own_id == 1 and node.stats.corrupted


def test_traffic_before_the_start_is_not_taken_for_the_ecu():
    """D07: foreign frames already on the bus (a bad-CRC EcuStatus among them) do not start the run."""
    from controller import node as ecu_node

    contract = load_contract()
    scenario = load_scenario("short-noise", contract)
    channel = "attack-d07"
    emu = LockstepVirtualBus(channel=channel, preserve_timestamps=True)
    intruder = LockstepVirtualBus(channel=channel, preserve_timestamps=True)
    rng = np.random.default_rng(7)
    for m in (_random_frames(rng, contract.frame_id("EcuStatus"), 3)
              + _random_frames(rng, 0x123, 2)):
        intruder.send(m)
    core = EcuCore(load_preset("default"), contract, scenario.control_period)
    stop = ecu_node._Stop()
    rows: list = []

    def late_ecu():
        # the ECU opens its bus end only now: frames sent before are lost to it
        time.sleep(0.3)
        bus = LockstepVirtualBus(channel=channel, preserve_timestamps=True)
        try:
            bus.send(core.hello(scenario.time_of(0)))
            ecu_node.run_lockstep(core, bus, scenario.time_of(0), scenario.control_period,
                                  stop, rows, None)
        finally:
            bus.shutdown()

    thread = threading.Thread(target=late_ecu)
    thread.start()
    node = PlantNode(scenario, contract)
    try:
        run_lockstep(node, emu, timeout=10.0, startup_timeout=30.0,
                     should_stop=lambda: node.k >= 50)
    finally:
        stop.flag = True
        thread.join(timeout=30)
        emu.shutdown()
        intruder.shutdown()
    assert node.k == 50 and node.stats.held == 0
    assert node.stats.ignored.get("before_start") == 5
    assert rows[0][0] == 0, "the ECU must have seen period 0"


def _bench(tmp_path, *extra: str) -> int:
    parser = argparse.ArgumentParser()
    bench.add_arguments(parser)
    return bench.main(parser.parse_args(["--scenario", "short-noise", "--out", str(tmp_path),
                                         "--rerun", "off", "--quiet", *extra]))


def test_bench_with_foreign_drive_frames_is_invalid_with_exit_3(tmp_path, monkeypatch, capsys):
    """The whole bench: the run goes to the end but is never reported completed."""
    original = bench.InProcessEcu.service
    rng = np.random.default_rng(80)
    foreign = _random_frames(rng, 0x091, 20)

    def service(self):
        if len(self.signals) == 1000:
            for m in foreign:
                self.bus.send(m)  # arrives at the plant before the ECU's answer
        original(self)

    monkeypatch.setattr(bench.InProcessEcu, "service", service)
    assert _bench(tmp_path) == bench.EXIT_CODES["invalid"] == 3
    err = capsys.readouterr().err
    assert "bench: invalid" in err
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["run"]["status"] == "invalid"
    cmds = report["run"]["emulator_commands"]
    assert cmds["corrupted"] is True
    assert sum(cmds["rejected"].values()) + cmds["out_of_period"] == 20
    assert "invalid" in (tmp_path / "report.md").read_text()


def test_run_outcome_never_completes_a_corrupted_or_short_run():
    assert bench.run_outcome(None, True, False, 10) == ("completed", 0)
    assert bench.run_outcome(None, True, True, 10) == ("invalid", 3)
    assert bench.run_outcome("timeout", False, True, 10) == ("incomplete", 1)
    assert bench.run_outcome("died", False, False, 10, ecu_exited=True) == ("incomplete", 4)
    assert bench.run_outcome("timeout", False, False, 0) == ("incomplete", 5)


def test_a_flood_in_a_period_is_counted_and_the_run_goes_on(clean):
    """2000 junk frames on a foreign identifier in one period: plant and ECU count, nothing else."""
    from controller.core import MAX_FRAMES_PER_PERIOD
    from emulator.node import MAX_FRAMES_PER_PERIOD as PLANT_MAX

    def attack(k, intruder, _ecu):
        if k == 150:
            for i in range(2000):
                intruder.send(can.Message(arbitration_id=0x3FF, is_extended_id=False,
                                          data=i.to_bytes(8, "little")))

    node, ecu, speed = _run("attack-flood", attack)
    assert not node.stats.corrupted
    # the plant classified PLANT_MAX frames of that period and counted the rest (the
    # ECU's status frames behind the flood among them; its commands were still taken)
    assert node.stats.ignored["unknown_id"] == PLANT_MAX
    assert 2000 - PLANT_MAX <= node.stats.ignored["overflow"] <= 2000 - PLANT_MAX + 3
    r = ecu.core.rejects
    assert r.unknown_id <= MAX_FRAMES_PER_PERIOD and r.unknown_id + r.overflow == 2000
    np.testing.assert_array_equal(speed, clean)


@pytest.mark.parametrize("d", [15, 16])
def test_a_gateway_replaying_the_feedback_late_ends_in_the_safe_state(d):
    """D10 on the bench path: a gateway between plant and ECU hands the ECU the genuine
    feedback of period k - d (15: one alive-counter cycle, 16: one freshness cycle).
    The plant cannot see it; the ECU drops the old frames and its watchdog trips in
    the 5th period of the replay (with P01 alone it stayed in RUN for ever)."""
    from controller.safety import EcuState

    contract = load_contract()
    feedback = {contract.frame_id("EncoderFeedback"), contract.frame_id("PhaseCurrents")}
    sync = contract.frame_id("SimSync")
    start = 340  # in RUN: pre-magnetisation ends at period 300
    history: dict[int, list] = {}
    held: list = []

    def gateway(real_drain):
        def drain():
            out = []
            for m in real_drain():
                if m.arbitration_id in feedback:
                    held.append(m)
                    continue
                if m.arbitration_id == sync:
                    p = int.from_bytes(bytes(m.data[:4]), "little")
                    history[p] = list(held)
                    held.clear()
                    out.extend(history[p - d] if p >= start else history[p])
                out.append(m)
            return out
        return drain

    def attack(_k, _intruder, ecu):
        if not getattr(ecu, "behind_gateway", False):
            ecu.bus.drain = gateway(ecu.bus.drain)
            ecu.behind_gateway = True

    node, ecu, _ = _run(f"attack-gateway-{d}", attack, periods=start + 30)
    states = [EcuState(int(s.state)) for s in ecu.signals]
    assert all(st == EcuState.RUN for st in states[start - 30:start])
    first_safe = states.index(EcuState.SAFE_STATE)
    assert first_safe == start + load_preset("default").safety.feedback_timeout_periods - 1
    assert all(st == EcuState.SAFE_STATE for st in states[first_safe:])
    assert ecu.core.rejects.e2e_errors >= 2 * 5
    assert not node.stats.corrupted  # invisible to the plant: the ECU's safe state is the outcome


# ------------------------------------------------------------ property-based attack campaign

from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

FUZZ_PERIODS = 120
#: attacks that put frames on the drive's identifiers: the run must never be "completed"
CORRUPTING = ("DriveCommand", "DriveFrame", "SimSync", "EncoderFeedback", "PhaseCurrents",
              "BenchSetpoint", "forged_feedback")
#: attacks the nodes can ignore: counted, and the trajectory is the clean run's
IGNORABLE = ("fd_on_drive_ids", "junk_flood", "EcuStatus")


@pytest.fixture(scope="module")
def clean_short():
    node, _, speed = _run("attack-fuzz-clean", periods=FUZZ_PERIODS)
    assert not node.stats.corrupted
    return speed


@pytest.mark.parametrize("kind", CORRUPTING + IGNORABLE)
@settings(max_examples=3, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(start=st.integers(5, FUZZ_PERIODS - 20), count=st.integers(1, 40),
       seed=st.integers(0, 2**32 - 1))
def test_any_attack_is_counted_and_a_corrupted_run_never_completes(clean_short, kind, start,
                                                                   count, seed):
    """For each attack class, draws when it starts, how many frames it sends a period (for 3
    periods) and their payloads, and runs the lockstep bench path. Frames on the drive's identifiers (random
    payloads, foreign SimSync, a second sender of the plant's feedback or set-point, feedback
    forged with a valid CRC and the next counter) must make the run ``invalid`` (exit 3);
    frames the nodes may ignore (CAN FD on the drive's identifiers, a flood on an unknown
    one, EcuStatus, which the plant does not take) must be counted by the plant or the ECU
    and leave the trajectory bit-identical to the clean run. No exception either way."""
    contract = load_contract()
    rng = np.random.default_rng(seed)
    forged = contract.transmitter("EncoderFeedback")
    sent = {"n": 0}

    def frame(k: int) -> can.Message:
        if kind == "fd_on_drive_ids":
            arb = int(rng.choice([contract.frame_id(n) for n in ("DriveCommand", "DriveFrame",
                                                                  "EncoderFeedback")]))
            return can.Message(arbitration_id=arb, is_extended_id=False, is_fd=True,
                               data=bytes(rng.integers(0, 256, 8, dtype=np.uint8)))
        if kind == "junk_flood":
            return can.Message(arbitration_id=0x3FF, is_extended_id=False,
                               data=bytes(rng.integers(0, 256, 8, dtype=np.uint8)))
        if kind == "forged_feedback":
            return forged.pack({"Position": int(rng.integers(0, 65536)),
                                "Speed": float(rng.uniform(-300, 300)),
                                "Edges": int(rng.integers(0, 65536)), "Freshness": k % 16})
        arb = contract.frame_id(kind)
        n = 4 if kind == "SimSync" else 8
        return can.Message(arbitration_id=arb, is_extended_id=False,
                           data=bytes(rng.integers(0, 256, n, dtype=np.uint8)))

    def attack(k, intruder, _ecu):
        if start <= k < start + 3:
            for _ in range(count * (50 if kind == "junk_flood" else 1)):
                intruder.send(frame(k))
                sent["n"] += 1

    node, ecu, speed = _run(f"attack-fuzz-{kind}", attack, periods=FUZZ_PERIODS)
    s = node.stats
    status, code = bench.run_outcome(None, True, s.corrupted, FUZZ_PERIODS)
    if kind in CORRUPTING:
        assert s.corrupted and (status, code) == ("invalid", 3), s.as_dict()
    else:
        assert not s.corrupted and (status, code) == ("completed", 0), s.as_dict()
        r = ecu.core.rejects
        seen = {"fd_on_drive_ids": s.ignored.get("fd", 0) + r.fd_frame,
                "junk_flood": s.ignored.get("unknown_id", 0) + s.ignored.get("overflow", 0),
                "EcuStatus": r.e2e_errors + r.unknown_id + r.overflow}[kind]
        # EcuStatus: the plant leaves the ECU's status to the bench; the ECU counts it
        assert seen >= sent["n"], (seen, sent["n"], s.as_dict(), vars(r))
        np.testing.assert_array_equal(speed, clean_short)


def test_an_operator_request_behind_a_flood_is_still_taken_and_a_flood_of_them_is_bounded():
    """A plant behind its period reads a backlog of frames in one period (the
    QEMU guest's realtime bench lost an operator's BenchControl so): the
    operator's request after MAX_FRAMES_PER_PERIOD other frames is taken and
    applied; a flood on the operator's identifier is cut at the operator bound."""
    from emulator.control import OperatorTool
    from emulator.node import MAX_FRAMES_PER_PERIOD as PLANT_MAX
    from emulator.node import MAX_OPERATOR_FRAMES_PER_PERIOD as OP_MAX

    tool = OperatorTool(load_contract())

    def attack(k, intruder, _ecu):
        if k == 150:
            for i in range(PLANT_MAX + 10):
                intruder.send(can.Message(arbitration_id=0x3FF, is_extended_id=False,
                                          data=i.to_bytes(8, "little")))
            intruder.send(tool.inject("bias", "EncoderFeedback.Speed", {"offset": 5.0}, slot=2))
        if k == 200:
            for i in range(PLANT_MAX):
                intruder.send(can.Message(arbitration_id=0x3FF, is_extended_id=False,
                                          data=i.to_bytes(8, "little")))
            for _ in range(OP_MAX + 6):
                intruder.send(tool.clear(2))

    node, _, _ = _run("attack-operator-backlog", attack)
    op = node.control.stats
    # 1 request at 150, then OP_MAX of the 10 clears at 200 read, the rest overflow
    assert op.received == 1 + OP_MAX
    assert op.applied == 1 + OP_MAX
    assert node.stats.ignored["overflow"] >= 10 + 6
