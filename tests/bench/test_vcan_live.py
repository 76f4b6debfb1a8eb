"""A live realtime bench over real SocketCAN, steered from a third process.

``make test-vcan`` runs this inside the QEMU guest (tools/run-with-vcan.sh).
The bench runs in realtime as two processes (the plant node, and the ECU as
its ``drive-ecu run`` child); once the plant's feedback is on vcan0, a third
process, the operator, runs ``drive-emulator setpoint`` and ``drive-emulator
inject`` as a user at the bench would. What is checked is function, not
timing (the guest's Python is an order of magnitude slower than a host's;
the run uses a 10 ms control period, which it can follow): both requests are taken and applied, each from the
period after the one the plant read it in (so within two periods of its
arrival, counted in the plant's own feedback frames in ``bus.log``), their
effect is in the trace and the events, and the realtime timing figures are in
the report with their histogram.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import can
import numpy as np
import pyarrow.parquet as pq
import pytest

pytestmark = pytest.mark.vcan

CHANNEL = os.environ.get("VCAN_CHANNEL", "vcan0")
STARTUP_TIMEOUT_S = os.environ.get("VCAN_STARTUP_TIMEOUT", "900")
REPO = Path(__file__).resolve().parents[2]
#: scenario seconds: long enough for two operator commands to start (each a
#: new Python process, several seconds in the guest) while the run goes on
DURATION_S = 150.0
#: the guest does not hold the drive's 1 ms with both processes (every period
#: overruns, the run takes 17 times its length and the ECU's watchdog trips);
#: 10 ms, the longest period the scenario ranges allow, it holds or nearly
#: (benchmarks/bench_rt_period.py measures it, docs/live-bench.md)
CONTROL_PERIOD_S = 0.01
SPEED_RPM = 900.0
#: the runtime fault: EncoderFeedback.Speed stuck at this value (rad/s), a value
#: the drive's speed never has, plain to see in every frame while it acts
STUCK_RAD_S = 12.34


def _scenario(folder: Path) -> Path:
    """short-noise without its load, fault and requirements, DURATION_S long at CONTROL_PERIOD_S."""
    text = (REPO / "emulator" / "scenarios" / "short-noise.toml").read_text(encoding="utf-8")
    # no load step: when the guest's ECU falls back to its safe state (its
    # watchdog trips on late feedback, docs/live-bench.md) the motor coasts
    # instead of being driven backwards into the Speed signal's DBC limit,
    # where the fault's bias could not show
    text = (text[: text.index("[[load]]")].replace("duration = 3.5", f"duration = {DURATION_S}")
            .replace("control_period = 1e-3", f"control_period = {CONTROL_PERIOD_S}"))
    path = folder / "live.toml"
    path.write_text(text, encoding="utf-8")
    return path


def _operator(*words: str, counters: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "emulator", *words, "--bus", f"socketcan:{CHANNEL}",
                           "--counter-file", str(counters)],
                          capture_output=True, text=True, timeout=600)


#: how often a command is sent before its effect must have shown on the bus,
#: and how long to look for it after each (s)
ATTEMPTS, EFFECT_WAIT_S = 4, 20.0


def _steer(words: list[str], frame_id: int, shows, counters: Path, bench) -> int:
    """Run an operator command until its effect shows on the bus; the number of sends.

    A plant that falls behind its period (the guest's does, the more so on a
    busy machine) can lose a frame in its own socket queue before it reads
    it, a request too: then nothing of it is in bus.log and the operator, who
    watches the bench, sends it again (a new alive counter; a lost frame does
    not block the next, docs/live-bench.md). A request that arrives and is not
    applied is still a failure: the effect never shows. The watch reads all
    the while the command runs, so that its own queue never overflows.
    """
    watch = can.Bus(interface="socketcan", channel=CHANNEL,
                    can_filters=[{"can_id": frame_id, "can_mask": 0x7FF}])
    try:
        for attempt in range(1, ATTEMPTS + 1):
            proc = subprocess.Popen([sys.executable, "-m", "emulator", *words, "--bus",
                                     f"socketcan:{CHANNEL}", "--counter-file", str(counters)],
                                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            deadline = None
            while True:
                msg = watch.recv(timeout=0.5)
                if deadline is None and proc.poll() is not None:
                    assert proc.returncode == 0, proc.communicate()
                    deadline = time.monotonic() + EFFECT_WAIT_S
                # a socket gets every frame until its filter is set: look at its own id only
                if (msg is not None and msg.arbitration_id == frame_id and shows(msg)
                        and deadline is not None):
                    return attempt
                if deadline is not None and time.monotonic() > deadline:
                    break
            assert bench.poll() is None, f"the run ended before {words[0]} took effect"
    finally:
        watch.shutdown()
    raise AssertionError(f"{' '.join(words)}: no effect on the bus after {ATTEMPTS} sends")


@pytest.fixture(scope="module")
def live_run(tmp_path_factory):
    """(bench process, its output folder, the sends the inject and the setpoint took)."""
    if not Path(f"/sys/class/net/{CHANNEL}").exists():
        pytest.skip(f"{CHANNEL} does not exist here (run through make test-vcan)")
    from dbc import load_contract

    wc = load_contract()
    feedback_id, setpoint_id = wc.frame_id("EncoderFeedback"), wc.frame_id("BenchSetpoint")
    work = tmp_path_factory.mktemp("vcan-live")
    out = work / "run"
    watch = can.Bus(interface="socketcan", channel=CHANNEL,
                    can_filters=[{"can_id": feedback_id, "can_mask": 0x7FF}])
    bench = subprocess.Popen(
        [sys.executable, "-m", "emulator", "bench", "--scenario", str(_scenario(work)),
         "--bus", f"socketcan:{CHANNEL}", "--mode", "realtime", "--rerun", "off", "--out", str(out),
         "--startup-timeout", STARTUP_TIMEOUT_S, "--quiet"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + float(STARTUP_TIMEOUT_S) + 60
        while (first := watch.recv(timeout=1.0)) is None:
            assert bench.poll() is None, f"the bench ended before its first feedback: {bench.communicate()}"
            assert time.monotonic() < deadline, "no EncoderFeedback on the bus"
    finally:
        watch.shutdown()
    counters = work / "counters.json"
    try:
        inject, setpoint, stdout, stderr = _steered(bench, wc, feedback_id, setpoint_id, counters)
    finally:
        if bench.poll() is None:  # a failed step must not leave the bench on the bus for the next test
            bench.kill()
            bench.communicate()
    print(stdout)
    print(stderr, file=sys.stderr)
    return bench, out, setpoint, inject


def _steered(bench, wc, feedback_id: int, setpoint_id: int, counters: Path):
    """The inject, then the setpoint, then the run to its end; (sends, sends, stdout, stderr)."""
    inject = _steer(["inject", "stuck", f"value={STUCK_RAD_S:g}", "--target", "EncoderFeedback.Speed",
                     "--slot", "1"], feedback_id,
                    lambda m: abs(float(wc.decode(m)["Speed"]) - STUCK_RAD_S) < 0.005,
                    counters, bench)
    setpoint = _steer(["setpoint", "--speed-rpm", f"{SPEED_RPM:g}"], setpoint_id,
                      lambda m: abs(float(wc.decode(m)["SpeedRef"]) - SPEED_RPM * math.pi / 30) < 0.02,
                      counters, bench)
    stdout, stderr = bench.communicate(timeout=3600)
    return inject, setpoint, stdout, stderr


def test_operator_commands_are_taken_and_applied_and_the_run_completes(live_run):
    bench, out, setpoint, inject = live_run
    print(f"sends: inject {inject}, setpoint {setpoint}")
    report = json.loads((out / "report.json").read_text())
    assert report["run"]["status"] == "completed", report["run"]
    op = report["run"]["operator"]
    # every request the plant read was applied; at most the resent ones were lost
    assert op["refused"] == {}, op
    assert 2 <= op["received"] <= inject + setpoint and op["applied"] == op["received"], op


def test_each_request_acts_from_the_period_after_it_was_read(live_run):
    """In bus.log the plant logs the operator frame in the period it read it;
    the next feedback frames are its own periods. The stuck speed must be in
    the first or second feedback after the BenchFault frame, not before it,
    and stay."""
    from dbc import load_contract

    _, out, _, _ = live_run
    wc = load_contract()
    fb, fault = wc.frame_id("EncoderFeedback"), wc.frame_id("BenchFault")
    speeds_before, after = [], None
    with can.LogReader(str(out / "bus.log")) as reader:
        for msg in reader:
            if msg.arbitration_id == fault and after is None:
                after = []
            elif msg.arbitration_id == fb:
                speed = float(wc.decode(msg)["Speed"])
                (speeds_before if after is None else after).append(speed)
                if after is not None and len(after) == 3:
                    break
    assert after is not None, "no BenchFault frame in bus.log"
    assert len(after) == 3 and len(speeds_before) >= 3
    stuck = [abs(s - STUCK_RAD_S) < 0.005 for s in after]
    # (the last frames before it: the run-up from standstill passes every speed)
    assert not any(abs(s - STUCK_RAD_S) < 0.005 for s in speeds_before[-5:]), speeds_before[-5:]
    assert stuck[:2] != [False, False], after
    assert stuck[2], after


def test_effects_are_in_trace_and_events(live_run):
    _, out, _, _ = live_run
    report = json.loads((out / "report.json").read_text())
    kinds = [e["kind"] for e in report["events"]]
    assert "fault_start" in kinds
    speed_events = [e for e in report["events"] if e["kind"] == "speed_ref" and e["t_s"] > 0]
    assert speed_events, report["events"]
    trace = pq.read_table(out / "trace.parquet").to_pydict()
    faults = np.asarray(trace["runtime_faults"])
    assert np.all(faults[faults != 0] == 1 << 1)  # slot 1's bit
    first = int(np.argmax(faults != 0))
    assert faults[first] and np.all(faults[first:] != 0)  # until cleared: to the end
    # the plant's set-point frames carry the operator's speed from then on (the
    # ECU's own speed_ref column depends on its state: the stuck speed may have
    # put it into its safe state first)
    from dbc import load_contract

    wc = load_contract()
    refs = []
    with can.LogReader(str(out / "bus.log")) as reader:
        for msg in reader:
            if msg.arbitration_id == wc.frame_id("BenchSetpoint"):
                refs.append(float(wc.decode(msg)["SpeedRef"]))
    assert math.isclose(refs[-1], SPEED_RPM * math.pi / 30, abs_tol=0.01), refs[-3:]


def test_realtime_timing_figures_are_in_the_report(live_run):
    _, out, _, _ = live_run
    report = json.loads((out / "report.json").read_text())
    rt = report["timing"]["realtime"]
    assert rt is not None, report["timing"]
    assert 0 < rt["periods"] <= report["run"]["periods"]
    for key in ("start_jitter_s", "response_s"):
        stats = rt[key]
        assert stats["p50"] <= stats["p99"] <= stats["max"], stats
        assert 0 <= stats["p50"] < 10.0, stats  # plausible: neither negative nor seconds
    assert rt["overruns"] <= rt["periods"] and isinstance(rt["realtime_valid"], bool)
    assert (out / "timing.png").stat().st_size > 10_000
    assert "## Realtime timing" in (out / "report.md").read_text()
