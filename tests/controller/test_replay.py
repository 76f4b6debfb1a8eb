"""drive-ecu replay: golden log bit for bit, a fresh bench log, perturbations, foreign DBC, bad logs.

The claims are checked against the log files themselves where possible
(frames read back with python-can and decoded with cantools), not only
against the replay's own verdict.
"""

from __future__ import annotations

import argparse
import gzip
import json
import math
from pathlib import Path

import can
import cantools
import numpy as np
import pytest

from controller import replay
from controller.replay_map import MappingError, load_mapping
from dbc import load_contract

REPO = Path(__file__).resolve().parents[2]
DATA = REPO / "tests" / "data" / "replay"
GOLDEN = DATA / "golden-short-noise.log.gz"
DRIVE_DBC = REPO / "dbc" / "drive.dbc"
OTHER_DBC = DATA / "other_drive.dbc"
OTHER_MAP = DATA / "other_drive.toml"
TS = 1e-3


def run(argv: list[str]) -> int:
    """``drive-ecu replay ARGV`` in this process; its exit status."""
    parser = argparse.ArgumentParser()
    replay.add_arguments(parser)
    return replay.main(parser.parse_args(argv))


def result_of(out: Path) -> dict:
    return json.loads((out / "replay.json").read_text())


def frames_of(path: Path, frame_id: int, is_rx: bool | None = None) -> list[can.Message]:
    with can.LogReader(str(path)) as reader:
        return [m for m in reader if m.arbitration_id == frame_id
                and (is_rx is None or m.is_rx == is_rx)]


def candump_lines(path: Path) -> list[str]:
    opener = gzip.open if path.suffix == ".gz" else open
    with opener(path, "rt") as f:
        return f.read().splitlines(keepends=True)


@pytest.fixture(scope="module")
def contract():
    return load_contract()


@pytest.fixture(scope="module")
def short_log(tmp_path_factory) -> Path:
    """The first 400 periods of the golden log (pre-magnetisation and start): fast to replay."""
    lines = candump_lines(GOLDEN)
    out = []
    syncs = 0
    for line in lines:
        out.append(line)
        if " 7F0#" in line:
            syncs += 1
        # keep the ECU's answer to the last SimSync kept: stop at the next feedback
        if syncs == 400 and " 100#" in line:
            out.pop()
            break
    path = tmp_path_factory.mktemp("short") / "short.log"
    path.write_text("".join(out))
    return path


@pytest.fixture(scope="module")
def bench_log(tmp_path_factory) -> Path:
    """bus.log of the current bench on short-noise (lockstep, in-process ECU)."""
    from emulator import bench

    out = tmp_path_factory.mktemp("bench-short-noise")
    parser = argparse.ArgumentParser()
    bench.add_arguments(parser)
    args = parser.parse_args(["--scenario", "short-noise", "--out", str(out), "--rerun", "off",
                              "--quiet"])
    assert bench.main(args) == 0
    return out / "bus.log"


# --------------------------------------------------------------------------- time base


def test_epoch_and_sync_id_are_the_emulators(contract):
    from emulator.trace import LOG_EPOCH

    assert replay.BENCH_LOG_EPOCH == LOG_EPOCH
    assert contract.frame_id("SimSync") == 0x7F0
    from controller.core import RECEIVED

    assert replay.ECU_INPUTS == RECEIVED


# --------------------------------------------------------------------------- golden


def test_golden_log_is_small_and_regenerable():
    assert GOLDEN.stat().st_size < 1_000_000
    assert (DATA / "make_golden.py").is_file()


def test_golden_drive_commands_reproduced_bit_for_bit(tmp_path, contract, capsys):
    out = tmp_path / "golden"
    assert run([str(GOLDEN), "--preset", "default", "--out", str(out)]) == 0
    cmd = contract.frame_id("DriveCommand")
    recorded = frames_of(GOLDEN, cmd, is_rx=True)
    replayed = frames_of(out / "replay.log", cmd)
    assert len(recorded) == len(replayed) == 3800
    assert [bytes(m.data) for m in recorded] == [bytes(m.data) for m in replayed]
    # same time base as the input: lockstep timestamps t + 1000 s
    assert [round(m.timestamp, 6) for m in recorded] == [round(m.timestamp, 6) for m in replayed]
    res = result_of(out)
    assert res["status"] == "pass" and res["run"]["stepping"] == "simsync"
    assert res["run"]["epoch"] == 1000.0 and res["run"]["control_period"] == TS
    assert res["comparison"]["messages"]["DriveCommand"]["max_deviation"]["IsqRef"] == 0.0
    assert res["comparison"]["first_divergence"] is None
    text = capsys.readouterr().out
    assert "PASS" in text and len(text.splitlines()) <= 8


