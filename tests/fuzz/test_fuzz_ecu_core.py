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
import numpy as np
import pytest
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


PERIODS = _periods(FIRST_MUTATED + 420)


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


# --- D10: genuine feedback replayed with a constant delay ------------------------------

PHASE_CURRENTS = CONTRACT.frame_id("PhaseCurrents")
FEEDBACK_IDS = {ENCODER, PHASE_CURRENTS}
SETPOINT = CONTRACT.frame_id("BenchSetpoint")
#: the replay starts here (in RUN, after the start-up)
REPLAY_FROM = FIRST_MUTATED + 10


def _delayed(d: int, start: int) -> list[tuple[float, list[can.Message]]]:
    """The golden stream behind a gateway that, from period *start* on, hands the ECU the
    feedback frames of period k - d instead of period k's (set-points pass unchanged)."""
    out = []
    for k, (t, frames) in enumerate(PERIODS):
        if k >= start:
            old = [_copy(f) for f in PERIODS[k - d][1] if f.arbitration_id in FEEDBACK_IDS]
            frames = old + [f for f in frames if f.arbitration_id not in FEEDBACK_IDS]
        out.append((t, frames))
    return out


_STARTED_BY_WINDOW: dict = {}


def _core_in_run(window: int):
    """A core with freshness window *window* stepped through the clean start-up, copied."""
    if window not in _STARTED_BY_WINDOW:
        core = EcuCore(PRESET, CONTRACT, 1e-3, freshness_window=window)
        for t, frames in PERIODS[:FIRST_MUTATED]:
            core.step(t, frames)
        _STARTED_BY_WINDOW[window] = core
    return copy.deepcopy(_STARTED_BY_WINDOW[window])


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
@pytest.mark.parametrize("d", [1, 7, 15, 16])
def test_a_constant_delay_replay_of_genuine_feedback_is_detected_in_time(ecu_frame_count, mode, d):
    """P01 alone keeps the ECU in RUN for ever under these replays (15 is one counter cycle,
    16 one freshness cycle). docs/safety.md gives the bounds checked here."""
    n = PRESET.safety.feedback_timeout_periods
    window = 0 if mode == "lockstep" else PRESET.safety.freshness_window_periods
    core = _core_in_run(window)
    states = {}
    dropped_at = {}
    for k, (t, frames) in enumerate(_delayed(d, REPLAY_FROM)[:REPLAY_FROM + 40]):
        if k < FIRST_MUTATED:
            continue
        s = core.step(t, frames).signals
        ecu_frame_count[0] += len(frames)
        states[k] = EcuState(int(s.state))
        dropped_at[k] = core.rejects.e2e_errors
    assert all(states[k] == EcuState.RUN for k in range(FIRST_MUTATED, REPLAY_FROM))
    assert dropped_at[REPLAY_FROM - 1] == 0
    # detected in the replay's first period: both feedback frames are dropped, by P01
    # (a repeated counter for d = 1 and 16, a counter jump for 7) or as stale (15: the
    # counter steps by one, only the freshness shows the age)
    assert dropped_at[REPLAY_FROM] == 2
    if mode == "lockstep":
        # whatever P01 lets through of the old stream, the freshness refuses
        assert core.rejects.stale > 0
    if d > window:
        # dropped like an E2E error: the n-th stale period trips the watchdog, and the
        # drive stays in the safe state (nothing here asks for a reset)
        first_safe = min(k for k, st in states.items() if st == EcuState.SAFE_STATE)
        assert first_safe == REPLAY_FROM + n - 1
        assert all(states[k] == EcuState.SAFE_STATE for k in states if k >= first_safe)
        assert core.fault_code.name in ("ENCODER_TIMEOUT", "CURRENT_TIMEOUT")
    else:
        # realtime, d <= window: the first d frames of each message are not newer than
        # the last one taken (counted); then the stream is a d-period transport delay,
        # which a realtime ECU cannot tell from the plant's own jitter
        assert all(st == EcuState.RUN for st in states.values())
        assert core.rejects.e2e_errors == 2 * d


def _jittered(extra_steps: dict[int, int]) -> list[tuple[float, list[can.Message]]]:
    """The golden stream as a realtime ECU steps on it: before period k, ``extra_steps[k]``
    steps on its own clock without frames (the plant's frames were late)."""
    out = []
    for k, (t, frames) in enumerate(PERIODS):
        out.extend((t, []) for _ in range(extra_steps.get(k, 0)))
        out.append((t, frames))
    return out


def test_realtime_jitter_of_the_ecus_steps_is_no_freshness_error(ecu_frame_count):
    """Own-clock steps (one, and two in a row) move the ECU's count ahead of the plant's:
    within the window nothing is stale and the drive stays in RUN; the lockstep check,
    exact, would refuse the same stream (so the window is what keeps realtime running)."""
    extra = {k: 1 for k in range(FIRST_MUTATED + 5, FIRST_MUTATED + WINDOW, 17)}
    extra[FIRST_MUTATED + 60] = 2
    stream = _jittered(extra)
    start = FIRST_MUTATED + sum(v for k, v in extra.items() if k < FIRST_MUTATED)
    for window, expect_stale in ((PRESET.safety.freshness_window_periods, False), (0, True)):
        core = _core_in_run(window)
        states = []
        for t, frames in stream[start:start + WINDOW + 10]:
            states.append(EcuState(int(core.step(t, frames).signals.state)))
            ecu_frame_count[0] += len(frames)
        assert (core.rejects.stale > 0) == expect_stale
        if not expect_stale:
            assert all(st == EcuState.RUN for st in states)


