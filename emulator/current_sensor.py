"""Phase-current sensors: offset, noise, range and ADC quantisation.

Simplifications: each sensor is memoryless (no bandwidth limit, no sampling
jitter), gain error is not modelled (a fault injector can add it), the noise
is white Gaussian drawn from the generator passed in (never a global one).
The noise is drawn in blocks of ``NOISE_BLOCK`` samples per phase, because one
``Generator.normal`` call costs about as much as the rest of a plant sample;
the sequence is still fixed by the generator's seed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CurrentSensorParams:
    """Phase-current sensor parameters (the same for the three phases, except the offset).

    Parameters
    ----------
    lsb : float
        ADC resolution [A]; 0 disables quantisation. Default: 12 bits over +-25 A.
    noise_std : float
        Standard deviation of white Gaussian noise [A].
    offset : float or tuple of 3 floats
        Offset [A], common to all phases (float) or per phase ``(a, b, c)``.
    full_scale : float
        Measuring range +-full_scale [A]; readings are clipped to it.
    """

    # Source: not in the paper; a typical 12-bit, +-25 A measurement chain.
    lsb: float = 50.0 / 4096.0
    noise_std: float = 0.0
    offset: float | tuple[float, float, float] = 0.0
    full_scale: float = 25.0

    def __post_init__(self) -> None:
        if self.lsb < 0.0:
            raise ValueError(f"CurrentSensorParams.lsb must be >= 0, got {self.lsb!r}")
        if self.noise_std < 0.0:
            raise ValueError(f"CurrentSensorParams.noise_std must be >= 0, got {self.noise_std!r}")
        if not self.full_scale > 0.0:
            raise ValueError(f"CurrentSensorParams.full_scale must be > 0, got {self.full_scale!r}")
        off = self.offset
        if isinstance(off, (int, float)):
            off = (float(off),) * 3
        else:
            off = tuple(float(x) for x in off)
            if len(off) != 3:
                raise ValueError("CurrentSensorParams.offset must be a float or 3 floats")
        # Normalise to a tuple so TOML arrays and scalars give the same object.
        object.__setattr__(self, "offset", off)


#: Samples per phase drawn from the generator at a time.
NOISE_BLOCK = 1024


class CurrentSensor:
    """Measures three phase currents.

    Parameters
    ----------
    params : CurrentSensorParams
        Sensor parameters.
    rng : numpy.random.Generator
        Source of the noise (seeded by the caller).
    """

    def __init__(self, params: CurrentSensorParams, rng: np.random.Generator) -> None:
        self.params = params
        self.rng = rng
        self._off = params.offset
        self._lsb = params.lsb
        self._fs = params.full_scale
        self._noise: list[tuple[float, float, float]] = []
        self._k = 0

    def _next_noise(self) -> tuple[float, float, float]:
        if self._k >= len(self._noise):
            block = self.rng.normal(0.0, self.params.noise_std, (NOISE_BLOCK, 3))
            self._noise = [tuple(row) for row in block.tolist()]
            self._k = 0
        n = self._noise[self._k]
        self._k += 1
        return n

    def _reading(self, x: float) -> float:
        fs = self._fs
        x = fs if x > fs else (-fs if x < -fs else x)
        if self._lsb > 0.0:
            x = round(x / self._lsb) * self._lsb
        return float(x)

    def measure(self, i_a: float, i_b: float, i_c: float) -> tuple[float, float, float]:
        """Readings of the three sensors [A] for true phase currents [A]."""
        oa, ob, oc = self._off
        xa, xb, xc = i_a + oa, i_b + ob, i_c + oc
        if self.params.noise_std > 0.0:
            na, nb, nc = self._next_noise()
            xa, xb, xc = xa + na, xb + nb, xc + nc
        r = self._reading
        return r(xa), r(xb), r(xc)


__all__ = ["CurrentSensorParams", "CurrentSensor"]
