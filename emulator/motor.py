"""Squirrel-cage induction motor: 5th-order space-vector model plus rotor angle.

Transform
---------
This module names the transform once for the whole project: **power-invariant
Clarke transform**,

.. math::

    x_{\\alpha} + j x_{\\beta} = \\sqrt{2/3}\\,(x_a + a x_b + a^2 x_c),
    \\qquad a = e^{j 2\\pi/3}.

With it, power is invariant (``p = Re(v conj(i))`` is the three-phase power
without a 3/2 factor) and the electromagnetic torque is

.. math::

    T_e = p \\frac{L_m}{L_r}\\, \\mathrm{Im}(\\overline{\\psi_r}\\, i_s)
        = p \\frac{L_m}{L_r} (\\psi_{r\\alpha} i_{s\\beta} - \\psi_{r\\beta} i_{s\\alpha}),

which is exactly the paper's eq. (2) (no 3/2 factor there), so the paper's
torque constant ``k_t = p L_m / L_r`` holds for the d-q currents and fluxes
used everywhere in this project. A space-vector magnitude is ``sqrt(3/2)``
times the phase peak value and ``sqrt(3)`` times the phase rms value. The
name-plate supports the choice: the rated point (1 Wb, 32.9 N·m) needs
``|i_s| = 12.0 A`` = 6.9 A rms per phase, just under the 7.5 A rating.

Model
-----
States in the stationary (alpha-beta) frame, as complex space vectors:
stator current ``i_s`` [A], rotor flux ``psi_r`` [Wb], mechanical speed
``omega_m`` [rad/s] and mechanical angle ``theta_m`` [rad]:

.. math::

    \\dot\\psi_r = -\\frac{R_r}{L_r}\\psi_r + \\frac{R_r L_m}{L_r} i_s + j p \\omega_m \\psi_r

    \\sigma L_s \\dot i_s = v_s - R_s i_s - \\frac{L_m}{L_r}\\dot\\psi_r

    J \\dot\\omega_m = T_e - f_v \\omega_m - T_L, \\qquad \\dot\\theta_m = \\omega_m

Simplifications (stated because the bench inherits them): linear magnetics
(no saturation, constant ``L_m``), constant resistances (no temperature or skin
effect), no iron losses, a single cage, a rigid shaft, viscous friction only.
The paper's parameters have ``L_r < L_m``, i.e. a negative rotor leakage
inductance when the rotor is referred 1:1; the model stays well posed because
``sigma = 1 - L_m**2/(L_s L_r) ~ 0.113 > 0``.
"""

from __future__ import annotations

import cmath
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from emulator.exact_period import transition_coefficients

#: Name of the transform used by every space vector in the project.
TRANSFORM = "power-invariant"

_SQRT_2_3 = math.sqrt(2.0 / 3.0)
_SQRT_1_2 = math.sqrt(0.5)
_SQRT_3_2 = math.sqrt(1.5)