# --- D09: BenchSetpoint is E2E protected ----------------------------------------------

def _setpoint_periods() -> list[int]:
    return [k for k, (_, frames) in enumerate(PERIODS)
            if k >= FIRST_MUTATED and any(f.arbitration_id == SETPOINT for f in frames)]


def _with_setpoint(frames, new) -> list[can.Message]:
    return [new if f.arbitration_id == SETPOINT else f for f in frames]


def _acted_on(core) -> tuple:
    return (core.speed_ref, core.flux_ref, core.enable, core.mode, core.fdi_enable)


def test_a_bench_setpoint_with_any_single_flipped_bit_is_counted_and_never_acted_on():
    k = _setpoint_periods()[0]
    t, frames = PERIODS[k]
    genuine = next(f for f in frames if f.arbitration_id == SETPOINT)
    base = _core_in_run(0)
    for t0, f0 in PERIODS[FIRST_MUTATED:k]:
        base.step(t0, f0)
    for bit in range(64):
        core = copy.deepcopy(base)
        before = _acted_on(core)
        data = bytearray(genuine.data)
        data[bit // 8] ^= 1 << (bit % 8)
        core.step(t, _with_setpoint(frames, _copy(genuine, data=bytes(data))))
        assert _acted_on(core) == before, bit
        assert core.rejects.wrong_crc == 1, bit


def _in_safe_state():
    """A core put in the safe state by 5 periods without encoder frames; then the genuine
    stream again, so that the cause is gone. Returns the core and the next period."""
    core = _core_in_run(0)
    n = PRESET.safety.feedback_timeout_periods
    k = FIRST_MUTATED
    for k in range(FIRST_MUTATED, FIRST_MUTATED + n):
        t, frames = PERIODS[k]
        core.step(t, [f for f in frames if f.arbitration_id != ENCODER])
    assert core.state is EcuState.SAFE_STATE
    return core, k + 1


def _reset_requests(flip_only: bool):
    """The golden stream after the safe state, every BenchSetpoint asking for a reset:
    the ResetSafeState bit flipped in the genuine frame (CRC left as it was), or set and
    protected as the bench would send it."""
    core, k0 = _in_safe_state()
    tx = CONTRACT.transmitter("BenchSetpoint")
    states = []
    for k in range(k0, min(k0 + 60, len(PERIODS))):
        t, frames = PERIODS[k]
        out = []
        for f in frames:
            if f.arbitration_id == SETPOINT:
                if flip_only:
                    data = bytearray(f.data)
                    data[49 // 8] |= 1 << (49 % 8)  # BenchSetpoint_ResetSafeState
                    f = _copy(f, data=bytes(data))
                else:
                    v = CONTRACT.decode(f)
                    counter = int(v.pop("Counter"))
                    del v["CRC"]
                    v["ResetSafeState"] = 1.0
                    f = _copy(f, data=bytes(tx.pack_data(v, counter=counter)))
            out.append(f)
        states.append(EcuState(int(core.step(t, out).signals.state)))
    return core, states


def test_a_flipped_reset_bit_never_releases_the_safe_state():
    core, states = _reset_requests(flip_only=True)
    assert all(st == EcuState.SAFE_STATE for st in states)
    assert core.rejects.wrong_crc >= 5
    # the same requests sent as the bench sends them release it (the test can fail)
    core, states = _reset_requests(flip_only=False)
    assert states[-1] == EcuState.RUN and core.rejects.wrong_crc == 0


def test_a_flood_of_random_bench_setpoints_never_releases_the_safe_state(ecu_frame_count):
    """D09: before the E2E protection, the flood left the safe state 12-26 times in 400 periods."""
    rng = np.random.default_rng(9)
    core, k0 = _in_safe_state()
    before = _acted_on(core)
    periods = min(400, len(PERIODS) - k0)
    for k in range(k0, k0 + periods):
        t, frames = PERIODS[k]
        flood = [can.Message(arbitration_id=SETPOINT, is_extended_id=False,
                             data=bytes(rng.integers(0, 256, 8, dtype=np.uint8)))
                 for _ in range(3)]
        frames = [f for f in frames if f.arbitration_id != SETPOINT] + flood
        s = core.step(t, frames).signals
        ecu_frame_count[0] += len(frames)
        assert EcuState(int(s.state)) == EcuState.SAFE_STATE, k
    # a random frame passes CRC and counter about once in 2000: none reached the set-points
    assert _acted_on(core) == before
    assert core.rejects.e2e_errors >= 3 * periods - 5