def test_every_ecu_frame_of_the_golden_log_is_reproduced(tmp_path):
    """replay.log equals the ECU's ('R') lines of the input, line for line."""
    out = tmp_path / "golden"
    assert run([str(GOLDEN), "--out", str(out)]) == 0
    recorded = [ln.rsplit(" ", 1)[0] for ln in candump_lines(GOLDEN) if ln.rstrip().endswith(" R")]
    replayed = [ln.rsplit(" ", 1)[0] for ln in candump_lines(out / "replay.log")]
    assert recorded == replayed


@pytest.mark.parametrize("suffix, epoch", [(".trc", None), (".asc.gz", None), (".csv", None),
                                           (".blf", "0.3")])
def test_other_formats_of_the_same_traffic(tmp_path, short_log, suffix, epoch):
    """python-can readers for other formats; .blf gives times from 0 at the first frame (epoch 0.3)."""
    path = tmp_path / f"copy{suffix}"
    with can.LogReader(str(short_log)) as reader, can.Logger(str(path)) as writer:
        for msg in reader:
            writer.on_message_received(msg)
    argv = [str(path), "--out", str(tmp_path / "out")]
    assert run(argv + (["--epoch", epoch] if epoch else [])) == 0
    if epoch:
        # with the first frame taken as t = 0 the pre-magnetisation is lost: a divergence
        assert run(argv) == 1


# --------------------------------------------------------------------------- current bench


def test_log_of_the_current_bench_replays_within_tolerance(tmp_path, bench_log):
    out = tmp_path / "bench"
    assert run([str(bench_log), "--out", str(out)]) == 0
    res = result_of(out)
    assert res["comparison"]["messages"]["DriveFrame"]["recorded"] == 3800
    assert all(m["ok"] for m in res["comparison"]["messages"].values())


def test_without_simsync_the_period_rule_reproduces_the_lockstep_run(tmp_path, bench_log):
    path = tmp_path / "no-sync.log"
    path.write_text("".join(ln for ln in candump_lines(bench_log) if " 7F0#" not in ln))
    out = tmp_path / "out"
    assert run([str(path), "--epoch", "1000", "--out", str(out)]) == 0
    res = result_of(out)
    assert res["run"]["stepping"] == "period" and res["run"]["periods"] == 3800


def test_period_rule_with_jittered_periods(tmp_path, bench_log):
    """A realtime-like copy: no SimSync, each period shifted by up to 0.3 ms."""
    rng = np.random.default_rng(5)
    path = tmp_path / "jitter.log"
    with can.LogReader(str(bench_log)) as reader, can.Logger(str(path)) as writer:
        shift = 0.0
        for msg in reader:
            if msg.arbitration_id == 0x7F0:
                continue
            if msg.arbitration_id == 0x100:  # a period starts with its encoder frame
                shift = round(rng.uniform(0.0, 3e-4), 6)
            msg.timestamp = round(msg.timestamp + shift, 6)
            writer.on_message_received(msg)
    out = tmp_path / "out"
    assert run([str(path), "--epoch", "1000", "--out", str(out)]) == 0
    res = result_of(out)
    assert res["run"]["periods"] == 3800 and res["run"]["empty_steps"] == 0


def test_frame_faults_of_every_kind_are_replayed_bit_for_bit(tmp_path, frame_faults_run):
    """Dropouts, bit flips, wrong lengths, a foreign id, counter faults, delays, a timeout."""
    out = frame_faults_run
    live = json.loads((out / "report.json").read_text())
    assert run([str(out / "bus.log"), "--out", str(tmp_path / "replay")]) == 0
    res = result_of(tmp_path / "replay")
    assert res["run"]["ecu_rejects"] == live["e2e_errors"]["by_class"]
    assert sum(res["run"]["ecu_rejects"].values()) > 40  # the faults did reach the ECU
    assert (res["run"]["ecu_state"], res["run"]["ecu_fault"]) == ("SAFE_STATE", "ENCODER_TIMEOUT")
    assert res["run"]["unknown_ids"] == 3


def _perturbed(src: Path, dst: Path, contract, t_log: float, delta: float) -> float:
    """Copy *src* with the EncoderFeedback speed at log time >= t_log changed by *delta*."""
    enc_id = contract.frame_id("EncoderFeedback")
    tx = contract.transmitter("EncoderFeedback")
    done = None
    with can.LogReader(str(src)) as reader, can.Logger(str(dst)) as writer:
        for msg in reader:
            if done is None and msg.arbitration_id == enc_id and msg.timestamp >= t_log:
                v = contract.decode(msg)
                counter = int(v.pop("Counter"))
                v.pop("CRC")
                v["Speed"] += delta
                new = tx.pack(v, timestamp=msg.timestamp, counter=counter)
                msg = can.Message(timestamp=msg.timestamp, arbitration_id=enc_id, dlc=8,
                                  is_extended_id=False,
                                  data=new.data, is_rx=msg.is_rx, channel=msg.channel)
                done = msg.timestamp
            writer.on_message_received(msg)
    assert done is not None
    return done


