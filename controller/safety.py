"""ECU state machine, feedback watchdogs, trips and the safe-state torque ramp.

States (DBC value table EcuState): INIT until both feedback messages have been
received once; MAGNETISING while ``t < 0`` (the flux is built up with speed
reference 0); RUN; DISABLED while the bench's enable is off; SAFE_STATE after
a fault. In the safe state the torque reference is ramped to zero at
``torque_ramp_rate`` and then the power stage is disabled (pulses off), so the
machine coasts without torque; the state is left only on a confirmed reset
request (BenchSetpoint_ResetSafeState set in several consecutive frames, see
``controller.core.RESET_CONFIRM_FRAMES``) that arrives when the cause is gone:
both feedbacks fresh, speed and currents within their trips. Faults (DBC value table FaultCode):

* ENCODER_TIMEOUT / CURRENT_TIMEOUT: no usable EncoderFeedback / PhaseCurrents
  frame for ``feedback_timeout_periods`` consecutive periods (missing and
  invalid frames count alike; the last good value is held until then);
* OVERSPEED: a usable speed above ``speed_max``;
* OVERCURRENT: a usable phase current above ``current_trip``.

E2E_PERSISTENT is in the DBC table but not raised: a persistently corrupted
feedback message already ends in the matching timeout.
"""

from __future__ import annotations

import enum
from typing import NamedTuple

from controller.preset import SafetySpec


class EcuState(enum.IntEnum):
    """EcuStatus_State."""

    INIT = 0
    MAGNETISING = 1
    RUN = 2
    SAFE_STATE = 3
    DISABLED = 4


class FaultCode(enum.IntEnum):
    """EcuStatus_FaultCode: cause of the safe state."""

    NONE = 0
    ENCODER_TIMEOUT = 1
    CURRENT_TIMEOUT = 2
    OVERSPEED = 3
    OVERCURRENT = 4
    E2E_PERSISTENT = 5


# Module-level aliases of the members the state machine tests every period
# (an Enum attribute lookup costs several times a global lookup).
_INIT = EcuState.INIT
_RUN = EcuState.RUN
_SAFE_STATE = EcuState.SAFE_STATE


class FeedbackWatchdog:
    """Counts consecutive periods without a usable frame; times out at ``n_periods``."""

    __slots__ = ("n_periods", "missing", "seen")

    def __init__(self, n_periods: int) -> None:
        self.n_periods = n_periods
        self.missing = 0
        self.seen = False

    def update(self, got_usable: bool) -> bool:
        """Record one period; True when the timeout is reached."""
        if got_usable:
            self.missing = 0
            self.seen = True
            return False
        self.missing += 1
        return self.seen and self.missing >= self.n_periods

    @property
    def holding(self) -> bool:
        """True while a held (not fresh) value is in use."""
        return self.missing > 0


class SafetyInputs(NamedTuple):
    """What the supervisor needs from one period.

    Attributes
    ----------
    t : float
        Scenario time (s), negative during pre-magnetisation.
    enable : bool
        Bench enable.
    encoder_ok, currents_ok : bool
        A usable frame of that message arrived this period.
    speed_meas : float
        Latest usable speed (rad/s).
    i_phase_max : float
        Largest |phase current| of the latest usable frame (A).
    reset_edge : bool
        A confirmed reset request this period (the core's repeated-bit rule).
    """

    t: float
    enable: bool
    encoder_ok: bool
    currents_ok: bool
    speed_meas: float
    i_phase_max: float
    reset_edge: bool


class SafetySupervisor:
    """The ECU state machine.

    Parameters
    ----------
    spec : SafetySpec
        Timeouts, trips, ramp rate.
    Ts : float
        Control period (s).
    """

    __slots__ = ("spec", "state", "fault", "encoder", "currents", "_ramp_step", "ramp_torque",
                 "ramp_done", "entered_safe", "refused_resets")

    def __init__(self, spec: SafetySpec, Ts: float) -> None:
        self.spec = spec
        self.state = EcuState.INIT
        self.fault = FaultCode.NONE
        self.encoder = FeedbackWatchdog(spec.feedback_timeout_periods)
        self.currents = FeedbackWatchdog(spec.feedback_timeout_periods)
        self._ramp_step = spec.torque_ramp_rate * Ts
        self.ramp_torque = 0.0
        self.ramp_done = False
        #: True in the period the safe state was entered (the core latches the torque then).
        self.entered_safe = False
        #: reset requests refused because the cause was still there
        self.refused_resets = 0

    def step(self, inp: SafetyInputs) -> EcuState:
        """Advance the state machine one period and return the new state."""
        return self.step_values(*inp)

    def step_values(self, t: float, enable: bool, encoder_ok: bool, currents_ok: bool,
                    speed_meas: float, i_phase_max: float, reset_edge: bool) -> EcuState:
        """:meth:`step` with the fields of :class:`SafetyInputs` as arguments.

        The core calls this every period; it saves building the tuple.
        """
        encoder = self.encoder
        currents = self.currents
        enc_timeout = encoder.update(encoder_ok)
        cur_timeout = currents.update(currents_ok)
        self.entered_safe = False
        state = self.state
        if state is _SAFE_STATE:
            if not reset_edge:
                return state
            spec = self.spec
            if (encoder.missing or currents.missing or abs(speed_meas) > spec.speed_max
                    or i_phase_max > spec.current_trip):
                # the cause is not gone (or the feedback is not fresh): refused,
                # and a new request (the bit dropped and set again) is needed
                self.refused_resets += 1
                return state
            # Reset: re-check from scratch.
            self.fault = FaultCode.NONE
            self.state = state = EcuState.INIT
        if state is _INIT:
            if not (encoder.seen and currents.seen):
                return state
        spec = self.spec
        fault = None
        if enc_timeout:
            fault = FaultCode.ENCODER_TIMEOUT
        elif cur_timeout:
            fault = FaultCode.CURRENT_TIMEOUT
        elif abs(speed_meas) > spec.speed_max:
            fault = FaultCode.OVERSPEED
        elif i_phase_max > spec.current_trip:
            fault = FaultCode.OVERCURRENT
        if fault is not None:
            self.fault = fault
            self.state = _SAFE_STATE
            self.entered_safe = True
            self.ramp_done = False
            return _SAFE_STATE
        if not enable:
            state = EcuState.DISABLED
        elif t < 0.0:
            state = EcuState.MAGNETISING
        else:
            state = _RUN
        self.state = state
        return state

    def start_ramp(self, torque: float) -> None:
        """Latch the torque (N m) the safe-state ramp starts from."""
        self.ramp_torque = torque
        self.ramp_done = torque == 0.0

    def ramp(self) -> float:
        """Next torque of the safe-state ramp towards zero (N m)."""
        tq = self.ramp_torque
        step = self._ramp_step
        if tq > step:
            tq -= step
        elif tq < -step:
            tq += step
        else:
            tq = 0.0
            self.ramp_done = True
        self.ramp_torque = tq
        return tq
