"""Speed controllers K1/K2: continuous LTI systems discretised at the control period.

Both controllers are given in the preset as continuous-time systems (transfer
function or state space) from the speed error ``e = omega_ref - omega_meas``
(rad/s) to the torque reference ``T_e_ref`` (N·m). They are discretised once,
with the **Tustin (bilinear) transform without pre-warping**, at the control
period ``Ts``. Tustin maps the stable left half-plane onto the unit disc, so a
stable design stays stable at any ``Ts``, and its gain/phase error is small
well below the Nyquist frequency (pi/Ts = 3142 rad/s at 1 ms), far above the
speed-loop crossover (a few tens of rad/s). ZOH is offered for comparison.

The conversions (transfer function to state space, Tustin, the tracking
observer's gain) are written here with numpy alone, as the same sequence of
operations as ``scipy.signal.tf2ss``, ``cont2discrete(..., "bilinear")`` and
the single-output case of ``place_poles``: ``drive-ecu run`` builds them at
start-up, and importing ``scipy.signal`` costs 2-5 s on a host and about a
minute in a slow guest, longer than the bench waits for the ECU. The tests
hold them to scipy bit for bit on every shipped preset and on random systems.

The per-period step uses plain Python floats over precomputed tuples: at
third order this is a few microseconds, much cheaper than numpy's per-call
overhead for 3x3 products.

Both controllers run on the same speed error in every period (the inactive one
is not frozen), so switching just selects the other output; the torque step at
a switch (``bump``) is measured by :class:`SpeedControllerPair`.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

Matrix = tuple[tuple[float, ...], ...]


class Discretisation(enum.Enum):
    """Continuous-to-discrete mapping used for every controller and filter."""

    TUSTIN = "tustin"
    ZOH = "zoh"


def _as_matrix(rows: Sequence[Sequence[float]] | np.ndarray) -> Matrix:
    arr = np.atleast_2d(np.asarray(rows, dtype=float))
    return tuple(tuple(float(v) for v in row) for row in arr)


@dataclass(frozen=True)
class ContinuousLti:
    """Continuous-time state-space system ``x' = A x + B u``, ``y = C x + D u``.

    Attributes
    ----------
    A, B, C, D : tuple of tuple of float
        State-space matrices (n x n, n x m, p x n, p x m). A static gain has
        ``n = 0`` and is stored with empty ``A``/``B``/``C``.
    """

    A: Matrix
    B: Matrix
    C: Matrix
    D: Matrix

    @property
    def nstates(self) -> int:
        """Number of states n."""
        return len(self.A)

    @property
    def ninputs(self) -> int:
        """Number of inputs m."""
        return len(self.D[0])

    @property
    def noutputs(self) -> int:
        """Number of outputs p."""
        return len(self.D)

    @classmethod
    def from_ss(cls, A, B, C, D) -> "ContinuousLti":
        """Build from array-likes; shapes are checked by :meth:`arrays`."""
        sys = cls(_as_matrix(A) if np.size(A) else (), _as_matrix(B) if np.size(B) else (),
                  _as_matrix(C) if np.size(C) else (), _as_matrix(D))
        sys.arrays()
        return sys

    @classmethod
    def from_tf(cls, num: Sequence[float], den: Sequence[float]) -> "ContinuousLti":
        """SISO realisation of ``num(s)/den(s)`` (descending powers of s, proper).

        The controllable canonical form of ``scipy.signal.tf2ss``: companion
        matrix of the monic denominator, ``C = b[1:] - b[0] a[1:]``,
        ``D = b[0]`` with ``b`` the numerator padded to the denominator's
        length. A static gain keeps scipy's one zero state.
        """
        num_a = np.atleast_1d(np.asarray(num, dtype=float))
        den_a = np.trim_zeros(np.atleast_1d(np.asarray(den, dtype=float)), "f")
        if den_a.size == 0:
            raise ValueError("the denominator is zero")
        num_a = num_a / den_a[0]
        den_a = den_a / den_a[0]
        num_a = np.trim_zeros(num_a, "f") if np.any(num_a) else num_a[-1:]
        K, M = len(den_a), len(num_a)
        if M > K:
            raise ValueError("improper transfer function: deg(num) > deg(den)")
        b = np.concatenate([np.zeros(K - M), num_a])[None, :]
        D = np.atleast_2d(b[:, 0]).reshape(1, 1)
        if K == 1:
            return cls.from_ss(np.zeros((1, 1)), np.zeros((1, 1)), np.zeros((1, 1)), D)
        A = np.r_[-np.array([den_a[1:]]), np.eye(K - 2, K - 1)]
        B = np.eye(K - 1, 1)
        C = b[:, 1:] - np.outer(b[:, 0], den_a[1:])
        return cls.from_ss(A, B, C, D)

    @classmethod
    def hstack_tf(cls, tfs: Sequence[tuple[Sequence[float], Sequence[float]]]) -> "ContinuousLti":
        """One-output, multi-input system ``y = sum_i H_i(s) u_i`` (block-diagonal states)."""
        parts = [cls.from_tf(num, den).arrays() for num, den in tfs]
        n = sum(p[0].shape[0] for p in parts)
        m = len(parts)
        A = np.zeros((n, n))
        B = np.zeros((n, m))
        C = np.zeros((1, n))
        D = np.zeros((1, m))
        i = 0
        for j, (a, b, c, d) in enumerate(parts):
            k = a.shape[0]
            A[i:i + k, i:i + k] = a
            B[i:i + k, j:j + 1] = b
            C[:, i:i + k] = c
            D[0, j] = d[0, 0]
            i += k
        return cls.from_ss(A, B, C, D)

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Matrices as numpy arrays with consistent shapes (raises ValueError)."""
        D = np.asarray(self.D, dtype=float).reshape(len(self.D), -1)
        p, m = D.shape
        n = len(self.A)
        A = np.asarray(self.A, dtype=float).reshape(n, n)
        B = np.asarray(self.B, dtype=float).reshape(n, m)
        C = np.asarray(self.C, dtype=float).reshape(p, n)
        return A, B, C, D

    def poles(self) -> np.ndarray:
        """Eigenvalues of A (rad/s)."""
        A = self.arrays()[0]
        return np.linalg.eigvals(A) if A.size else np.zeros(0)

    def dcgain(self) -> np.ndarray:
        """``D - C A^-1 B`` (inf where A is singular)."""
        A, B, C, D = self.arrays()
        if A.size == 0:
            return D
        try:
            return D - C @ np.linalg.solve(A, B)
        except np.linalg.LinAlgError:
            return np.full(D.shape, np.inf)