def test_perturbed_speed_frame_gives_exit_1_at_that_frame(tmp_path, bench_log, contract):
    path = tmp_path / "perturbed.log"
    t_frame = _perturbed(bench_log, path, contract, 1002.0, 5.0)
    # the perturbed frame still passes the ECU's E2E check
    enc = [m for m in frames_of(path, contract.frame_id("EncoderFeedback"))
           if abs(m.timestamp - t_frame) < 1e-9]
    rx = contract.receiver()
    assert rx.check(enc[0]).status.name in ("OK",)
    out = tmp_path / "out"
    assert run([str(path), "--out", str(out)]) == 1
    fd = result_of(out)["comparison"]["first_divergence"]
    assert fd["log_time"] >= t_frame - 1e-9
    assert fd["log_time"] <= t_frame + 0.01
    assert fd["message"] in ("DriveCommand", "DriveFrame", "EcuStatus", "EcuFdi")
    assert fd["recorded"] != fd["replayed"]


def test_a_frame_lost_from_the_recording_costs_one_pair(tmp_path, short_log):
    """Pairing by period: the frames after a lost one still pair with their own period's."""
    lines = candump_lines(short_log)
    lost = [i for i, ln in enumerate(lines) if " 090#" in ln][200]
    t_lost = float(lines[lost].split()[0][1:-1])
    del lines[lost]
    path = tmp_path / "lost.log"
    path.write_text("".join(lines))
    out = tmp_path / "out"
    assert run([str(path), "--out", str(out)]) == 1
    res = result_of(out)
    m = res["comparison"]["messages"]["DriveCommand"]
    assert (m["recorded"], m["replayed"], m["unmatched_replayed"], m["out_of_tolerance"]) == \
        (399, 400, 1, 0)
    assert res["comparison"]["messages"]["DriveFrame"]["ok"]
    fd = res["comparison"]["first_divergence"]
    assert fd["message"] == "DriveCommand" and fd["log_time"] == pytest.approx(t_lost)


def test_perturbation_below_one_lsb_is_not_a_divergence(tmp_path, bench_log, contract):
    """The same edit by 0.001 rad/s packs to the same raw value: the test above can pass too."""
    path = tmp_path / "same.log"
    _perturbed(bench_log, path, contract, 1002.0, 0.001)
    assert run([str(path)]) == 0


def test_start_up_ecustatus_of_an_ecu_process_is_answered_with_hello(tmp_path, short_log,
                                                                     contract):
    """An ECU in its own process (drive-ecu run) sends one EcuStatus before period 0.

    The log is made here the way controller/node.py answers: hello, then one
    step per SimSync with the frames since the previous one.
    """
    from controller.core import EcuCore
    from controller.preset import load_preset

    core = EcuCore(load_preset("default"), contract, TS)
    sync = contract.frame_id("SimSync")

    def as_rx(f, ts):
        return can.Message(timestamp=ts, arbitration_id=f.arbitration_id, is_extended_id=False,
                           dlc=f.dlc, data=f.data, is_rx=True, channel="vcan0")

    with can.LogReader(str(short_log)) as reader:
        plant = [m for m in reader if not m.is_rx]
    hello = as_rx(core.hello(-0.3), plant[0].timestamp)
    body, pending = [], []
    for m in plant:
        body.append(m)
        if m.arbitration_id != sync:
            pending.append(m)
            continue
        frames = core.step(round(m.timestamp - 1000.0, 6), pending).frames
        pending = []
        body += [as_rx(f, m.timestamp) for f in frames]  # the node sends them in this order
    for name, frames in (("with-hello", [hello] + body), ("hello-lost", body)):
        with can.Logger(str(tmp_path / f"{name}.log")) as writer:
            for m in frames:
                writer.on_message_received(m)
    out = tmp_path / "out"
    assert run([str(tmp_path / "with-hello.log"), "--out", str(out)]) == 0
    res = result_of(out)
    assert res["run"]["hello"] and res["comparison"]["messages"]["EcuStatus"]["recorded"] == 41
    # without the start-up frame the same traffic has the EcuStatus counters one behind
    out = tmp_path / "out2"
    assert run([str(tmp_path / "hello-lost.log"), "--out", str(out)]) == 1
    fd = result_of(out)["comparison"]["first_divergence"]
    assert (fd["message"], fd["signal"]) == ("EcuStatus", "Counter")


