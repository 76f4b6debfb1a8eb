"""Direct rotor-field-oriented control: transforms, current-model flux observer, flux PI.

Transform: **power-invariant Clarke**, matching the plant (emulator/motor.py
names the transform for the whole project): ``i_alpha + j i_beta =
sqrt(2/3) (i_a + a i_b + a^2 i_c)``. A space-vector magnitude is sqrt(3/2)
times the phase peak, and the torque is ``T_e = p (Lm/Lr) psi_rd i_sq``
(N m), the paper's eq. (2) without a 3/2 factor. The constant lives in
:attr:`controller.preset.MotorModel.torque_per_flux_current`. The currents
sent in DriveCommand are in these units too (what the power stage expects).

Rotor flux, current model in the estimated rotor-flux frame (rotor equations
with ``psi_rq = 0``)::

    Tr psi_rd' = Lm i_sd - psi_rd
    omega_slip = Lm i_sq / (Tr psi_rd)
    omega_frame = p omega_mech + omega_slip        (electrical rad/s)

``psi_rd`` is advanced with the exact discretisation of the first-order lag
(i_sd held over the period), the frame angle with the rate of the period:
``theta[k+1] = theta[k] + omega_frame[k] Ts``. The power stage rotates the
reference with that same rate between frames, so the ECU's angle and the
power stage's angle advance identically.

Two sources of the rotor angle ``p theta_m`` inside the frame angle (preset
``[foc] angle_source``):

* ``"integrated_speed"`` (the paper's DR-FOC): the measured speed is
  integrated, as above; noise on the speed value becomes a random walk of
  the frame angle, pulled back only through the rotor time constant;
* ``"encoder_position"`` (indirect FOC as an encoder-equipped drive builds
  it): ``theta[k] = p theta_m[k] + theta_slip[k]`` with ``theta_m`` from the
  encoder's position count (:class:`EncoderAngle`) and ``theta_slip`` the
  integrated slip; the speed value then reaches the torque only through
  the speed controller. The rate sent for the period is ``p`` times the
  position rate of the last period plus the slip.
"""

from __future__ import annotations

import math

from controller.preset import FluxControllerSpec, MotorModel

TWO_PI = 2.0 * math.pi
_K_ALPHA = math.sqrt(2.0 / 3.0)
_K_BETA = 1.0 / math.sqrt(2.0)


def clarke(i_a: float, i_b: float, i_c: float) -> tuple[float, float]:
    """Power-invariant Clarke transform (A) -> ``(i_alpha, i_beta)`` (A).

    ``i_alpha = sqrt(2/3) (i_a - i_b/2 - i_c/2)``, ``i_beta = (i_b - i_c)/sqrt(2)``.
    All three measured phases are used, so a common offset on the three
    sensors (zero sequence) cancels.
    """
    return _K_ALPHA * (i_a - 0.5 * (i_b + i_c)), _K_BETA * (i_b - i_c)


def alphabeta_to_dq(i_alpha: float, i_beta: float, theta: float) -> tuple[float, float]:
    """Park rotation by the frame angle ``theta`` (rad) -> ``(i_d, i_q)``."""
    c = math.cos(theta)
    s = math.sin(theta)
    return c * i_alpha + s * i_beta, -s * i_alpha + c * i_beta


def dq_to_alphabeta(i_d: float, i_q: float, theta: float) -> tuple[float, float]:
    """Inverse Park rotation."""
    c = math.cos(theta)
    s = math.sin(theta)
    return c * i_d - s * i_q, s * i_d + c * i_q


def wrap_angle(theta: float) -> float:
    """Angle in [0, 2 pi) (rad)."""
    theta = math.fmod(theta, TWO_PI)
    return theta + TWO_PI if theta < 0.0 else theta


class CurrentModelFluxObserver:
    """Rotor flux magnitude ``psi_rd`` (Wb) and frame angle ``theta`` (rad) from currents and speed.

    Parameters
    ----------
    motor : MotorModel
        Lm, Lr, Rr, p.
    Ts : float
        Control period (s).
    psi_min : float
        Floor of ``psi_rd`` in the slip division (Wb), so the slip stays
        finite while the machine is still being magnetised.
    """

    __slots__ = ("_alpha", "_Lm", "_gain_slip", "_p", "_Ts", "_psi_min", "psi_rd", "theta",
                 "omega_frame", "theta_slip")

    def __init__(self, motor: MotorModel, Ts: float, psi_min: float) -> None:
        self._alpha = math.exp(-Ts / motor.Tr)
        self._Lm = motor.Lm
        self._gain_slip = motor.Lm / motor.Tr
        self._p = motor.p
        self._Ts = Ts
        self._psi_min = psi_min
        self.psi_rd = 0.0
        self.theta = 0.0
        self.omega_frame = 0.0
        self.theta_slip = 0.0

    def align(self, theta_rotor: float) -> None:
        """Set the frame angle of this period from the rotor's electrical angle (rad).

        ``theta = theta_rotor + theta_slip``: the indirect-FOC angle, called
        before :meth:`update` in each period when the rotor angle is measured.
        """
        th = theta_rotor + self.theta_slip
        if th >= TWO_PI or th < 0.0:
            th = wrap_angle(th)
        self.theta = th

    def update(self, i_sd: float, i_sq: float, omega_mech: float) -> float:
        """Advance one period; return the frame rate of this period (electrical rad/s).

        ``self.theta`` is the angle at the start of this period when called
        (the one to publish), and the angle at the start of the next period
        afterwards.
        """
        psi = self.psi_rd
        omega_slip = self._gain_slip * i_sq / (psi if psi > self._psi_min else self._psi_min)
        omega_frame = self._p * omega_mech + omega_slip
        a = self._alpha
        self.psi_rd = a * psi + (1.0 - a) * self._Lm * i_sd
        th = self.theta + omega_frame * self._Ts
        if th >= TWO_PI or th < 0.0:
            th = wrap_angle(th)
        self.theta = th
        ts = self.theta_slip + omega_slip * self._Ts
        if ts >= TWO_PI or ts < 0.0:
            ts = wrap_angle(ts)
        self.theta_slip = ts
        self.omega_frame = omega_frame
        return omega_frame

    def reset(self) -> None:
        """Flux and angle to zero (machine demagnetised)."""
        self.psi_rd = 0.0
        self.theta = 0.0
        self.omega_frame = 0.0
        self.theta_slip = 0.0