@dataclass(frozen=True)
class DiscreteLti:
    """Discrete-time system ``x[k+1] = Ad x[k] + Bd u[k]``, ``y[k] = Cd x[k] + Dd u[k]``.

    Attributes
    ----------
    Ad, Bd, Cd, Dd : tuple of tuple of float
        Discrete matrices.
    Ts : float
        Sample period (s).
    method : Discretisation
        How it was obtained from the continuous system.
    """

    Ad: Matrix
    Bd: Matrix
    Cd: Matrix
    Dd: Matrix
    Ts: float
    method: Discretisation

    @classmethod
    def from_continuous(cls, sys: ContinuousLti, Ts: float,
                        method: Discretisation = Discretisation.TUSTIN) -> "DiscreteLti":
        """Discretise ``sys`` at ``Ts`` (s) with ``method``.

        Tustin is the generalised bilinear transform with alpha = 1/2, as
        ``scipy.signal.cont2discrete`` computes it:
        ``Ad = (I - A Ts/2)^-1 (I + A Ts/2)``, ``Bd = (I - A Ts/2)^-1 B Ts``,
        ``Cd = C (I - A Ts/2)^-1``, ``Dd = D + C Bd / 2``. ZOH takes the
        exponential of ``[[A, B], [0, 0]] Ts`` (scipy.linalg, imported only
        then: no shipped preset uses it).
        """
        A, B, C, D = sys.arrays()
        if A.size == 0:
            return cls((), (), (), _as_matrix(D), float(Ts), method)
        n, m = B.shape
        if method is Discretisation.TUSTIN:
            alpha = 0.5
            ima = np.eye(n) - alpha * Ts * A
            Ad = np.linalg.solve(ima, np.eye(n) + (1.0 - alpha) * Ts * A)
            Bd = np.linalg.solve(ima, Ts * B)
            Cd = np.linalg.solve(ima.T, C.T).T
            Dd = D + alpha * (C @ Bd)
        else:
            from scipy.linalg import expm

            em = np.zeros((n + m, n + m))
            em[:n, :n] = A * Ts
            em[:n, n:] = B * Ts
            ms = expm(em)
            Ad, Bd, Cd, Dd = ms[:n, :n], ms[:n, n:], C, D
        return cls(_as_matrix(Ad), _as_matrix(Bd), _as_matrix(Cd), _as_matrix(Dd), float(Ts), method)


