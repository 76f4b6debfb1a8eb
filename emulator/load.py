"""Load-torque profiles: composable parts summed into one profile.

Every part has ``torque(t, omega) -> float`` [N m] for time ``t`` [s] and
mechanical speed ``omega`` [rad/s]; a positive load torque opposes positive
speed. Parts add with ``+``. The parts are frozen dataclasses so a scenario
file can build them by field name.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass


class LoadProfile:
    """Base of the load-torque profiles."""

    def torque(self, t: float, omega: float) -> float:
        """Load torque [N m] at time ``t`` [s] and mechanical speed ``omega`` [rad/s]."""
        raise NotImplementedError

    def __add__(self, other: LoadProfile) -> LoadProfile:
        if not isinstance(other, LoadProfile):
            return NotImplemented
        left = self.parts if isinstance(self, LoadSum) else (self,)
        right = other.parts if isinstance(other, LoadSum) else (other,)
        return LoadSum(left + right)


@dataclass(frozen=True)
class Constant(LoadProfile):
    """Constant torque.

    Parameters
    ----------
    torque_value : float
        Torque [N m].
    """

    torque_value: float = 0.0

    def torque(self, t: float, omega: float) -> float:
        return self.torque_value


@dataclass(frozen=True)
class Step(LoadProfile):
    """Step from ``initial`` to ``final`` at ``time``.

    Parameters
    ----------
    time : float
        Step time [s].
    final : float
        Torque from ``time`` on [N m]. Default: the paper's rated load,
        5000 W / (1450 rpm) = 32.9 N m.
    initial : float
        Torque before ``time`` [N m].
    """

    # Source: the paper's test 1/2 apply the rated load at 1 s.
    time: float = 1.0
    final: float = 5000.0 / (1450.0 * math.pi / 30.0)
    initial: float = 0.0

    def torque(self, t: float, omega: float) -> float:
        return self.final if t >= self.time else self.initial


@dataclass(frozen=True)
class Ramp(LoadProfile):
    """Linear ramp from ``(t_start, torque_start)`` to ``(t_end, torque_end)``, held outside.

    Parameters
    ----------
    t_start, t_end : float
        Start and end of the ramp [s], ``t_end > t_start``.
    torque_start, torque_end : float
        Torque at the start and at the end [N m].
    """

    t_start: float = 0.0
    t_end: float = 1.0
    torque_start: float = 0.0
    torque_end: float = 0.0

    def __post_init__(self) -> None:
        if not self.t_end > self.t_start:
            raise ValueError("Ramp: t_end must be > t_start")

    def torque(self, t: float, omega: float) -> float:
        if t <= self.t_start:
            return self.torque_start
        if t >= self.t_end:
            return self.torque_end
        x = (t - self.t_start) / (self.t_end - self.t_start)
        return self.torque_start + x * (self.torque_end - self.torque_start)


@dataclass(frozen=True)
class SpeedProportional(LoadProfile):
    """Torque proportional to speed, ``k omega``, from ``t_start`` on.

    Parameters
    ----------
    k : float
        Coefficient [N m s/rad].
    t_start : float
        Time from which it acts [s].
    """

    k: float = 0.0
    t_start: float = float("-inf")

    def torque(self, t: float, omega: float) -> float:
        return self.k * omega if t >= self.t_start else 0.0


@dataclass(frozen=True)
class Table(LoadProfile):
    """Torque interpolated linearly in a time table, held before the first and after the last point.

    Parameters
    ----------
    times : tuple of float
        Strictly increasing times [s].
    torques : tuple of float
        Torques at those times [N m].
    """

    times: tuple[float, ...] = (0.0,)
    torques: tuple[float, ...] = (0.0,)

    def __post_init__(self) -> None:
        times = tuple(float(x) for x in self.times)
        torques = tuple(float(x) for x in self.torques)
        if len(times) != len(torques) or not times:
            raise ValueError("Table: times and torques must be non-empty and of equal length")
        if any(b <= a for a, b in zip(times, times[1:])):
            raise ValueError("Table: times must be strictly increasing")
        # Normalise lists (from TOML) to tuples so the dataclass stays hashable.
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "torques", torques)

    def torque(self, t: float, omega: float) -> float:
        ts, qs = self.times, self.torques
        if t <= ts[0]:
            return qs[0]
        if t >= ts[-1]:
            return qs[-1]
        k = bisect.bisect_right(ts, t)
        t0, t1 = ts[k - 1], ts[k]
        return qs[k - 1] + (t - t0) / (t1 - t0) * (qs[k] - qs[k - 1])


@dataclass(frozen=True)
class LoadSum(LoadProfile):
    """Sum of parts.

    Parameters
    ----------
    parts : tuple of LoadProfile
        The parts; an empty sum is no load.
    """

    parts: tuple[LoadProfile, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "parts", tuple(self.parts))

    def torque(self, t: float, omega: float) -> float:
        total = 0.0  # a plain loop: a generator in sum() costs more per call
        for part in self.parts:
            total += part.torque(t, omega)
        return total


__all__ = ["LoadProfile", "Constant", "Step", "Ramp", "SpeedProportional", "Table", "LoadSum"]
