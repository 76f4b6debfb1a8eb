"""The plant node: lockstep protocol, timeouts that stop cleanly, command checks."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from controller.core import EcuCore
from controller.preset import load_preset
from controller.safety import EcuState, FaultCode
from dbc import FrameStatus, load_contract
from emulator.bench import InProcessEcu, LockstepVirtualBus
from emulator.node import LockstepTimeout, PlantNode, run_lockstep
from emulator.scenario import load_scenario
from emulator.trace import read_trace


@pytest.fixture()
def rig(request):
    contract = load_contract()
    scenario = load_scenario("short-noise", contract)
    channel = f"node-test-{request.node.name}"
    emu = LockstepVirtualBus(channel=channel, preserve_timestamps=True)
    ecu_bus = LockstepVirtualBus(channel=channel, preserve_timestamps=True)
    ecu = InProcessEcu(EcuCore(load_preset("default"), contract, scenario.control_period),
                       ecu_bus, contract)
    yield contract, scenario, emu, ecu
    emu.shutdown()
    ecu_bus.shutdown()


def test_ecu_that_stops_answering_ends_the_run_with_a_clear_error(rig):
    contract, scenario, emu, ecu = rig
    node = PlantNode(scenario, contract)
    served = {"n": 0}

    def service():
        if served["n"] < 50:
            ecu.service()
        served["n"] += 1

    records = []
    with pytest.raises(LockstepTimeout, match=r"did not answer period 50 .* within 0.05 s"):
        run_lockstep(node, emu, ecu_service=service, on_period=records.append, timeout=0.05)
    # everything simulated before the timeout was delivered
    assert [r.k for r in records] == list(range(50))


def test_no_ecu_at_all_exits_1_and_keeps_the_trace(tmp_path):
    trace = tmp_path / "truth.parquet"
    proc = subprocess.run(
        [sys.executable, "-m", "emulator", "run", "--bus", "virtual:nobody-listens",
         "--scenario", "short-noise", "--startup-timeout", "0.2", "--trace", str(trace)],
        capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 1
    assert "the ECU sent no start-up frame within 0.2 s" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert trace.exists()
    assert len(read_trace(trace)["t"]) == 0


def test_bad_scenario_and_bad_bus_are_refused_with_one_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('duration = "long"\n')
    proc = subprocess.run([sys.executable, "-m", "emulator", "run", "--bus", "virtual:x",
                           "--scenario", str(bad)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "bad.toml" in proc.stderr and "duration" in proc.stderr
    assert "Traceback" not in proc.stderr
    proc = subprocess.run([sys.executable, "-m", "emulator", "run", "--bus", "nosuchbus:x",
                           "--scenario", "short-noise"], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 2
    assert "nosuchbus" in proc.stderr and "Traceback" not in proc.stderr


def test_a_corrupted_command_is_rejected_and_the_last_good_one_held(rig):
    contract, scenario, emu, ecu = rig
    node = PlantNode(scenario, contract)
    run_periods = 400
    corrupt_at = 350

    def service():
        before = len(ecu.signals)
        ecu.service()
        if before == corrupt_at:
            # flip one payload bit of the DriveCommand the ECU just sent, as a
            # corrupted frame on the wire would arrive: drain and resend the rest
            frames = []
            while (m := emu.recv(0.0)) is not None:
                frames.append(m)
            for m in frames:
                if m.arbitration_id == contract.frame_id("DriveCommand"):
                    data = bytearray(m.data)
                    data[3] ^= 0x10
                    m.data = data
                ecu.bus.send(m)

    class Stop:
        def __call__(self):
            return node.k >= run_periods

    run_lockstep(node, emu, ecu_service=service, should_stop=Stop())
    assert node.stats.rejected == {FrameStatus.WRONG_CRC.name: 1}
    assert node.stats.held == 1


def test_realtime_run_holds_late_commands_and_counts_them():
    """Realtime: the plant node paces itself on the wall clock against an ECU in another
    thread (its own 1 ms timer, no SimSync); late or missing commands are held and counted.
    Nothing here is timed: the counts are checked for consistency, not for size."""
    import threading

    from controller import node as ecu_node
    from emulator.node import run_realtime

    contract = load_contract()
    scenario = load_scenario("short-noise", contract)
    emu = LockstepVirtualBus(channel="realtime-test")
    ecu_bus = LockstepVirtualBus(channel="realtime-test")
    core = EcuCore(load_preset("default"), contract, scenario.control_period)
    stop = ecu_node._Stop()
    rows: list = []
    ecu = threading.Thread(target=ecu_node.run_realtime,
                           args=(core, ecu_bus, scenario.time_of(0), scenario.control_period,
                                 stop, rows, None))
    ecu.start()
    node = PlantNode(scenario, contract)
    records = []
    # pre-magnetisation and 0.4 s of the speed step, ending before the load step
    # at 0.5 s: at rated load a thread scheduled late by the GIL can misalign the
    # frame enough to lose this motor (docs/findings.md, section 5), which would
    # make the check depend on the machine's load, not on the node
    periods = 700
    try:
        run_realtime(node, emu, on_period=records.append,
                     should_stop=lambda: len(records) >= periods)
    finally:
        stop.flag = True
        ecu.join(timeout=10)
        emu.shutdown()
        ecu_bus.shutdown()
    assert len(records) == periods
    s = node.stats
    assert s.received > 0 and sum(s.rejected.values()) == 0
    # every period either had its command pair in time or held the last one
    assert s.late <= periods and s.held >= 0 and s.overruns >= 0
    # Either the ECU's commands drove the motor up towards the reference, or --
    # on a machine so busy that the ECU thread missed its feedback for the
    # watchdog's N periods -- the ECU went to its defined safe state for a
    # feedback timeout and switched the inverter off. Which one happens depends
    # on the scheduler, not on the code, so both count; anything else fails.
    driven = max(r.truth.speed for r in records) > 50.0
    timed_out = (core.state is EcuState.SAFE_STATE
                 and core.fault_code in (FaultCode.ENCODER_TIMEOUT, FaultCode.CURRENT_TIMEOUT)
                 and not records[-1].truth.enabled)
    assert driven or timed_out, (core.state, core.fault_code)


def test_realtime_waits_for_the_ecu_before_its_clock_starts():
    """Realtime with an ECU in another process: no period runs before the ECU's first frame."""
    import threading
    import time

    from emulator.node import run_realtime

    contract = load_contract()
    scenario = load_scenario("short-noise", contract)
    emu = LockstepVirtualBus(channel="realtime-wait")
    ecu_bus = LockstepVirtualBus(channel="realtime-wait")
    node = PlantNode(scenario, contract)
    try:
        # nobody there: a clear timeout, no period run
        t0 = time.monotonic()
        with pytest.raises(LockstepTimeout, match="the ECU sent no start-up frame within 0.2 s"):
            run_realtime(node, emu, startup_timeout=0.2)
        assert time.monotonic() - t0 >= 0.2 and node.k == 0
        # the ECU shows up after 0.3 s: the first period starts after its frame
        core = EcuCore(load_preset("default"), contract, scenario.control_period)
        hello_at = []

        def late_ecu():
            time.sleep(0.3)
            hello_at.append(time.monotonic())
            ecu_bus.send(core.hello(scenario.time_of(0)))

        started = []
        threading.Thread(target=late_ecu).start()
        run_realtime(node, emu, startup_timeout=5.0,
                     on_period=lambda rec: started.append(time.monotonic()),
                     should_stop=lambda: len(started) >= 3)
        assert hello_at and started[0] >= hello_at[0]
    finally:
        emu.shutdown()
        ecu_bus.shutdown()