@dataclass(frozen=True)
class MotorParams:
    """Induction-motor parameters (per phase, rotor referred to the stator).

    Default values are the paper's (Section 7: 5 kW, 220 V, 7.5 A;
    Rs, Rr, Ls, Lr, Lm, J, fv). The pole-pair count is not given in the paper;
    the 1450 rpm rated speed implies ``p = 2`` (50 Hz). The rated voltage is
    read as phase rms (220 V phase, 380 V line): 3 * 220 V * 7.5 A = 4.95 kVA
    fits a 5 kW machine, 220 V line-line would not.

    Parameters
    ----------
    r_s : float
        Stator resistance [Ohm].
    r_r : float
        Rotor resistance, referred to the stator [Ohm].
    l_s : float
        Stator self-inductance [H].
    l_r : float
        Rotor self-inductance [H].
    l_m : float
        Mutual (magnetising) inductance [H].
    p : int
        Pole-pair count [-].
    j : float
        Moment of inertia of rotor and load [kg m^2].
    f_v : float
        Viscous friction coefficient [N m s/rad].
    p_rated : float
        Rated mechanical output power [W].
    v_rated : float
        Rated phase voltage, rms [V].
    i_rated : float
        Rated phase current, rms [A].
    speed_rated : float
        Rated mechanical speed [rad/s] (1450 rpm).
    """

    # Source: the paper, Section 7 (simulation parameters of the IM).
    r_s: float = 1.78
    r_r: float = 1.68
    l_s: float = 0.295
    l_r: float = 0.104
    l_m: float = 0.165
    p: int = 2
    j: float = 0.01
    f_v: float = 0.00027
    p_rated: float = 5000.0
    v_rated: float = 220.0
    i_rated: float = 7.5
    speed_rated: float = 1450.0 * 2.0 * math.pi / 60.0

    def __post_init__(self) -> None:
        for name in ("r_s", "r_r", "l_s", "l_r", "l_m", "j"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"MotorParams.{name} must be > 0, got {getattr(self, name)!r}")
        if self.f_v < 0.0:
            raise ValueError(f"MotorParams.f_v must be >= 0, got {self.f_v!r}")
        if int(self.p) != self.p or self.p < 1:
            raise ValueError(f"MotorParams.p must be a positive integer, got {self.p!r}")
        if self.l_m * self.l_m >= self.l_s * self.l_r:
            raise ValueError("MotorParams: l_m**2 must be < l_s*l_r (sigma > 0)")

    @property
    def sigma(self) -> float:
        """Total leakage factor ``1 - l_m**2/(l_s l_r)`` [-]."""
        return 1.0 - self.l_m * self.l_m / (self.l_s * self.l_r)

    @property
    def tau_r(self) -> float:
        """Rotor time constant ``l_r/r_r`` [s]."""
        return self.l_r / self.r_r

    @property
    def torque_constant(self) -> float:
        """``k_t = p l_m / l_r`` [N m/(A Wb)]: ``T_e = k_t Im(conj(psi_r) i_s)``.

        Follows from the power-invariant transform (see module docstring).
        """
        return self.p * self.l_m / self.l_r

    @property
    def r_transient(self) -> float:
        """Resistance seen by the stator-current dynamics ``r_s + r_r (l_m/l_r)**2`` [Ohm]."""
        return self.r_s + self.r_r * (self.l_m / self.l_r) ** 2

    @property
    def l_ls(self) -> float:
        """Stator leakage inductance of the T-equivalent circuit ``l_s - l_m`` [H]."""
        return self.l_s - self.l_m

    @property
    def l_lr(self) -> float:
        """Rotor leakage inductance of the T-equivalent circuit ``l_r - l_m`` [H] (negative here)."""
        return self.l_r - self.l_m

    @property
    def rated_torque(self) -> float:
        """Rated torque ``p_rated / speed_rated`` [N m] (32.9 N m for the paper's machine)."""
        return self.p_rated / self.speed_rated


@dataclass(frozen=True)
class MotorState:
    """State of the motor; complex numbers are power-invariant alpha-beta space vectors.

    Parameters
    ----------
    i_s : complex
        Stator current [A].
    psi_r : complex
        Rotor flux linkage [Wb].
    omega_m : float
        Mechanical speed [rad/s].
    theta_m : float
        Mechanical angle [rad], not wrapped.
    """

    i_s: complex = 0j
    psi_r: complex = 0j
    omega_m: float = 0.0
    theta_m: float = 0.0


def alphabeta_to_abc(x: complex) -> tuple[float, float, float]:
    """Phase values of a power-invariant space vector (zero sequence is zero).

    Parameters
    ----------
    x : complex
        Space vector ``x_alpha + j x_beta``, any unit.

    Returns
    -------
    tuple of float
        ``(x_a, x_b, x_c)`` in the same unit.
    """
    xa = _SQRT_2_3 * x.real
    xb = _SQRT_2_3 * (-0.5 * x.real + 0.8660254037844386 * x.imag)
    return xa, xb, -xa - xb


