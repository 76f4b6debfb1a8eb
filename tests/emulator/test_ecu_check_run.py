"""``drive-emulator run --check-ecu`` end to end on python-can's virtual bus (no SocketCAN here).

The plant is the real CLI (``emulator.cli.main``, in the main thread: it
installs a SIGTERM handler); the ECU is a thread on the same virtual channel:
our own ECU node (``controller.node.run_lockstep`` with an ``EcuCore``), or a
stand-in that answers each SimSync with a correct DriveCommand and DriveFrame
and injects, in chosen periods, one frame of each violation class.
"""

from __future__ import annotations

import os
import threading
import time

import can
import can.interfaces.virtual
import pytest

from dbc import load_contract
from emulator import cli


def _wait_for_peer(channel: str, n: int = 2, timeout: float = 60.0) -> None:
    """Until *n* buses are open on the virtual *channel*: the plant's bus must exist before
    the ECU sends its start-up frame (a virtual bus keeps nothing for a bus opened later)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        with can.interfaces.virtual.channels_lock:
            if len(can.interfaces.virtual.channels.get(channel, ())) >= n:
                return
        time.sleep(0.01)
    raise AssertionError(f"the plant never opened virtual:{channel}")


def _run_plant(channel: str, *extra: str) -> int:
    return cli.main(["run", "--bus", f"virtual:{channel}", "--scenario", "short-noise",
                     "--check-ecu", "--startup-timeout", "60", "--timeout", "30", *extra])


def _table_counts(out: str) -> dict[str, int]:
    """class -> count from the printed table (its rows are "[!]class count ...")."""
    counts = {}
    for line in out.splitlines():
        words = line.lstrip("!").split()
        if len(words) >= 2 and words[1].isdigit():
            counts[words[0]] = int(words[1])
    return counts


def test_our_own_ecu_passes_the_check(capsys):
    """The controller node against the plant with --check-ecu: no violation, exit 0, and
    every period's command pair valid (the counts are the periods', an independent number).

    The deadline is relaxed to 2 s: the ECU here is a thread of the plant's own interpreter
    on a shared 2-core machine (its first step also loads the numba kernels), so its wall-
    clock response says nothing about the ECU; the frame classes do not depend on it."""
    from controller import node as ecu_node
    from controller.core import EcuCore
    from controller.preset import load_preset

    contract = load_contract()
    from emulator.scenario import load_scenario

    scenario = load_scenario("short-noise", contract)
    channel = f"check-own-{os.getpid()}"
    seconds = 0.2
    periods = round(seconds / scenario.control_period)
    bus = can.Bus(interface="virtual", channel=channel)
    core = EcuCore(load_preset("default"), contract, scenario.control_period, freshness_window=0)
    stop = ecu_node._Stop()
    rows: list = []

    def ecu():
        _wait_for_peer(channel)
        bus.send(core.hello(scenario.time_of(0)))
        ecu_node.run_lockstep(core, bus, scenario.time_of(0), scenario.control_period, stop,
                              rows, periods)

    thread = threading.Thread(target=ecu, daemon=True)
    thread.start()
    try:
        status = _run_plant(channel, "--check-seconds", str(seconds), "--check-deadline", "2")
    finally:
        stop.flag = True
        thread.join(30)
        bus.shutdown()
    out = capsys.readouterr().out
    assert status == 0, out
    assert "ECU check: passed, no violation" in out
    counts = _table_counts(out)
    assert counts["startup"] == 1
    # per period DriveCommand + DriveFrame, EcuStatus and EcuFdi every 10th, EcuDiagnostics
    # every 100th, EcuStatus also when a decision changed (a few): at least the cyclic ones
    cyclic = 2 * periods + 2 * (periods // 10) + periods // 100
    assert cyclic <= counts["valid"] <= cyclic + 20, counts
    assert len(rows) == periods
    assert not any(c in counts for c in ("wrong_crc", "late_response", "missing_command"))


class StandIn:
    """A minimal ECU: start-up EcuStatus, then per SimSync a DriveCommand and a DriveFrame,
    with the injections of :data:`INJECT` (period -> what)."""

    def __init__(self, contract, bus, inject: dict[int, str], late_s: float) -> None:
        self.bus = bus
        self.inject = inject
        self.late_s = late_s
        self.status = contract.transmitter("EcuStatus")
        self.cmd = contract.transmitter("DriveCommand")
        self.frame = contract.transmitter("DriveFrame")
        self.stop = False

    def run(self) -> None:
        self.bus.send(self.status.pack({"ActiveController": 1, "Alarm": 0, "State": 0, "SwitchReason": 0,
                                        "FaultCode": 0, "ResidualLevel": 0.0, "E2EErrors": 0}))
        while not self.stop:
            msg = self.bus.recv(0.05)
            if msg is None or msg.arbitration_id != 0x7F0:
                continue
            k = int.from_bytes(bytes(msg.data[:4]), "little")
            what = self.inject.get(k)
            if what == "late":
                time.sleep(self.late_s)
            if what == "unknown":
                self.bus.send(can.Message(arbitration_id=0x123, data=bytes(8), is_extended_id=False))
            cmd = self.cmd.pack({"Enable": 0, "IsdRef": 0.0, "IsqRef": 0.0, "Theta": 0.0})
            if what == "crc":
                bad = bytearray(cmd.data)
                bad[0] ^= 0xFF
                self.bus.send(can.Message(arbitration_id=cmd.arbitration_id, data=bad,
                                          is_extended_id=False))
            self.bus.send(cmd)
            if what == "repeat":
                self.bus.send(cmd)  # the same frame again: its counter repeats
            self.bus.send(self.frame.pack({"OmegaFrame": 0.0, "TorqueRef": 0.0, "FluxRef": 0.0}))


def test_a_stand_in_ecus_injected_faults_are_each_counted_once(capsys):
    """One wrong CRC, one repeated counter, one late answer, one unknown identifier, each
    in its own period: the table counts each class exactly once, nothing else is a
    violation, and the run exits 3. The deadline is 0.5 s and the late answer 1.5 s late,
    so neither a slow machine nor the check's own margin decides it."""
    contract = load_contract()
    channel = f"check-standin-{os.getpid()}"
    bus = can.Bus(interface="virtual", channel=channel)
    ecu = StandIn(contract, bus, {5: "crc", 9: "repeat", 14: "late", 20: "unknown"}, 1.5)

    def body():
        _wait_for_peer(channel)
        ecu.run()

    thread = threading.Thread(target=body, daemon=True)
    thread.start()
    try:
        status = _run_plant(channel, "--check-seconds", "0.03", "--check-deadline", "0.5")
    finally:
        ecu.stop = True
        thread.join(30)
        bus.shutdown()
    out = capsys.readouterr().out
    assert status == 3, out
    counts = _table_counts(out)
    violations = {c: n for c, n in counts.items() if c in
                  ("wrong_length", "wrong_crc", "counter_repeated", "counter_skipped",
                   "out_of_range", "unknown_id", "plant_id", "not_data", "extra_command",
                   "late_response", "missing_command")}
    assert violations == {"wrong_crc": 1, "counter_repeated": 1, "late_response": 1,
                          "unknown_id": 1}, out
    # 30 periods x 2 command frames, all valid, plus nothing else the stand-in sends
    assert counts["valid"] == 60 and counts["startup"] == 1, out
    assert "ECU check: FAILED, 4 violation(s)" in out
    # the plant's own count of the commands it refused agrees (emulator.node.CommandStats)
    assert "commands held 0, rejected {'WRONG_CRC': 1, 'REPEATED': 1}" in out
    # first occurrence: the period it was injected in
    rows = {line.lstrip("!").split()[0]: line.lstrip("!").split() for line in out.splitlines()
            if line.strip()}
    assert rows["wrong_crc"][2] == "5" and rows["counter_repeated"][2] == "9"
    assert rows["late_response"][2] == "14" and rows["unknown_id"][2] == "20"


