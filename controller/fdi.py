"""Fault detection: one LTI residual generator, an evaluation, a threshold.

Every residual generator is one LTI system with inputs ``[speed_meas (rad/s),
torque (N m)]`` and one output r (docs/architecture.md). It is discretised
at the control period with the preset's method and stepped with plain floats.
The evaluation is an optional LTI filter (band-pass/high-pass/low-pass) on r
followed by a norm: ``abs`` (instantaneous magnitude) or ``rms`` (moving RMS
over a window of whole periods). The alarm is ``level >= threshold``.

Torque pairing, two phases per period: :meth:`Fdi.step` computes
``r_k = C x_k + D_y y_k + D_u u_{k-1}`` from the speed sampled at t_k, before
the controller runs; :meth:`Fdi.update` then advances the state with
``(y_k, u_k)``, ``u_k`` being the torque applied over [t_k, t_{k+1}].

Discretisation (``fdi.method``): the shipped presets use **Tustin**. Tustin
maps s = 0 to z = 1 and keeps the observer's double zero of ``r/y`` there,
so a constant load (a speed ramp in open loop) leaves exactly no residual
(checked in tests/controller/test_fdi.py: 1e-11 rad/s), while ZOH on the
sampled speed leaves a residual proportional to the acceleration (1.7 rad/s
at 3290 rad/s^2). The ``D_u u_k`` term Tustin creates is taken with
``u_{k-1}`` (no algebraic loop through the controller); that error is a
short pulse at torque steps, well below the noise band's threshold.

Two residuals ship:

* ``load_torque_observer`` (default preset): a Luenberger observer of
  ``[omega, T_L]`` for ``J omega' = T - T_L - fv omega``, ``T_L' = 0``; the
  residual is the innovation ``r = y - omega_hat``. A constant load is an
  observer state, so it is rejected in steady state (decoupled from the load
  torque); with observer poles far above ``fv/J`` the innovation depends on
  J and fv only through the slow mechanical transients. It is evaluated in
  the sensor-noise band (high-pass) with a moving RMS.
* ``paper``: eq. 25-28, ``hy = F``, ``hu = -F G`` with ``G = k/(s+a)`` (the
  paper's ``G_u`` is taken as ``-G`` so that ``r = F (y - G u)``; DESIGN
  finding 3: the load torque drives it without bound, implemented literally).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from controller.preset import EvaluationSpec, FdiSpec
from controller.speed_control import ContinuousLti, Discretisation, DiscreteLti, LtiRunner


def load_torque_observer(J: float, fv: float, omega_0: float, output: str = "innovation") -> ContinuousLti:
    """Observer residual generator for ``[omega, T_L]``, both observer poles at ``-omega_0``.

    Parameters
    ----------
    J : float
        Model inertia (kg m^2).
    fv : float
        Model viscous friction (N m s/rad).
    omega_0 : float
        Observer bandwidth (rad/s), double pole.
    output : {"innovation", "speed"}
        ``r = y - omega_hat`` (the residual) or ``omega_hat`` itself (a
        model-based speed estimate, used for the orientation in K2 mode).

    Returns
    -------
    ContinuousLti
        Inputs ``[y (rad/s), T (N m)]``, one output (rad/s).

    Notes
    -----
    Plant ``A = [[-a, -1/J], [0, 0]]``, ``B = [1/J, 0]^T``, ``C = [1, 0]``,
    ``a = fv/J``. With ``L = [l1, l2]``, ``det(sI - A + LC) = s^2 + (a + l1) s
    - l2/J``, so ``l1 = 2 omega_0 - a`` and ``l2 = -J omega_0^2``.
    """
    a = fv / J
    l1 = 2.0 * omega_0 - a
    l2 = -J * omega_0 ** 2
    A = [[-a - l1, -1.0 / J], [-l2, 0.0]]
    B = [[l1, 1.0 / J], [l2, 0.0]]
    if output == "innovation":
        C, D = [[-1.0, 0.0]], [[1.0, 0.0]]
    elif output == "speed":
        C, D = [[1.0, 0.0]], [[0.0, 0.0]]
    else:
        raise ValueError(f"output must be 'innovation' or 'speed', got {output!r}")
    return ContinuousLti.from_ss(A, B, C, D)


def paper_residual_tfs(J: float, fv: float) -> dict[str, tuple[list[float], list[float]]]:
    """``hy = F``, ``hu = -F G`` of eq. 25-28 with ``G = (1/J)/(s + fv/J)``.

    Returns
    -------
    dict
        ``{"hy": (num, den), "hu": (num, den)}``, descending powers of s.
    """
    f_num = [476.0]
    f_den = [108.2, 678.6, 131.9]
    k = 1.0 / J
    a = fv / J
    return {"hy": (f_num, f_den),
            "hu": ([-476.0 * k], list(np.polymul(f_den, [1.0, a])))}


class FdiOutput(NamedTuple):
    """One period of the FDI: raw residual r, evaluated level, alarm (bool)."""

    residual: float
    level: float
    alarm: bool


class ResidualEvaluator:
    """Optional filter then abs or moving RMS over ``window`` (s, rounded to whole periods)."""

    __slots__ = ("_filter", "_rms", "_n", "_buf", "_i", "_sumsq", "_count", "_since_resum")

    def __init__(self, spec: EvaluationSpec, Ts: float, method: Discretisation) -> None:
        self._filter = (LtiRunner(DiscreteLti.from_continuous(spec.filter, Ts, method))
                        if spec.filter is not None else None)
        self._rms = spec.norm == "rms"
        self._n = max(1, int(round(spec.window / Ts)))
        self._buf = [0.0] * self._n
        self._i = 0
        self._sumsq = 0.0
        self._count = 0
        self._since_resum = 0

    def step(self, r: float) -> float:
        """Evaluated level for the new residual sample ``r``."""
        filt = self._filter
        f = filt.step_scalar(r) if filt is not None else r
        if not self._rms:
            return abs(f)
        sq = f * f
        i = self._i
        n = self._n
        buf = self._buf
        self._sumsq += sq - buf[i]
        buf[i] = sq
        self._i = i + 1 if i + 1 < n else 0
        if self._count < n:
            self._count += 1
        since = self._since_resum + 1
        # A running sum drifts by rounding; re-summing once per window keeps
        # it exact at O(1) amortised cost.
        if since >= n:
            self._sumsq = math.fsum(buf)
            since = 0
        self._since_resum = since
        s = self._sumsq
        # max(s, 0.0) without the call (same result for -0.0 and NaN)
        return math.sqrt((0.0 if s < 0.0 else s) / n)

    def reset(self) -> None:
        """Forget the filter state and the window."""
        if self._filter is not None:
            self._filter.reset()
        self._buf = [0.0] * self._n
        self._i = 0
        self._sumsq = 0.0
        self._count = 0


class Fdi:
    """Residual generator + evaluator + threshold, stepped once per control period.

    Parameters
    ----------
    spec : FdiSpec
        From the preset.
    Ts : float
        Control period (s).
    method : Discretisation
        Discretisation of the residual generator and the filter.
    """

    __slots__ = ("spec", "threshold", "generator", "evaluator", "_y", "_u_prev")

    def __init__(self, spec: FdiSpec, Ts: float, method: Discretisation) -> None:
        self.spec = spec
        self.threshold = spec.threshold
        m = spec.method if spec.method is not None else method
        self.generator = LtiRunner(DiscreteLti.from_continuous(spec.residual, Ts, m))
        self.evaluator = ResidualEvaluator(spec.evaluation, Ts, m)
        self._y = 0.0
        self._u_prev = 0.0

    def step(self, speed_meas: float, enabled: bool = True) -> FdiOutput:
        """Residual, level and alarm from ``speed_meas`` (rad/s) sampled at t_k.

        With ``enabled`` false the residual and level are still computed (so
        they can be watched) but the alarm is suppressed. Call :meth:`update`
        once the torque of this period is known.
        """
        return FdiOutput(*self.evaluate(speed_meas, enabled))

    def evaluate(self, speed_meas: float, enabled: bool = True) -> tuple[float, float, bool]:
        """:meth:`step` as a plain ``(residual, level, alarm)`` tuple.

        The core calls this every period; a plain tuple is cheaper to build
        than :class:`FdiOutput`.
        """
        self._y = speed_meas
        r = self.generator.output_pair(speed_meas, self._u_prev)
        level = self.evaluator.step(r)
        return r, level, enabled and level >= self.threshold

    def update(self, torque: float) -> None:
        """Advance the generator with the torque (N m) applied over [t_k, t_{k+1}]."""
        self.generator.update_pair(self._y, torque)
        self._u_prev = torque

    def reset(self) -> None:
        """Zero the generator and the evaluator."""
        self.generator.reset()
        self.evaluator.reset()
        self._y = 0.0
        self._u_prev = 0.0