# --------------------------------------------------------------------------- stepping rule


class RecordingCore:
    """Stands in for EcuCore: records each step's t and frame ids."""

    def __init__(self):
        self.steps: list[tuple[float, list[int]]] = []

    def step(self, t, frames):
        self.steps.append((round(t, 9), [f.arbitration_id for f in frames]))

        class Result:
            pass

        r = Result()
        r.frames = []
        return r


def _frame(contract, name: str, ts: float) -> can.Message:
    return can.Message(timestamp=ts, arbitration_id=contract.frame_id(name), dlc=8,
                       data=bytes(8), is_extended_id=False)


def test_period_rule_groups_feedback_and_fills_silences(contract):
    E, C, S = 0x100, 0x101, 0x300
    frames = [_frame(contract, n, ts) for n, ts in [
        ("EncoderFeedback", 10.0), ("PhaseCurrents", 10.0), ("BenchSetpoint", 10.0),
        ("EncoderFeedback", 10.0012), ("PhaseCurrents", 10.0015),   # jitter within a period
        ("EncoderFeedback", 10.0041), ("PhaseCurrents", 10.0041),   # two periods silent
        ("EncoderFeedback", 10.005), ("EncoderFeedback", 10.0051),  # currents lost: rule (b)
    ]]
    core = RecordingCore()
    run_ = replay.step_log(core, contract, frames, 10.0, TS)
    assert run_.stepping == "period"
    assert [ids for _, ids in core.steps] == [[E, C, S], [E, C], [], [], [E, C], [E], [E]]
    assert [t for t, _ in core.steps][:5] == [0.0, 0.0015, 0.0025, 0.0035, 0.0041]
    assert run_.empty_steps == 2


def test_simsync_rule_steps_on_each_sync_with_the_frames_since(contract):
    sync = contract.frame_id("SimSync")
    frames = [_frame(contract, "EncoderFeedback", 999.7), _frame(contract, "PhaseCurrents", 999.7),
              can.Message(timestamp=999.7, arbitration_id=sync, dlc=4, data=bytes(4),
                          is_extended_id=False),
              _frame(contract, "DriveCommand", 999.7),
              can.Message(timestamp=999.701, arbitration_id=sync, dlc=4, data=b"\x01\0\0\0",
                          is_extended_id=False),
              _frame(contract, "EncoderFeedback", 999.702)]
    core = RecordingCore()
    run_ = replay.step_log(core, contract, frames, 1000.0, TS)
    assert core.steps == [(-0.3, [0x100, 0x101]), (-0.299, [])]
    assert len(run_.recorded) == 1 and run_.not_stepped == 1


# --------------------------------------------------------------------------- foreign DBC


def write_foreign_log(path: Path, duration: float = 0.4, t_switch: float = 0.1) -> int:
    """Traffic of the other drive: speed 600 rpm then 1400 rpm, set-point 1000 rpm.

    Returns the number of InverterFeedback frames (one per 1 ms period).
    """
    db = cantools.database.load_file(str(OTHER_DBC))
    fb = db.get_message_by_name("InverterFeedback")
    angle = db.get_message_by_name("RotorAngle")
    plc = db.get_message_by_name("PlcCommand")
    echo = db.get_message_by_name("InverterTorqueEcho")
    rng = np.random.default_rng(7)
    t0 = 1_700_000_000.0  # a wall-clock log
    n = round(duration / TS)
    with can.Logger(str(path)) as writer:
        def send(msg, ts, values):
            writer.on_message_received(can.Message(
                timestamp=ts, arbitration_id=msg.frame_id, is_extended_id=msg.is_extended_frame,
                data=msg.encode(values), channel="can0"))

        for k in range(n):
            t = k * TS
            ts = t0 + t + rng.uniform(0.0, 1e-4)
            rpm = 600.0 if t < t_switch else 1400.0
            w_e = 2 * 2 * math.pi * rpm / 60.0
            amp = 800.0  # cA
            send(fb, ts, {"MotorSpeed": rpm, "CurrentU": amp * math.cos(w_e * t),
                          "CurrentV": amp * math.cos(w_e * t - 2.0944),
                          "CurrentW": amp * math.cos(w_e * t + 2.0944)})
            send(angle, ts + 1e-4, {"AngleDeg": (rpm * 6.0 * t) % 360.0, "Sequence": k % 256})
            send(echo, ts + 2e-4, {"TorqueDemand": 1.0})
            if k % 10 == 0:
                send(plc, ts + 3e-4, {"SpeedSetpoint": 1000.0, "FluxSetpoint": 1000.0,
                                      "RunRequest": 1})
    return n