class _FakeClock:
    """Monotonic and wall time that move only when the node waits (or a test says so)."""

    def __init__(self) -> None:
        self.now = 100.0

    def monotonic(self) -> float:
        return self.now

    def time(self) -> float:
        return 1.7e9 + self.now


class _SilentBus:
    """A bus with no ECU on it: a receive waits out its timeout and returns nothing.

    Like an operating system it wakes the waiter up a little late (10 us).
    """

    def __init__(self, clock: _FakeClock) -> None:
        self.clock = clock

    def send(self, msg, timeout=None) -> None:
        pass

    def recv(self, timeout=None):
        if timeout:
            self.clock.now += timeout + 1e-5
        return None


@pytest.mark.parametrize("work_periods", [0.0, 1.5])
def test_realtime_schedule_and_overrun_count(monkeypatch, work_periods):
    """Overruns are periods whose own work outlasts the period; the others keep a fixed grid.

    A fake clock that moves only while the node waits (plus *work_periods*
    control periods of work per period) makes this exact: with no work no
    period overruns and the periods stay exactly Ts apart, although every
    wait wakes up 10 us late; with 1.5 Ts of work every period overruns. No
    command ever arrives, so every period is late.
    """
    import types

    from emulator import node as node_mod

    clock = _FakeClock()
    monkeypatch.setattr(node_mod, "time", types.SimpleNamespace(monotonic=clock.monotonic,
                                                                 time=clock.time))
    contract = load_contract()
    scenario = load_scenario("short-noise", contract)
    node = PlantNode(scenario, contract)
    Ts = scenario.control_period
    starts = []
    outgoing = node.outgoing

    def working_outgoing():
        starts.append(clock.now)
        clock.now += work_periods * Ts
        return outgoing()

    node.outgoing = working_outgoing
    periods = 40
    node_mod.run_realtime(node, _SilentBus(clock), should_stop=lambda: node.k >= periods)
    assert node.k == periods
    assert node.stats.late == periods
    if work_periods == 0.0:
        assert node.stats.overruns == 0
        # every send is 10 us late (the wake-up), but the lateness does not add up
        assert np.allclose(np.diff(starts[1:]), Ts, rtol=0, atol=1e-9)
    else:
        assert node.stats.overruns == periods


