"""The two-process bench over real SocketCAN under attack and with a node killed.

``make test-vcan`` runs these in the QEMU guest (or on a host with vcan). Each
test runs ``drive-emulator bench`` over vcan0 on a short scenario
(tests/data/scenarios/vcan-attacks.toml: run-up and rated load, no fault,
requirements that the drive stays out of the safe state and raises no
alarm), with the ECU as its ``drive-ecu run`` child, and checks the documented outcome
(README, "Exit codes"; docs/safety.md):

- ``cangen`` traffic on identifiers the drive does not use: ignored and
  counted by both nodes, the run completes and passes (exit 0);
- ``cangen`` frames on the drive's own identifiers (DriveFrame, which the
  ECU sends, and EncoderFeedback, which the plant sends): the run is marked
  invalid (exit 3), never completed;
- the ECU child killed mid-run: the report is kept, incomplete, exit 4;
- the plant (the bench process) killed mid-run: the orphaned ECU steps into
  its safe state on its own, sends Enable 0, writes its trace and exits.

Nothing here is timed: the guest runs Python several times slower than a
host, so the waits are generous hang guards, and "mid-run" means "after the
ECU's commands have been seen on the bus". The foreign traffic is sparse
(100 and 2 x 20 frames/s) because in an emulated guest each received frame
costs both Python nodes about a millisecond: a cangen at full rate turns a
two-minute run into most of an hour there without testing anything more
(the flood bound is tested on the host: tests/bench/test_wire_attacks.py).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest

pytestmark = pytest.mark.vcan

CHANNEL = os.environ.get("VCAN_CHANNEL", "vcan0")
STARTUP_TIMEOUT_S = os.environ.get("VCAN_STARTUP_TIMEOUT", "900")
#: hang guard for one bench run in the guest (a run takes 1-5 minutes there,
#: up to 20 on a busy machine)
RUN_TIMEOUT_S = 2400
SCENARIO = Path(__file__).resolve().parents[1] / "data" / "scenarios" / "vcan-attacks.toml"
#: DriveCommand frames seen before a node is killed: well into the run of 1300
#: periods (0.3 s of pre-magnetisation, then 1 s)
KILL_AFTER_COMMANDS = 300


def _need_vcan() -> None:
    if not Path(f"/sys/class/net/{CHANNEL}").exists():
        pytest.skip(f"{CHANNEL} does not exist here (run through make test-vcan)")


def _cangen(*args: str) -> subprocess.Popen:
    if shutil.which("cangen") is None:
        pytest.skip("cangen (can-utils) is not installed; tools/run-with-vcan.sh installs it "
                    "with apt-get where it can")
    return subprocess.Popen(["cangen", CHANNEL, *args], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)


def _bench(out: Path, *options: str) -> subprocess.Popen:
    """The bench over vcan0; ``--timeout 30`` (the ECU's answer) unless *options* say otherwise."""
    if "--timeout" not in options:
        options = ("--timeout", "30", *options)
    return subprocess.Popen(
        [sys.executable, "-m", "emulator", "bench", "--scenario", str(SCENARIO),
         "--bus", f"socketcan:{CHANNEL}", "--out", str(out), "--rerun", "off",
         "--startup-timeout", STARTUP_TIMEOUT_S, "--quiet", *options],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _finish(proc: subprocess.Popen, timeout: float = RUN_TIMEOUT_S) -> tuple[int, str]:
    try:
        _, stderr = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, stderr = proc.communicate()
        pytest.fail(f"the bench did not end within {timeout} s:\n{stderr[-3000:]}")
    print(stderr, file=sys.stderr)
    return proc.returncode, stderr


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _ecu_child(bench_pid: int, timeout: float = 600.0) -> int:
    """The pid of the bench's ``drive-ecu run`` child (python -m controller run)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for entry in Path("/proc").iterdir():
            if not entry.name.isdigit():
                continue
            try:
                stat = (entry / "stat").read_text()
                cmdline = (entry / "cmdline").read_bytes().split(b"\0")
            except OSError:
                continue
            ppid = int(stat.rsplit(")", 1)[1].split()[1])
            if ppid == bench_pid and b"controller" in cmdline and b"run" in cmdline:
                return int(entry.name)
        time.sleep(0.5)
    pytest.fail("the bench started no drive-ecu child")


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"  # a zombie has exited (the guest's init may not reap it at once)


def _wait_for_commands(bench: subprocess.Popen, n: int, timeout: float = 1200.0) -> list:
    """Listen on vcan0 until *n* DriveCommand frames have passed; the decoded commands."""
    from dbc import load_contract

    wc = load_contract()
    command_id = wc.frame_id("DriveCommand")
    seen = []
    deadline = time.monotonic() + timeout
    with can.Bus(interface="socketcan", channel=CHANNEL) as bus:
        while len(seen) < n:
            if bench.poll() is not None:
                pytest.fail(f"the bench ended (status {bench.returncode}) before {n} commands:\n"
                            f"{bench.stderr.read()[-3000:]}")
            if time.monotonic() > deadline:
                pytest.fail(f"only {len(seen)} DriveCommand frames within {timeout} s")
            msg = bus.recv(timeout=1.0)
            if msg is not None and msg.arbitration_id == command_id:
                seen.append(wc.decode(msg))
    return seen


def _report(out: Path) -> dict:
    return json.loads((out / "report.json").read_text())


def test_cangen_traffic_on_other_identifiers_is_ignored_and_counted(tmp_path):
    """Random DLC and data on 0x555 (no drive message), a frame every 10 ms."""
    _need_vcan()
    gen = _cangen("-I", "555", "-L", "r", "-D", "r", "-g", "10")
    try:
        rc, stderr = _finish(_bench(tmp_path))
    finally:
        _stop(gen)
    report = _report(tmp_path)
    run = report["run"]
    assert rc == 0, stderr[-3000:]
    assert run["status"] == "completed"
    cmd = run["emulator_commands"]
    assert cmd["ignored"].get("unknown_id", 0) > 0, cmd
    assert not cmd["corrupted"], cmd
    # the ECU child's own count reaches the report (it once said "E2E errors 0")
    assert report["e2e_errors"]["by_class"]["unknown_id"] > 0, report["e2e_errors"]


def test_cangen_frames_on_the_drive_identifiers_mark_the_run_invalid(tmp_path):
    """Random 8-byte payloads on DriveFrame (0x091, the ECU's) and EncoderFeedback (0x100, the
    plant's): the plant refuses them and marks the run, the ECU drops what fails E2E."""
    _need_vcan()
    gens = [_cangen("-I", "091", "-L", "8", "-D", "r", "-g", "50"),
            _cangen("-I", "100", "-L", "8", "-D", "r", "-g", "50")]
    try:
        rc, stderr = _finish(_bench(tmp_path))
    finally:
        for gen in gens:
            _stop(gen)
    run = _report(tmp_path)["run"]
    assert rc == 3, stderr[-3000:]
    assert run["status"] == "invalid"
    cmd = run["emulator_commands"]
    assert cmd["corrupted"]
    assert cmd["foreign_own_id"] > 0                      # EncoderFeedback from someone else
    assert sum(cmd["rejected"].values()) + cmd["out_of_period"] > 0  # DriveFrame payloads
    by_class = _report(tmp_path)["e2e_errors"]["by_class"]
    assert by_class["wrong_crc"] > 0, by_class  # the random EncoderFeedback payloads


def test_ecu_killed_mid_run_keeps_an_incomplete_report_with_exit_4(tmp_path):
    _need_vcan()
    bench = _bench(tmp_path)
    try:
        ecu = _ecu_child(bench.pid)
        _wait_for_commands(bench, KILL_AFTER_COMMANDS)
        os.kill(ecu, signal.SIGKILL)
        rc, stderr = _finish(bench)
    finally:
        _stop(bench)
    run = _report(tmp_path)["run"]
    assert rc == 4, stderr[-3000:]
    assert run["status"] == "incomplete"
    assert "ECU" in run["error"] and "-9" in run["error"], run["error"]
    assert run["periods"] >= KILL_AFTER_COMMANDS - 1
    with can.LogReader(str(tmp_path / "bus.log")) as reader:  # the log stays readable
        assert sum(1 for _ in reader) > KILL_AFTER_COMMANDS
    assert (tmp_path / "report.md").exists()


def test_plant_killed_mid_run_puts_the_ecu_in_its_safe_state(tmp_path):
    """SIGKILL to the bench (the plant): no more SimSync. The orphaned ECU child must notice
    the silence (--plant-silence: 30 s with --timeout 10), step into SAFE_STATE, send Enable 0
    and exit, leaving its trace."""
    import pyarrow.parquet as pq

    from controller.safety import EcuState
    from dbc import load_contract

    _need_vcan()
    wc = load_contract()
    command_id = wc.frame_id("DriveCommand")
    bench = _bench(tmp_path, "--timeout", "10")
    try:
        ecu = _ecu_child(bench.pid)
        before = _wait_for_commands(bench, KILL_AFTER_COMMANDS)
        assert before[-1]["Enable"] == 1
        with can.Bus(interface="socketcan", channel=CHANNEL) as bus:
            bench.kill()
            bench.wait()
            after = []
            deadline = time.monotonic() + 600.0
            while _alive(ecu) and time.monotonic() < deadline:
                msg = bus.recv(timeout=1.0)
                if msg is not None and msg.arbitration_id == command_id:
                    after.append(wc.decode(msg))
            while (msg := bus.recv(timeout=0.5)) is not None:
                if msg.arbitration_id == command_id:
                    after.append(wc.decode(msg))
    finally:
        _stop(bench)
    if not _alive(ecu):  # both writers of the bench's pipes are gone: what the ECU said
        print(bench.stderr.read(), file=sys.stderr)
    assert not _alive(ecu), "the ECU child still runs 600 s after its plant was killed"
    assert after and after[-1]["Enable"] == 0, after[-3:]
    trace = pq.read_table(tmp_path / "ecu-trace.parquet").to_pydict()
    assert trace["state"][-1] == float(EcuState.SAFE_STATE) and trace["enable"][-1] == 0.0
    assert len(trace["period"]) > KILL_AFTER_COMMANDS