class LtiRunner:
    """State of a :class:`DiscreteLti`, stepped with plain floats.

    Splitting :meth:`output1` and :meth:`update` lets a caller saturate the
    output and decide whether to update (anti-windup) without recomputing.

    :meth:`output_scalar`/:meth:`update_scalar` (one input) and
    :meth:`output_pair`/:meth:`update_pair` (two inputs) take the inputs as
    plain floats and are unrolled for two and three states, the orders of
    every controller and filter shipped. Each unrolled sum adds its terms in
    the order of the generic loop (``0.0``, then ``C x`` by state, then
    ``D u`` by input), so the results are bit-for-bit those of
    :meth:`output1`/:meth:`update`.
    """

    __slots__ = ("sys", "x", "_A", "_B", "_C", "_D", "_n", "_m", "_c", "_d", "_ab")

    def __init__(self, sys: DiscreteLti) -> None:
        self.sys = sys
        self._A = sys.Ad
        self._B = sys.Bd
        self._C = sys.Cd
        self._D = sys.Dd
        self._n = len(sys.Ad)
        self._m = len(sys.Dd[0])
        # Flat coefficient tuples for the unrolled paths: first output row,
        # its feed-through row, and [A | B] row by row.
        self._c = tuple(sys.Cd[0]) if self._n else ()
        self._d = tuple(sys.Dd[0])
        self._ab = tuple(v for i in range(self._n) for v in sys.Ad[i] + sys.Bd[i])
        self.x = [0.0] * self._n

    def reset(self) -> None:
        """Set the state to zero."""
        self.x = [0.0] * self._n

    def output1(self, u: Sequence[float]) -> float:
        """First output ``y0 = Cd[0] x + Dd[0] u`` for the current state."""
        c = self._C[0] if self._n else ()
        d = self._D[0]
        x = self.x
        y = 0.0
        for i in range(self._n):
            y += c[i] * x[i]
        for j in range(self._m):
            y += d[j] * u[j]
        return y

    def update(self, u: Sequence[float]) -> None:
        """Advance the state one period with input ``u``."""
        A = self._A
        B = self._B
        x = self.x
        n = self._n
        m = self._m
        new = [0.0] * n
        for i in range(n):
            a = A[i]
            b = B[i]
            s = 0.0
            for j in range(n):
                s += a[j] * x[j]
            for j in range(m):
                s += b[j] * u[j]
            new[i] = s
        self.x = new

    def step1(self, u: Sequence[float]) -> float:
        """Output then update; returns the first output."""
        y = self.output1(u)
        self.update(u)
        return y

    def output_scalar(self, u0: float) -> float:
        """:meth:`output1` of a one-input system, input as a float."""
        n = self._n
        if n == 3:
            c0, c1, c2 = self._c
            x0, x1, x2 = self.x
            return 0.0 + c0 * x0 + c1 * x1 + c2 * x2 + self._d[0] * u0
        if n == 2:
            c0, c1 = self._c
            x0, x1 = self.x
            return 0.0 + c0 * x0 + c1 * x1 + self._d[0] * u0
        return self.output1((u0,))

    def update_scalar(self, u0: float) -> None:
        """:meth:`update` of a one-input system, input as a float."""
        n = self._n
        if n == 3:
            a00, a01, a02, b0, a10, a11, a12, b1, a20, a21, a22, b2 = self._ab
            x0, x1, x2 = self.x
            self.x = [0.0 + a00 * x0 + a01 * x1 + a02 * x2 + b0 * u0,
                      0.0 + a10 * x0 + a11 * x1 + a12 * x2 + b1 * u0,
                      0.0 + a20 * x0 + a21 * x1 + a22 * x2 + b2 * u0]
        elif n == 2:
            a00, a01, b0, a10, a11, b1 = self._ab
            x0, x1 = self.x
            self.x = [0.0 + a00 * x0 + a01 * x1 + b0 * u0,
                      0.0 + a10 * x0 + a11 * x1 + b1 * u0]
        else:
            self.update((u0,))

    def step_scalar(self, u0: float) -> float:
        """:meth:`output_scalar` then :meth:`update_scalar` in one call; returns the output."""
        if self._n == 3:
            c0, c1, c2 = self._c
            a00, a01, a02, b0, a10, a11, a12, b1, a20, a21, a22, b2 = self._ab
            x0, x1, x2 = self.x
            self.x = [0.0 + a00 * x0 + a01 * x1 + a02 * x2 + b0 * u0,
                      0.0 + a10 * x0 + a11 * x1 + a12 * x2 + b1 * u0,
                      0.0 + a20 * x0 + a21 * x1 + a22 * x2 + b2 * u0]
            return 0.0 + c0 * x0 + c1 * x1 + c2 * x2 + self._d[0] * u0
        if self._n == 2:
            c0, c1 = self._c
            a00, a01, b0, a10, a11, b1 = self._ab
            x0, x1 = self.x
            self.x = [0.0 + a00 * x0 + a01 * x1 + b0 * u0,
                      0.0 + a10 * x0 + a11 * x1 + b1 * u0]
            return 0.0 + c0 * x0 + c1 * x1 + self._d[0] * u0
        y = self.output_scalar(u0)
        self.update_scalar(u0)
        return y

    def output_pair(self, u0: float, u1: float) -> float:
        """:meth:`output1` of a two-input system, inputs as floats."""
        n = self._n
        if n == 3:
            c0, c1, c2 = self._c
            d0, d1 = self._d
            x0, x1, x2 = self.x
            return 0.0 + c0 * x0 + c1 * x1 + c2 * x2 + d0 * u0 + d1 * u1
        if n == 2:
            c0, c1 = self._c
            d0, d1 = self._d
            x0, x1 = self.x
            return 0.0 + c0 * x0 + c1 * x1 + d0 * u0 + d1 * u1
        return self.output1((u0, u1))

    def update_pair(self, u0: float, u1: float) -> None:
        """:meth:`update` of a two-input system, inputs as floats."""
        n = self._n
        if n == 3:
            (a00, a01, a02, b00, b01, a10, a11, a12, b10, b11,
             a20, a21, a22, b20, b21) = self._ab
            x0, x1, x2 = self.x
            self.x = [0.0 + a00 * x0 + a01 * x1 + a02 * x2 + b00 * u0 + b01 * u1,
                      0.0 + a10 * x0 + a11 * x1 + a12 * x2 + b10 * u0 + b11 * u1,
                      0.0 + a20 * x0 + a21 * x1 + a22 * x2 + b20 * u0 + b21 * u1]
        elif n == 2:
            a00, a01, b00, b01, a10, a11, b10, b11 = self._ab
            x0, x1 = self.x
            self.x = [0.0 + a00 * x0 + a01 * x1 + b00 * u0 + b01 * u1,
                      0.0 + a10 * x0 + a11 * x1 + b10 * u0 + b11 * u1]
        else:
            self.update((u0, u1))

    def add_scaled(self, gain: Sequence[float], k: float) -> None:
        """``x += gain * k`` element by element (the tracking correction)."""
        if self._n == 3:
            x0, x1, x2 = self.x
            g0, g1, g2 = gain
            self.x = [x0 + g0 * k, x1 + g1 * k, x2 + g2 * k]
        else:
            self.x = [x + g * k for x, g in zip(self.x, gain)]


