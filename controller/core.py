"""The ECU core: one pure step per control period, frames in, frames and signals out.

``EcuCore(preset, contract, control_period).step(t, frames)`` is called once
per control period with every frame received in that period. It checks
every frame (E2E Profile 1, length, range, and the feedback's freshness)
before any value reaches the control law, holds the last good feedback for at most
``safety.feedback_timeout_periods`` periods, runs the field-oriented control,
both speed controllers, the FDI and the switching law, and returns:

* EcuStatus every 10th period (periods 0, 10, 20, ...) and in any period
  where the active controller, the alarm, the state or the fault code changed,
* EcuFdi every 10th period, EcuDiagnostics every 100th period (0, 100, ...),
* DriveCommand + DriveFrame every period (the same alive counter value), last,

plus :class:`EcuSignals` for traces. The live node, lockstep runs and
replays all drive this same object; it has no clock and no I/O of its own.

Order inside a period k (measurements sampled at t_k):

1. check frames (at most :data:`MAX_FRAMES_PER_PERIOD`, the newest; the rest
   counted as ``overflow``); freshness (:mod:`dbc.freshness`: the period
   index the feedback carries against the core's period count) and
   plausibility (:class:`PlausibilityCounts`) of the period's last usable
   feedback; update held values and watchdogs;
2. state machine (INIT, MAGNETISING for t < 0, RUN, SAFE_STATE, DISABLED);
3. (``[foc] angle_source = "encoder_position"``: theta_k = p theta_m,k +
   theta_slip,k from the position count); Clarke/Park of the phase currents
   with the frame angle theta_k, current model -> psi_rd, omega_frame_k,
   theta_{k+1};
4. FDI residual from speed_k; switching law;
5. flux PI -> i_sd_ref; K1 and K2 on the same error; torque limit (torque_max
   and the current circle); i_sq_ref = T_ref/(k_t psi_rd);
6. FDI state update with the torque of this period;
7. pack DriveCommand (Theta = theta_k, the angle at the start of the period
   the command applies to) and DriveFrame (OmegaFrame = omega_frame_k).

Steps 2-6 are one compiled function, :func:`controller.law_kernel.law_period`
(``law="kernel"``, the default), or the objects of :mod:`controller.foc`,
``speed_control``, ``fdi``, ``ftc`` and ``safety`` (``law="python"``); the
two agree to the last bit (tests/controller/test_law_kernel.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple, Sequence

import can
import numpy as np

from controller import law_kernel
from controller.fdi import Fdi, load_torque_observer
from controller.foc import (
    TWO_PI,
    CurrentModelFluxObserver,
    EncoderAngle,
    FluxController,
    alphabeta_to_dq,
    clarke,
    limit_torque_current,
)
from controller.ftc import ActiveController, ControllerMode, SwitchingLaw, SwitchReason
from controller.preset import Preset
from controller.safety import EcuState, FaultCode, SafetySupervisor
from controller.speed_control import DiscreteLti, LtiRunner, SpeedControllerPair

#: Messages the ECU receives; any other identifier is UNKNOWN_ID.
RECEIVED = ("EncoderFeedback", "PhaseCurrents", "BenchSetpoint")
#: The received messages whose silence in a period is a missing feedback
#: (the watchdog's, and the alive-counter check's no-new-data periods).
FEEDBACK = ("EncoderFeedback", "PhaseCurrents")
#: Messages the ECU sends, in their order inside a period (DriveFrame closes it).
SENT_ORDER = ("EcuStatus", "EcuFdi", "EcuDiagnostics", "DriveCommand", "DriveFrame")
#: Largest DriveCommand_Theta the DBC encodes (65535 LSB); above it the angle wraps to 0.
_THETA_LSB = 9.587379924285257e-05
_THETA_WRAP = TWO_PI - 0.5 * _THETA_LSB

#: Pack the ECU's frames through the transmitters' compiled packers (False:
#: ``Transmitter.pack`` from a dict, the reference path the benchmark and the
#: tests compare against; the bytes are the same)
COMPILED_FRAMES = True

STATUS_EVERY = 10
DIAGNOSTICS_EVERY = 100
#: Frames checked per period. A period's own traffic is 3 frames (EncoderFeedback,
#: PhaseCurrents, every 10th period BenchSetpoint); beyond this the oldest are
#: dropped unchecked and counted (RejectCounts.overflow), so that a flood costs
#: a bounded time per period (benchmarks/bench_ecu_core.py: 1000 junk frames).
MAX_FRAMES_PER_PERIOD = 16
#: BenchSetpoint frames in a row (10 ms apart) that must carry ResetSafeState
#: before the request counts (docs/safety.md)
RESET_CONFIRM_FRAMES = 3
#: Position counts of quantisation allowed in the encoder plausibility checks:
#: each of the two counts compared is quantised to one count.
_POSITION_QUANTUM_COUNTS = 2.0


class EcuSignals(NamedTuple):
    """One period of ECU signals (floats; enums as their integer values).

    Attributes
    ----------
    t : float
        Scenario time (s).
    speed_ref, speed_meas : float
        Speed reference in use and measured (held) speed, mechanical (rad/s).
    torque_ref : float
        Applied torque reference (N m).
    torque_k1, torque_k2 : float
        Limited outputs of K1 and K2 this period (N m).
    isd_ref, isq_ref : float
        Current references sent (A, power-invariant d-q).
    i_sd, i_sq : float
        Measured currents in the estimated frame (A).
    flux_ref, flux_est : float
        Rotor-flux reference and current-model estimate (Wb).
    theta : float
        Frame angle sent, at the start of the period (rad, electrical).
    omega_frame : float
        Frame rate sent (rad/s, electrical).
    residual, residual_level, threshold : float
        Raw residual, evaluated level, threshold (preset units).
    alarm : float
        1.0 while level >= threshold and FDI enabled, else 0.0.
    active_controller : float
        1 (K1) or 2 (K2).
    state, fault_code, switch_reason : float
        EcuState, FaultCode, SwitchReason values.
    bump : float
        Torque step at the latest switch, ``T_new - T_old`` (N m).
    e2e_errors : float
        Received frames dropped by E2E/length/range checks so far.
    enable : float
        DriveCommand_Enable sent.
    """

    t: float
    speed_ref: float
    speed_meas: float
    torque_ref: float
    torque_k1: float
    torque_k2: float
    isd_ref: float
    isq_ref: float
    i_sd: float
    i_sq: float
    flux_ref: float
    flux_est: float
    theta: float
    omega_frame: float
    residual: float
    residual_level: float
    threshold: float
    alarm: float
    active_controller: float
    state: float
    fault_code: float
    switch_reason: float
    bump: float
    e2e_errors: float
    enable: float


#: EcuSignals from a list of its fields in order (the kernel's output array as floats)
_signals = EcuSignals._make


class EcuStepResult(NamedTuple):
    """Frames to send this period and the signals of the period.

    A named tuple (immutable, cheaper to build than a frozen dataclass:
    one is built every period).
    """

    frames: list[can.Message]
    signals: EcuSignals


@dataclass
class RejectCounts:
    """Received frames dropped, by class (saturated only when packed)."""

    wrong_crc: int = 0
    repeated: int = 0
    wrong_sequence: int = 0
    wrong_length: int = 0
    unknown_id: int = 0
    out_of_range: int = 0
    decode_error: int = 0
    fd_frame: int = 0
    #: frames beyond MAX_FRAMES_PER_PERIOD in a period, dropped unchecked
    overflow: int = 0
    #: feedback frames that passed E2E but carry an old period index
    #: (dbc.freshness: a replay, or a plant further off than the window)
    stale: int = 0

    @property
    def e2e_errors(self) -> int:
        """Frames of received messages dropped by E2E, freshness, length, range or frame-type checks.

        Unknown identifiers and the flood overflow are not in it.
        """
        return (self.wrong_crc + self.repeated + self.wrong_sequence + self.wrong_length
                + self.out_of_range + self.decode_error + self.fd_frame + self.stale)


@dataclass
class PlausibilityCounts:
    """Feedback frames that passed E2E but not the ECU's own plausibility checks.

    Checks on the period's last usable frame of each feedback message
    (docs/safety.md gives the bounds and the measured detection rates):

    current_sum : int
        ``|i_a + i_b + i_c| > safety.current_sum_tolerance`` (a star-connected
        machine without neutral: the sum is zero up to the sensors' error).
        The frame is dropped: the watchdog counts it as a missing frame, so a
        persistent violation ends in CURRENT_TIMEOUT after the same
        ``feedback_timeout_periods`` as an E2E error.
    position_jump : int
        The position count moved further than ``speed_max`` allows over the
        periods since the last accepted count (plus quantisation). Dropped,
        and ends in ENCODER_TIMEOUT like an E2E error when it persists.
        Independent of the speed value, so a speed-sensor fault never trips
        it. A frame that agrees with the previous period's refused one (a
        real discontinuity, confirmed twice) is taken as the new reference.
    position_speed : int
        Count only: the position change disagrees with the reported speed by
        more than quantisation and acceleration allow. A noisy or biased
        speed value (the paper's sensor fault) trips it, and that fault is
        the FDI's to handle, so it does not feed the safe state.
    speed_change : int
        Count only: the speed changed more than ``2 torque_max / J`` over
        the elapsed periods allows (load torque taken as at most the drive's
        torque, J the motor's own inertia, the smallest any load gives).
        The paper's speed noise trips it too, hence count only.
    """

    current_sum: int = 0
    position_jump: int = 0
    position_speed: int = 0
    speed_change: int = 0


def _sat(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else hi if v > hi else v


# Module-level aliases of the states step() tests every period (an Enum
# attribute lookup costs several times a global lookup).
_INIT = EcuState.INIT
_MAGNETISING = EcuState.MAGNETISING
_RUN = EcuState.RUN
_SAFE_STATE = EcuState.SAFE_STATE

#: The control law EcuCore runs unless told otherwise: "kernel" (controller/law_kernel.py,
#: compiled by numba) or "python" (the objects of foc, speed_control, fdi, ftc, safety).
#: tests/controller/test_law_kernel.py holds the two equal bit for bit.
DEFAULT_LAW = "kernel"


class EcuCore:
    """The drive ECU as a step function.

    Parameters
    ----------
    preset : Preset
        Validated preset.
    contract : dbc.WireContract
        The wire contract (``dbc.load_contract()``).
    control_period : float
        Ts (s), 1e-3 by default.
    freshness_window : int
        Periods the feedback's period index may be off the ECU's own count
        (:class:`dbc.freshness.FreshnessCheck`): 0, the default, in lockstep
        (the ECU steps on the plant's SimSync, so the counts agree exactly);
        the realtime node passes ``safety.freshness_window_periods``, and
        then a reference older than ``feedback_timeout_periods`` is given up
        (the drive is in the safe state by then).
    law : {"kernel", "python"} or None
        The control law's implementation (:data:`DEFAULT_LAW` when None):
        the compiled kernel of :mod:`controller.law_kernel`, or the objects
        (``flux_observer``, ``speed``, ``fdi``, ``ftc``, ``safety``, ...)
        it is built from. Both give the same signals to the last bit. With
        the kernel, ``safety``, ``ftc`` and ``speed`` are read-only views of
        its state and the other law objects are not kept.
    """

    def __init__(self, preset: Preset, contract, control_period: float = 1e-3,
                 freshness_window: int = 0, law: str | None = None) -> None:
        from dbc import FrameStatus
        from dbc.freshness import FreshnessCheck

        Ts = float(control_period)
        if not Ts > 0.0:
            raise ValueError(f"control_period must be > 0, got {control_period}")
        law = DEFAULT_LAW if law is None else law
        if law not in ("kernel", "python"):
            raise ValueError(f"law must be 'kernel' or 'python', got {law!r}")
        self.preset = preset
        self.Ts = Ts
        self._rx = contract.receiver(preset.safety.max_delta_counter, names=RECEIVED)
        # the operator's requests are for the plant node (docs/live-bench.md):
        # seen here, counted apart, never an unknown identifier
        self._operator_ids = frozenset(contract.frame_id(n) for n in contract.sent_by("OPERATOR"))
        self.operator_frames = 0
        self._unknown_id = FrameStatus.UNKNOWN_ID
        self._tx_cmd = contract.transmitter("DriveCommand")
        self._tx_frame = contract.transmitter("DriveFrame")
        self._tx_status = contract.transmitter("EcuStatus")
        self._tx_fdi = contract.transmitter("EcuFdi")
        self._tx_diag = contract.transmitter("EcuDiagnostics")
        self._status_ok = (FrameStatus.OK, FrameStatus.OK_SOME_LOST)
        self._count_attr = {
            FrameStatus.WRONG_CRC: "wrong_crc",
            FrameStatus.REPEATED: "repeated",
            FrameStatus.WRONG_SEQUENCE: "wrong_sequence",
            FrameStatus.WRONG_LENGTH: "wrong_length",
            FrameStatus.UNKNOWN_ID: "unknown_id",
            FrameStatus.OUT_OF_RANGE: "out_of_range",
            FrameStatus.DECODE_ERROR: "decode_error",
        }
        self._count_attr[FrameStatus.FD_FRAME] = "fd_frame"
        self.rejects = RejectCounts()
        self._e2e_errors = 0
        self.plausibility = PlausibilityCounts()
        reanchor = preset.safety.feedback_timeout_periods if freshness_window else None
        self._fresh_enc = FreshnessCheck(freshness_window, reanchor)
        self._fresh_cur = FreshnessCheck(freshness_window, reanchor)

        m = preset.motor
        self._k_t = m.torque_per_flux_current
        lim = preset.limits
        self._torque_max = lim.torque_max
        self._current_max = lim.current_max
        self._psi_min = lim.psi_min
        self.flux_observer = CurrentModelFluxObserver(m, Ts, lim.psi_min)
        fo = preset.foc
        # Indirect FOC: the rotor angle from the position count, not the speed value.
        # The count on the wire wraps at the encoder's counter or at the DBC
        # field's width, whichever is narrower.
        wire = next(s for s in contract.message("EncoderFeedback").signals
                    if s.name == "Position")
        bits = min(fo.encoder_counter_bits, (wire.raw_max - wire.raw_min + 1).bit_length() - 1)
        self.encoder_angle = (EncoderAngle(fo.encoder_counts_per_rev, bits, Ts)
                              if fo.angle_source == "encoder_position" else None)
        # plausibility bounds (PlausibilityCounts)
        sp = preset.safety
        self._current_sum_tol = sp.current_sum_tolerance
        self._pos_wrap = 1 << bits
        self._counts_per_rad = fo.encoder_counts_per_rev / TWO_PI
        self._speed_max = sp.speed_max
        self._accel_max = 2.0 * lim.torque_max / m.J  # rad/s^2, load <= torque_max
        # rad/s: the Speed field's LSB (the value on the wire is quantised to it)
        self._speed_quantum = next(sig.scale for sig in contract.message("EncoderFeedback").signals
                                   if sig.name == "Speed")
        self._enc_age = 0          # periods since the last accepted encoder frame
        self._last_pos: float | None = None
        self._last_speed = 0.0
        # the count of the previous period's frame refused as a jump
        self._jump_candidate: float | None = None
        self._pole_pairs = m.p
        self.flux_controller = FluxController(preset.flux, m, Ts)
        self.speed = SpeedControllerPair(
            DiscreteLti.from_continuous(preset.K1.sys, Ts, preset.method),
            DiscreteLti.from_continuous(preset.K2.sys, Ts, preset.method),
            anti_windup=preset.anti_windup == "clamp",
            tracking_bandwidth=preset.tracking_bandwidth)
        self.fdi = Fdi(preset.fdi, Ts, preset.method)
        self._fdi_estimated = preset.fdi.torque_input == "estimated"
        # Model-based speed estimate for the orientation in sensor-fault mode.
        self._orient_by_observer = preset.foc.orientation_speed == "observer_when_k2"
        self.speed_observer = LtiRunner(DiscreteLti.from_continuous(
            load_torque_observer(m.J, m.fv, preset.foc.observer_bandwidth, output="speed"),
            Ts, preset.method))
        self._obs_u_prev = 0.0
        self.ftc = SwitchingLaw(preset.ftc.hold_time, preset.ftc.clear_time, Ts)
        self.safety = SafetySupervisor(preset.safety, Ts)

        d = preset.defaults
        self.speed_ref = d.speed_ref
        self.flux_ref = d.flux_ref
        self.enable = d.enable
        self.mode = ControllerMode[d.controller_mode]
        self.fdi_enable = d.fdi_enable
        # consecutive BenchSetpoint frames with ResetSafeState set; -1 once a
        # request has been taken (until a frame without the bit)
        self._reset_run = 0

        self.speed_meas = 0.0
        self.position = 0.0
        self.i_abc = (0.0, 0.0, 0.0)
        self._torque_applied = 0.0
        self._torque_ref = 0.0
        self._reason = SwitchReason.NONE
        self.k = 0
        self._last_decision: tuple | None = None

        self.law = law
        self._P = self._S = None
        if law == "kernel":
            # The kernel's arrays from the objects just built (their constants and
            # their initial state); the objects themselves are then dropped, so
            # that nothing reads a state the kernel no longer advances.
            P, S, self.law_layout = law_kernel.build_law(
                Ts=Ts, k_t=self._k_t, torque_max=self._torque_max,
                current_max=self._current_max, psi_min=self._psi_min, theta_wrap=_THETA_WRAP,
                flux_observer=self.flux_observer, encoder_angle=self.encoder_angle,
                pole_pairs=self._pole_pairs, flux_controller=self.flux_controller,
                speed=self.speed, fdi=self.fdi, fdi_estimated=self._fdi_estimated,
                orient_by_observer=self._orient_by_observer,
                speed_observer=self.speed_observer, ftc=self.ftc, safety=self.safety)
            self._P = P
            self._S = S
            self._out = np.zeros(law_kernel.N_SIGNALS)
            self._law_period = law_kernel.law_period
            law_kernel.warm_up(P, S)  # compiled (or loaded) before the first period
            self.safety = law_kernel.SafetyView(S, preset.safety)
            self.ftc = law_kernel.SwitchingLawView(S, self.ftc.hold_periods,
                                                   self.ftc.clear_periods)
            self.speed = law_kernel.SpeedPairView(P, S)
            del (self.flux_observer, self.encoder_angle, self.flux_controller, self.fdi,
                 self.speed_observer)
        else:
            self._period = self._period_objects

    # ------------------------------------------------------------------ frames

    def _receive(self, frames: Sequence[can.Message]) -> tuple[bool, bool, bool]:
        n = len(frames)
        if n > MAX_FRAMES_PER_PERIOD:
            # Bounded work: the newest frames are kept (the period's feedback
            # is sent last before SimSync), the older ones dropped unchecked.
            self.rejects.overflow += n - MAX_FRAMES_PER_PERIOD
            frames = frames[n - MAX_FRAMES_PER_PERIOD:]
        encoder = currents = None
        reset_edge = False
        rx = self._rx
        ok, ok_some_lost = self._status_ok
        for msg in frames:
            res = rx.check(msg)
            status = res.status
            if status is ok or status is ok_some_lost:
                name = res.name
                v = res.values
                if name == "EncoderFeedback":
                    encoder = (v["Speed"], v["Position"], v["Counter"], v["Freshness"])
                elif name == "PhaseCurrents":
                    currents = (v["Ia"], v["Ib"], v["Ic"], v["Counter"], v["Freshness"])
                else:  # BenchSetpoint (E2E protected: only a checked frame gets here)
                    reset_edge |= self._apply_setpoint(
                        v["SpeedRef"], v["FluxRef"], v["Enable"], v["ControllerMode"],
                        v["FdiEnable"], v["ResetSafeState"])
            elif status is self._unknown_id and msg.arbitration_id in self._operator_ids:
                self.operator_frames += 1
            else:
                self._reject(status)
        # A period without a usable frame widens the counter jump the next
        # frame may make (AUTOSAR MaxDeltaCounter growth), so a dropout is
        # OK_SOME_LOST, not WRONG_SEQUENCE. (An implausible frame did arrive
        # in sequence: its counter was consumed.)
        if encoder is None:
            rx.no_new_data("EncoderFeedback", 0.0)  # FEEDBACK
        if currents is None:
            rx.no_new_data("PhaseCurrents", 0.0)
        enc, cur = self._take_feedback(*self._fresh(encoder, currents))
        return enc, cur, reset_edge

    def _fresh(self, encoder: tuple | None, currents: tuple | None
               ) -> tuple[tuple[float, float] | None, tuple[float, float, float] | None]:
        """Freshness of the period's last E2E-valid feedback (:mod:`dbc.freshness`).

        *encoder* is ``(Speed, Position, Counter, Freshness)``, *currents*
        ``(Ia, Ib, Ic, Counter, Freshness)``. A stale frame is dropped and
        counted (``RejectCounts.stale``): the watchdog sees a missing frame,
        so a replay that lasts ends in the safe state after
        ``feedback_timeout_periods``, as an E2E error does. Its alive counter
        was consumed by the E2E check. Returns the values without the
        freshness fields, None for a frame dropped here.
        """
        k = self.k
        enc = cur = None
        if encoder is not None:
            if self._fresh_enc.check(int(encoder[2]), int(encoder[3]), k):
                enc = encoder[:2]
            else:
                self._stale()
        if currents is not None:
            if self._fresh_cur.check(int(currents[3]), int(currents[4]), k):
                cur = currents[:3]
            else:
                self._stale()
        return enc, cur

    def _stale(self) -> None:
        self.rejects.stale += 1
        self._e2e_errors = self.rejects.e2e_errors

    def _take_feedback(self, encoder: tuple[float, float] | None,
                       currents: tuple[float, float, float] | None) -> tuple[bool, bool]:
        """Plausibility of the period's last E2E-valid feedback; hold what passes.

        Returns whether a plausible EncoderFeedback / PhaseCurrents was taken
        (the watchdogs' "usable frame this period"). See
        :class:`PlausibilityCounts` for the checks.
        """
        p = self.plausibility
        cur = False
        if currents is not None:
            ia, ib, ic = currents
            if abs(ia + ib + ic) > self._current_sum_tol:
                p.current_sum += 1
            else:
                self.i_abc = currents
                cur = True
        enc = False
        self._enc_age += 1
        if encoder is not None:
            speed, pos = encoder
            last = self._last_pos
            age = self._enc_age
            if last is None:
                enc = True
            else:
                wrap = self._pos_wrap
                half = wrap >> 1
                moved = (pos - last + half) % wrap - half  # counts, signed
                span = age * self.Ts
                cpr = self._counts_per_rad
                bound = self._speed_max * span * cpr + _POSITION_QUANTUM_COUNTS
                cand = self._jump_candidate
                self._jump_candidate = None
                if bound < half and abs(moved) > bound and not (
                        cand is not None
                        and abs((pos - cand + half) % wrap - half)
                        <= self._speed_max * self.Ts * cpr + _POSITION_QUANTUM_COUNTS):
                    # A jump. A single corrupt frame leaves the reference alone;
                    # a real discontinuity (the count re-zeroed) is confirmed
                    # by the next frame agreeing with the jumped one, and then
                    # taken: one period held, not a safe state.
                    p.position_jump += 1
                    self._jump_candidate = pos
                else:
                    if cand is not None and abs(moved) > bound:
                        moved = (pos - cand + half) % wrap - half
                        span = self.Ts
                    enc = True
                    last_speed = self._last_speed
                    expected = 0.5 * (speed + last_speed) * span * cpr
                    slack = (_POSITION_QUANTUM_COUNTS
                             + 0.5 * self._accel_max * span * span * cpr
                             + self._speed_quantum * span * cpr)
                    if abs(moved - expected) > slack:
                        p.position_speed += 1
                    if abs(speed - last_speed) > self._accel_max * span + 2.0 * self._speed_quantum:
                        p.speed_change += 1
            if enc:
                self.speed_meas = speed
                self.position = pos
                self._last_pos = pos
                self._last_speed = speed
                self._enc_age = 0
        return enc, cur

    def _apply_setpoint(self, speed_ref: float, flux_ref: float, enable: float, mode: float,
                        fdi_enable: float, reset: float) -> bool:
        """Take a checked BenchSetpoint; True when a reset request is confirmed."""
        self.speed_ref = speed_ref
        self.flux_ref = flux_ref
        self.enable = enable >= 0.5
        self.mode = ControllerMode(int(mode))
        self.fdi_enable = fdi_enable >= 0.5
        # The reset is a request that must be repeated: the bit set in
        # RESET_CONFIRM_FRAMES consecutive checked BenchSetpoint frames after
        # a frame without it (one frame, even one that passed E2E by a CRC
        # collision, can never release the safe state). The supervisor then
        # honours it only when the cause is gone.
        if reset < 0.5:
            self._reset_run = 0
            return False
        if self._reset_run < 0:
            return False  # this request was already counted: the bit must drop first
        self._reset_run += 1
        if self._reset_run >= RESET_CONFIRM_FRAMES:
            self._reset_run = -1
            return True
        return False

    def _reject(self, status) -> None:
        attr = self._count_attr.get(status)
        if attr is not None:
            setattr(self.rejects, attr, getattr(self.rejects, attr) + 1)
            # cached for the frames: RejectCounts changes only here
            self._e2e_errors = self.rejects.e2e_errors

    # ------------------------------------------------------------------ step

    def step(self, t: float, frames: Sequence[can.Message]) -> EcuStepResult:
        """Run one control period.

        Parameters
        ----------
        t : float
            Scenario time of the period start (s); used for the MAGNETISING
            decision (t < 0) and as frame timestamp.
        frames : sequence of can.Message
            Every frame received since the previous step (any order, any
            identifiers; junk is counted and dropped).

        Returns
        -------
        EcuStepResult
        """
        enc, cur, reset_edge = self._receive(frames)
        sig, status_due = self._period(t, enc, cur, reset_edge)
        return EcuStepResult(self._frames(sig, status_due, self.k - 1), sig)

    def step_checked(self, t: float, encoder: tuple[float, float] | None,
                     currents: tuple[float, float, float] | None,
                     setpoints: Sequence[tuple] = (), rejects: Sequence = ()
                     ) -> tuple[EcuSignals, bool]:
        """One period from inputs already checked, without packing frames.

        :meth:`step` is ``_receive`` (the frame checks), this, and the
        packing. The columnar replay (:mod:`controller.replay_columns`)
        checks a whole log's frames at once and packs all output frames at
        once, so it calls this per period.

        Parameters
        ----------
        t : float
            Scenario time of the period start (s).
        encoder : (float, float, int, int) or None
            EncoderFeedback Speed (rad/s), Position (counts), Counter and
            Freshness of the period's last E2E-valid frame; None when the
            period had none (the held values are used). Its freshness is
            checked here, as in :meth:`step`.
        currents : (float, float, float, int, int) or None
            PhaseCurrents Ia, Ib, Ic (A), Counter and Freshness of the last
            E2E-valid frame, or None.
        setpoints : sequence of tuple
            The usable BenchSetpoint frames of the period, in order, each
            ``(SpeedRef, FluxRef, Enable, ControllerMode, FdiEnable,
            ResetSafeState)``.
        rejects : sequence of dbc.FrameStatus
            Statuses of the frames dropped this period.

        Returns
        -------
        signals : EcuSignals
        status_due : bool
            EcuStatus is sent this period (cyclic or a changed decision).
        """
        for status in rejects:
            self._reject(status)
        enc, cur = self._take_feedback(*self._fresh(encoder, currents))
        reset_edge = False
        for v in setpoints:
            reset_edge |= self._apply_setpoint(*v)
        return self._period(t, enc, cur, reset_edge)

    def _period(self, t: float, enc: bool, cur: bool, reset_edge: bool
                ) -> tuple[EcuSignals, bool]:
        """The control law of one period on the held inputs; advances the period count.

        The compiled kernel (:func:`controller.law_kernel.law_period`); with
        ``law="python"`` the instance runs :meth:`_period_objects` instead.
        """
        ia, ib, ic = self.i_abc
        k = self.k
        out = self._out
        # the booleans as one int (law_kernel.F_*): numba types an int faster than five bools
        flags = enc + 2 * cur + 4 * reset_edge + 8 * self.enable + 16 * self.fdi_enable
        due = self._law_period(self._P, self._S, out, t, flags, ia, ib, ic, self.speed_meas,
                               self.position, int(self.mode), self.speed_ref, self.flux_ref,
                               self._e2e_errors, k)
        self.k = k + 1
        return _signals(out.tolist()), due

    def _period_objects(self, t: float, enc: bool, cur: bool, reset_edge: bool
                        ) -> tuple[EcuSignals, bool]:
        """:meth:`_period` on the law's objects (``law="python"``)."""
        ia, ib, ic = self.i_abc
        speed_meas = self.speed_meas
        i_peak = max(abs(ia), abs(ib), abs(ic))
        sup = self.safety
        prev_state = sup.state
        state = sup.step_values(t, self.enable, enc, cur, speed_meas, i_peak, reset_edge)
        if sup.entered_safe:
            sup.start_ramp(self._torque_ref)
        if prev_state is _SAFE_STATE and state is not _SAFE_STATE:
            self._restart()
        running = state is _RUN
        safe = state is _SAFE_STATE

        # Field orientation from the measured (held) currents and speed, or
        # from the position count in place of the integrated speed.
        obs = self.flux_observer
        angle = self.encoder_angle
        if angle is not None:
            obs.align(self._pole_pairs * angle.update(self.position if enc else None))
        theta = obs.theta
        psi = obs.psi_rd
        i_alpha, i_beta = clarke(ia, ib, ic)
        i_sd, i_sq = alphabeta_to_dq(i_alpha, i_beta, theta)
        # The decision of the previous period selects the orientation speed:
        # in sensor-fault mode the noisy measurement puts its noise into the
        # slip and hence into the torque (preset [foc], off by default).
        omega_orient = speed_meas if angle is None else angle.rate
        if self._orient_by_observer:
            omega_hat = self.speed_observer.output_pair(speed_meas, self._obs_u_prev)
            if self.ftc.active == 2 and running:
                omega_orient = omega_hat
        omega_frame = obs.update(i_sd, i_sq, omega_orient)

        # FDI output from the speed of t_k; its state advances with this
        # period's torque once that is known (controller/fdi.py).
        fdi = self.fdi
        residual, level, alarm = fdi.evaluate(speed_meas, self.fdi_enable and running)

        speed_ref = self.speed_ref if running or safe else 0.0
        flux_ref = self.flux_ref
        ftc = self.ftc
        if running or state is _MAGNETISING:
            self._reason = ftc.step_reason(alarm, self.mode)
        elif safe:
            self._reason = SwitchReason.SAFE_STATE
        active = int(ftc.active)

        enable = True
        if running or state is _MAGNETISING or (safe and not sup.ramp_done):
            current_max = self._current_max
            psi_min = self._psi_min
            k_t = self._k_t
            i_sd_ref = self.flux_controller.step(flux_ref, psi, current_max)
            psi_eff = psi if psi > psi_min else psi_min
            rest = current_max * current_max - i_sd_ref * i_sd_ref
            t_avail = k_t * psi_eff * (rest ** 0.5 if rest > 0.0 else 0.0)
            t_lim = self._torque_max if self._torque_max < t_avail else t_avail
            torque = self.speed.step(speed_ref - speed_meas, t_lim, active)
            if safe:
                torque = sup.ramp()
            i_sq_ref, _ = limit_torque_current(torque, i_sd_ref, psi, k_t, current_max, psi_min)
        else:
            # INIT, DISABLED, or the safe state after its ramp: pulses off and
            # controllers cleared, so a later start begins without stored state.
            enable = False
            torque = 0.0
            i_sd_ref = 0.0
            i_sq_ref = 0.0
            self.speed.reset()
            self.flux_controller.reset()
        self._torque_ref = torque
        torque_applied = self._k_t * psi * i_sq if self._fdi_estimated else torque
        self._torque_applied = torque_applied
        fdi.update(torque_applied)
        if self._orient_by_observer:
            self.speed_observer.update_pair(speed_meas, torque_applied)
            self._obs_u_prev = torque_applied

        # Signals, and whether EcuStatus is due.
        k = self.k
        self.k = k + 1
        theta_tx = 0.0 if theta >= _THETA_WRAP else theta
        fault = int(sup.fault)
        state_i = int(state)
        alarm_f = 1.0 if alarm else 0.0
        enable_f = 1.0 if enable else 0.0
        cyclic = k % STATUS_EVERY == 0
        # EcuStatus is cyclic (every STATUS_EVERY periods) and also sent in the
        # period a decision changes, so that the bus shows alarm, switch and
        # safe-state times to the control period, not to the status cycle.
        decision = (active, alarm, state_i, fault)
        status_due = cyclic or decision != self._last_decision
        self._last_decision = decision
        speed = self.speed
        sig = EcuSignals(
            t, speed_ref, speed_meas, torque, speed.k1.torque, speed.k2.torque,
            i_sd_ref, i_sq_ref, i_sd, i_sq, flux_ref, psi, theta_tx, omega_frame,
            residual, level, fdi.threshold, alarm_f, float(active),
            float(state_i), float(fault), float(self._reason), speed.bump,
            float(self._e2e_errors), enable_f)
        return sig, status_due

    #: the compiled per-message packers (``Transmitter.compiled``), made on the first period
    _packers: tuple | None = None

    def _make_packers(self) -> tuple:
        packers = (
            self._tx_status.compiled(("ActiveController", "Alarm", "State", "SwitchReason",
                                      "FaultCode", "ResidualLevel", "E2EErrors")),
            self._tx_fdi.compiled(("Residual", "ResidualLevel", "Threshold")),
            self._tx_diag.compiled(("WrongCrc", "Repeated", "WrongSequence", "WrongLength",
                                    "UnknownId", "OutOfRange")),
            self._tx_cmd.compiled(("Enable", "IsdRef", "IsqRef", "Theta")),
            self._tx_frame.compiled(("OmegaFrame", "TorqueRef", "FluxRef")))
        self._packers = packers
        return packers

    def _frames(self, sig: EcuSignals, status_due: bool, k: int) -> list[can.Message]:
        """The frames of period *k* from its signals (which and when: the module docstring).

        With :data:`COMPILED_FRAMES` (the default) through the transmitters'
        compiled packers, positional values and no dict a frame; otherwise
        through ``Transmitter.pack`` from a dict (the reference path: the
        bytes are the same, ``tests/dbc/test_compiled_packer.py``).
        """
        if not COMPILED_FRAMES:
            return self._frames_dict(sig, status_due, k)
        packers = self._packers
        if packers is None:
            packers = self._make_packers()
        pack_status, pack_fdi, pack_diag, pack_cmd, pack_frame = packers
        t = sig.t
        level = sig.residual_level
        level = 0.0 if level < 0.0 else 65.535 if level > 65.535 else level
        frames_out: list[can.Message] = []
        if status_due:
            e2e = int(sig.e2e_errors)
            frames_out.append(pack_status(
                int(sig.active_controller), sig.alarm, int(sig.state), int(sig.switch_reason),
                int(sig.fault_code), level, e2e if e2e < 65535 else 65535, t))
        if k % STATUS_EVERY == 0:
            frames_out.append(pack_fdi(_sat(sig.residual, -32.768, 32.767), level,
                                       _sat(sig.threshold, 0.0, 65.535), t))
        if k % DIAGNOSTICS_EVERY == 0:
            rej = self.rejects
            frames_out.append(pack_diag(
                min(rej.wrong_crc, 255), min(rej.repeated, 255), min(rej.wrong_sequence, 255),
                min(rej.wrong_length, 255), min(rej.unknown_id, 255),
                min(rej.out_of_range + rej.decode_error, 255), t))
        # the command pair goes last: on the wire DriveFrame closes the period
        frames_out.append(pack_cmd(sig.enable, sig.isd_ref, sig.isq_ref, sig.theta, t))
        frames_out.append(pack_frame(sig.omega_frame, sig.torque_ref, sig.flux_ref, t))
        return frames_out

    def _frames_dict(self, sig: EcuSignals, status_due: bool, k: int) -> list[can.Message]:
        """:meth:`_frames` through ``Transmitter.pack`` from a dict per frame (the reference)."""
        t = sig.t
        level = sig.residual_level
        frames_out: list[can.Message] = []
        if status_due:
            e2e = int(sig.e2e_errors)
            frames_out.append(self._tx_status.pack({
                "ActiveController": int(sig.active_controller), "Alarm": sig.alarm,
                "State": int(sig.state), "SwitchReason": int(sig.switch_reason),
                "FaultCode": int(sig.fault_code),
                "ResidualLevel": _sat(level, 0.0, 65.535),
                "E2EErrors": e2e if e2e < 65535 else 65535}, timestamp=t))
        if k % STATUS_EVERY == 0:
            frames_out.append(self._tx_fdi.pack({
                "Residual": _sat(sig.residual, -32.768, 32.767),
                "ResidualLevel": _sat(level, 0.0, 65.535),
                "Threshold": _sat(sig.threshold, 0.0, 65.535)}, timestamp=t))
        if k % DIAGNOSTICS_EVERY == 0:
            rej = self.rejects
            frames_out.append(self._tx_diag.pack({
                "WrongCrc": min(rej.wrong_crc, 255), "Repeated": min(rej.repeated, 255),
                "WrongSequence": min(rej.wrong_sequence, 255),
                "WrongLength": min(rej.wrong_length, 255),
                "UnknownId": min(rej.unknown_id, 255),
                "OutOfRange": min(rej.out_of_range + rej.decode_error, 255)}, timestamp=t))
        # the command pair goes last: on the wire DriveFrame closes the period
        frames_out.append(self._tx_cmd.pack({
            "Enable": sig.enable, "IsdRef": sig.isd_ref, "IsqRef": sig.isq_ref,
            "Theta": sig.theta}, timestamp=t))
        frames_out.append(self._tx_frame.pack({
            "OmegaFrame": sig.omega_frame, "TorqueRef": sig.torque_ref,
            "FluxRef": sig.flux_ref}, timestamp=t))
        return frames_out

    def transmitter(self, name: str):
        """The core's own ``dbc.Transmitter`` of *name* (one of :data:`SENT_ORDER`).

        For a caller that packs the core's frames itself (the columnar
        replay): the alive counters then continue the core's sequence.
        """
        return {"EcuStatus": self._tx_status, "EcuFdi": self._tx_fdi,
                "EcuDiagnostics": self._tx_diag, "DriveCommand": self._tx_cmd,
                "DriveFrame": self._tx_frame}[name]

    def hello(self, t: float) -> can.Message:
        """An EcuStatus frame of the present state, sent by a node when it starts listening.

        It uses the core's own EcuStatus transmitter, so the alive-counter
        sequence seen by the receivers stays continuous.
        """
        return self._tx_status.pack({
            "ActiveController": int(self.ftc.active), "Alarm": 0.0,
            "State": int(self.safety.state), "SwitchReason": int(self.reason),
            "FaultCode": int(self.safety.fault), "ResidualLevel": 0.0,
            "E2EErrors": min(self.rejects.e2e_errors, 65535)}, timestamp=t)

    def _restart(self) -> None:
        """Leaving the safe state: controllers, FDI and switching law start afresh.

        The object path's; the kernel restarts itself (``law_kernel.law_restart``).
        """
        if self._S is not None:
            law_kernel.law_restart(self._P, self._S)
            return
        self.speed.reset()
        self.speed.active = int(ActiveController.K1)
        self.flux_controller.reset()
        self.fdi.reset()
        self.speed_observer.reset()
        self._obs_u_prev = 0.0
        self.ftc.reset()
        self._torque_ref = 0.0
        self._torque_applied = 0.0

    @property
    def reason(self) -> SwitchReason:
        """Reason of the latest FTC decision."""
        if self._S is not None:
            return SwitchReason(int(self._S[law_kernel.S_REASON]))
        return self._reason

    @property
    def torque_ref(self) -> float:
        """Torque reference of the latest period (N m)."""
        if self._S is not None:
            return float(self._S[law_kernel.S_TORQUE_REF])
        return self._torque_ref

    @property
    def torque_applied(self) -> float:
        """Torque the FDI took as applied in the latest period (N m)."""
        if self._S is not None:
            return float(self._S[law_kernel.S_TORQUE_APPLIED])
        return self._torque_applied

    @property
    def fault_code(self) -> FaultCode:
        """Current fault code."""
        return self.safety.fault

    @property
    def state(self) -> EcuState:
        """Current ECU state."""
        return self.safety.state