def abc_to_alphabeta(x_a: float, x_b: float, x_c: float) -> complex:
    """Power-invariant Clarke transform of three phase values (zero sequence dropped).

    Parameters
    ----------
    x_a, x_b, x_c : float
        Phase values, any unit.

    Returns
    -------
    complex
        ``x_alpha + j x_beta`` in the same unit.
    """
    return complex(
        _SQRT_2_3 * (x_a - 0.5 * x_b - 0.5 * x_c),
        _SQRT_1_2 * (x_b - x_c),
    )


def phase_peak_to_vector(x: float) -> float:
    """Space-vector magnitude of a balanced set with phase peak ``x`` (``sqrt(3/2) x``)."""
    return _SQRT_3_2 * x


def vector_to_phase_peak(x: float) -> float:
    """Phase peak of a balanced set whose space-vector magnitude is ``x`` (``sqrt(2/3) x``)."""
    return _SQRT_2_3 * x


def derivatives(
    t: float,
    x: np.ndarray,
    v_alpha: float,
    v_beta: float,
    load_torque: float,
    params: MotorParams,
) -> np.ndarray:
    """Right-hand side of the motor model with real states, for ``solve_ivp``.

    The same equations as :class:`Motor` (module docstring), written with real
    components so a general-purpose integrator can serve as the reference.

    Parameters
    ----------
    t : float
        Time [s] (unused: the model is autonomous for given inputs).
    x : numpy.ndarray
        ``[i_alpha, i_beta, psi_alpha, psi_beta, omega_m, theta_m]`` in
        A, A, Wb, Wb, rad/s, rad.
    v_alpha, v_beta : float
        Stator voltage space vector [V].
    load_torque : float
        Load torque [N m], opposing positive speed.
    params : MotorParams
        Motor parameters.

    Returns
    -------
    numpy.ndarray
        Time derivative of ``x``.
    """
    i_a, i_b, f_a, f_b, w, _ = x
    a_r = params.r_r / params.l_r
    we = params.p * w
    k = params.l_m / params.l_r
    df_a = -a_r * f_a - we * f_b + a_r * params.l_m * i_a
    df_b = -a_r * f_b + we * f_a + a_r * params.l_m * i_b
    sls = params.sigma * params.l_s
    di_a = (v_alpha - params.r_s * i_a - k * df_a) / sls
    di_b = (v_beta - params.r_s * i_b - k * df_b) / sls
    te = params.torque_constant * (f_a * i_b - f_b * i_a)
    dw = (te - params.f_v * w - load_torque) / params.j
    return np.array([di_a, di_b, df_a, df_b, dw, w])


def electromagnetic_torque(params: MotorParams, i_s: complex, psi_r: complex) -> float:
    """Electromagnetic torque ``k_t Im(conj(psi_r) i_s)`` [N m]."""
    return params.torque_constant * (psi_r.real * i_s.imag - psi_r.imag * i_s.real)


def rotor_current(params: MotorParams, i_s: complex, psi_r: complex) -> complex:
    """Rotor current referred to the stator ``(psi_r - l_m i_s)/l_r`` [A]."""
    return (psi_r - params.l_m * i_s) / params.l_r


def magnetic_energy(params: MotorParams, i_s: complex, psi_r: complex) -> float:
    """Energy stored in the magnetic field ``(Re(conj(i_s) psi_s) + Re(conj(i_r) psi_r))/2`` [J].

    Valid as the total three-phase energy because the transform is power-invariant.
    """
    i_r = rotor_current(params, i_s, psi_r)
    psi_s = params.l_s * i_s + params.l_m * i_r
    return 0.5 * ((i_s.conjugate() * psi_s).real + (i_r.conjugate() * psi_r).real)


def copper_losses(params: MotorParams, i_s: complex, psi_r: complex) -> float:
    """Stator plus rotor copper losses ``r_s |i_s|^2 + r_r |i_r|^2`` [W]."""
    i_r = rotor_current(params, i_s, psi_r)
    return params.r_s * abs(i_s) ** 2 + params.r_r * abs(i_r) ** 2


