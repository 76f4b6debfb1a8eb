"""The bench as two processes over real SocketCAN (vcan0), in lockstep and in realtime.

``make test-vcan`` runs this inside a QEMU guest with vcan0 when the host
kernel has none (tools/run-with-vcan.sh). The bench runs the plant node in its
own process and starts the ECU as a ``drive-ecu run`` child; the test checks
that both exit 0, that the candump log holds every message type with valid
E2E and counters, that the alarm and the switch to K2 show in EcuStatus, and
that both processes logged into the one Rerun recording; and, once in
realtime, that the run completes on the wall clock with the ECU answering.
Python in the guest is several times slower and a frame round trip takes
milliseconds: nothing here is timed. The ECU child's start-up wait is long
(STARTUP_TIMEOUT_S) so that a slow or busy machine cannot fail a run; a
broken start-up still fails it, with the bench's own message.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import can
import pytest

pytestmark = pytest.mark.vcan

CHANNEL = os.environ.get("VCAN_CHANNEL", "vcan0")
#: The ECU child took 83 s to build its core in the guest before it stopped
#: importing scipy and about a tenth of that after; two guests on two cores
#: and a slower CPU stay far inside this.
STARTUP_TIMEOUT_S = os.environ.get("VCAN_STARTUP_TIMEOUT", "900")


def _bench_over_vcan(tmp_path_factory, name: str, *options: str):
    """``drive-emulator bench`` on short-noise over vcan0 as two processes; (process, output folder)."""
    if not Path(f"/sys/class/net/{CHANNEL}").exists():
        pytest.skip(f"{CHANNEL} does not exist here (run through make test-vcan)")
    out = tmp_path_factory.mktemp(name)
    proc = subprocess.run(
        [sys.executable, "-m", "emulator", "bench", "--scenario", "short-noise",
         "--bus", f"socketcan:{CHANNEL}", "--out", str(out), "--startup-timeout", STARTUP_TIMEOUT_S,
         *options, "--quiet"],
        capture_output=True, text=True, timeout=1800,
    )
    print(proc.stdout)
    print(proc.stderr, file=sys.stderr)
    return proc, out


#: Seconds the lockstep plant waits for one answer of the ECU. The check is of
#: function, not timing: in a clean-clone run beside two CPU-bound processes
#: (two guests on 2 cores) one answer took more than 30 s, and the run ended
#: incomplete at period 1000. A dead ECU still fails the test, later.
LOCKSTEP_ANSWER_TIMEOUT_S = "120"


@pytest.fixture(scope="module")
def vcan_run(tmp_path_factory):
    return _bench_over_vcan(tmp_path_factory, "vcan-bench", "--rerun", "save",
                            "--timeout", LOCKSTEP_ANSWER_TIMEOUT_S)


def test_both_processes_exit_zero(vcan_run):
    proc, out = vcan_run
    assert proc.returncode == 0, proc.stderr[-2000:]
    report = json.loads((out / "report.json").read_text())
    assert report["run"]["status"] == "completed"
    assert "ECU process exited with status 0" in proc.stderr


def test_log_has_every_message_with_valid_e2e(vcan_run):
    from dbc import load_contract

    _, out = vcan_run
    wc = load_contract()
    rx = wc.receiver(max_delta_counter=1)
    seen: dict[str, int] = {}
    bad = []
    with can.LogReader(str(out / "bus.log")) as reader:
        for msg in reader:
            res = rx.check(msg)
            seen[res.name] = seen.get(res.name, 0) + 1
            if res.status.name != "OK":
                bad.append((msg.timestamp, res.name, res.status.name))
    # every cyclic message; the operator's BenchControl/BenchFault are sent
    # only when someone steers the bench (drive-emulator setpoint/inject)
    expected = {n for n in wc.message_names if "OPERATOR" not in wc.message(n).senders}
    assert {"BenchControl", "BenchFault"} <= set(wc.message_names) - expected
    assert expected <= set(seen), f"missing: {expected - set(seen)}"
    # the first frame of each message initialises the check state (OK); after
    # that every counter must follow: no repeat, no jump, no CRC error
    assert bad == [], bad[:10]


def test_alarm_and_switch_in_ecu_status(vcan_run):
    from dbc import load_contract

    _, out = vcan_run
    wc = load_contract()
    status_id = wc.frame_id("EcuStatus")
    alarm = switch = None
    with can.LogReader(str(out / "bus.log")) as reader:
        for msg in reader:
            if msg.arbitration_id != status_id:
                continue
            v = wc.decode(msg)
            if alarm is None and v["Alarm"] == 1:
                alarm = msg.timestamp
            if switch is None and v["ActiveController"] == 2:
                switch = msg.timestamp
    assert alarm is not None, "no alarm in EcuStatus"
    assert switch is not None, "no switch to K2 in EcuStatus"
    assert switch > alarm


def test_both_nodes_in_one_rerun_recording(vcan_run):
    from emulator.rerun_log import read_recording

    _, out = vcan_run
    rec = read_recording(str(out / "run.rrd"))
    texts = " ".join(text for _, _, text in rec.events)
    # the plant node logged the scenario, the ECU process its own decisions
    assert "[emulator]" in texts and "[ecu]" in texts
    assert "speed/true" in rec.scalars and "residual/level" in rec.scalars
    assert not (out / "run-ecu.rrd").exists()  # merged into run.rrd


@pytest.fixture(scope="module")
def vcan_realtime_run(tmp_path_factory):
    return _bench_over_vcan(tmp_path_factory, "vcan-realtime", "--mode", "realtime", "--rerun", "off")


def test_realtime_two_processes_run_on_the_wall_clock(vcan_realtime_run):
    """Realtime over SocketCAN: the plant waits for the ECU process, then paces itself.

    The guest is far too slow to hold 1 ms: what is checked is function, not
    timing. The run completes, the ECU's commands start a round trip after the
    first feedback (the plant waited for its start-up frame), the ECU leaves
    INIT (it read its feedback although every one of its steps was late),
    late commands are counted, and the log is on the wall clock. The
    scenario's requirements hold only where the period is held: exit 1 is
    accepted when they, and nothing else, failed (a fast host with native
    vcan passes them, exit 0)."""
    from dbc import load_contract

    proc, out = vcan_realtime_run
    report = json.loads((out / "report.json").read_text())
    assert report["run"]["status"] == "completed", proc.stderr[-2000:]
    if proc.returncode != 0:
        verdicts = json.loads((out / "verdicts.json").read_text())
        assert proc.returncode == 1 and not verdicts["passed"], proc.stderr[-2000:]
    assert "ECU process exited with status 0" in proc.stderr
    cmd = report["run"]["emulator_commands"]
    assert cmd["received"] > 0
    assert 0 <= cmd["late"] <= report["run"]["periods"]
    wc = load_contract()
    feedback_id, command_id = wc.frame_id("EncoderFeedback"), wc.frame_id("DriveCommand")
    status_id = wc.frame_id("EcuStatus")
    first = {}
    with can.LogReader(str(out / "bus.log")) as reader:
        for msg in reader:
            first.setdefault(msg.arbitration_id, msg.timestamp)
    assert first[feedback_id] > 1e9  # wall-clock seconds, not scenario time plus the lockstep epoch
    states = set()
    with can.LogReader(str(out / "bus.log")) as reader:
        for msg in reader:
            if msg.arbitration_id == status_id:
                states.add(int(wc.decode(msg)["State"]))
    assert states - {0}, "the ECU never left INIT: it never took its feedback"
    # the plant started its clock on the ECU's start-up frame (its first
    # EcuStatus), so its first feedback comes after it; without the wait the
    # feedback would lead it by the ECU's start-up time (seconds)
    assert first[status_id] <= first[feedback_id]
    # and the ECU answers the first feedback (a round trip is ~3 ms in the
    # guest; the bound only says "not after seconds of start-up")
    assert first[command_id] - first[feedback_id] < 10.0
