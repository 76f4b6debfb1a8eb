"""Freshness of the plant's feedback: its period index, carried in 8 bits of each frame.

E2E Profile 1 tells a frame that is corrupted, lost or repeated from a good
one, but not an old one: a stream of genuine frames replayed with a constant
delay keeps a valid CRC and an alive counter that steps by one. The plant
therefore writes its control-period index k into every EncoderFeedback and
PhaseCurrents frame, in bits the frame already had (no bus-load cost):

========================  ==============  ==========================
``<msg>_Counter``         bits 8..11      k mod 15 (the alive counter)
``<msg>_Freshness``       bits 12..15     k mod 16
========================  ==============  ==========================

15 and 16 are coprime, so the pair is k mod 240 (Chinese remainder theorem):
a frame's age is known modulo 240 periods (240 ms at 1 ms) from bits that
are all under the CRC. :class:`FreshnessCheck` compares it with the ECU's
own period count:

* the first frame sets the reference (p_ref, k_ref): its period index and the
  ECU period it arrived in;
* a later frame in ECU period k is expected to carry e = p_ref + (k - k_ref);
  its index p is the value congruent to the frame's k mod 240 nearest to e;
  it is fresh when ``p > p_ref`` (newer than anything taken before) and
  ``|p - e| <= window``; then it becomes the reference;
* a stale frame leaves the reference alone, so a constant-delay replay stays
  stale for as long as it lasts.

``window = 0`` is lockstep: the ECU steps on the plant's SimSync, its period
count is the plant's, and any delay that is not a multiple of 240 periods is
refused from its first frame. In realtime the ECU steps on the plant's
frames or on its own clock when they are late, so its count may run a
period or two ahead of or behind the plant's (``window``, the preset's
``safety.freshness_window_periods``); there a replay is refused in its first
``d`` frames (they are not newer than the last frame taken) and for as long
as it lasts when ``d > window``. With ``reanchor_after`` (realtime) a
reference older than that many ECU periods is given up and the next frame
taken as the new one: the feedback watchdog has put the drive in the safe
state by then (docs/safety.md), and a plant that stalled longer than the
window must be able to come back after a reset.
"""

from __future__ import annotations

from dataclasses import dataclass

from dbc.e2e import COUNTER_MODULUS

__all__ = ["FRESHNESS_MODULUS", "CYCLE", "period_mod_cycle", "FreshnessCheck"]

#: The Freshness field holds k mod 16 (4 bits).
FRESHNESS_MODULUS = 16
#: Period indices a frame's (counter, freshness) pair tells apart: lcm(15, 16).
CYCLE = COUNTER_MODULUS * FRESHNESS_MODULUS
_HALF = CYCLE // 2


def _crt_table() -> tuple[tuple[int, ...], ...]:
    table = [[-1] * FRESHNESS_MODULUS for _ in range(COUNTER_MODULUS)]
    for k in range(CYCLE):
        table[k % COUNTER_MODULUS][k % FRESHNESS_MODULUS] = k
    return tuple(tuple(row) for row in table)


_CRT = _crt_table()


def period_mod_cycle(counter: int, freshness: int) -> int:
    """The period index mod :data:`CYCLE` of a frame's alive counter (0..14) and freshness (0..15)."""
    return _CRT[counter][freshness]


@dataclass(slots=True)
class FreshnessCheck:
    """The freshness reference of one feedback message (see the module docstring).

    Attributes
    ----------
    window : int
        Largest |p - e| of a fresh frame, in periods: 0 in lockstep.
    reanchor_after : int or None
        ECU periods without a fresh frame after which the next frame is
        taken as the new reference; None never (lockstep).
    ref_period : int or None
        Period index of the last fresh frame (unwrapped), None before the first.
    ref_step : int
        ECU period count at that frame.
    """

    window: int = 0
    reanchor_after: int | None = None
    ref_period: int | None = None
    ref_step: int = 0

    def __post_init__(self) -> None:
        if not 0 <= self.window < _HALF:
            raise ValueError(f"freshness window must be 0..{_HALF - 1} periods, got {self.window}")

    def check(self, counter: int, freshness: int, step: int) -> bool:
        """True if a frame with this *counter* and *freshness* is fresh in ECU period *step*.

        Takes it as the reference when it is.
        """
        x = _CRT[counter][freshness]
        ref = self.ref_period
        elapsed = step - self.ref_step
        if ref is None or (self.reanchor_after is not None and elapsed > self.reanchor_after):
            # the first frame: its index lifted to the one nearest the ECU's count
            self.ref_period = step + (x - step + _HALF) % CYCLE - _HALF
            self.ref_step = step
            return True
        expected = ref + elapsed
        off = (x - expected + _HALF) % CYCLE - _HALF
        p = expected + off
        if p <= ref or (off if off >= 0 else -off) > self.window:
            return False
        self.ref_period = p
        self.ref_step = step
        return True