def test_no_ecu_exits_1_with_the_table_and_the_pages_waiting_line(capsys):
    """Nobody answers: the run stops (exit 1, as for any run without an ECU) and the check
    still prints, saying why; the line the plant prints once it listens is the page's."""
    status = cli.main(["run", "--bus", "virtual:check-nobody", "--scenario", "short-noise",
                       "--check-ecu", "--startup-timeout", "0.05"])
    captured = capsys.readouterr()
    assert status == 1
    assert "ECU check: FAILED, no start-up frame" in captured.out
    from pathlib import Path

    page = (Path(__file__).resolve().parents[2] / "docs" / "connect-an-ecu.md").read_text()
    shown = next(line for line in page.splitlines() if "waiting up to" in line)
    first = captured.err.splitlines()[0]
    assert first == shown.replace("socketcan:vcan0", "virtual:check-nobody").replace(
        "up to 60 s", "up to 0.05 s")


@pytest.mark.parametrize("argv, message", [
    (["--check-seconds", "1"], "--check-seconds needs --check-ecu"),
    (["--check-deadline", "1"], "--check-deadline needs --check-ecu"),
    (["--check-ecu", "--check-seconds", "0"], "--check-seconds must be a finite number"),
    (["--check-ecu", "--check-deadline", "nan"], "--check-deadline must be a finite number"),
])
def test_check_options_are_refused_with_one_line_before_the_bus_opens(capsys, argv, message):
    status = cli.main(["run", "--bus", "nosuchbus:x", "--scenario", "short-noise", *argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and len(err) == 1 and message in err[0], err
