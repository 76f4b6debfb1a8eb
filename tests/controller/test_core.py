"""EcuCore: frame cadence, integrity checks, feedback timeout and the safe state."""

from __future__ import annotations


import can

import pytest

from controller.core import EcuCore
from controller.ftc import SwitchReason
from controller.preset import load_preset
from controller.safety import EcuState, FaultCode
from dbc import load_contract
from dbc.e2e import protect_p01

TS = 1e-3
N_TIMEOUT = load_preset("default").safety.feedback_timeout_periods


class Feeder:
    """Valid emulator/bench traffic at a constant operating point."""

    def __init__(self, wc, speed=100.0):
        self.wc = wc
        self.enc = wc.transmitter("EncoderFeedback")
        self.cur = wc.transmitter("PhaseCurrents")
        self.bench = wc.transmitter("BenchSetpoint")
        self.speed = speed
        self.setpoint = {"SpeedRef": speed, "FluxRef": 1.0, "Enable": 1, "ResetSafeState": 0,
                         "ControllerMode": 0, "FdiEnable": 1}

    def encoder(self, t, **over):
        values = {"Position": 0, "Speed": self.speed, "Edges": 0}
        counter = over.pop("counter", None)
        values.update(over)
        return self.enc.pack(values, timestamp=t, counter=counter)

    def currents(self, t):
        return self.cur.pack({"Ia": 5.0, "Ib": -2.5, "Ic": -2.5}, timestamp=t)

    def setpoints(self, t, **over):
        return self.bench.pack({**self.setpoint, **over}, timestamp=t)

    def period(self, t, k, encoder=True, currents=True):
        # a frame that is missing was lost on the wire: the plant made it (its
        # period index, counter and freshness, went on), the ECU never sees it
        frames = [self.encoder(t), self.currents(t)]
        frames = [f for f, sent in zip(frames, (encoder, currents)) if sent]
        if k % 10 == 0:
            frames.append(self.setpoints(t))
        return frames


@pytest.fixture()
def rig():
    wc = load_contract()
    core = EcuCore(load_preset("default"), wc, TS)
    return wc, core, Feeder(wc)


def _run(core, feeder, k0, n, **kw):
    out = []
    for k in range(k0, k0 + n):
        out.append(core.step(k * TS, feeder.period(k * TS, k, **kw)))
    return out


def _names(wc, result):
    return [wc.name_of(m.arbitration_id) for m in result.frames]


def test_frame_cadence_and_shared_counter(rig):
    wc, core, feeder = rig
    results = _run(core, feeder, 0, 201)
    for k, res in enumerate(results):
        names = _names(wc, res)
        # the command pair closes the period on the wire
        assert names[-2:] == ["DriveCommand", "DriveFrame"]
        if k % 10 == 0:
            assert "EcuStatus" in names
        assert ("EcuFdi" in names) == (k % 10 == 0)
        assert ("EcuDiagnostics" in names) == (k % 100 == 0)
        cmd = wc.decode(res.frames[-2])
        frm = wc.decode(res.frames[-1])
        assert cmd["Counter"] == frm["Counter"] == k % 15
        assert cmd["Theta"] == pytest.approx(res.signals.theta, abs=1e-4)
        assert frm["OmegaFrame"] == pytest.approx(res.signals.omega_frame, abs=0.011)
    assert results[-1].signals.state == EcuState.RUN
    # Every outgoing frame passes an independent receiver's E2E check.
    rx = wc.receiver()
    for res in results:
        for m in res.frames:
            assert rx.check(m).usable


def test_magnetising_before_t0_with_zero_speed_ref(rig):
    wc, core, feeder = rig
    for k in range(-300, 0):
        s = core.step(k * TS, feeder.period(k * TS, k)).signals
        if k > -299:
            assert s.state == EcuState.MAGNETISING and s.speed_ref == 0.0
    # Flux is being built (d-current commanded); the fed currents are not a plant.
    assert s.isd_ref > 0.0
    assert core.step(0.0, feeder.period(0.0, 0)).signals.state == EcuState.RUN


