"""Incremental encoder with its interface module (counter and speed value).

The module counts quadrature edges (x4 decoding), keeps a position counter
that wraps at the counter width, and computes a speed value once per control
period, by the M method (edges counted in a fixed window) or the MT method
(edges counted between the last edge of the previous window and the last edge
of this one, the time between them measured with a timer clock).

Simplifications: ideal disk (no line-pitch error, no eccentricity), no
quadrature phase error, no glitch filter. For the MT method the edge instants
are interpolated linearly between the shaft angles given at consecutive
samples (the speed changes little within one control period) and then rounded
down to the timer clock.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import NamedTuple

_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class EncoderParams:
    """Encoder and encoder-module parameters.

    Parameters
    ----------
    lines : int
        Lines per revolution; 4*lines edges per revolution (x4 decoding).
    counter_bits : int
        Width of the position counter [bit]; the count wraps modulo ``2**counter_bits``.
    method : {"M", "MT"}
        Speed computation of the module.
    delay_periods : int
        Sampling delay of the module's outputs [control periods].
    mt_clock_hz : float
        Timer clock of the MT method [Hz].
    """

    # Source: not in the paper; a common industrial encoder (2048 lines) and a
    # 16-bit counter, as in the issue.
    lines: int = 2048
    counter_bits: int = 16
    method: str = "M"
    delay_periods: int = 0
    mt_clock_hz: float = 10e6

    def __post_init__(self) -> None:
        if int(self.lines) != self.lines or self.lines < 1:
            raise ValueError(f"EncoderParams.lines must be a positive integer, got {self.lines!r}")
        if int(self.counter_bits) != self.counter_bits or not 2 <= self.counter_bits <= 32:
            raise ValueError(f"EncoderParams.counter_bits must be in 2..32, got {self.counter_bits!r}")
        if self.method not in ("M", "MT"):
            raise ValueError(f"EncoderParams.method must be 'M' or 'MT', got {self.method!r}")
        if int(self.delay_periods) != self.delay_periods or self.delay_periods < 0:
            raise ValueError(f"EncoderParams.delay_periods must be an integer >= 0, got {self.delay_periods!r}")
        if not self.mt_clock_hz > 0.0:
            raise ValueError(f"EncoderParams.mt_clock_hz must be > 0, got {self.mt_clock_hz!r}")

    @property
    def edges_per_rev(self) -> int:
        """Edges per revolution with x4 decoding [-]."""
        return 4 * self.lines

    def m_resolution(self, window: float) -> float:
        """Speed quantum of the M method ``2 pi/(4 lines window)`` [rad/s].

        Parameters
        ----------
        window : float
            Counting window (the control period) [s].
        """
        return _TWO_PI / (4 * self.lines * window)


class EncoderSample(NamedTuple):
    """What the encoder module reports for one control period (a named tuple: cheap to build).

    Parameters
    ----------
    position_count : int
        Position counter, ``0 .. 2**counter_bits - 1``.
    speed : float
        Speed value of the module [rad/s, mechanical].
    edges : int
        Signed number of edges counted in the period.
    """

    position_count: int
    speed: float
    edges: int


class Encoder:
    """Encoder module, sampled once per control period.

    Parameters
    ----------
    params : EncoderParams
        Encoder parameters.
    window : float
        Control period, the M-method window [s].
    t0 : float
        Time of the first sample [s].
    theta0 : float
        Mechanical angle at ``t0`` [rad].
    """

    def __init__(self, params: EncoderParams, window: float, t0: float = 0.0, theta0: float = 0.0) -> None:
        if not window > 0.0:
            raise ValueError(f"Encoder window must be > 0, got {window!r}")
        self.params = params
        self.window = window
        self._k = params.edges_per_rev / _TWO_PI  # edges per rad
        self._delta = _TWO_PI / params.edges_per_rev  # rad per edge
        self._mask = (1 << params.counter_bits) - 1
        self._m_quantum = params.m_resolution(window)
        self._count = math.floor(theta0 * self._k)
        self._t = t0
        self._theta = theta0
        # MT state: count and (clock-quantised) time of the last edge seen.
        self._edge_count = self._count
        self._edge_time = t0
        self._mt_speed = 0.0
        first = EncoderSample(self._count & self._mask, 0.0, 0)
        self._queue: deque[EncoderSample] = deque([first] * (params.delay_periods + 1), maxlen=params.delay_periods + 1)

    def sample(self, t: float, theta_m: float) -> EncoderSample:
        """Sample the shaft and return the module's (possibly delayed) outputs.

        Parameters
        ----------
        t : float
            Sample time [s].
        theta_m : float
            True mechanical angle [rad], unwrapped.

        Returns
        -------
        EncoderSample
            Outputs of ``delay_periods`` periods ago (the present ones if 0).
        """
        count = math.floor(theta_m * self._k)
        edges = count - self._count
        if self.params.method == "M":
            speed = edges * self._m_quantum
        else:
            speed = self._mt(t, theta_m, count, edges)
        self._count = count
        self._t = t
        self._theta = theta_m
        self._queue.append(EncoderSample(count & self._mask, speed, edges))
        return self._queue[0]

    def _mt(self, t: float, theta_m: float, count: int, edges: int) -> float:
        """MT speed: edges between the last edges of two windows over the timer-measured time."""
        f_c = self.params.mt_clock_hz
        if edges == 0:
            # No edge: the speed is at most one edge over the time since the last edge.
            bound = self._delta / max(t - self._edge_time, 1.0 / f_c)
            if abs(self._mt_speed) > bound:
                self._mt_speed = math.copysign(bound, self._mt_speed)
            return self._mt_speed
        # Angle of the last edge crossed: count*delta going forward, (count+1)*delta backward.
        theta_e = (count if edges > 0 else count + 1) * self._delta
        d_theta = theta_m - self._theta
        frac = (theta_e - self._theta) / d_theta if d_theta != 0.0 else 1.0
        frac = min(max(frac, 0.0), 1.0)
        t_e = math.floor((self._t + frac * (t - self._t)) * f_c) / f_c
        dt = t_e - self._edge_time
        if dt > 0.0:
            self._mt_speed = (count - self._edge_count) * self._delta / dt
        self._edge_count = count
        self._edge_time = t_e
        return self._mt_speed


__all__ = ["EncoderParams", "EncoderSample", "Encoder"]
