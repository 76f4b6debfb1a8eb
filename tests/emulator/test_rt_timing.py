"""Realtime timing: the figures from per-period stamps, the loop's stamps, the OS options."""

from __future__ import annotations

import json
import os
import types

import numpy as np
import pytest

from dbc import load_contract
from dbc import rt_options
from emulator.node import PlantNode
from emulator.rt_timing import TimingRecorder, markdown, per_period, stats, summarise, timing_figure
from emulator.scenario import load_scenario

TS = 1e-3


def _stamps(n: int, *, jitter, response, work, planned0: float = 10.0):
    """Stamps of *n* periods on a fixed grid: start = planned + jitter, sent = start, done = start + work."""
    planned = planned0 + TS * np.arange(n)
    start = planned + jitter
    sent = start.copy()
    received = sent + response
    done = start + work
    return {"planned": planned, "start": start, "sent": sent, "received": received, "done": done}


def test_percentiles_are_the_interpolated_order_statistics():
    """0, 1, ..., 1000 us: p50 = 500, p99 = 990, p99.9 = 999 (rank q*(n-1) falls on an integer)
    and max 1000 us, by counting alone."""
    x = np.arange(1001) * 1e-6
    rng = np.random.default_rng(1)
    s = stats(rng.permutation(x))
    assert s["n"] == 1001
    for key, want in (("p50", 500e-6), ("p99", 990e-6), ("p99_9", 999e-6), ("max", 1000e-6)):
        assert s[key] == pytest.approx(want, abs=1e-12)
    # between order statistics: rank 0.999 * 9 = 8.991 of 0..9 us
    assert stats(np.arange(10) * 1e-6)["p99_9"] == pytest.approx(8.991e-6, abs=1e-15)
    assert stats(np.array([np.nan]))["n"] == 0 and stats(np.array([]))["p50"] is None


def test_counts_by_construction_and_the_verdict_threshold():
    """Of 1000 periods, 10 overrun (work 1.2 Ts), 7 miss their command, 3 take it after the end;
    1 % overruns is still realtime-valid, one more is not."""
    n = 1000
    work = np.full(n, 0.3 * TS)
    work[:10] = 1.2 * TS
    response = np.full(n, 200e-6)
    response[100:107] = np.nan                     # missing
    response[:3] = 1.5 * TS                        # late: taken in the overrun's late reads
    s = summarise(_stamps(n, jitter=np.full(n, 5e-6), response=response, work=work), TS)
    assert (s["periods"], s["overruns"], s["missing_commands"], s["late_commands"]) == (n, 10, 7, 3)
    assert s["realtime_valid"] and s["overrun_fraction"] == pytest.approx(0.01)
    assert s["start_jitter_s"]["max"] == pytest.approx(5e-6)
    assert s["response_s"]["n"] == n - 7
    work[10] = 1.01 * TS
    s = summarise(_stamps(n, jitter=np.zeros(n), response=response, work=work), TS)
    assert s["overruns"] == 11 and not s["realtime_valid"]
    assert "not realtime-valid" in "\n".join(markdown(s))
    json.dumps(s, allow_nan=False)  # the report's block is plain JSON


def test_no_period_is_not_valid_and_lockstep_says_why():
    s = summarise({k: [] for k in ("planned", "start", "sent", "received", "done")}, TS)
    assert s["periods"] == 0 and not s["realtime_valid"]
    assert "lockstep" in markdown(None)[-1]


def test_recorder_keeps_only_complete_periods_and_figure_draws():
    rec = TimingRecorder()
    for name in ("planned", "start", "sent", "received", "done"):
        getattr(rec, name).extend([1.0, 2.0])
    rec.planned.append(3.0)  # a period stopped before its other stamps
    assert len(rec) == 2 and all(len(v) == 2 for v in rec.arrays().values())
    fig = timing_figure(_stamps(50, jitter=np.full(50, 1e-5), response=np.full(50, 3e-4),
                                work=np.zeros(50)), TS)
    assert len(fig.axes) == 2


# --- the stamps of the loop itself, on a fake clock -------------------------

class _Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def monotonic(self) -> float:
        return self.now

    def time(self) -> float:
        return 1.7e9 + self.now


class _EchoBus:
    """An ECU that answers PhaseCurrents *delay* s later; the OS wakes a sleeper *wake* s late.

    A receive with a timeout sleeps to the first of the answer and the timeout
    (plus *wake* when it is the timeout); a zero-timeout poll costs *poll* s.
    """

    def __init__(self, clock, core, node, contract, delay: float, wake: float = 10e-6,
                 poll: float = 1e-6) -> None:
        self.clock, self.core, self.node = clock, core, node
        self.phase = contract.frame_id("PhaseCurrents")
        self.delay, self.wake, self.poll = delay, wake, poll
        self.pending: list[tuple[float, object]] = []

    def send(self, msg, timeout=None) -> None:
        if msg.arbitration_id == self.phase:
            due = self.clock.now + self.delay
            self.pending += [(due, f) for f in self.core.step(self.node.t, [msg]).frames]

    def recv(self, timeout=None):
        c = self.clock
        if self.pending and self.pending[0][0] <= c.now + (timeout or 0.0):
            due, f = self.pending.pop(0)
            c.now = max(c.now, due)
            return f
        c.now += (timeout + self.wake) if timeout else self.poll
        return None