class Motor:
    """Fixed-step integrator of the motor model with a voltage input.

    This is the block the power stage drives, and also the way to run the
    motor straight from a voltage source (tests of the torque-speed curve, the
    synchronous speed and the energy balance use it that way). The state is
    kept in plain Python floats and complex numbers because this runs in the
    10 kHz inner loop of a pure-Python bench (numpy's per-call overhead would
    cost more than the arithmetic).

    Parameters
    ----------
    params : MotorParams
        Motor parameters.
    state : MotorState, optional
        Initial state (default: at rest, demagnetised).
    method : {"exact", "rk4", "rk2"}
        One-step method. The voltage and the load torque are held constant
        over a step (zero-order hold). ``"exact"``: the electrical states are
        advanced by the exact ZOH map at the speed predicted for the middle
        of the step (:func:`electrical_transition`), the mechanics by the
        trapezoid rule (friction implicit); it is the fastest and the
        default of the bench, because the power stage reuses one map for a
        whole control period. ``"rk4"``/``"rk2"``: classical explicit
        Runge-Kutta on all five states, kept as cross-checks. Measured in the
        bench's loop (benchmarks/bench_plant.py, 10 kHz): exact about 5 us
        per 1 ms period compiled (emulator/exact_period.py; 20 us in CPython)
        and 0.02 rpm from the reference, RK4 about 36 us and < 1e-4 rpm, RK2
        about 22 us but 0.22 rpm (too coarse at 10 kHz); RK4 and RK2 run in
        CPython.
    """

    def __init__(self, params: MotorParams, state: MotorState | None = None, method: str = "exact") -> None:
        if method not in ("exact", "rk4", "rk2"):
            raise ValueError(f"Motor method must be 'exact', 'rk4' or 'rk2', got {method!r}")
        self.method = method
        state = state if state is not None else MotorState()
        self.i_s: complex = complex(state.i_s)
        self.psi_r: complex = complex(state.psi_r)
        self.omega_m: float = float(state.omega_m)
        self.theta_m: float = float(state.theta_m)
        self.set_params(params)

    def set_params(self, params: MotorParams) -> None:
        """Replace the parameters (e.g. a change of J and f_v) and rederive the constants."""
        self.params = params
        # Constants derived once; the names follow the model in the module docstring.
        self._a_r = params.r_r / params.l_r
        self._b_r = params.r_r * params.l_m / params.l_r
        self._k_r = params.l_m / params.l_r
        self._inv_sls = 1.0 / (params.sigma * params.l_s)
        self._r_s = params.r_s
        self._p = float(params.p)
        self._k_t = params.torque_constant
        self._inv_j = 1.0 / params.j
        self._f_v = params.f_v
        self._a11 = -self._inv_sls * (params.r_s + self._k_r * self._b_r)

    def transition(self, omega_m: float, h: float) -> ElectricalStep:
        """Exact electrical one-step map at a frozen speed (see :func:`electrical_transition`)."""
        g = self._inv_sls
        return _transition(self._a11, g, g * self._k_r, self._b_r, self._a_r, self._p * omega_m, h)

    @property
    def state(self) -> MotorState:
        """Snapshot of the state."""
        return MotorState(self.i_s, self.psi_r, self.omega_m, self.theta_m)

    @property
    def torque(self) -> float:
        """Electromagnetic torque at the current state [N m]."""
        return self._k_t * (self.psi_r.real * self.i_s.imag - self.psi_r.imag * self.i_s.real)

    def step(self, v_s: complex, load_torque: float, h: float) -> None:
        """Advance the state by ``h`` seconds with constant stator voltage and load.

        Parameters
        ----------
        v_s : complex
            Stator voltage space vector (power-invariant alpha-beta) [V].
        load_torque : float
            Load torque [N m].
        h : float
            Step [s].
        """
        if self.method == "exact":
            self._step_exact(v_s, load_torque, h)
            return
        f = self._derivatives
        i0 = self.i_s
        f0 = self.psi_r
        w0 = self.omega_m
        di1, df1, dw1 = f(i0, f0, w0, v_s, load_torque)
        if self.method == "rk2":
            # Heun's method (explicit trapezoid).
            w1 = w0 + h * dw1
            di2, df2, dw2 = f(i0 + h * di1, f0 + h * df1, w1, v_s, load_torque)
            hh = 0.5 * h
            self.i_s = i0 + hh * (di1 + di2)
            self.psi_r = f0 + hh * (df1 + df2)
            self.omega_m = w0 + hh * (dw1 + dw2)
            self.theta_m += hh * (w0 + w1)
            return
        # classical RK4
        hh = 0.5 * h
        w1 = w0 + hh * dw1
        di2, df2, dw2 = f(i0 + hh * di1, f0 + hh * df1, w1, v_s, load_torque)
        w2 = w0 + hh * dw2
        di3, df3, dw3 = f(i0 + hh * di2, f0 + hh * df2, w2, v_s, load_torque)
        w3 = w0 + h * dw3
        di4, df4, dw4 = f(i0 + h * di3, f0 + h * df3, w3, v_s, load_torque)
        h6 = h / 6.0
        self.i_s = i0 + h6 * (di1 + 2.0 * (di2 + di3) + di4)
        self.psi_r = f0 + h6 * (df1 + 2.0 * (df2 + df3) + df4)
        self.omega_m = w0 + h6 * (dw1 + 2.0 * (dw2 + dw3) + dw4)
        self.theta_m += h6 * (w0 + 2.0 * (w1 + w2) + w3)

    def _derivatives(self, i_s: complex, psi_r: complex, omega_m: float, v_s: complex,
                     load_torque: float) -> tuple[complex, complex, float]:
        """``(di_s/dt, dpsi_r/dt, domega_m/dt)`` of the model at a state (the RK stages' f)."""
        dpsi = complex(-self._a_r, self._p * omega_m) * psi_r + self._b_r * i_s
        di = (v_s - self._r_s * i_s - self._k_r * dpsi) * self._inv_sls
        dw = (self._k_t * (psi_r.real * i_s.imag - psi_r.imag * i_s.real) - self._f_v * omega_m
              - load_torque) * self._inv_j
        return di, dpsi, dw

    def _step_exact(self, v_s: complex, load_torque: float, h: float) -> None:
        """One ``"exact"`` step; the speed for the map is predicted from the present acceleration."""
        w0 = self.omega_m
        te0 = self.torque
        acc = (te0 - self._f_v * w0 - load_torque) * self._inv_j
        tr = self.transition(w0 + 0.5 * h * acc, h)
        self.advance_electrical(tr, v_s, load_torque, h, te0)

    def advance_electrical(self, tr: ElectricalStep, v_s: complex, load_torque: float, h: float, te0: float) -> float:
        """Apply an electrical map ``tr`` for one step and the trapezoid rule to the mechanics.

        Parameters
        ----------
        tr : ElectricalStep
            Map for this step (from :meth:`transition`).
        v_s : complex
            Stator voltage held over the step [V].
        load_torque : float
            Load torque [N m].
        h : float
            Step [s].
        te0 : float
            Electromagnetic torque at the start of the step [N m].

        Returns
        -------
        float
            Electromagnetic torque at the end of the step [N m].
        """
        i0 = self.i_s
        f0 = self.psi_r
        i1 = tr.p11 * i0 + tr.p12 * f0 + tr.g1 * v_s
        f1 = tr.p21 * i0 + tr.p22 * f0 + tr.g2 * v_s
        te1 = self._k_t * (f1.real * i1.imag - f1.imag * i1.real)
        w0 = self.omega_m
        q = 0.5 * h * self._f_v * self._inv_j
        w1 = (w0 * (1.0 - q) + h * self._inv_j * (0.5 * (te0 + te1) - load_torque)) / (1.0 + q)
        self.i_s = i1
        self.psi_r = f1
        self.omega_m = w1
        self.theta_m += 0.5 * h * (w0 + w1)
        return te1

    def step_open(self, load_torque: float, h: float) -> None:
        """Advance ``h`` seconds with the stator open (inverter disabled).

        ``i_s = 0``; the rotor flux then obeys ``dpsi_r/dt = (-r_r/l_r + j p omega_m) psi_r``,
        solved exactly with the speed of the step's start (it changes little
        in one step); the mechanics see friction and load only (Heun step).

        Parameters
        ----------
        load_torque : float
            Load torque [N m].
        h : float
            Step [s].
        """
        self.i_s = 0j
        self.psi_r *= cmath.exp(complex(-self._a_r, self._p * self.omega_m) * h)
        w0 = self.omega_m
        dw1 = (-self._f_v * w0 - load_torque) * self._inv_j
        w1 = w0 + h * dw1
        dw2 = (-self._f_v * w1 - load_torque) * self._inv_j
        self.omega_m = w0 + 0.5 * h * (dw1 + dw2)
        self.theta_m += 0.5 * h * (w0 + w1)

    @property
    def open_circuit_voltage(self) -> complex:
        """Stator terminal voltage with ``i_s = 0``, ``(l_m/l_r) dpsi_r/dt`` [V]."""
        return self._k_r * complex(-self._a_r, self._p * self.omega_m) * self.psi_r


