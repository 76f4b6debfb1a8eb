"""The ECU core fed mutated frame streams: no exception, commands always inside the DBC
ranges and the preset's current limit, and the safe state within the documented
number of periods (``safety.feedback_timeout_periods``) of bad feedback.

The stream is the golden bench log's (the ECU's inputs of each period, grouped
on SimSync); hypothesis mutates frames of a window of periods after the
start-up: drop, duplicate, flip a bit, replace the data, change the length or
the identifier, delay into the next period, or replay an older frame.
"""

from __future__ import annotations

import copy
import gzip
import io
import math
from pathlib import Path

import can
import cantools
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from controller.core import EcuCore
from controller.preset import load_preset
from controller.safety import EcuState
from dbc import load_contract

GOLDEN = Path(__file__).resolve().parents[1] / "data" / "replay" / "golden-short-noise.log.gz"
CONTRACT = load_contract()
DB = cantools.database.load_file(str(CONTRACT.path))
PRESET = load_preset("default")
SYNC = CONTRACT.frame_id("SimSync")
INPUTS = {CONTRACT.frame_id(n) for n in ("EncoderFeedback", "PhaseCurrents", "BenchSetpoint")}
ENCODER = CONTRACT.frame_id("EncoderFeedback")
COMMAND = DB.get_message_by_name("DriveCommand")
SETTINGS = settings(max_examples=60, deadline=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture,
                                           HealthCheck.too_slow])
#: the run is in RUN from here (pre-magnetisation ends at period 300)
FIRST_MUTATED = 320
WINDOW = 80


def _periods(n: int) -> list[tuple[float, list[can.Message]]]:
    text = gzip.decompress(GOLDEN.read_bytes()).decode()
    out, pending = [], []
    for msg in can.CanutilsLogReader(io.StringIO(text)):
        if msg.arbitration_id == SYNC:
            out.append((msg.timestamp - 1000.0, pending))
            pending = []
            if len(out) == n:
                break
        elif msg.arbitration_id in INPUTS and not msg.is_rx:
            pending.append(msg)
    return out


PERIODS = _periods(FIRST_MUTATED + WINDOW + 10)


def _copy(msg, **kw):
    fields = dict(timestamp=msg.timestamp, arbitration_id=msg.arbitration_id,
                  is_extended_id=msg.is_extended_id, data=bytes(msg.data))
    fields.update(kw)
    return can.Message(**fields)


mutation = st.tuples(
    st.integers(0, WINDOW - 1),                  # period in the window
    st.integers(0, 3),                           # frame of that period
    st.sampled_from(["drop", "duplicate", "flip", "data", "length", "id", "delay", "replay"]),
    st.integers(0, 2**31),                       # the mutation's parameter
)


def _core_at_first_mutated():
    """A core stepped through the clean start-up, copied for each example (the start-up
    is the same for all of them and costs most of an example's periods)."""
    if not _STARTED:
        core = EcuCore(PRESET, CONTRACT, 1e-3)
        for t, frames in PERIODS[:FIRST_MUTATED]:
            core.step(t, frames)
        _STARTED.append(core)
    return copy.deepcopy(_STARTED[0])


_STARTED: list = []


def _mutated(mutations) -> list[tuple[float, list[can.Message]]]:
    periods = [(t, list(f)) for t, f in PERIODS]
    base = FIRST_MUTATED
    for offset, index, op, x in sorted(mutations):
        t, frames = periods[base + offset]
        if not frames:
            continue
        i = index % len(frames)
        msg = frames[i]
        if op == "drop":
            del frames[i]
        elif op == "duplicate":
            frames.insert(i, _copy(msg))
        elif op == "flip":
            data = bytearray(msg.data)
            if data:
                bit = x % (8 * len(data))
                data[bit // 8] ^= 1 << (bit % 8)
            frames[i] = _copy(msg, data=bytes(data))
        elif op == "data":
            frames[i] = _copy(msg, data=x.to_bytes(8, "little") if x % 2 else bytes(8))
        elif op == "length":
            frames[i] = _copy(msg, data=bytes(msg.data)[:x % 9] + bytes(max(0, x % 3 - 2)))
        elif op == "id":
            frames[i] = _copy(msg, arbitration_id=x % 0x800)
        elif op == "delay":
            periods[base + offset + 1][1].insert(0, frames.pop(i))
        elif op == "replay":
            old = periods[base + offset - 1 - x % 50][1]
            if old:
                frames.insert(i, _copy(old[x % len(old)]))
    return periods


def _check_command(frames) -> None:
    for f in frames:
        if f.arbitration_id != COMMAND.frame_id:
            continue
        v = COMMAND.decode(bytes(f.data), decode_choices=False)
        for sig in COMMAND.signals:
            if sig.minimum is not None:
                assert sig.minimum <= v[sig.name] <= sig.maximum, sig.name
        isd, isq = v["DriveCommand_IsdRef"], v["DriveCommand_IsqRef"]
        # the packed values are rounded to 1 mA
        assert math.hypot(isd, isq) <= PRESET.limits.current_max + 2e-3


@SETTINGS
@given(st.lists(mutation, max_size=40))
def test_mutated_streams_keep_the_commands_in_range(ecu_frame_count, mutations):
    core = _core_at_first_mutated()
    for t, frames in _mutated(mutations)[FIRST_MUTATED:]:
        result = core.step(t, frames)
        ecu_frame_count[0] += len(frames)
        _check_command(result.frames)
        assert all(math.isfinite(x) for x in result.signals)


@SETTINGS
@given(st.integers(0, WINDOW - 20), st.sampled_from(["drop", "flip", "length", "replay"]),
       st.integers(0, 2**31))
def test_bad_encoder_feedback_reaches_the_safe_state_in_time(ecu_frame_count, start, how, x):
    core = _core_at_first_mutated()
    n = PRESET.safety.feedback_timeout_periods
    periods = _mutated([])
    bad_from = FIRST_MUTATED + start
    for k, (t, frames) in enumerate(periods[:bad_from + n + 1]):
        if k < FIRST_MUTATED:
            continue
        if k >= bad_from:
            frames = list(frames)
            for i, msg in enumerate(frames):
                if msg.arbitration_id != ENCODER:
                    continue
                if how == "drop":
                    frames[i] = None
                elif how == "flip":
                    data = bytearray(msg.data)
                    bit = x % 64
                    data[bit // 8] ^= 1 << (bit % 8)
                    frames[i] = _copy(msg, data=bytes(data))
                elif how == "length":
                    frames[i] = _copy(msg, data=bytes(msg.data)[:x % 8])
                else:  # the frame of the period before bad_from, again and again
                    frames[i] = _copy(periods[bad_from - 1][1][0])
            frames = [f for f in frames if f is not None]
        result = core.step(t, frames)
        ecu_frame_count[0] += len(frames)
        state = EcuState(int(result.signals.state))
        if k < bad_from:
            assert state == EcuState.RUN
        elif k == bad_from + n - 1:
            # the n-th period without a usable encoder frame trips the watchdog
            assert state == EcuState.SAFE_STATE, (k - bad_from, state)