@pytest.mark.parametrize("busy_wait_us", [0.0, 50.0])
def test_loop_stamps_give_the_response_and_jitter_of_the_fake_ecu(monkeypatch, busy_wait_us):
    """An ECU answering 300 us after PhaseCurrents: every response is 300 us, no command is
    missing, no period overruns. Sleeping, each period starts 10 us late (the fake OS's wake-up);
    with a 50 us busy wait polled every 1 us it starts at most 1 us late."""
    from controller.core import EcuCore
    from controller.preset import load_preset
    from emulator import node as node_mod

    clock = _Clock()
    monkeypatch.setattr(node_mod, "time", types.SimpleNamespace(monotonic=clock.monotonic,
                                                                 time=clock.time))
    contract = load_contract()
    scenario = load_scenario("short-noise", contract)
    node = PlantNode(scenario, contract)
    core = EcuCore(load_preset("default"), contract, scenario.control_period)
    rec = TimingRecorder()
    periods = 40
    node_mod.run_realtime(node, _EchoBus(clock, core, node, contract, 300e-6), timing=rec,
                          rt=rt_options.RtOptions(busy_wait_us=busy_wait_us),
                          should_stop=lambda: node.k >= periods)
    s = summarise(rec.arrays(), scenario.control_period)
    assert s["periods"] == periods and s["overruns"] == node.stats.overruns == 0
    assert s["missing_commands"] == node.stats.late == 0
    assert s["response_s"]["max"] == pytest.approx(300e-6, abs=1e-9)
    assert s["response_s"]["p50"] == pytest.approx(300e-6, abs=1e-9)
    jitter = per_period(rec.arrays(), scenario.control_period)["jitter"][1:]
    if busy_wait_us:
        assert jitter.max() <= 1e-6 + 1e-9
    else:
        assert np.allclose(jitter, 10e-6, atol=1e-9)


def test_loop_overruns_in_the_stamps_equal_the_nodes_count(monkeypatch):
    """Work of 1.5 Ts every period: the stamps' overruns are the node's, every period."""
    from emulator import node as node_mod

    clock = _Clock()
    monkeypatch.setattr(node_mod, "time", types.SimpleNamespace(monotonic=clock.monotonic,
                                                                 time=clock.time))
    contract = load_contract()
    scenario = load_scenario("short-noise", contract)
    node = PlantNode(scenario, contract)
    outgoing = node.outgoing

    def slow():
        clock.now += 1.5 * scenario.control_period
        return outgoing()

    node.outgoing = slow

    class Silent:
        def send(self, msg, timeout=None):
            pass

        def recv(self, timeout=None):
            clock.now += timeout or 0.0
            return None

    rec = TimingRecorder()
    node_mod.run_realtime(node, Silent(), timing=rec, should_stop=lambda: node.k >= 20)
    s = summarise(rec.arrays(), scenario.control_period)
    assert s["overruns"] == node.stats.overruns == 20 and not s["realtime_valid"]
    assert s["missing_commands"] == node.stats.late == 20


# --- the OS options ---------------------------------------------------------

@pytest.mark.parametrize("mode", ["realtime", "lockstep"])
@pytest.mark.parametrize("value", [-5.0, float("nan"), float("inf")])
def test_a_negative_or_nan_busy_wait_is_refused_in_both_modes(value, mode):
    # NaN never compares > 0, so a check behind "any option given?" let it through
    # and the realtime loop ran unpaced
    with pytest.raises(rt_options.RtSetupError, match="--busy-wait-us"):
        rt_options.check(rt_options.RtOptions(busy_wait_us=value), mode)


def test_no_such_cpu_is_refused_in_one_line():
    with pytest.raises(rt_options.RtSetupError, match=r"--cpu 4096: no such CPU") as exc:
        rt_options.check(rt_options.RtOptions(cpu=4096))
    assert "\n" not in str(exc.value)


def test_fifo_without_the_capability_is_refused_in_one_line(monkeypatch):
    def refuse(*a):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    with pytest.raises(rt_options.RtSetupError, match="CAP_SYS_NICE") as exc:
        rt_options.check(rt_options.RtOptions(rt_priority=50))
    assert "\n" not in str(exc.value)
    with pytest.raises(rt_options.RtSetupError, match="priorities are 1..99"):
        rt_options.check(rt_options.RtOptions(rt_priority=500))