class ElectricalStep(NamedTuple):
    """Exact one-step map of the electrical states for a frozen speed.

    ``i_s' = p11 i_s + p12 psi_r + g1 v_s`` and
    ``psi_r' = p21 i_s + p22 psi_r + g2 v_s`` (complex coefficients) for a
    voltage held over the step; see :func:`electrical_transition`.
    """

    p11: complex
    p12: complex
    p21: complex
    p22: complex
    g1: complex
    g2: complex


def electrical_transition(params: MotorParams, omega_m: float, h: float) -> ElectricalStep:
    """Exact zero-order-hold discretisation of the electrical equations at a frozen speed.

    With the speed frozen, ``d/dt [i_s, psi_r] = A [i_s, psi_r] + B v_s`` is
    linear with a complex 2x2 ``A``; ``Phi = exp(A h)`` and
    ``Gamma = integral_0^h exp(A s) ds B`` are evaluated in closed form with
    Sylvester's formula over the two eigenvalues (plain complex arithmetic,
    no numpy, because this runs once per control period of the bench).

    Parameters
    ----------
    params : MotorParams
        Motor parameters.
    omega_m : float
        Mechanical speed held over the step [rad/s].
    h : float
        Step [s].

    Returns
    -------
    ElectricalStep
        Coefficients of the one-step map.
    """
    g = 1.0 / (params.sigma * params.l_s)
    a_r = params.r_r / params.l_r
    b_r = params.r_r * params.l_m / params.l_r
    k_r = params.l_m / params.l_r
    return _transition(-g * (params.r_s + k_r * b_r), g, g * k_r, b_r, a_r, params.p * omega_m, h)