def test_bad_frames_are_counted_and_never_reach_the_control_law(rig):
    wc, core, feeder = rig
    _run(core, feeder, 0, 50)
    t = 50 * TS
    bad_speed = 300.0   # above speed_max: used by mistake it would trip OVERSPEED
    good = feeder.encoder(t)
    c = feeder.enc.last_counter
    crc = feeder.encoder(t, Speed=bad_speed, counter=(c + 1) % 15)
    crc.data[0] ^= 0xFF
    repeated = feeder.encoder(t, Speed=bad_speed, counter=c)
    short = can.Message(arbitration_id=good.arbitration_id, data=bytes(good.data[:6]), dlc=6,
                        is_extended_id=False, timestamp=t)
    foreign = can.Message(arbitration_id=0x123, data=bytes(8), is_extended_id=False, timestamp=t)
    out_of_range = feeder.setpoints(t, SpeedRef=bad_speed)
    out_of_range.data[6] |= 0b1100   # ControllerMode raw 3, outside 0..2, CRC made valid
    out_of_range.data[:] = protect_p01(out_of_range.data, wc.data_id("BenchSetpoint"))
    frames = [good, crc, repeated, short, foreign, out_of_range, feeder.currents(t)]
    s = core.step(t, frames).signals
    assert s.speed_meas == pytest.approx(100.0) and s.speed_ref == pytest.approx(100.0)
    assert s.state == EcuState.RUN and s.fault_code == FaultCode.NONE
    rej = core.rejects
    assert (rej.wrong_crc, rej.repeated, rej.wrong_length, rej.unknown_id, rej.out_of_range) \
        == (1, 1, 1, 1, 1)
    # Skipped counters: a jump beyond max_delta_counter is WRONG_SEQUENCE.
    k = 51
    feeder.encoder(k * TS)  # the plant's frame of period 51, replaced on the wire by:
    skipped = feeder.encoder(k * TS, Speed=bad_speed, counter=(feeder.enc.counter + 5) % 15)
    s = core.step(k * TS, [skipped, feeder.currents(k * TS)]).signals
    assert rej.wrong_sequence == 1 and s.speed_meas == pytest.approx(100.0)
    assert s.e2e_errors == 5   # unknown identifiers are counted apart
    # The counts go out in EcuDiagnostics (period 100).
    results = _run(core, feeder, 52, 49)
    diag = next(m for m in results[-1].frames if wc.name_of(m.arbitration_id) == "EcuDiagnostics")
    d = wc.decode(diag)
    assert (d["WrongCrc"], d["Repeated"], d["WrongLength"], d["UnknownId"], d["OutOfRange"]) \
        == (1, 1, 1, 1, 1)
    assert d["WrongSequence"] >= 1
    assert all(r.signals.fault_code == FaultCode.NONE for r in results)


@pytest.mark.parametrize("missing, code", [("encoder", FaultCode.ENCODER_TIMEOUT),
                                           ("currents", FaultCode.CURRENT_TIMEOUT)])
def test_feedback_timeout_enters_safe_state_within_n_periods(rig, missing, code):
    wc, core, feeder = rig
    _run(core, feeder, 0, 100)
    states = []
    torques = []
    enables = []
    for k in range(100, 400):
        kw = {missing: False}
        s = core.step(k * TS, feeder.period(k * TS, k, **kw)).signals
        states.append(s.state)
        torques.append(s.torque_ref)
        enables.append(s.enable)
    first_safe = states.index(EcuState.SAFE_STATE)
    assert first_safe == N_TIMEOUT - 1          # the N-th missing period
    assert all(st == EcuState.RUN for st in states[:first_safe])
    assert core.fault_code is code
    # Torque ramped to zero at the preset rate, then pulses off.
    ramp = load_preset("default").safety.torque_ramp_rate * TS
    mags = [abs(x) for x in torques[first_safe:]]
    assert all(b <= a + 1e-12 and a - b <= ramp + 1e-9 for a, b in zip(mags, mags[1:]))
    assert mags[-1] == 0.0 and enables[-1] == 0.0
    # Feedback back: still safe until the reset edge.
    res = _run(core, feeder, 400, 20)
    assert all(r.signals.state == EcuState.SAFE_STATE for r in res)
    assert res[-1].signals.switch_reason == SwitchReason.SAFE_STATE
    status = next(m for r in res for m in r.frames if wc.name_of(m.arbitration_id) == "EcuStatus")
    assert wc.decode(status)["FaultCode"] == code
    # the reset is a repeated request: RESET_CONFIRM_FRAMES BenchSetpoints with the bit
    from controller.core import RESET_CONFIRM_FRAMES

    for i in range(RESET_CONFIRM_FRAMES):
        assert core.state is EcuState.SAFE_STATE
        t = (420 + 10 * i) * TS
        s = core.step(t, [feeder.encoder(t), feeder.currents(t),
                          feeder.setpoints(t, ResetSafeState=1)]).signals
    assert s.state == EcuState.RUN and s.fault_code == FaultCode.NONE