def test_foreign_drive_log_through_a_mapping(tmp_path, contract):
    log = tmp_path / "other.blf"
    n = write_foreign_log(log)
    out = tmp_path / "out"
    assert run([str(log), "--map", str(OTHER_MAP), "--out", str(out)]) == replay.EXIT_NOTHING_COMPARED
    res = result_of(out)
    assert res["run"]["stepping"] == "period"
    assert res["mapping"]["unmapped"] == n  # the torque echo
    assert res["mapping"]["translated"] == 2 * n + n // 10  # feedback, angle, set-points
    assert res["mapping"]["undecodable"] == 0 and res["mapping"]["clamped"] == 0
    assert res["comparison"]["compared"] is False
    # every translated frame passed the ECU's E2E and range checks
    assert all(v == 0 for v in res["run"]["ecu_rejects"].values())
    db = cantools.database.load_file(str(DRIVE_DBC))
    cmd = db.get_message_by_name("DriveCommand")
    frames = frames_of(out / "replay.log", cmd.frame_id)
    assert len(frames) == n == res["run"]["periods"]  # one command per period
    t = np.array([m.timestamp for m in frames]) - frames[0].timestamp
    isq = np.array([cmd.decode(m.data)["DriveCommand_IsqRef"] for m in frames])
    # numbers, not the value table's names (Enable has one: 0 DISABLED, 1 ENABLED)
    enable = np.array([cmd.decode(m.data, decode_choices=False)["DriveCommand_Enable"]
                       for m in frames])
    assert enable[5:].min() == 1
    # speed error +400 rpm, then -400 rpm from 0.1 s: i_sq_ref has its sign once K1 has
    # reacted (a few periods; the slow, near-integral part of K1 only ramps, so the first
    # phase is kept short)
    assert (isq[(t > 0.01) & (t < 0.1)] > 0).all()
    assert (isq[t > 0.11] < 0).all()


def test_translator_converts_units_and_protects_the_frames(contract, tmp_path):
    from controller.replay_map import Translator

    db = cantools.database.load_file(str(OTHER_DBC))
    text = OTHER_MAP.read_text()
    no_ic = text.split("[feedback.ic]")[0] + "[feedback.position]" + text.split("[feedback.position]")[1]
    path = tmp_path / "no_ic.toml"
    path.write_text(no_ic)
    defaults = {"speed_ref": 0.0, "flux_ref": 1.0, "enable": 1.0}
    fb = db.get_message_by_name("InverterFeedback")
    plc = db.get_message_by_name("PlcCommand")
    data = fb.encode({"MotorSpeed": -1000.0, "CurrentU": 123, "CurrentV": -456, "CurrentW": 0})
    for mapping, ic in ((load_mapping(OTHER_MAP), 0.0), (load_mapping(path), 3.33)):
        tr = Translator(mapping, db, contract, defaults)
        rx = contract.receiver()
        out = tr.translate(can.Message(timestamp=5.0, arbitration_id=fb.frame_id,
                                       is_extended_id=True, data=data))
        out += tr.translate(can.Message(timestamp=5.0, arbitration_id=plc.frame_id,
                                        is_extended_id=False, data=plc.encode(
                                            {"SpeedSetpoint": 1450, "FluxSetpoint": 900,
                                             "RunRequest": 0})))
        checked = {r.name: r for r in map(rx.check, out)}
        assert all(r.usable for r in checked.values())
        assert checked["EncoderFeedback"].values["Speed"] == pytest.approx(-104.72, abs=0.006)
        cur = checked["PhaseCurrents"].values
        assert (cur["Ia"], cur["Ib"], cur["Ic"]) == pytest.approx((1.23, -4.56, ic), abs=6e-4)
        sp = checked["BenchSetpoint"].values
        assert (sp["SpeedRef"], sp["FluxRef"], sp["Enable"]) == pytest.approx((151.84, 0.9, 0.0),
                                                                              abs=0.006)
        assert all(m.timestamp == 5.0 for m in out)


