"""The ECU node's own Rerun logging lands in the run's recording under the bench's paths."""

from __future__ import annotations

import math

import numpy as np

from controller.core import EcuCore
from controller.preset import load_preset
from controller.rerun_trace import APPLICATION_ID, EcuRerun
from dbc import load_contract


def test_ecu_rows_and_decisions_read_back(tmp_path):
    from emulator.rerun_log import APPLICATION_ID as BENCH_APP, read_recording

    assert APPLICATION_ID == BENCH_APP  # one recording for both nodes
    wc = load_contract()
    core = EcuCore(load_preset("default"), wc, 1e-3)
    tx_set = wc.transmitter("BenchSetpoint")
    tx_enc, tx_cur = wc.transmitter("EncoderFeedback"), wc.transmitter("PhaseCurrents")
    rows = []
    for k in range(600):
        t = -0.3 + k * 1e-3
        # feedback for the first 200 periods only, then silence
        frames = [] if k >= 200 else [
            tx_enc.pack({"Position": 0, "Speed": 0.0, "Edges": 0}, timestamp=t),
            tx_cur.pack({"Ia": 0.0, "Ib": 0.0, "Ic": 0.0}, timestamp=t)]
        if k % 10 == 0:
            frames.append(tx_set.pack({"SpeedRef": 0.0, "FluxRef": 1.0, "Enable": 1,
                                       "ControllerMode": 0, "FdiEnable": 1}, timestamp=t))
        rows.append((k, core.step(t, frames).signals))
    path = tmp_path / "ecu.rrd"
    log = EcuRerun(f"save:{path}", "run-1")
    log.log_rows(rows[:400])
    log.log_rows(rows[400:])
    log.close()
    rec = read_recording(str(path))
    assert rec.recording_id == "run-1"
    state = rec.scalars["status/state"]
    assert len(state.t) == 600
    np.testing.assert_allclose(state.t, [r[1].t for r in rows])
    np.testing.assert_array_equal(state.values, [r[1].state for r in rows])
    speed = rec.scalars["speed/ref"]
    np.testing.assert_allclose(speed.values, [r[1].speed_ref * 60 / (2 * math.pi) for r in rows])
    # the feedback stops: the watchdog trips, a state change logged as an ECU event
    assert any("[ecu] state" in text for _, _, text in rec.events)