def _transition(a11: float, g: float, gk_r: float, b_r: float, a_r: float, omega_e: float, h: float) -> ElectricalStep:
    """:func:`electrical_transition` from precomputed constants (the arithmetic is in
    :func:`emulator.exact_period.transition_coefficients`, compiled)."""
    return ElectricalStep._make(transition_coefficients(a11, g, gk_r, b_r, a_r, omega_e, h))


def steady_state_voltage(
    params: MotorParams, omega_m: float, psi_r: float, torque: float
) -> tuple[complex, complex, float]:
    """Stator voltage and current in rotor-flux coordinates at a steady operating point.

    Rotor flux on the d axis (``psi_r`` real), so ``i_sd = psi_r/l_m``,
    ``i_sq = T/(k_t psi_r)``, slip ``omega_sl = r_r l_m i_sq/(l_r psi_r)`` and
    ``v = r_s i + j omega_e (sigma l_s i + (l_m/l_r) psi_r)``.

    Parameters
    ----------
    params : MotorParams
        Motor parameters.
    omega_m : float
        Mechanical speed [rad/s].
    psi_r : float
        Rotor flux magnitude [Wb].
    torque : float
        Electromagnetic torque [N m].

    Returns
    -------
    v_dq : complex
        Stator voltage space vector in the flux frame [V] (power-invariant).
    i_dq : complex
        Stator current space vector in the flux frame [A].
    omega_e : float
        Electrical (flux) angular frequency [rad/s].
    """
    i_sd = psi_r / params.l_m
    i_sq = torque / (params.torque_constant * psi_r)
    omega_sl = params.r_r * params.l_m * i_sq / (params.l_r * psi_r)
    omega_e = params.p * omega_m + omega_sl
    i_dq = complex(i_sd, i_sq)
    v_dq = params.r_s * i_dq + 1j * omega_e * (params.sigma * params.l_s * i_dq + params.l_m / params.l_r * psi_r)
    return v_dq, i_dq, omega_e


