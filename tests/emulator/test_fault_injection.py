"""Wire faults: each kind shows in the frames, and only inside its window."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from dbc import FrameStatus, load_contract
from emulator.fault_injection import FAULT_KINDS, FaultInjector
from emulator.plant import Measurements
from emulator.scenario import parse_scenario

TS = 1e-3
PREMAG = 0.1
DURATION = 1.0
START, STOP = 0.3, 0.6
#: periods k = 0 .. N-1 cover t = -PREMAG .. DURATION
N = int(round((PREMAG + DURATION) / TS))
ENC, CUR = 0x100, 0x101


@pytest.fixture(scope="module")
def wc():
    return load_contract()


def measurements(t: float) -> Measurements:
    """Smooth made-up sensor readings, so that every period differs from the last."""
    speed = 100.0 + 20.0 * math.sin(7.0 * t)
    position = int(8192 * 15.0 * (t + PREMAG)) + 65000  # wraps past 2^16 during the run
    ia = 5.0 * math.sin(300.0 * t)
    ib = 5.0 * math.sin(300.0 * t - 2.0944)
    return Measurements(t, position, speed, 40 + int(10 * math.sin(t)), ia, ib, -ia - ib)


def scenario(wc, *faults, seed=5):
    data = {
        "duration": DURATION,
        "premagnetisation": PREMAG,
        "seed": seed,
        "setpoints": {"speed_ref": 100.0, "flux_ref": 1.0},
        "faults": [dict(f) for f in faults],
    }
    return parse_scenario(data, Path("test.toml"), contract=wc)


def fault(kind, message="EncoderFeedback", signal=None, **params):
    f = {"kind": kind, "message": message, "start": START, "stop": STOP, **params}
    if signal:
        f["signal"] = signal
    return f


def run(wc, *faults, seed=5):
    """Frames of every period: list (one entry per k) of lists of can.Message."""
    s = scenario(wc, *faults, seed=seed)
    inj = FaultInjector.from_scenario(s, contract=wc)
    times = [s.time_of(k) for k in range(N)]
    return times, [inj.frames(k, t, measurements(t)) for k, t in enumerate(times)]


def key(frames):
    return [(m.arbitration_id, m.dlc, bytes(m.data), m.timestamp) for m in frames]


@pytest.fixture(scope="module")
def clean(wc):
    return run(wc)[1]


def in_window(t):
    return START - 1e-9 <= t < STOP - 1e-9


def split(times, got, clean):
    """Assert frames outside the window are the fault-free ones; return the in-window pairs."""
    inside = []
    for t, a, b in zip(times, got, clean):
        if in_window(t):
            inside.append((t, a, b))
        else:
            assert key(a) == key(b), f"t = {t:.3f}: frames differ outside the fault window"
    assert inside
    return inside


def decoded(wc, frames, frame_id):
    return [wc.decode(m) for m in frames if m.arbitration_id == frame_id]


def test_no_fault_frames_are_valid_and_carry_the_measurements(wc, clean):
    rx = wc.receiver()
    for k, frames in enumerate(clean):
        t = k * TS - PREMAG
        assert [m.arbitration_id for m in frames] == [ENC, CUR]
        results = [rx.check(m) for m in frames]
        assert all(r.status is FrameStatus.OK for r in results), [r.detail for r in results]
        enc = results[0].values
        m = measurements(t)
        assert enc["Speed"] == pytest.approx(m.encoder_speed, abs=0.006)
        assert enc["Position"] == m.position_count % 65536
        assert results[1].values["Ia"] == pytest.approx(m.ia, abs=0.0006)
        assert frames[0].timestamp == t


# (fault, check of one in-window EncoderFeedback/PhaseCurrents pair) for every kind

SIGNAL_CASES = {
    "bias": (fault("bias", signal="Speed", offset=5.0), lambda f, c, t: f["Speed"] - c["Speed"] == pytest.approx(5.0, abs=0.011)),
    "gain": (fault("gain", signal="Speed", factor=0.5), lambda f, c, t: f["Speed"] == pytest.approx(0.5 * c["Speed"], abs=0.011)),
    "drift": (fault("drift", signal="Speed", rate=10.0), lambda f, c, t: f["Speed"] - c["Speed"] == pytest.approx(10.0 * (t - START), abs=0.011)),
    "stuck-value": (fault("stuck", signal="Speed", value=42.0), lambda f, c, t: f["Speed"] == pytest.approx(42.0)),
}


@pytest.mark.parametrize("case", SIGNAL_CASES, ids=list(SIGNAL_CASES))
def test_signal_fault_changes_the_value_with_valid_e2e(wc, clean, case):
    spec, check = SIGNAL_CASES[case]
    times, got = run(wc, spec)
    rx = wc.receiver()
    for frames in got:
        assert all(rx.check(m).status is FrameStatus.OK for m in frames)
    for t, a, b in split(times, got, clean):
        (fa,), (fb,) = decoded(wc, a, ENC), decoded(wc, b, ENC)
        assert check(fa, fb, t), (t, fa, fb)
        # the other signals and the other message are untouched
        assert fa["Position"] == fb["Position"]
        assert key(a[1:]) == key(b[1:])


def test_noise_has_the_given_sigma_and_valid_e2e(wc, clean):
    times, got = run(wc, fault("noise", signal="Speed", sigma=10.0))
    inside = split(times, got, clean)
    err = np.array([decoded(wc, a, ENC)[0]["Speed"] - decoded(wc, b, ENC)[0]["Speed"] for _, a, b in inside])
    assert abs(err.mean()) < 2.0
    assert 8.5 < err.std() < 11.5
    rx = wc.receiver()
    assert all(rx.check(m).status is FrameStatus.OK for frames in got for m in frames)


def test_stuck_without_value_holds_the_value_at_fault_start(wc, clean):
    times, got = run(wc, fault("stuck", signal="Speed"))
    inside = split(times, got, clean)
    first = decoded(wc, inside[0][2], ENC)[0]["Speed"]
    assert {decoded(wc, a, ENC)[0]["Speed"] for _, a, _ in inside} == {first}
    # the clean speed does move inside the window, so holding it is visible
    assert decoded(wc, inside[-1][2], ENC)[0]["Speed"] != first


@pytest.mark.parametrize("sig", ["Ia", "Ib", "Ic"])
def test_phase_current_faults(wc, clean, sig):
    for spec, check in (
        (fault("bias", "PhaseCurrents", sig, offset=1.5), lambda f, c: f - c == pytest.approx(1.5, abs=0.0011)),
        (fault("stuck", "PhaseCurrents", sig, value=-2.0), lambda f, c: f == pytest.approx(-2.0)),
        (fault("noise", "PhaseCurrents", sig, sigma=0.5), lambda f, c: abs(f - c) < 5 * 0.5),
    ):
        times, got = run(wc, spec)
        inside = split(times, got, clean)
        diffs = 0
        for _, a, b in inside:
            (fa,), (fb,) = decoded(wc, a, CUR), decoded(wc, b, CUR)
            assert check(fa[sig], fb[sig])
            diffs += fa[sig] != fb[sig]
            assert key(a[:1]) == key(b[:1])  # EncoderFeedback untouched
        assert diffs > len(inside) // 2


def test_position_fault_wraps_like_the_counter(wc, clean):
    times, got = run(wc, fault("bias", signal="Position", offset=1000.0))
    for t, a, b in split(times, got, clean):
        fa, fb = decoded(wc, a, ENC)[0], decoded(wc, b, ENC)[0]
        assert fa["Position"] == (fb["Position"] + 1000) % 65536


def test_intermittent_gate_turns_a_fault_on_and_off(wc, clean):
    spec = fault("bias", signal="Speed", offset=5.0, intermittent={"period": 0.1, "duty": 0.3})
    times, got = run(wc, spec)
    inside = split(times, got, clean)
    on = [decoded(wc, a, ENC)[0]["Speed"] != decoded(wc, b, ENC)[0]["Speed"] for _, a, b in inside]
    expected = [((t - START + 1e-9) % 0.1) < 0.03 for t, _, _ in inside]
    assert on == expected
    assert sum(on) == pytest.approx(0.3 * len(on), abs=3)


def test_dropout_burst_drops_every_frame_in_the_window(wc, clean):
    times, got = run(wc, fault("dropout"))
    for t, a, b in split(times, got, clean):
        assert [m.arbitration_id for m in a] == [CUR]
        assert key(a) == key(b[1:])
    # the alive counter ran on under the gap (split() compared the frames after it)


def test_dropout_rate_is_seeded(wc, clean):
    times, got = run(wc, fault("dropout", rate=0.5))
    inside = split(times, got, clean)
    dropped = [len(a) == 1 for _, a, _ in inside]
    assert 0.35 < np.mean(dropped) < 0.65
    again = run(wc, fault("dropout", rate=0.5))[1]
    assert [key(f) for f in again] == [key(f) for f in got]  # same seed, same frames
    other = run(wc, fault("dropout", rate=0.5), seed=6)[1]
    assert [len(f) for f in other] != [len(f) for f in got]


def test_delay_sends_stale_frames_late(wc, clean):
    times, got = run(wc, fault("delay", periods=3))
    inside = split(times, got, clean)
    for i, (t, a, b) in enumerate(inside):
        enc = [m for m in a if m.arbitration_id == ENC]
        if i < 3:
            assert enc == []  # the first periods only fill the queue
            continue
        (m,) = enc
        late = inside[i - 3][2][0]
        assert bytes(m.data) == bytes(late.data)  # the data of 3 periods ago, its own counter
        assert m.timestamp == t  # sent now


def test_counter_frozen_is_seen_as_repeated(wc, clean):
    times, got = run(wc, fault("counter_frozen"))
    inside = split(times, got, clean)
    counters = {a[0].data[1] & 0x0F for _, a, _ in inside}
    assert counters == {inside[0][2][0].data[1] & 0x0F}
    rx = wc.receiver()
    statuses = [rx.check(m).status for _, a, _ in inside for m in a[:1]]
    assert statuses.count(FrameStatus.REPEATED) == len(inside) - 1


def test_counter_frozen_at_a_given_value(wc, clean):
    times, got = run(wc, fault("counter_frozen", value=15))
    rx = wc.receiver()
    for t, a, b in split(times, got, clean):
        assert a[0].data[1] & 0x0F == 15
        assert rx.check(a[0]).status is FrameStatus.OUT_OF_RANGE


def test_counter_skip_is_seen_as_wrong_sequence(wc, clean):
    times, got = run(wc, fault("counter_skip", step=3))
    inside = split(times, got, clean)
    counters = [a[0].data[1] & 0x0F for _, a, _ in inside]
    assert all((b - a) % 15 == 3 for a, b in zip(counters, counters[1:]))
    rx = wc.receiver(max_delta_counter=1)
    statuses = [rx.check(m).status for frames in got for m in frames[:1]]
    # Without resynchronisation (AUTOSAR P01) the reference stays the last
    # frame before the window: the jumps 3, 6, 9, 12, 0 (mod 15) are each a
    # wrong sequence or a repetition, never usable
    refused = statuses.count(FrameStatus.WRONG_SEQUENCE) + statuses.count(FrameStatus.REPEATED)
    assert refused >= len(inside) - 1
    assert statuses.count(FrameStatus.WRONG_SEQUENCE) >= 3 * (len(inside) - 1) // 5


def test_bit_flips_fail_the_crc(wc, clean):
    for spec in (fault("bit_flip", bits=[17, 40]), fault("bit_flip", count=2)):
        times, got = run(wc, spec)
        rx = wc.receiver()
        for t, a, b in split(times, got, clean):
            flipped = int.from_bytes(a[0].data, "little") ^ int.from_bytes(b[0].data, "little")
            assert bin(flipped).count("1") == 2
            if "bits" in spec:
                assert flipped == (1 << 17) | (1 << 40)
            assert rx.check(a[0]).status is FrameStatus.WRONG_CRC


@pytest.mark.parametrize("dlc", [0, 5])
def test_wrong_length(wc, clean, dlc):
    times, got = run(wc, fault("wrong_length", "PhaseCurrents", dlc=dlc))
    rx = wc.receiver()
    for t, a, b in split(times, got, clean):
        assert a[1].dlc == dlc and bytes(a[1].data) == bytes(b[1].data)[:dlc]
        assert rx.check(a[1]).status is FrameStatus.WRONG_LENGTH


def test_foreign_id(wc, clean):
    times, got = run(wc, fault("foreign_id", arbitration_id=0x123))
    rx = wc.receiver()
    for t, a, b in split(times, got, clean):
        assert a[0].arbitration_id == 0x123 and bytes(a[0].data) == bytes(b[0].data)
        assert rx.check(a[0]).status is FrameStatus.UNKNOWN_ID


def test_every_kind_has_a_test():
    covered = {"noise", "bias", "gain", "drift", "stuck", "dropout", "delay", "counter_frozen",
               "counter_skip", "bit_flip", "wrong_length", "foreign_id"}
    assert covered == set(FAULT_KINDS)


def test_adding_a_fault_keeps_the_others_noise(wc):
    noise = fault("noise", signal="Speed", sigma=10.0)
    _, alone = run(wc, noise)
    _, with_more = run(wc, noise, fault("noise", "PhaseCurrents", "Ia", sigma=1.0))
    assert [key(f[:1]) for f in alone] == [key(f[:1]) for f in with_more]
    _, reseeded = run(wc, noise, seed=6)
    assert [key(f[:1]) for f in alone] != [key(f[:1]) for f in reseeded]


def test_active_names_the_faults_in_their_windows(wc):
    s = scenario(wc, dict(fault("bias", signal="Speed", offset=1.0), name="b"),
                 dict(fault("dropout", "PhaseCurrents"), name="d", start=0.5, stop=0.9))
    inj = FaultInjector.from_scenario(s, contract=wc)
    assert inj.active(0.2) == []
    assert inj.active(0.3) == ["b"]
    assert inj.active(0.55) == ["b", "d"]
    assert inj.active(0.6) == ["d"]
    assert inj.active(0.95) == []


def test_fault_to_the_end_of_the_run(wc):
    s = scenario(wc, {"kind": "bias", "message": "EncoderFeedback", "signal": "Speed",
                      "start": 0.9, "offset": 1.0})
    inj = FaultInjector.from_scenario(s, contract=wc)
    assert inj.active(DURATION) == [s.faults[0].name]


@pytest.mark.parametrize("faults", [
    (),
    (fault("noise", signal="Speed", sigma=2.0),),
    (fault("stuck", message="PhaseCurrents", signal="Ia"), fault("bias", signal="Position",
                                                                  offset=60000.0)),
    (fault("counter_frozen", value=15), fault("drift", message="PhaseCurrents", signal="Ib",
                                              rate=3.0)),
    (fault("counter_skip", step=3), fault("dropout", message="PhaseCurrents", rate=0.5)),
    (fault("delay", periods=2), fault("gain", signal="Edges", factor=-3.0)),
], ids=["none", "noise", "stuck+bias", "frozen+drift", "skip+dropout", "delay+gain"])
def test_compiled_packers_give_the_reference_frames(wc, monkeypatch, faults):
    """The injector's compiled packers against Transmitter.pack from a dict, byte for byte."""
    from emulator import fault_injection

    got = {}
    for compiled in (True, False):
        monkeypatch.setattr(fault_injection, "COMPILED_FRAMES", compiled)
        got[compiled] = [key(f) for f in run(wc, *faults)[1]]
    assert got[True] == got[False]
