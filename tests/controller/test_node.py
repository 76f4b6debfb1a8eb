"""drive-ecu run: lockstep over a virtual bus, trace file, clean stop on SIGTERM."""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import threading
import uuid
from pathlib import Path

import can
import pytest

from controller import node
from dbc import load_contract

N = 30


def _args(**kw):
    p = argparse.ArgumentParser()
    node.add_arguments(p)
    argv = []
    for k, v in kw.items():
        argv += [f"--{k.replace('_', '-')}", str(v)]
    return p.parse_args(argv)


def _emulator(channel: str, answers: list, errors: list, ready: threading.Event) -> None:
    """A minimal lockstep emulator: feedback, SimSync(k), wait for DriveFrame."""
    wc = load_contract()
    enc = wc.transmitter("EncoderFeedback")
    cur = wc.transmitter("PhaseCurrents")
    frame_id = wc.frame_id("DriveFrame")
    try:
        with can.Bus(interface="virtual", channel=channel) as bus:
            ready.set()   # listening: the node's hello cannot be lost now
            hello = bus.recv(timeout=20.0)
            if hello is None or wc.name_of(hello.arbitration_id) != "EcuStatus":
                errors.append(f"no hello EcuStatus: {hello}")
                # Release the node: it stops after N periods.
                for k in range(N):
                    bus.send(can.Message(arbitration_id=node.SIMSYNC_ID, is_extended_id=False,
                                         data=k.to_bytes(4, "little")))
                return
            for k in range(N):
                t = -0.01 + k * 1e-3
                bus.send(enc.pack({"Position": 0, "Speed": 0.0, "Edges": 0}, timestamp=t))
                bus.send(cur.pack({"Ia": 0.0, "Ib": 0.0, "Ic": 0.0}, timestamp=t))
                bus.send(can.Message(arbitration_id=node.SIMSYNC_ID, is_extended_id=False,
                                     data=k.to_bytes(4, "little"), timestamp=t))
                got = []
                while True:
                    msg = bus.recv(timeout=5.0)
                    if msg is None:
                        errors.append(f"no answer in period {k}")
                        return
                    got.append(wc.name_of(msg.arbitration_id))
                    if msg.arbitration_id == frame_id:
                        break
                answers.append(got)
    except Exception as exc:  # reported to the test thread
        errors.append(repr(exc))


def test_lockstep_over_virtual_bus_writes_trace(tmp_path):
    pq = pytest.importorskip("pyarrow.parquet")
    channel = f"ecu-test-{uuid.uuid4().hex}"
    answers: list = []
    errors: list = []
    ready = threading.Event()
    th = threading.Thread(target=_emulator, args=(channel, answers, errors, ready), daemon=True)
    th.start()
    assert ready.wait(timeout=20.0)
    trace = tmp_path / "ecu.parquet"
    rc = node.main(_args(bus=f"virtual:{channel}", preset="default", mode="lockstep",
                         t0=-0.01, trace=trace, max_periods=N))
    th.join(timeout=10.0)
    assert rc == 0 and not errors, errors
    assert len(answers) == N
    for k, names in enumerate(answers):
        assert names[-2:] == ["DriveCommand", "DriveFrame"]
        assert ("EcuStatus" in names) == (k % 10 == 0)
    table = pq.read_table(trace).to_pydict()
    # the core's counts travel with the trace, for the bench's report of a child ECU
    from emulator.bench import _read_ecu_counts

    counts = _read_ecu_counts(trace)
    assert set(counts) == {"rejects", "plausibility"}
    assert counts["rejects"]["wrong_crc"] == 0 and "stale" in counts["rejects"]
    assert table["period"] == list(range(N))
    assert table["t"][0] == pytest.approx(-0.01) and table["t"][-1] == pytest.approx(-0.01 + (N - 1) * 1e-3)
    assert table["state"][5] == 1.0 and table["state"][-1] == 2.0   # MAGNETISING for t < 0, then RUN