class EncoderAngle:
    """Rotor mechanical angle (rad) and rate (rad/s) from a wrapping encoder position count.

    The count (``counts_per_rev`` per revolution, wrapping at
    ``2**counter_bits``) is unwrapped by the shortest step into an integer
    count, so the angle at a sample is exact to the count however long the
    run. Up to half the counter range may pass between two fresh samples:
    with the shipped encoder (8192 counts, 16 bits, 4 revolutions) a
    dropout longer than about 0.17 s at rated speed aliases the step and
    puts a one-period spike into the rate. In a period without a fresh
    sample the angle advances at the last rate, and the next sample's step
    is spread over the periods it covers.

    Parameters
    ----------
    counts_per_rev : int
        Position counts per mechanical revolution (4 x lines for x4 decoding).
    counter_bits : int
        Width of the position counter as it arrives (bit).
    Ts : float
        Control period (s).
    """

    __slots__ = ("_rad_per_count", "_modulus", "_half", "_Ts", "theta_m", "rate", "_count",
                 "_last", "_periods")

    def __init__(self, counts_per_rev: int, counter_bits: int, Ts: float) -> None:
        self._rad_per_count = TWO_PI / counts_per_rev
        self._modulus = 1 << counter_bits
        self._half = 1 << (counter_bits - 1)
        self._Ts = Ts
        self.reset()

    def update(self, count: float | None) -> float:
        """Take this period's position count (None: no fresh sample); return ``theta_m`` (rad)."""
        if count is None:
            if self._last is not None:
                self.theta_m = (self._count * self._rad_per_count
                                + self.rate * self._periods * self._Ts)
                self._periods += 1
            return self.theta_m
        c = int(count)
        if self._last is None:
            self._count = c
            self.rate = 0.0
        else:
            step = (c - self._last + self._half) % self._modulus - self._half
            self._count += step
            self.rate = step * self._rad_per_count / (self._periods * self._Ts)
        self._last = c
        self._periods = 1
        self.theta_m = self._count * self._rad_per_count
        return self.theta_m

    def reset(self) -> None:
        """Forget the position: the next sample starts the angle afresh."""
        self.theta_m = 0.0
        self.rate = 0.0
        self._count = 0  # unwrapped count of the last sample
        self._last: int | None = None  # the last sample as it came (wrapped)
        self._periods = 1  # periods since the last sample, counting its own


class FluxController:
    """PI flux controller ``psi_ref - psi_rd`` -> ``i_sd_ref`` (A) with clamping anti-windup.

    The integral uses forward Euler (``x += Ki e Ts``); the optional
    feed-forward ``psi_ref/Lm`` is the steady-state d-current, so the PI only
    corrects the transient and model error.
    """

    __slots__ = ("Kp", "Ki", "_ff", "_Lm_inv", "_Ts", "integral")

    def __init__(self, spec: FluxControllerSpec, motor: MotorModel, Ts: float) -> None:
        self.Kp = spec.Kp
        self.Ki = spec.Ki
        self._ff = spec.feedforward
        self._Lm_inv = 1.0 / motor.Lm
        self._Ts = Ts
        self.integral = 0.0

    def step(self, psi_ref: float, psi_rd: float, i_sd_max: float) -> float:
        """``i_sd_ref`` (A) in ``[0, i_sd_max]``."""
        e = psi_ref - psi_rd
        base = (psi_ref * self._Lm_inv if self._ff else 0.0) + self.Kp * e
        i_unsat = base + self.integral
        if i_unsat > i_sd_max:
            out = i_sd_max
        elif i_unsat < 0.0:
            out = 0.0
        else:
            out = i_unsat
        # Integrate only if not pushing further into the active limit.
        if not ((i_unsat >= i_sd_max and e > 0.0) or (i_unsat <= 0.0 and e < 0.0)):
            self.integral += self.Ki * e * self._Ts
        return out

    def reset(self) -> None:
        """Zero the integrator."""
        self.integral = 0.0


def limit_torque_current(torque_ref: float, i_sd_ref: float, psi_rd: float, k_t: float,
                         current_max: float, psi_min: float) -> tuple[float, float]:
    """q-current for ``torque_ref`` within the current circle; returns ``(i_sq_ref, torque_max_i)``.

    ``torque_max_i`` (N m) is the torque available at the current limit with
    the present flux: ``k_t psi sqrt(I_max^2 - i_sd^2)``.
    """
    psi = psi_rd if psi_rd > psi_min else psi_min
    rest = current_max * current_max - i_sd_ref * i_sd_ref
    i_sq_max = math.sqrt(rest) if rest > 0.0 else 0.0
    i_sq = torque_ref / (k_t * psi)
    if i_sq > i_sq_max:
        i_sq = i_sq_max
    elif i_sq < -i_sq_max:
        i_sq = -i_sq_max
    return i_sq, k_t * psi * i_sq_max