def test_options_are_for_realtime_only_and_applied_ones_are_undone():
    with pytest.raises(rt_options.RtSetupError, match="--mode realtime"):
        rt_options.check(rt_options.RtOptions(gc_freeze=True), mode="lockstep")
    import gc

    cpu = min(os.sched_getaffinity(0))
    before = os.sched_getaffinity(0)
    with rt_options.applied(rt_options.RtOptions(cpu=cpu, gc_freeze=True)):
        assert os.sched_getaffinity(0) == {cpu} and not gc.isenabled()
    assert os.sched_getaffinity(0) == before and gc.isenabled()


@pytest.mark.parametrize("argv, match", [
    (["--cpu", "4096"], "no such CPU"),
    (["--mode", "lockstep", "--gc-freeze"], "--mode realtime"),
])
def test_commands_exit_2_on_a_refused_option(argv, match, capsys):
    """drive-emulator bench and run refuse before anything runs: exit 2, one line."""
    from emulator.cli import main

    for head in (["bench", "--scenario", "short-noise", "--mode", "realtime", "--rerun", "off"],
                 ["run", "--scenario", "short-noise", "--bus", "virtual:rt-refuse",
                  "--mode", "realtime"]):
        assert main(head + argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and match in err[0], err


def test_the_ecu_side_refuses_in_one_line(capsys):
    """drive-ecu run --cpu 4096 and the bench's --ecu-cpu 4096: exit 2, the option named."""
    from controller.cli import main as ecu_main
    from emulator.cli import main

    assert ecu_main(["run", "--bus", "virtual:rt-ecu-refuse", "--mode", "realtime",
                     "--cpu", "4096"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--cpu 4096: no such CPU" in err[0], err
    assert main(["bench", "--scenario", "short-noise", "--mode", "realtime", "--rerun", "off",
                 "--ecu-cpu", "4096"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--ecu-cpu 4096: no such CPU" in err[0], err


def test_a_realtime_bench_writes_the_timing_block_png_and_section(tmp_path, monkeypatch):
    """The bench in realtime, its ECU "child" a thread on a virtual bus (this host has no vcan):
    report.json's timing.realtime is the summary of the loop's own stamps (its overruns and
    missing commands are the node's counts), report.md has the section, timing.png exists.
    Nothing is timed: the figures' sizes depend on the machine, their consistency does not."""
    import threading

    import dbc.busspec
    from controller import node as ecu_node
    from controller.core import EcuCore
    from controller.preset import load_preset
    from emulator import bench

    contract = load_contract()
    scenario = load_scenario("short-noise", contract)
    channel = f"rt-bench-{os.getpid()}"
    ecu_bus = bench.LockstepVirtualBus(channel=channel)
    monkeypatch.setattr(dbc.busspec, "open_bus", lambda spec: bench.LockstepVirtualBus(channel=channel))

    class ThreadEcu:
        """What the bench uses of a Popen: poll, returncode, send_signal, wait."""

        def __init__(self, cmd) -> None:
            assert "--gc-freeze" in cmd  # the ECU options reach the child's command line
            core = EcuCore(load_preset("default"), contract, scenario.control_period)
            self.stop = ecu_node._Stop()
            self.returncode = None

            def body():
                ecu_bus.send(core.hello(scenario.time_of(0)))
                ecu_node.run_realtime(core, ecu_bus, scenario.time_of(0),
                                      scenario.control_period, self.stop, [], None)

            self.thread = threading.Thread(target=body)
            self.thread.start()

        def poll(self):
            return self.returncode

        def send_signal(self, sig):
            self.stop.flag = True

        def wait(self, timeout=None):
            self.thread.join(timeout)
            self.returncode = 0
            return 0

    monkeypatch.setattr(bench.subprocess, "Popen", ThreadEcu)
    try:
        out = bench.run_bench(scenario, load_preset("default"), out=tmp_path, mode="realtime",
                              bus=bench.BusChoice("socketcan:fake", False, "test"),
                              rerun="off", contract=contract, startup_timeout=10.0,
                              rt=rt_options.RtOptions(gc_freeze=True),
                              ecu_rt=rt_options.RtOptions(gc_freeze=True))
    finally:
        ecu_bus.shutdown()
    report = json.loads(out.report_json.read_text())
    block = report["timing"]["realtime"]
    cmds = report["run"]["emulator_commands"]
    assert block["periods"] == report["run"]["periods"] > 0
    assert block["overruns"] == cmds["overruns"] and block["missing_commands"] == cmds["late"]
    assert block["options"]["gc_freeze"] is True and report["timing"]["realtime_reason"] is None
    j = block["start_jitter_s"]
    assert 0.0 <= j["p50"] <= j["p99"] <= j["p99_9"] <= j["max"]
    assert (tmp_path / "timing.png").stat().st_size > 0
    assert "## Realtime timing" in (tmp_path / "report.md").read_text()