def test_bad_preset_refused_before_start(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("name = 'x'\n", encoding="utf-8")
    assert node.main(_args(bus="virtual:nothing", preset=bad)) == 2
    err = capsys.readouterr().err
    assert "bad.toml" in err and "motor" in err


@pytest.mark.skipif(os.name != "posix", reason="SIGTERM")
def test_sigterm_stops_cleanly_with_trace(tmp_path):
    trace = tmp_path / "rt.parquet"
    root = Path(__file__).resolve().parents[2]
    proc = subprocess.Popen(
        [sys.executable, "-m", "controller", "run", "--bus", "virtual:sig", "--mode", "realtime",
         "--trace", str(trace)], cwd=root, stderr=subprocess.PIPE, text=True)
    # A hung child must not hang the test run: kill it after a generous bound.
    guard = threading.Timer(60.0, proc.kill)
    guard.start()
    try:
        line = proc.stderr.readline()
        assert "running" in line, line
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(timeout=30)
    finally:
        guard.cancel()
        if proc.poll() is None:
            proc.kill()
    assert rc == 0
    assert trace.exists()


def test_realtime_node_that_is_always_late_still_reads_its_feedback(monkeypatch):
    """Every step outlasts the period (a slow guest): the node must still take the frames that
    have arrived before it steps on its own clock. The old loop skipped the bus whenever it was
    late, so such an ECU never saw a feedback frame and stayed in INIT for the whole run."""
    import types

    Ts = 1e-3
    clock = {"t": 0.0}
    monkeypatch.setattr(node.time, "monotonic", lambda: clock["t"])

    class Bus:
        """Two feedback frames per period, arriving on the fake clock."""

        def __init__(self):
            self.frames = [(k * Ts, can.Message(arbitration_id=arb, data=bytes(8)))
                           for k in range(200) for arb in (0x100, node.PHASE_CURRENTS_ID)]

        def recv(self, timeout):
            if self.frames and self.frames[0][0] <= clock["t"]:
                return self.frames.pop(0)[1]
            clock["t"] += timeout
            return None

        def send(self, msg):
            pass

    class Core:
        rejects = types.SimpleNamespace(overflow=0)

        def __init__(self):
            self.seen = []

        def step(self, t, frames):
            self.seen.append(len(frames))
            clock["t"] += 2.5 * Ts  # the work of a step: always late
            return types.SimpleNamespace(frames=[], signals=())

    core = Core()
    overruns = node.run_realtime(core, Bus(), 0.0, Ts, types.SimpleNamespace(flag=False), [], 50)
    assert overruns >= 45  # the premise: nearly every step was late
    assert sum(core.seen) >= 50  # and the feedback still reached the core
    assert all(n > 0 for n in core.seen[1:])


def test_lockstep_node_whose_plant_goes_silent_steps_into_the_safe_state(monkeypatch):
    """A killed plant sends no more SimSync, so in lockstep no period passes and the
    period-counting watchdog could never fire: the old loop waited for ever with the last
    command standing. After --plant-silence seconds (of a fake clock here) the node must step
    on without feedback until the core is in its safe state, send those answers, and stop."""
    from controller.core import EcuCore
    from controller.preset import load_preset
    from controller.safety import EcuState

    wc = load_contract()
    enc, cur = wc.transmitter("EncoderFeedback"), wc.transmitter("PhaseCurrents")
    setpoint = wc.transmitter("BenchSetpoint")
    # 0.3 s of pre-magnetisation with the measured currents at i_sd = 25 A (frame angle 0:
    # ia = i_sd, ib = ic = -i_sd / 2), then 0.1 s of run-up
    Ts, t0, live = 1e-3, -0.3, 400
    clock = {"t": 0.0}
    frames = []
    for k in range(live):
        t = t0 + k * Ts
        if k % 10 == 0:  # a running drive: a speed far above the measured 0 asks for full torque
            frames.append(setpoint.pack({"SpeedRef": 150.0, "FluxRef": 1.0, "Enable": 1,
                                         "ResetSafeState": 0, "ControllerMode": 0,
                                         "FdiEnable": 1}, timestamp=t))
        frames += [enc.pack({"Position": 0, "Speed": 0.0, "Edges": 0}, timestamp=t),
                   cur.pack({"Ia": 25.0, "Ib": -12.5, "Ic": -12.5}, timestamp=t),
                   can.Message(arbitration_id=node.SIMSYNC_ID, is_extended_id=False,
                               data=k.to_bytes(4, "little"), timestamp=t)]

    class Bus:
        sent: list = []

        def recv(self, timeout):
            if frames:
                return frames.pop(0)
            clock["t"] += timeout  # silence: the wall clock runs on
            return None

        def send(self, msg):
            self.sent.append((clock["t"], msg))

    core = EcuCore(load_preset("default"), wc, Ts)
    rows: list = []
    bus = Bus()
    with pytest.raises(node.PlantSilent, match=f"no SimSync for 2 s after period {live - 1}"):
        node.run_lockstep(core, bus, t0, Ts, argparse.Namespace(flag=False), rows, None,
                          plant_silence=2.0, clock=lambda: clock["t"])
    assert core.state is EcuState.SAFE_STATE
    periods = [k for k, _ in rows]
    assert periods == list(range(len(periods))) and len(periods) > live
    assert 2.0 <= clock["t"] <= 2.2  # it waited the silence out, no more
    commands = [wc.decode(m) for _, m in bus.sent if wc.name_of(m.arbitration_id) == "DriveCommand"]
    torque = [signals.torque_ref for _, signals in rows]
    assert torque[live - 1] > 10.0  # the premise: the drive was pushing when the plant went
    # the safe state ramps the torque down first, then switches the pulses off: the node
    # must go on until that last command (it once stopped at the state change, Enable 1)
    assert commands[live - 1]["Enable"] == 1 and commands[-1]["Enable"] == 0
    assert abs(torque[-1]) < 1e-9 and len(rows) - live > 10