def test_one_corrupted_setpoint_frame_never_releases_the_safe_state(rig):
    """D09: BenchSetpoint has no E2E protection; one frame with the reset bit is not a reset."""
    from controller.core import RESET_CONFIRM_FRAMES

    wc, core, feeder = rig
    _run(core, feeder, 0, 20)
    _run(core, feeder, 20, N_TIMEOUT, encoder=False)
    assert core.state is EcuState.SAFE_STATE
    _run(core, feeder, 20 + N_TIMEOUT, 20)  # the cause is gone
    for k in range(40 + N_TIMEOUT, 240, 10):
        # every other setpoint frame has the bit flipped: never RESET_CONFIRM_FRAMES in a row
        bit = (k // 10) % 2
        core.step(k * TS, [feeder.encoder(k * TS), feeder.currents(k * TS),
                           feeder.setpoints(k * TS, ResetSafeState=bit)])
    assert core.state is EcuState.SAFE_STATE
    # a confirmed request while the encoder is still missing is refused
    for i in range(RESET_CONFIRM_FRAMES):
        k = 300 + 10 * i
        core.step(k * TS, [feeder.currents(k * TS), feeder.setpoints(k * TS, ResetSafeState=1)])
    assert core.state is EcuState.SAFE_STATE and core.safety.refused_resets == 1
    # after a refusal nothing happens by itself: a new request is needed
    _run(core, feeder, 330, 20)
    assert core.state is EcuState.SAFE_STATE


def test_held_value_used_while_missing(rig):
    wc, core, feeder = rig
    _run(core, feeder, 0, 20)
    feeder.speed = 50.0
    s = core.step(20 * TS, feeder.period(20 * TS, 20, encoder=False)).signals
    assert s.speed_meas == pytest.approx(100.0) and s.state == EcuState.RUN


def test_overspeed_trips(rig):
    wc, core, feeder = rig
    _run(core, feeder, 0, 20)
    feeder.speed = 260.0
    s = core.step(20 * TS, feeder.period(20 * TS, 20)).signals
    assert s.state == EcuState.SAFE_STATE and s.fault_code == FaultCode.OVERSPEED


def test_disable_and_forced_controller(rig):
    wc, core, feeder = rig
    _run(core, feeder, 0, 20)
    t = 20 * TS
    s = core.step(t, [feeder.encoder(t), feeder.currents(t),
                      feeder.setpoints(t, ControllerMode=2)]).signals
    assert s.active_controller == 2 and s.switch_reason == SwitchReason.FORCED_BY_BENCH
    assert s.torque_ref == pytest.approx(s.torque_k2)
    t = 21 * TS
    s = core.step(t, [feeder.encoder(t), feeder.currents(t), feeder.setpoints(t, Enable=0)]).signals
    assert s.state == EcuState.DISABLED and s.enable == 0.0 and s.isq_ref == 0.0


def test_orientation_from_observer_only_in_k2(tmp_path):
    from controller.preset import PRESET_DIR

    text = (PRESET_DIR / "designed.toml").read_text(encoding="utf-8")
    text = text.replace("[limits]", '[foc]\norientation_speed = "observer_when_k2"\n'
                                    'observer_bandwidth = 30.0\n\n[limits]')
    path = tmp_path / "obs.toml"
    path.write_text(text, encoding="utf-8")
    wc = load_contract()
    plain = EcuCore(load_preset("designed"), wc, TS)
    obs = EcuCore(load_preset(path), wc, TS)
    fa, fb = Feeder(wc), Feeder(wc)
    for k in range(30):
        sa = plain.step(k * TS, fa.period(k * TS, k)).signals
        sb = obs.step(k * TS, fb.period(k * TS, k)).signals
        assert sb.omega_frame == sa.omega_frame          # K1: measured speed in both
    fa.setpoint["ControllerMode"] = fb.setpoint["ControllerMode"] = 2
    for k in range(30, 60):
        sa = plain.step(k * TS, fa.period(k * TS, k)).signals
        sb = obs.step(k * TS, fb.period(k * TS, k)).signals
    assert sb.active_controller == 2 and sb.omega_frame != pytest.approx(sa.omega_frame)


def test_core_switches_to_k2_exactly_hold_time_after_the_alarm(rig):
    import numpy as np

    wc, core, feeder = rig
    hold = load_preset("default").ftc.hold_time
    rng = np.random.default_rng(5)
    k_noise = 300
    n_hold = int(round(hold / TS))
    alarm_k = switch_k = None
    for k in range(k_noise + n_hold + 100):
        feeder.speed = 100.0 + (rng.normal(0.0, 10.0) if k >= k_noise else 0.0)
        s = core.step(k * TS, feeder.period(k * TS, k)).signals
        # The rig has no plant: a speed of 100 rad/s from the first frame is a
        # start-up transient for the observer; it must have died out by k = 200.
        if 200 <= k < k_noise:
            assert not s.alarm
        if s.alarm and alarm_k is None and k >= k_noise:
            alarm_k = k
        if s.active_controller == 2 and switch_k is None:
            switch_k = k
            assert s.switch_reason == SwitchReason.ALARM_HOLD_ELAPSED
            assert s.bump == pytest.approx(s.torque_k2 - s.torque_k1)
    assert alarm_k is not None and k_noise <= alarm_k < k_noise + 50
    assert switch_k - alarm_k == n_hold


def test_status_is_sent_in_the_period_a_decision_changes(rig):
    """Off-cycle EcuStatus: the bus shows a state change to the control period."""
    wc, core, feeder = rig
    results = _run(core, feeder, 0, 201)
    previous = None
    changes = 0
    for k, res in enumerate(results):
        s = res.signals
        decision = (s.active_controller, s.alarm, s.state, s.fault_code)
        names = _names(wc, res)
        if previous is not None and decision != previous:
            changes += 1
            assert "EcuStatus" in names, f"no EcuStatus in period {k} where {previous} -> {decision}"
            status = wc.decode(res.frames[names.index("EcuStatus")])
            assert status["State"] == s.state
        elif k % 10:
            assert "EcuStatus" not in names
        previous = decision
    assert changes >= 1  # the run goes through MAGNETISING -> RUN at least


def _angle_errors(preset, omega: float = 150.0, n: int = 800):
    """Frame angle minus p theta_m over n periods of a rotor at omega (rad/s), no current."""
    import math

    import numpy as np

    wc = load_contract()
    core = EcuCore(preset, wc, TS)
    feeder = Feeder(wc)
    p = preset.motor.p
    err, rate = [], []
    for k in range(n):
        t = -0.3 + k * TS
        count = math.floor(omega * k * TS * 8192 / (2 * math.pi)) % 65536  # the wire's 16 bits
        frames = [feeder.encoder(t, Position=count, Speed=omega),
                  feeder.cur.pack({"Ia": 0.0, "Ib": 0.0, "Ic": 0.0}, timestamp=t)]
        sig = core.step(t, frames).signals
        err.append(np.angle(np.exp(1j * (sig.theta - p * omega * k * TS))))
        rate.append(sig.omega_frame - p * omega)
    return np.abs(np.array(err)), np.abs(np.array(rate[2:]))


def test_encoder_counter_wider_than_the_wire_wraps_at_the_wire(tmp_path):
    """A 24-bit encoder counter arrives as the DBC's 16-bit Position: unwrapped at 2**16."""
    import math

    from controller.preset import PRESET_DIR

    text = (PRESET_DIR / "designed.toml").read_text(encoding="utf-8")
    path = tmp_path / "wide.toml"
    path.write_text(text.replace("[limits]", '[foc]\nangle_source = "encoder_position"\n'
                                 'encoder_counter_bits = 24\n\n[limits]', 1), encoding="utf-8")
    # 150 rad/s for 0.8 s: 19 revolutions, the 16-bit count wraps twice
    angle, rate = _angle_errors(load_preset(path))
    count = 2 * math.pi / 8192
    assert angle.max() < 2 * count + 1e-9
    assert rate.max() < 2 * count / TS  # no spike where the count wraps


def test_frame_angle_from_the_encoder_position_ignores_the_speed_value():
    """angle_source = "encoder_position" (default): Theta = p theta_m + slip angle, whatever
    the speed value says; the integrated-speed preset (designed) follows the speed value."""
    import math

    import numpy as np

    wc = load_contract()
    rng = np.random.default_rng(1)
    p = load_preset("default").motor.p
    runs = {}
    for name in ("default", "designed"):
        core = EcuCore(load_preset(name), wc, TS)
        feeder = Feeder(wc)
        omega = 100.0  # rad/s: the rotor the position counts describe
        theta, rate = [], []
        for k in range(300):
            t = -0.3 + k * TS
            count = math.floor(omega * k * TS * 8192 / (2 * math.pi)) % 65536
            frames = [feeder.encoder(t, Position=count, Speed=omega + 30.0 * rng.standard_normal()),
                      # no current: no slip, so the frame angle is the rotor's alone
                      feeder.cur.pack({"Ia": 0.0, "Ib": 0.0, "Ic": 0.0}, timestamp=t)]
            if k % 10 == 0:
                frames.append(feeder.setpoints(t, Enable=0))
            sig = core.step(t, frames).signals
            theta.append(sig.theta)
            rate.append(sig.omega_frame)
        runs[name] = (np.array(theta), np.array(rate))
    theta_e = (p * omega * np.arange(300) * TS) % (2 * math.pi)
    theta, rate = runs["default"]
    err = np.angle(np.exp(1j * (theta - theta_e)))
    assert np.max(np.abs(err)) < p * 2 * math.pi / 8192 + 1e-9   # one encoder count
    assert np.allclose(rate[2:], p * omega, atol=p * 2 * math.pi / 8192 / TS)
    theta_int, _ = runs["designed"]
    err_int = np.angle(np.exp(1j * (theta_int - theta_e)))
    assert np.max(np.abs(err_int)) > 50 * np.max(np.abs(err))   # the noise walked the angle


# --- wire safety: frame type, sequence, plausibility, bounded work (docs/safety.md) ---

CPR = load_preset("default").foc.encoder_counts_per_rev


class MovingFeeder(Feeder):
    """Traffic whose position count moves with the speed, as the encoder's does."""

    def __init__(self, wc, speed=100.0, noise=None):
        super().__init__(wc, speed)
        self.noise = noise  # callable k -> speed error, rad/s (the paper's sensor fault)

    def position(self, k):
        return round(k * self.speed * TS * CPR / (2 * 3.141592653589793)) % 65536

    def period(self, t, k, encoder=True, currents=True):
        pos = self.position(k)
        speed = self.speed + (self.noise(k) if self.noise else 0.0)
        frames = []
        if encoder:
            frames.append(self.encoder(t, Position=pos, Speed=speed))
        if currents:
            frames.append(self.currents(t))
        if k % 10 == 0:
            frames.append(self.setpoints(t))
        return frames


@pytest.fixture()
def moving():
    wc = load_contract()
    return wc, EcuCore(load_preset("default"), wc, TS), MovingFeeder(wc)


def test_can_fd_frames_on_classic_identifiers_are_rejected_and_counted(moving):
    wc, core, feeder = moving
    _run(core, feeder, 0, 20)
    good = feeder.period(20 * TS, 20)
    fd = [can.Message(arbitration_id=m.arbitration_id, is_extended_id=False, is_fd=True,
                      data=m.data, timestamp=m.timestamp) for m in good]
    core.step(20 * TS, fd)
    assert core.rejects.fd_frame == len(fd)
    assert core.safety.encoder.missing == 1  # nothing of it was used


def test_a_crc_passing_frame_with_a_wrong_counter_does_not_drop_the_next_genuine_one(moving):
    wc, core, feeder = moving
    _run(core, feeder, 0, 30)
    # a CRC-valid EncoderFeedback with a counter 7 ahead (a collision, a replay)
    rogue = feeder.enc.pack({"Position": 0, "Speed": 0.0, "Edges": 0}, timestamp=30 * TS,
                            counter=(feeder.enc.counter + 7) % 15)
    core.step(30 * TS, [rogue, *feeder.period(30 * TS, 30)[1:]])
    assert core.rejects.wrong_sequence == 1
    core.step(31 * TS, feeder.period(31 * TS, 31))
    # the genuine frame after it is taken: no second sequence error, fresh speed
    assert core.rejects.wrong_sequence == 1 and core.safety.encoder.missing == 0


def test_currents_that_do_not_sum_to_zero_are_dropped_and_trip_like_an_e2e_error(moving):
    wc, core, feeder = moving
    _run(core, feeder, 0, 50)
    assert core.state is EcuState.RUN

    def frames(k):  # sum 1.5 A, three times the tolerance
        return [feeder.encoder(k * TS, Position=feeder.position(k), Speed=feeder.speed),
                feeder.cur.pack({"Ia": 5.0, "Ib": -2.5, "Ic": -1.0}, timestamp=k * TS)]

    for k in range(50, 50 + N_TIMEOUT - 1):
        core.step(k * TS, frames(k))
    assert core.plausibility.current_sum == N_TIMEOUT - 1
    assert core.state is EcuState.RUN  # same debounce as a missing frame
    core.step((50 + N_TIMEOUT) * TS, frames(50 + N_TIMEOUT))
    assert core.state is EcuState.SAFE_STATE and core.fault_code is FaultCode.CURRENT_TIMEOUT


def test_a_position_jump_is_dropped_once_and_a_persistent_one_trips(moving):
    wc, core, feeder = moving
    _run(core, feeder, 0, 50)

    def frames(k, pos):
        return [feeder.encoder(k * TS, Position=pos, Speed=feeder.speed), feeder.currents(k * TS)]

    core.step(50 * TS, frames(50, feeder.position(50) ^ 0x4000))
    assert core.plausibility.position_jump == 1 and core.safety.encoder.missing == 1
    _run(core, feeder, 51, 5)
    assert core.state is EcuState.RUN and core.safety.encoder.missing == 0
    assert core.plausibility.position_jump == 1
    # one jump between genuine frames is dropped and no more
    for k in range(56, 66):
        core.step(k * TS, frames(k, (feeder.position(k) + (0x4000 if k % 2 else 0)) % 65536))
    assert core.state is EcuState.RUN and core.plausibility.position_jump == 6
    # a count that jumps every period (an encoder gone wrong) ends in the timeout
    for i, k in enumerate(range(66, 66 + N_TIMEOUT)):
        core.step(k * TS, frames(k, (feeder.position(k) + 0x2000 * (i + 1)) % 65536))
    assert core.state is EcuState.SAFE_STATE and core.fault_code is FaultCode.ENCODER_TIMEOUT


def test_the_papers_speed_noise_is_counted_but_never_drops_a_frame():
    """sigma 10 rad/s on the speed value: count-only checks see it, the enforcing ones do not."""
    import numpy as np

    wc = load_contract()
    core = EcuCore(load_preset("default"), wc, TS)
    rng = np.random.default_rng(10)
    feeder = MovingFeeder(wc, speed=150.0, noise=lambda k: float(rng.normal(0.0, 10.0)))
    _run(core, feeder, 0, 3000)
    p = core.plausibility
    assert p.position_jump == 0 and p.current_sum == 0
    assert p.position_speed > 300 and p.speed_change > 300
    assert core.state is EcuState.RUN and core.safety.encoder.missing == 0


def test_a_flood_is_bounded_and_the_newest_frames_are_taken(moving):
    import numpy as np

    from controller.core import MAX_FRAMES_PER_PERIOD

    wc, core, feeder = moving
    _run(core, feeder, 0, 20)
    rng = np.random.default_rng(1)
    junk = [can.Message(arbitration_id=0x100, is_extended_id=False,
                        data=rng.integers(0, 256, 8, dtype=np.uint8).tobytes())
            for _ in range(1000)]
    before = core.rejects.wrong_crc + core.rejects.wrong_sequence + core.rejects.repeated
    frames = junk + feeder.period(20 * TS, 20)
    core.step(20 * TS, frames)
    assert core.rejects.overflow == len(frames) - MAX_FRAMES_PER_PERIOD
    checked = core.rejects.wrong_crc + core.rejects.wrong_sequence + core.rejects.repeated - before
    assert checked <= MAX_FRAMES_PER_PERIOD
    assert core.safety.encoder.missing == 0 and core.safety.currents.missing == 0