class SpeedController:
    """One discretised speed controller with a torque limit and clamping anti-windup.

    Anti-windup (valid for any LTI controller, integrating or not): when the
    output is saturated and the state update would push the unsaturated
    output further beyond the limit, the state is held. A plain integrator
    back-calculation has no meaning for a general third-order controller.

    Parameters
    ----------
    sys : DiscreteLti
        SISO controller, speed error (rad/s) -> torque (N·m).
    """

    __slots__ = ("runner", "torque_unsat", "torque", "anti_windup")

    def __init__(self, sys: DiscreteLti, anti_windup: bool = True) -> None:
        self.runner = LtiRunner(sys)
        self.anti_windup = anti_windup
        self.torque_unsat = 0.0
        self.torque = 0.0

    def step(self, e: float, torque_limit: float) -> float:
        """Compute the limited torque (N·m) for speed error ``e`` (rad/s) and update."""
        runner = self.runner
        old = runner.x
        # output and update in one call; the update is undone below if the
        # anti-windup holds the state (step_scalar replaces x, never mutates it)
        y = runner.step_scalar(e)
        lim = torque_limit
        if y > lim:
            ys = lim
        elif y < -lim:
            ys = -lim
        else:
            ys = y
        if ys != y and self.anti_windup:
            y_next = runner.output_scalar(e)
            # Hold the state only if it would drive the output deeper into
            # saturation; recovering motion is always allowed.
            if (y > lim and y_next > y) or (y < -lim and y_next < y):
                runner.x = old
        self.torque_unsat = y
        self.torque = ys
        return ys

    def reset(self) -> None:
        """Zero the controller state."""
        self.runner.reset()
        self.torque_unsat = 0.0
        self.torque = 0.0