def test_mapping_naming_a_missing_signal_is_refused(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(OTHER_MAP.read_text().replace('signal = "CurrentV"', 'signal = "CurrentX"')
                   .replace('dbc = "other_drive.dbc"', f'dbc = "{OTHER_DBC.as_posix()}"'))
    log = tmp_path / "other.log"
    write_foreign_log(log, duration=0.02)
    assert run([str(log), "--map", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "CurrentX" in err and "InverterFeedback" in err and "Traceback" not in err


def test_mapping_without_position_needs_an_integrated_speed_preset(tmp_path, capsys):
    """default takes the frame angle from the encoder position: a mapping must give it."""
    text = OTHER_MAP.read_text().replace('dbc = "other_drive.dbc"', f'dbc = "{OTHER_DBC.as_posix()}"')
    text = text[:text.index("[feedback.position]")] + text[text.index("[setpoints.speed_ref]"):]
    mapping = tmp_path / "no-position.toml"
    mapping.write_text(text)
    log = tmp_path / "foreign.log"
    log.write_text("(0.000000) can0 123#00 R\n")
    assert run([str(log), "--map", str(mapping)]) == 2
    err = capsys.readouterr().err
    assert "[feedback.position]" in err and "--preset designed" in err and "Traceback" not in err


def test_mapping_naming_a_missing_message_is_refused(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(OTHER_MAP.read_text().replace('message = "RotorAngle"', 'message = "Resolver"'))
    log = tmp_path / "other.log"
    write_foreign_log(log, duration=0.02)
    # the DBC given on the command line does not carry what the mapping names
    assert run([str(log), "--map", str(bad), "--dbc", str(OTHER_DBC)]) == 2
    assert "'Resolver' is not in the DBC" in capsys.readouterr().err


def test_mapping_file_errors(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[feedback.speed]\nmessage = "A"\nsignal = "B"\n')
    with pytest.raises(MappingError, match="feedback.ia"):
        load_mapping(bad)
    bad.write_text('[feedback.torque]\nmessage = "A"\nsignal = "B"\n')
    with pytest.raises(MappingError, match=r"bad.toml: feedback.torque: unknown key"):
        load_mapping(bad)
    bad.write_text('[feedback.speed]\nvalue = 3.0\n')
    with pytest.raises(MappingError, match="set-points only"):
        load_mapping(bad)
    bad.write_text("not toml [")
    with pytest.raises(MappingError, match="TOML"):
        load_mapping(bad)


def test_foreign_log_without_map_or_with_nothing_mapped(tmp_path, capsys):
    log = tmp_path / "other.log"
    write_foreign_log(log, duration=0.02)
    assert run([str(log)]) == 2
    assert "needs --map" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    # a mapping valid for the DBC, but the log carries none of its messages
    text = OTHER_MAP.read_text().replace('dbc = "other_drive.dbc"', f'dbc = "{OTHER_DBC.as_posix()}"')
    bad.write_text(text)
    only_echo = tmp_path / "echo.log"
    with can.LogReader(str(log)) as reader, can.Logger(str(only_echo)) as writer:
        for msg in reader:
            if msg.arbitration_id == 0x600:
                writer.on_message_received(msg)
    assert run([str(only_echo), "--map", str(bad)]) == 2
    assert "none of its 20 frames is a message the mapping names" in capsys.readouterr().err


def test_dbc_without_map_is_refused(short_log, capsys):
    assert run([str(short_log), "--dbc", str(OTHER_DBC)]) == 2
    assert "--map" in capsys.readouterr().err


# --------------------------------------------------------------------------- bad logs


def test_missing_file_and_unknown_suffix(tmp_path, capsys):
    assert run([str(tmp_path / "nope.log")]) == 2
    assert "no such log file" in capsys.readouterr().err
    odd = tmp_path / "traffic.xyz"
    odd.write_text("(1.0) can0 100#00\n")
    assert run([str(odd)]) == 2
    err = capsys.readouterr().err
    assert "unknown log format .xyz" in err and ".asc" in err


def test_empty_and_garbage_only_files(tmp_path, capsys):
    empty = tmp_path / "empty.log"
    empty.write_text("")
    assert run([str(empty)]) == 2
    junk = tmp_path / "junk.log"
    junk.write_text("hello\nworld\n")
    assert run([str(junk)]) == 2
    err = capsys.readouterr().err
    assert "no CAN frame" in err and "2 lines refused" in err and "Traceback" not in err


def test_garbage_lines_are_skipped_counted_and_the_rest_replayed(tmp_path, short_log, capsys):
    lines = candump_lines(short_log)
    lines.insert(100, "this is not candump\n")
    lines.insert(200, "(1000.1) virtual 100#ZZ\n")
    lines.insert(300, "\x00\x01garbage\n")
    path = tmp_path / "garbage.log"
    path.write_text("".join(lines))
    out = tmp_path / "out"
    assert run([str(path), "--out", str(out)]) == 2  # a damaged log is a bad input...
    res = result_of(out)
    assert res["input"]["skipped_lines"] == 3
    assert res["input"]["bad_lines"][0].startswith("line 101:")
    assert res["run"]["periods"] == 400  # ...but all of it was replayed
    assert res["comparison"]["ok"]
    assert "3 unreadable line(s) skipped" in capsys.readouterr().out


def test_log_cut_inside_the_ecus_answer(tmp_path, short_log, capsys):
    """Cut at a line boundary just before the last DriveFrame: no parser error, still a cut log."""
    lines = candump_lines(short_log)
    assert " 091#" in lines[-1]
    path = tmp_path / "cut.log"
    path.write_text("".join(lines[:-1]))
    out = tmp_path / "out"
    assert run([str(path), "--out", str(out)]) == 2
    res = result_of(out)
    assert res["run"]["tail_cut"] and res["comparison"]["ok"]
    # the last period's DriveCommand is in the log and compared; its DriveFrame is not
    assert res["comparison"]["messages"]["DriveCommand"]["recorded"] == 400
    assert res["comparison"]["messages"]["DriveFrame"]["recorded"] == 399
    assert res["comparison"]["messages"]["DriveFrame"]["replayed"] == 400
    assert "ends inside the ECU's answer" in capsys.readouterr().out


def test_truncated_candump_and_gzip(tmp_path, short_log):
    text = short_log.read_text()
    cut = tmp_path / "cut.log"
    cut.write_text(text[: len(text) // 2 + 7])  # ends inside a line
    out = tmp_path / "out"
    # the cut last line is reported and not read; every frame before it compares
    assert run([str(cut), "--out", str(out)]) == 0
    res = result_of(out)
    assert res["input"]["skipped_lines"] == 0 and res["run"]["periods"] > 150
    assert res["input"]["cut_last_line"] is not None
    gz = tmp_path / "cut.log.gz"
    data = gzip.compress(text.encode())
    gz.write_bytes(data[: len(data) // 2])
    out = tmp_path / "out-gz"
    assert run([str(gz), "--out", str(out)]) == 2
    res = result_of(out)
    assert res["input"]["read_error"] and res["run"]["periods"] > 100


def test_unknown_identifiers_are_counted_and_reach_the_ecu(tmp_path, short_log):
    lines = candump_lines(short_log)
    for i in (50, 60, 70):
        ts = lines[i].split()[0]
        lines.insert(i, f"{ts} virtual 123#0011 T\n")
    path = tmp_path / "unknown.log"
    path.write_text("".join(lines))
    out = tmp_path / "out"
    # the live ECU would have counted them in EcuDiagnostics.UnknownId: a real difference
    assert run([str(path), "--out", str(out)]) == 1
    res = result_of(out)
    assert res["run"]["unknown_ids"] == 3
    fd = res["comparison"]["first_divergence"]
    assert (fd["message"], fd["signal"], fd["replayed"]) == ("EcuDiagnostics", "UnknownId", 3.0)
    assert run([str(path), "--tolerance", "EcuDiagnostics.UnknownId=255"]) == 0


def test_timestamps_going_backwards_are_counted(tmp_path, short_log):
    lines = candump_lines(short_log)
    rest = lines[500].split(" ", 1)[1]
    lines[500] = f"(999.000000) {rest}"
    path = tmp_path / "back.log"
    path.write_text("".join(lines))
    out = tmp_path / "out"
    assert run([str(path), "--out", str(out)]) == 0
    assert result_of(out)["input"]["backwards"] == 1


def test_bad_options(short_log, capsys):
    assert run([str(short_log), "--tolerance", "Nope=1"]) == 2
    assert run([str(short_log), "--tolerance", "DriveCommand.Nope=1"]) == 2
    assert run([str(short_log), "--tolerance", "EcuFdi=-1"]) == 2
    assert run([str(short_log), "--epoch", "soon"]) == 2
    assert run([str(short_log), "--preset", "no-such-preset"]) == 2
    assert "Traceback" not in capsys.readouterr().err


# --------------------------------------------------------------------------- tolerances


def test_tolerance_specs(contract):
    tol = replay.parse_tolerances([], contract)
    assert tol.bitwise == {"DriveCommand", "DriveFrame"}
    assert tol.of("EcuFdi", "Residual") == replay.DEFAULT_TOLERANCE
    tol = replay.parse_tolerances(["0.01", "EcuFdi=0.5", "DriveCommand.IsqRef=0.002",
                                   "EcuStatus=exact"], contract)
    assert tol.of("EcuDiagnostics", "Repeated") == 0.01
    assert tol.of("EcuFdi", "Residual") == 0.5
    assert "DriveCommand" not in tol.bitwise
    assert tol.of("DriveCommand", "IsqRef") == 0.002 and tol.of("DriveCommand", "IsdRef") == 0.0
    assert tol.bitwise == {"DriveFrame", "EcuStatus"}
    with pytest.raises(replay.ReplayInputError):
        replay.parse_tolerances(["DriveCommand.IsqRef=exact"], contract)


def test_a_relaxed_tolerance_accepts_the_perturbation(tmp_path, short_log, contract):
    """An IsqRef tolerance of 1 A hides a small speed edit that bit-for-bit comparison catches."""
    path = tmp_path / "p.log"
    t_frame = _perturbed(short_log, path, contract, 1000.05, 0.05)
    out = tmp_path / "out"
    assert run([str(path), "--out", str(out)]) == 1
    fd = result_of(out)["comparison"]["first_divergence"]
    assert fd["log_time"] >= t_frame - 1e-9
    loose = ["--tolerance", "DriveCommand=1", "--tolerance", "DriveFrame=1",
             "--tolerance", "1", "--tolerance", "EcuDiagnostics=0"]
    assert run([str(path)] + loose) == 0


def test_json_file_has_the_summary_content(tmp_path, short_log):
    path = tmp_path / "r.json"
    assert run([str(short_log), "--json", str(path)]) == 0
    res = json.loads(path.read_text())
    assert res["exit_status"] == 0 and res["input"]["format"] == "candump"
    assert set(res["comparison"]["messages"]) == {"DriveCommand", "DriveFrame", "EcuStatus",
                                                  "EcuFdi", "EcuDiagnostics"}
    assert not (tmp_path / "replay.log").exists()  # no --out: no log written


# --------------------------------------------------------------------------- plot


def test_replay_png_when_it_fails_or_is_asked_for(tmp_path, short_log):
    lines = candump_lines(short_log)
    out = tmp_path / "pass"
    assert run([str(short_log), "--out", str(out)]) == 0
    assert not (out / "replay.png").exists() and "plot" not in result_of(out)["outputs"]
    assert run([str(short_log), "--out", str(out), "--plot"]) == 0
    assert (out / "replay.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert result_of(out)["outputs"]["plot"] == "replay.png"
    del lines[[i for i, ln in enumerate(lines) if " 090#" in ln][200]]  # a lost recorded frame
    path = tmp_path / "lost.log"
    path.write_text("".join(lines))
    out = tmp_path / "fail"
    assert run([str(path), "--out", str(out)]) == 1
    assert (out / "replay.png").stat().st_size > 10_000


def test_plotted_series_are_the_logs_frames_decoded_by_cantools(contract):
    from controller.replay_plot import ecu_series

    series = ecu_series(GOLDEN, contract, 1000.0)
    db = cantools.database.load_file(str(DRIVE_DBC))
    frames = frames_of(GOLDEN, contract.frame_id("DriveCommand"))
    t, values = series["DriveCommand"]
    assert len(t) == len(frames) == 3800
    expected = [db.decode_message(m.arbitration_id, m.data)["DriveCommand_IsqRef"] for m in frames]
    assert np.allclose(values["IsqRef"], expected, rtol=0, atol=1e-9)
    assert np.allclose(t, [m.timestamp - 1000.0 for m in frames])


# --------------------------------------------------------------------------- old logs


def _old_wire(lines: list[str], contract) -> list[str]:
    """*lines* as the plant wrote them before its feedback carried the period index:
    bits 12..15 of EncoderFeedback and PhaseCurrents 0, the CRC over that."""
    from dbc.e2e import protect_p01

    ids = {f"{contract.frame_id(n):03X}": contract.data_id(n)
           for n in ("EncoderFeedback", "PhaseCurrents")}
    out = []
    for line in lines:
        head, sep, rest = line.partition("#")
        fid = head.rsplit(" ", 1)[-1]
        if sep and fid in ids:
            payload, _, tail = rest.partition(" ")
            data = bytearray(bytes.fromhex(payload))
            data[1] &= 0x0F
            line = f"{head}#{protect_p01(data, ids[fid]).hex().upper()} {tail}"
        out.append(line)
    return out


@pytest.mark.parametrize("engine", [[], ["--stream"]])
def test_a_log_from_before_the_feedback_freshness_is_refused_in_one_line(
        tmp_path, short_log, contract, capsys, engine):
    old = tmp_path / "old.log"
    old.write_text("".join(_old_wire(candump_lines(short_log), contract)))
    assert run([str(old), "--out", str(tmp_path / "out"), *engine]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("drive-ecu replay: old.log: recorded with the "
                                               "wire contract before the feedback carried")
    # the same log as recorded (with its freshness) replays
    assert run([str(short_log), "--out", str(tmp_path / "new"), *engine]) == 0
