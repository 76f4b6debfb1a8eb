"""Tests of emulator.rerun_log: batched logging to an .rrd file, read back."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from emulator.rerun_log import (
    APPLICATION_ID,
    TraceLogger,
    parse_sink,
    read_recording,
)

N = 2500  # rows: two full batches of 1000 and a partial one


def test_parse_sink():
    assert parse_sink("off").kind == "off"
    assert parse_sink("save:a/b.rrd").target == "a/b.rrd"
    assert parse_sink("connect").target is None
    assert parse_sink("connect=rerun+http://127.0.0.1:9876/proxy").target.startswith("rerun+http")
    for bad in ("save:", "file.rrd", "connect=", ""):
        with pytest.raises(ValueError, match="bad rerun sink"):
            parse_sink(bad)


def test_rows_blocks_and_events_round_trip(tmp_path):
    path = tmp_path / "run_{node}.rrd"
    t = np.arange(N) * 1e-3
    speed = 100.0 + np.sin(t)  # rad/s
    with TraceLogger(f"save:{path}", "rec-42", "ecu", flush_every=1000) as log:
        for k in range(N):
            row = {"t": t[k], "speed_ref": 100.0, "speed_meas": speed[k], "alarm": float(k >= 2000)}
            if k % 2 == 0:
                row["extra"] = float(k)  # a column present in every other row only
            log.log_row(t[k], row, period=k)
        log.event(2.0, "alarm raised", "WARN")
        # a block right after: periods continue from the rows
        log.log_block(N * 1e-3 + t[:10], {"torque_ref": np.full(10, 3.5)})
    rec = read_recording(tmp_path / "run_ecu.rrd")
    assert rec.application_id == APPLICATION_ID
    assert rec.recording_id == "rec-42"
    assert rec.has_blueprint
    s = rec.scalars
    assert set(s) == {"speed/ref", "speed/meas", "residual/alarm", "signals/extra", "torque/ref"}
    meas = s["speed/meas"]
    assert len(meas.t) == N
    np.testing.assert_allclose(meas.t, t, atol=1e-9)
    np.testing.assert_array_equal(meas.period, np.arange(N))
    # speeds are logged in rpm
    np.testing.assert_allclose(meas.values, speed * 60 / (2 * math.pi))
    assert s["residual/alarm"].values.sum() == N - 2000
    # rows without the column are not sent for it
    np.testing.assert_array_equal(s["signals/extra"].values, np.arange(0, N, 2))
    assert list(s["torque/ref"].period) == list(range(N, N + 10))
    assert rec.events == [(pytest.approx(2.0), "WARN", "[ecu] alarm raised")]


def test_two_nodes_share_the_recording_id(tmp_path):
    for node, col in (("emulator", "speed_true"), ("ecu", "speed_ref")):
        with TraceLogger(f"save:{tmp_path}/{{node}}.rrd", "shared", node) as log:
            log.log_block(np.arange(5) * 1e-3, {col: np.arange(5.0)})
    a = read_recording(tmp_path / "emulator.rrd")
    b = read_recording(tmp_path / "ecu.rrd")
    assert a.recording_id == b.recording_id == "shared"
    assert set(a.scalars) == {"speed/true"} and set(b.scalars) == {"speed/ref"}


def test_off_costs_no_rerun_import():
    code = (
        "import sys\n"
        "from emulator.rerun_log import TraceLogger\n"
        "log = TraceLogger('off', None, 'ecu')\n"
        "log.log_row(0.0, {'speed_ref': 1.0}); log.event(0.0, 'x'); log.close()\n"
        "assert not any(m == 'rerun' or m.startswith('rerun.') for m in sys.modules), 'rerun imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_shared_stream_one_file_for_two_nodes(tmp_path):
    with TraceLogger(f"save:{tmp_path}/run.rrd", "one", "emulator", flush_every=7) as emu:
        ecu = emu.share("ecu")
        for k in range(20):
            emu.log_row(k * 1e-3, {"speed_true": 1.0}, period=k)
            ecu.log_row(k * 1e-3, {"speed_ref": 2.0}, period=k)
        ecu.event(0.01, "switch to K2")
    # closing the parent flushed the child's partial batch (20 = 2 * 7 + 6)
    rec = read_recording(tmp_path / "run.rrd")
    assert len(rec.scalars["speed/true"].t) == 20 and len(rec.scalars["speed/ref"].t) == 20
    assert rec.events[0][2] == "[ecu] switch to K2"


def test_log_run_derives_alarm_switch_and_safe_state_events(tmp_path):
    from dataclasses import dataclass

    from emulator.rerun_log import log_run, trace_events

    @dataclass
    class Ev:
        t: float
        kind: str
        text: str

    n = 100
    t = np.arange(n) * 1e-3
    cols = {
        "t": t,
        "period": np.arange(n),
        "speed_ref": np.full(n, 10.0),
        "alarm": ((t >= 0.02) & (t < 0.05)).astype(float),
        "active_controller": np.where(t >= 0.04, 2.0, 1.0),
        "state": np.where(t >= 0.09, 3.0, 2.0),
    }
    cols["state"][:5] = -1  # unfilled rows as trace.py writes them: no event
    expected = [
        (0.02, "FDI alarm raised", "WARN"),
        (0.04, "switch K1 -> K2", "WARN"),
        (0.05, "FDI alarm cleared", "INFO"),
        (0.09, "safe state entered", "ERROR"),
    ]
    got = trace_events(cols)
    assert [(round(a, 6), b, c) for a, b, c in got] == expected
    with TraceLogger(f"save:{tmp_path}/run.rrd", "r", "bench") as log:
        log_run(log, cols, [Ev(0.01, "fault_start", "enc: noise on EncoderFeedback.Speed")])
    rec = read_recording(tmp_path / "run.rrd")
    assert [e[2] for e in rec.events] == [
        "[bench] fault_start: enc: noise on EncoderFeedback.Speed",
        *[f"[bench] {b}" for _, b, _ in expected],
    ]
    assert len(rec.scalars["residual/alarm"].t) == n
    np.testing.assert_array_equal(rec.scalars["controller/active"].period, np.arange(n))