def test_start_up_wait_ends_when_the_ecu_process_is_gone():
    """An ECU child that dies while starting ends the wait at once (no 30 s timeout, no period
    run); should_stop is what the bench polls for the child's exit status."""
    from emulator.node import run_lockstep

    contract = load_contract()
    scenario = load_scenario("short-noise", contract)
    emu = LockstepVirtualBus(channel="startup-gone")
    node = PlantNode(scenario, contract)
    polls = []

    def child_gone() -> bool:
        polls.append(1)
        return len(polls) > 2

    try:
        run_lockstep(node, emu, startup_timeout=30.0, should_stop=child_gone)
    finally:
        emu.shutdown()
    assert node.k == 0 and len(polls) == 3


def test_realtime_plant_whose_work_outlasts_two_periods_still_takes_commands(monkeypatch):
    """Each period's own work takes 2.5 Ts (an emulated guest): the plant must still take the
    ECU's commands that have arrived. The old bound ("at most one more period" after the
    period's end) had already passed when reading began, so it read nothing and applied no
    command in a whole run."""
    import types

    from controller.core import EcuCore
    from emulator import node as node_mod

    clock = _FakeClock()
    monkeypatch.setattr(node_mod, "time", types.SimpleNamespace(monotonic=clock.monotonic,
                                                                 time=clock.time))
    contract = load_contract()
    scenario = load_scenario("short-noise", contract)
    node = PlantNode(scenario, contract)
    Ts = scenario.control_period
    core = EcuCore(load_preset("default"), contract, Ts)
    queue: list = []

    class AnsweringBus(_SilentBus):
        """The ECU answers every feedback at once; its frames wait in the queue."""

        def send(self, msg, timeout=None):
            if msg.arbitration_id == contract.frame_id("PhaseCurrents"):
                queue.extend(core.step(node.t, [msg]).frames)

        def recv(self, timeout=None):
            if queue:
                return queue.pop(0)
            return super().recv(timeout)

    outgoing = node.outgoing

    def slow_outgoing():
        clock.now += 2.5 * Ts
        return outgoing()

    node.outgoing = slow_outgoing
    periods = 30
    node_mod.run_realtime(node, AnsweringBus(clock), should_stop=lambda: node.k >= periods)
    assert node.stats.overruns == periods  # the premise: every period overran
    assert node.stats.received >= periods  # and the commands were still taken


def test_a_counter_gap_is_the_plants_own_loss_in_realtime_but_corrupts_lockstep():
    """Realtime: frames lost in the plant's queue leave a counter gap; that is counted as a
    sequence gap and does not make the run invalid. In lockstep nothing can be lost, so the
    same gap is a frame that is not the ECU's command of the period."""
    contract = load_contract()
    scenario = load_scenario("short-noise", contract)
    tx = contract.transmitter("DriveFrame")
    frames = [tx.pack({"OmegaFrame": 0.0, "TorqueRef": 0.0, "FluxRef": 1.0}) for _ in range(8)]
    for strict in (False, True):
        node = PlantNode(scenario, contract)
        node.accept(frames[0], strict=strict)
        node.accept(frames[7], strict=strict)  # six frames lost: beyond the receiver's window
        if strict:
            assert node.stats.corrupted
        else:
            assert not node.stats.corrupted and node.stats.ignored["sequence_gap"] == 1