class SpeedControllerPair:
    """K1 and K2 on the same speed error; selects the active one and measures the bump.

    ``bump`` is the torque step at the latest switch, ``T_new - T_old`` (N·m),
    both evaluated in the switching period; it stays at that value until the
    next switch.

    With ``tracking_bandwidth`` = 0 the inactive controller runs open on the
    speed error (the paper's scheme). That is bumpless only if both
    controllers happen to output the same torque; two controllers with
    (near-)integrators do not: the inactive one never sees the error it would
    need to build up the load torque, and the switch steps the torque by tens
    of N·m. With ``tracking_bandwidth`` > 0 the inactive controller is run as
    an observer of the applied torque, ``x+ = Ad x + Bd e + L (T_applied - y)``,
    with L placing the eigenvalues of ``Ad - L Cd`` at ``exp(-w Ts)`` for
    w = bw, 1.5 bw, 2 bw (rad/s): its output converges to the torque being
    applied, so at the switch it takes over from that torque (observer-based
    bumpless transfer, Astrom and Hagglund's tracking generalised to a
    state-space controller).
    """

    __slots__ = ("k1", "k2", "active", "bump", "_gain", "_gain1", "_gain2")

    def __init__(self, k1: DiscreteLti, k2: DiscreteLti, anti_windup: bool = True,
                 tracking_bandwidth: float = 0.0) -> None:
        self.k1 = SpeedController(k1, anti_windup)
        self.k2 = SpeedController(k2, anti_windup)
        self.active = 1
        self.bump = 0.0
        self._gain = None
        if tracking_bandwidth > 0.0:
            self._gain = (tracking_gain(k1, tracking_bandwidth),
                          tracking_gain(k2, tracking_bandwidth))
        # unpacked once: step() reads them every period
        self._gain1, self._gain2 = self._gain if self._gain is not None else (None, None)

    def step(self, e: float, torque_limit: float, active: int) -> float:
        """Run both controllers on ``e`` (rad/s); return the torque of ``active`` (1|2)."""
        k1 = self.k1
        k2 = self.k2
        t1 = k1.step(e, torque_limit)
        t2 = k2.step(e, torque_limit)
        if active != self.active:
            self.bump = (t2 - t1) if active == 2 else (t1 - t2)
            self.active = active
        if active == 1:
            applied = t1
            idle = k2
            gain = self._gain2
        else:
            applied = t2
            idle = k1
            gain = self._gain1
        if gain is not None:
            # the idle controller's update already ran; add the observer term
            # with the output it gave this period (its unsaturated output)
            idle.runner.add_scaled(gain, applied - idle.torque_unsat)
        return applied

    def reset(self) -> None:
        """Zero both controllers (after leaving the safe state)."""
        self.k1.reset()
        self.k2.reset()


