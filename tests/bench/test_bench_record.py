"""--record writes the same traffic as bus.log in every format python-can writes and reads.

Round trip per format: a short in-process bench records the bus with
``--record x.FMT``; ``drive-ecu replay x.FMT`` must then pass and replay the
ECU's frames exactly as the replay of the bench's own candump ``bus.log`` does
(``replay.log`` line for line), and the recorded frames must equal bus.log's
(identifier, flags, payload, and the timestamp on the lockstep time base).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import can
import pytest

from controller import replay
from emulator import bench
from emulator.trace import LOG_EPOCH

#: every format python-can both writes and reads, gzipped where it can be
ROUND_TRIP = [".asc", ".asc.gz", ".blf", ".csv", ".csv.gz", ".db", ".log", ".log.gz",
              ".mf4", ".trc", ".trc.gz"]

#: formats that do not store the direction (is_rx): the replay tells the ECU's
#: frames by identifier, so it does not need it
NO_DIRECTION = {".csv", ".db"}

#: a short run (0.3 s pre-magnetisation, 0.25 s after t = 0) with a load step
#: and sensor noise, so that the log is not only the start-up
SCENARIO = """
description = "record round trip"
duration = 0.25
control_period = 1e-3
premagnetisation = 0.3
seed = 3
[motor]
j = 0.01
f_v = 0.00027
[power_stage]
v_dc = 1000.0
[setpoints]
speed_ref_rpm = 1450.0
flux_ref = 1.0
controller_mode = "FTC"
fdi_enable = true
[[load]]
kind = "step"
t = 0.1
torque = 32.93
[[faults]]
name = "speed-noise"
kind = "noise"
message = "EncoderFeedback"
signal = "Speed"
start = 0.15
sigma = 10.0
"""


def run_bench(tmp_path: Path, *extra: str) -> int:
    scenario = tmp_path / "short.toml"
    scenario.write_text(SCENARIO)
    parser = argparse.ArgumentParser()
    bench.add_arguments(parser)
    args = parser.parse_args(["--scenario", str(scenario), "--out", str(tmp_path / "run"),
                              "--rerun", "off", "--quiet", *extra])
    return bench.main(args)


def run_replay(log: Path, out: Path) -> int:
    parser = argparse.ArgumentParser()
    replay.add_arguments(parser)
    return replay.main(parser.parse_args([str(log), "--out", str(out)]))


def frames(path: Path) -> list[can.Message]:
    """The frames as ``drive-ecu replay`` reads them (``.asc`` on its absolute time base)."""
    return replay.read_log(path).frames


def without_channel(path: Path) -> list[str]:
    """candump lines without the channel name, which each format keeps its own way."""
    return [" ".join(ln.split(" ")[::2]) for ln in path.read_text().splitlines()]


@pytest.mark.parametrize("suffix", ROUND_TRIP)
def test_record_replay_round_trip(tmp_path, request, suffix):
    if suffix.startswith(".mf4"):
        request.getfixturevalue("asammdf")  # skipped without it, unless the lock has it
    record = tmp_path / f"traffic{suffix}"
    assert run_bench(tmp_path, "--record", str(record)) == 0
    bus_log = tmp_path / "run" / "bus.log"
    logged, recorded = frames(bus_log), frames(record)
    assert len(logged) > 1000
    assert ([(m.arbitration_id, m.is_extended_id, m.is_remote_frame, bytes(m.data)) for m in recorded]
            == [(m.arbitration_id, m.is_extended_id, m.is_remote_frame, bytes(m.data)) for m in logged])
    # the lockstep time base: scenario time + LOG_EPOCH, first frame at -0.3 s
    assert logged[0].timestamp - LOG_EPOCH == pytest.approx(-0.3, abs=1e-9)
    worst = max(abs(a.timestamp - b.timestamp) for a, b in zip(recorded, logged))
    assert worst < 1e-9
    if suffix.removesuffix(".gz") not in NO_DIRECTION:
        assert [m.is_rx for m in recorded] == [m.is_rx for m in logged]
    # replaying the copy gives what replaying the candump original gives
    assert run_replay(bus_log, tmp_path / "ref") == 0
    assert run_replay(record, tmp_path / "copy") == 0
    ref, copy = (without_channel(tmp_path / d / "replay.log") for d in ("ref", "copy"))
    assert len(ref) > 1000 and copy == ref
    res = json.loads((tmp_path / "copy" / "replay.json").read_text())
    assert res["run"]["epoch"] == LOG_EPOCH  # the bench's time base was recognised
    from dbc import load_contract

    command = load_contract().frame_id("DriveCommand")
    assert (res["comparison"]["messages"]["DriveCommand"]["recorded"]
            == sum(m.arbitration_id == command for m in logged) > 500)


def test_record_to_txt_is_written_and_replay_says_it_cannot_read_it(tmp_path, capsys):
    record = tmp_path / "traffic.txt"
    assert run_bench(tmp_path, "--record", str(record)) == 0
    lines = record.read_text().splitlines()
    assert len(lines) == len(frames(tmp_path / "run" / "bus.log"))
    capsys.readouterr()
    assert run_replay(record, tmp_path / "x") == replay.EXIT_BAD_INPUT
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot read it back" in err[0] and ".log" in err[0]


@pytest.mark.parametrize("suffix", [".blf.gz", ".db.gz", ".mf4.gz", ".xyz", ".gz"])
def test_record_to_a_format_python_can_cannot_write_is_refused(tmp_path, capsys, suffix):
    assert run_bench(tmp_path, "--record", str(tmp_path / f"x{suffix}")) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].count("--record") == 1 and "Traceback" not in err[0]
    assert not (tmp_path / "run").exists() and not (tmp_path / f"x{suffix}").exists()


def test_mf4_without_asammdf_is_one_line_for_replay_and_review(tmp_path, capsys, monkeypatch):
    from emulator import review

    log = tmp_path / "x.mf4"
    log.write_bytes(b"MDF     4.10    ")  # not read: the format is refused first
    monkeypatch.setitem(sys.modules, "asammdf", None)  # an import of it now fails
    assert run_replay(log, tmp_path / "out") == replay.EXIT_BAD_INPUT
    parser = argparse.ArgumentParser()
    review.add_arguments(parser)
    assert review.main(parser.parse_args([str(log), "--out", str(tmp_path / "x.rrd")])) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2
    assert all("asammdf" in e and "pip install 'drive-hil-bench[mf4]'" in e for e in err)


def test_sqlite_recorder_keeps_frames_queued_at_the_end(tmp_path):
    """5000 frames handed over at once, then stop: every one is in the file.

    python-can's SqliteWriter alone (4.6.1) ends its thread after the batch
    in hand and drops the queue: a copy of 2124 frames made that way kept
    1002. How many it keeps depends on its thread's timing, so only the
    bench's recorder is checked here.
    """
    path = tmp_path / "x.db"
    w = bench._recorder(path, lockstep=True)
    sent = [can.Message(timestamp=LOG_EPOCH + k * 1e-4, arbitration_id=k % 0x7FF,
                        data=k.to_bytes(4, "little"), is_extended_id=False) for k in range(5000)]
    for msg in sent:
        w.on_message_received(msg)
    w.stop()
    with can.LogReader(str(path)) as reader:
        got = [(m.timestamp, m.arbitration_id, bytes(m.data)) for m in reader]
    assert got == [(m.timestamp, m.arbitration_id, bytes(m.data)) for m in sent]


FLAG_FRAMES = [
    dict(arbitration_id=0x123, data=b"\x01\x02"),
    dict(arbitration_id=0x1234567, data=b"\x03", is_extended_id=True),
    dict(arbitration_id=0x124, is_remote_frame=True, dlc=4),
    dict(arbitration_id=0x1234568, is_remote_frame=True, dlc=2, is_extended_id=True),
    dict(arbitration_id=0x125, is_fd=True, bitrate_switch=True, data=bytes(range(12))),
]


@pytest.mark.parametrize("suffix", ROUND_TRIP)
def test_frame_kinds_each_format_keeps(tmp_path, request, suffix):
    """Extended, remote and CAN FD frames through --record's writer: kept, or lost as LOSES says."""
    from dbc.logformats import LOSES, log_format

    if suffix.startswith(".mf4"):
        request.getfixturevalue("asammdf")
    path = tmp_path / f"x{suffix}"
    log = bench.FrameLog([tmp_path / "bus.log", path], "virtual", lockstep=True)
    for k, kw in enumerate(FLAG_FRAMES):
        log(can.Message(**{"is_extended_id": False, **kw}), k * 1e-3, False)
    log.close()
    loses = LOSES.get(log_format(path)[0], {})

    def kinds(m: can.Message):
        # python-can's candump writer gives a remote frame no length: its DLC is lost
        dlc = m.dlc if not (m.is_remote_frame and suffix.startswith(".log")) else None
        return (m.arbitration_id, m.is_extended_id, m.is_remote_frame, dlc,
                b"" if m.is_remote_frame else bytes(m.data),
                m.is_fd and "fd" not in loses, round(m.timestamp - LOG_EPOCH, 9))

    sent = [can.Message(**{"is_extended_id": False, **kw}, timestamp=LOG_EPOCH + k * 1e-3)
            for k, kw in enumerate(FLAG_FRAMES)]
    kept = [m for m in sent if not ("remote" in loses and m.is_remote_frame)
            and not ("fd" in loses and "not written" in loses["fd"] and m.is_fd)]
    assert [kinds(m) for m in replay.read_log(path).frames] == [kinds(m) for m in kept]
    warnings = log.losses()
    assert len(warnings) == len(loses)
    assert all(w.startswith(f"--record {path}: 2 remote") or f"{path}: 1 CAN FD" in w for w in warnings)


def test_deferred_asammdf_is_loaded_for_the_first_mf4(tmp_path, asammdf):
    """The entry points keep asammdf (and pandas) out of ``import can``; an .mf4 brings it back."""
    import subprocess

    code = f"""
import sys
from dbc.logformats import asammdf_missing, defer_asammdf
defer_asammdf()
import can
assert "asammdf" not in sys.modules or sys.modules["asammdf"] is None
assert "pandas" not in sys.modules
assert not asammdf_missing()
path = {str(tmp_path / "x.mf4")!r}
with can.Logger(path) as w:
    for k in range(3):
        w.on_message_received(can.Message(timestamp=5.0 + k, arbitration_id=0x100 + k, data=bytes([k])))
with can.LogReader(path) as r:
    print([(m.arbitration_id, bytes(m.data).hex()) for m in r])
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[(256, '00'), (257, '01'), (258, '02')]"
