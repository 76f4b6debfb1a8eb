"""Fault-tolerant switching: the paper's Eq. (1) with a hold delay.

K1 is active while the evaluated residual is below the threshold; K2 once
the alarm has been present, without interruption, for ``hold_time``. K2 is
latched; with ``clear_time`` set, the law returns to K1 after the alarm has
been absent, without interruption, for ``clear_time``. Times are counted in
whole control periods (``round(t/Ts)``), so an alarm first seen in period k0
switches in period ``k0 + round(hold_time/Ts)`` exactly: no float drift.

Every period's decision carries its reason, with the values of the DBC value
table ``SwitchReason``. BenchSetpoint_ControllerMode FORCE_K1/FORCE_K2 selects
one controller and bypasses the law (paper Test 1); the safe state reports
SAFE_STATE.
"""

from __future__ import annotations

import enum
from typing import NamedTuple


class SwitchReason(enum.IntEnum):
    """Reason of an FTC decision (DBC value table SwitchReason)."""

    NONE = 0
    RESIDUAL_BELOW_THRESHOLD = 1
    RESIDUAL_ABOVE_THRESHOLD_HOLDING = 2
    ALARM_HOLD_ELAPSED = 3
    CLEAR_TIME_ELAPSED = 4
    FORCED_BY_BENCH = 5
    SAFE_STATE = 6


class ControllerMode(enum.IntEnum):
    """BenchSetpoint_ControllerMode."""

    FTC = 0
    FORCE_K1 = 1
    FORCE_K2 = 2


class ActiveController(enum.IntEnum):
    """EcuStatus_ActiveController."""

    K1 = 1
    K2 = 2


# Module-level aliases of the members the law uses every period (an Enum
# attribute lookup costs several times a global lookup).
_FTC = ControllerMode.FTC
_K1 = ActiveController.K1
_K2 = ActiveController.K2
_BELOW = SwitchReason.RESIDUAL_BELOW_THRESHOLD


class FtcDecision(NamedTuple):
    """One period's decision: active controller, reason, and whether it changed this period."""

    active: ActiveController
    reason: SwitchReason
    switched: bool


class SwitchingLaw:
    """Eq. (1) with hold and optional clear delays, counted in periods.

    Parameters
    ----------
    hold_time : float
        Alarm duration before switching to K2 (s).
    clear_time : float or None
        Alarm-free duration before returning to K1 (s); None keeps K2 latched.
    Ts : float
        Control period (s).
    """

    __slots__ = ("hold_periods", "clear_periods", "active", "_alarm_run", "_clear_run",
                 "latched")

    def __init__(self, hold_time: float, clear_time: float | None, Ts: float) -> None:
        self.hold_periods = int(round(hold_time / Ts))
        self.clear_periods = None if clear_time is None else max(1, int(round(clear_time / Ts)))
        self.active = ActiveController.K1
        self._alarm_run = 0
        self._clear_run = 0
        #: True once K2 has been selected by the law (not by the bench).
        self.latched = False

    def step(self, alarm: bool, mode: ControllerMode = ControllerMode.FTC) -> FtcDecision:
        """Decide for this period from ``alarm`` (level >= threshold) and the bench mode."""
        before = self.active
        reason = self.step_reason(alarm, mode)
        return FtcDecision(self.active, reason, self.active != before)

    def step_reason(self, alarm: bool, mode: ControllerMode = ControllerMode.FTC) -> SwitchReason:
        """:meth:`step` without the decision tuple: updates :attr:`active`, returns the reason.

        The core calls this every period and reads :attr:`active` itself.
        """
        # The law keeps counting in a forced mode too, so that releasing the
        # force gives a decision consistent with the alarm history.
        if alarm:
            self._alarm_run += 1
            self._clear_run = 0
        else:
            self._alarm_run = 0
            self._clear_run += 1
        if mode is not _FTC:
            self.active = _K1 if mode is ControllerMode.FORCE_K1 else _K2
            return SwitchReason.FORCED_BY_BENCH
        if self.latched:
            if self.clear_periods is not None and self._clear_run >= self.clear_periods:
                self.latched = False
                self.active = _K1
                return SwitchReason.CLEAR_TIME_ELAPSED
            # Latched: the decision in force is still the one the hold made.
            self.active = _K2
            return SwitchReason.ALARM_HOLD_ELAPSED
        if alarm:
            if self._alarm_run > self.hold_periods:
                self.latched = True
                self.active = _K2
                return SwitchReason.ALARM_HOLD_ELAPSED
            self.active = _K1
            return SwitchReason.RESIDUAL_ABOVE_THRESHOLD_HOLDING
        self.active = _K1
        return _BELOW

    def reset(self) -> None:
        """Back to K1, counters cleared (after leaving the safe state)."""
        self.active = ActiveController.K1
        self._alarm_run = 0
        self._clear_run = 0
        self.latched = False