def tf_is_proper(num: Sequence[float], den: Sequence[float]) -> bool:
    """True when deg(num) <= deg(den) after stripping leading zeros."""
    n = np.trim_zeros(np.asarray(num, dtype=float), "f")
    d = np.trim_zeros(np.asarray(den, dtype=float), "f")
    return d.size > 0 and n.size <= d.size


def max_real_pole(sys: ContinuousLti) -> float:
    """Largest real part of the poles (rad/s); -inf for a static gain."""
    p = sys.poles()
    return float(np.max(p.real)) if p.size else -math.inf


def tracking_gain(sys: DiscreteLti, bandwidth: float) -> tuple[float, ...]:
    """Observer gain L of the bumpless-transfer tracking loop (see SpeedControllerPair).

    Places the eigenvalues of ``Ad - L Cd`` at ``exp(-w Ts)``, w = bandwidth
    (rad/s) times 1, 1.5, 2, ...; one per controller state.

    By duality this places the poles of ``A' - C' L'``, a single-input
    problem, with the Kautsky-Nichols-Van Dooren construction that
    ``scipy.signal.place_poles`` runs for one input (no iteration: with one
    input the gain is unique): one eigenvector per pole from the null space
    of ``U1' (A' - p I)``, then ``K`` from ``X diag(p) X^-1 = A' + B K``.
    Ackermann's formula gives the same gain in exact arithmetic but loses
    six digits here (the observability matrix of K2 has cond ~1e11).
    """
    A = np.array(sys.Ad, dtype=float)
    C = np.array(sys.Cd, dtype=float)
    n = A.shape[0]
    if n == 0:
        return ()
    poles = np.exp(-bandwidth * sys.Ts * (1.0 + 0.5 * np.arange(n)))
    At, Bt = A.T, C.T
    u, z = np.linalg.qr(Bt, mode="complete")
    u0, u1, z = u[:, :1], u[:, 1:], z[:1, :]
    vectors = []
    for p in poles:
        Q, _ = np.linalg.qr((u1.T @ (At - p * np.eye(n))).T, mode="complete")
        v = np.sum(Q[:, n - 1:], axis=1)[:, np.newaxis]
        vectors.append(v / np.linalg.norm(v))
    X = np.hstack(vectors)
    closed = np.linalg.solve(X.T, np.diag(poles) @ X.T).T
    L = np.linalg.solve(z, u0.T @ (closed - At))
    return tuple(float(-v) for v in L[0, :])
