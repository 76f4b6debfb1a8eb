"""A live realtime bench over real SocketCAN, steered from a third process.

``make test-vcan`` runs this inside the QEMU guest (tools/run-with-vcan.sh).
The bench runs in realtime as two processes (the plant node, and the ECU as
its ``drive-ecu run`` child); once the plant's feedback is on vcan0, a third
process, the operator, runs ``drive-emulator setpoint`` and ``drive-emulator
inject`` as a user at the bench would. What is checked is function, not
timing (the guest's Python is an order of magnitude slower than a host's and
does not hold 1 ms): both requests are taken and applied, each from the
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
DURATION_S = 60.0
SPEED_RPM = 900.0
BIAS_RAD_S = 40.0  # far above the feedback's 0.01 rad/s resolution and the drive's ripple


def _scenario(folder: Path) -> Path:
    """short-noise without its fault and requirements, held for DURATION_S."""
    text = (REPO / "emulator" / "scenarios" / "short-noise.toml").read_text(encoding="utf-8")
    text = text[: text.index("[[faults]]")].replace("duration = 3.5", f"duration = {DURATION_S}")
    path = folder / "live.toml"
    path.write_text(text, encoding="utf-8")
    return path


def _operator(*words: str, counters: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "emulator", *words, "--bus", f"socketcan:{CHANNEL}",
                           "--counter-file", str(counters)],
                          capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="module")
def live_run(tmp_path_factory):
    """(bench process, its output folder, the two operator processes)."""
    if not Path(f"/sys/class/net/{CHANNEL}").exists():
        pytest.skip(f"{CHANNEL} does not exist here (run through make test-vcan)")
    from dbc import load_contract

    feedback_id = load_contract().frame_id("EncoderFeedback")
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
        while watch.recv(timeout=1.0) is None:
            assert bench.poll() is None, f"the bench ended before its first feedback: {bench.communicate()}"
            assert time.monotonic() < deadline, "no EncoderFeedback on the bus"
    finally:
        watch.shutdown()
    counters = work / "counters.json"
    # the fault first, while the speed is steady: its step in the feedback is then
    # plain to see against the frame before it
    inject = _operator("inject", "bias", f"offset={BIAS_RAD_S:g}", "--target", "EncoderFeedback.Speed",
                       "--slot", "1", counters=counters)
    setpoint = _operator("setpoint", "--speed-rpm", f"{SPEED_RPM:g}", counters=counters)
    stdout, stderr = bench.communicate(timeout=1800)
    print(stdout)
    print(stderr, file=sys.stderr)
    return bench, out, setpoint, inject


def test_operator_commands_are_sent_and_the_run_completes(live_run):
    bench, out, setpoint, inject = live_run
    assert setpoint.returncode == 0, setpoint.stderr
    assert inject.returncode == 0, inject.stderr
    report = json.loads((out / "report.json").read_text())
    assert report["run"]["status"] == "completed", bench.stderr[-2000:]
    op = report["run"]["operator"]
    assert op["refused"] == {}, op
    assert op["received"] == 2 and op["applied"] == 2, (
        f"{op}: the run ended before both requests arrived (raise DURATION_S?)")


def test_each_request_acts_from_the_period_after_it_was_read(live_run):
    """In bus.log the plant logs the operator frame in the period it read it;
    the next feedback frames are its own periods. The biased speed must be in
    the first or second feedback after the BenchFault frame, and not before."""
    from dbc import load_contract

    _, out, _, _ = live_run
    wc = load_contract()
    fb, fault = wc.frame_id("EncoderFeedback"), wc.frame_id("BenchFault")
    speeds_before, after = [], None
    with can.LogReader(str(out / "bus.log")) as reader:
        for msg in reader:
            if msg.arbitration_id == fault:
                after = []
            elif msg.arbitration_id == fb:
                speed = float(wc.decode(msg)["Speed"])
                (speeds_before if after is None else after).append(speed)
                if after is not None and len(after) == 3:
                    break
    assert after is not None, "no BenchFault frame in bus.log"
    assert len(after) == 3 and len(speeds_before) >= 3
    # the speed moves by far less than the bias from one 1 ms period to the next
    reference = speeds_before[-1]
    jumped = [abs(s - reference) > BIAS_RAD_S / 2 for s in after]
    assert jumped[:2] != [False, False], (reference, after)
    assert jumped[2], (reference, after)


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
    speed_ref = np.asarray(trace["speed_ref"], dtype=float)
    assert math.isclose(speed_ref[-1], SPEED_RPM * math.pi / 30, abs_tol=0.01)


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