def required_dc_link_voltage(params: MotorParams, omega_m: float, psi_r: float, torque: float) -> float:
    """Smallest DC-link voltage that holds a steady operating point in the linear SVM range.

    The linear space-vector-modulation range is a phase peak of ``v_dc/sqrt(3)``,
    i.e. a power-invariant vector magnitude of ``v_dc/sqrt(2)``; so
    ``v_dc = sqrt(2) |v_dq|`` with ``v_dq`` from :func:`steady_state_voltage`.
    No dynamic headroom is included: add a margin for the current controller.

    Parameters
    ----------
    params : MotorParams
        Motor parameters.
    omega_m : float
        Mechanical speed [rad/s].
    psi_r : float
        Rotor flux magnitude [Wb].
    torque : float
        Electromagnetic torque [N m].

    Returns
    -------
    float
        DC-link voltage [V].
    """
    v_dq, _, _ = steady_state_voltage(params, omega_m, psi_r, torque)
    return math.sqrt(2.0) * abs(v_dq)


def equivalent_circuit_torque(params: MotorParams, v_phase_rms: float, omega_e: float, omega_m: float) -> float:
    """Steady-state torque from the T-equivalent circuit (independent of the state model).

    Per phase: ``Z = r_s + j w l_ls + (j w l_m) || (r_r/s + j w l_lr)`` with
    ``l_ls = l_s - l_m``, ``l_lr = l_r - l_m`` and slip ``s = (w - p omega_m)/w``.
    The air-gap power of three phases is ``3 |I_r|^2 r_r/s`` and
    ``T = p P_ag / w``.

    Parameters
    ----------
    params : MotorParams
        Motor parameters.
    v_phase_rms : float
        Phase voltage, rms [V].
    omega_e : float
        Supply angular frequency [rad/s], > 0.
    omega_m : float
        Mechanical speed [rad/s]; must differ from ``omega_e/p``.

    Returns
    -------
    float
        Electromagnetic torque [N m].
    """
    w = omega_e
    s = (w - params.p * omega_m) / w
    z_m = 1j * w * params.l_m
    z_r = params.r_r / s + 1j * w * params.l_lr
    z = params.r_s + 1j * w * params.l_ls + z_m * z_r / (z_m + z_r)
    i_s = v_phase_rms / z
    i_r = i_s * z_m / (z_m + z_r)
    p_ag = 3.0 * abs(i_r) ** 2 * params.r_r / s
    return params.p * p_ag / w


__all__ = [
    "TRANSFORM",
    "MotorParams",
    "MotorState",
    "Motor",
    "ElectricalStep",
    "electrical_transition",
    "derivatives",
    "electromagnetic_torque",
    "rotor_current",
    "magnetic_energy",
    "copper_losses",
    "alphabeta_to_abc",
    "abc_to_alphabeta",
    "phase_peak_to_vector",
    "vector_to_phase_peak",
    "steady_state_voltage",
    "required_dc_link_voltage",
    "equivalent_circuit_torque",
]

