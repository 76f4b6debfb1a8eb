"""drive-emulator setpoint / inject / clear / monitor (docs/live-bench.md).

Bad input: one line on stderr, exit 2, nothing sent. Good input: the frames
go on the bus and a running in-process bench applies them; the bench pauses
in its control hook while the command runs, so the period the request lands
in is known without any timing.
"""

from __future__ import annotations

import io
import json
import threading
import uuid
from contextlib import redirect_stdout
from pathlib import Path

import can
import pytest

from controller.preset import load_preset
from dbc import load_contract
from emulator import cli
from emulator.bench import BusChoice, run_bench
from emulator.control import PlantControl
from emulator.fault_injection import FaultInjector
from emulator.scenario import load_scenario

WC = load_contract()
SCENARIO = Path(__file__).resolve().parents[1] / "bench" / "test_bench_live.py"


def _channel() -> str:
    return f"live-{uuid.uuid4().hex[:8]}"


@pytest.mark.parametrize("argv, words", [
    (["inject", "bogus"], "unknown fault kind 'bogus'"),
    (["inject", "bias", "offset=1e6"], "outside [-655.35, 655.35] rad/s"),
    (["inject", "bias"], "needs offset=VALUE"),
    (["inject", "bias", "offset=x"], "not a number"),
    (["inject", "bias", "sigma=3"], "has no parameter 'sigma'"),
    (["inject", "noise", "sigma=1", "--target", "EncoderFeedback"], "needs a signal"),
    (["inject", "dropout", "--target", "Nowhere.Speed"], "unknown target"),
    (["inject", "bit_flip", "bits=3"], "does not fit the 8-byte BenchFault frame"),
    (["inject", "delay", "periods=5", "--slot", "4"], "runtime fault slots 0..3"),
    (["inject", "delay", "periods=5", "--duration", "-1"], "outside [0, 655.35] s"),
    (["inject", "counter_skip", "step=1"], "must be 2..14"),
    (["setpoint"], "nothing to send"),
    (["setpoint", "--speed-rpm", "1e6"], "outside BenchControl.SpeedRef"),
    (["clear", "--slot", "9"], "runtime fault slots 0..3"),
])
def test_bad_input_is_one_line_and_exit_2_and_nothing_is_sent(argv, words, capsys):
    channel = _channel()
    listener = can.Bus(interface="virtual", channel=channel)
    try:
        rc = cli.main([argv[0], "--bus", f"virtual:{channel}", "--counter-file", "none", *argv[1:]])
        err = capsys.readouterr().err.strip().splitlines()
        assert rc == 2
        assert len(err) == 1 and words in err[0], err
        assert listener.recv(timeout=0.0) is None
    finally:
        listener.shutdown()


def test_a_bus_that_cannot_be_opened_is_exit_2(capsys):
    rc = cli.main(["clear", "--all", "--bus", "socketcan:nosuch9", "--counter-file", "none"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "nosuch9" in err[0]
    rc = cli.main(["monitor", "--bus", "nosuch:x", "--count", "1"])
    assert rc == 2 and len(capsys.readouterr().err.strip().splitlines()) == 1


def test_counters_carry_over_between_calls(tmp_path, capsys):
    channel = _channel()
    listener = can.Bus(interface="virtual", channel=channel)
    store = tmp_path / "counters.json"
    try:
        for _ in range(2):
            assert cli.main(["clear", "--all", "--bus", f"virtual:{channel}",
                             "--counter-file", str(store)]) == 0
        frames = [listener.recv(timeout=1.0) for _ in range(2)]
    finally:
        listener.shutdown()
    # a plant's receiver takes both: the second call did not repeat the first's counter
    probe = load_scenario("short-noise", WC)
    control = PlantControl(probe, WC, FaultInjector.from_scenario(probe, WC))
    for f in frames:
        control.take(f, 0)
    assert control.stats.refused == {} and control.has_pending
    assert json.loads(store.read_text())[f"virtual:{channel}"]["BenchFault"] == 2


def test_inject_and_monitor_against_a_running_in_process_bench(tmp_path):
    import sys

    sys.path.insert(0, str(SCENARIO.parent))
    import test_bench_live as live

    scenario = live._scenario(tmp_path, "cli", duration=0.8)
    channel = _channel()
    reached, sent = threading.Event(), threading.Event()

    def hook(k: int, t: float):
        if k == 400:  # the bench waits here while the command runs
            reached.set()
            assert sent.wait(60.0)
        return None

    result = {}

    def bench():
        result["outcome"] = run_bench(
            scenario, load_preset("default"), out=tmp_path / "run", rerun="off", plots=False,
            contract=WC, bus=BusChoice(f"virtual:{channel}", True, "test"), control=hook,
            stdout=io.StringIO(), err=io.StringIO())

    runner = threading.Thread(target=bench)
    runner.start()
    assert reached.wait(120.0)
    rc = cli.main(["inject", "--bus", f"virtual:{channel}", "bias", "offset=25",
                   "--slot", "1", "--duration", "0.2", "--counter-file", "none"])
    assert rc == 0
    shown = io.StringIO()
    from can.interfaces.virtual import channels

    ends = len(channels[channel])
    monitor = threading.Thread(target=lambda: result.update(monitor=_monitor(channel, shown)))
    monitor.start()
    # the bench goes on once the monitor's bus end is on the channel (no timing)
    for _ in range(6000):
        if len(channels[channel]) > ends:
            break
        threading.Event().wait(0.01)
    sent.set()
    runner.join(300.0)
    monitor.join(60.0)
    report = json.loads(result["outcome"].report_json.read_text())
    assert report["run"]["operator"]["applied"] == 1
    starts = [e for e in report["events"] if e["kind"] == "fault_start"]
    assert [e["t_s"] for e in starts] == [scenario.time_of(401)]
    assert starts[0]["text"] == "slot1: bias on EncoderFeedback.Speed (offset=25)"
    assert [e["t_s"] for e in report["events"] if e["kind"] == "fault_stop"] == \
        [pytest.approx(scenario.time_of(401) + 0.2, abs=1e-12)]
    assert result["monitor"] == 0
    lines = shown.getvalue().splitlines()
    assert len(lines) == 3
    # the last line holds the latest values the monitor decoded
    assert "state RUN" in lines[-1] and "active K" in lines[-1] and "speed -" not in lines[-1]


def _monitor(channel: str, out: io.StringIO) -> int:
    with redirect_stdout(out):
        return cli.main(["monitor", "--bus", f"virtual:{channel}", "--count", "3"])
