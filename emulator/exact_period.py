"""One control period of the plant's hot path as pure functions, compiled with numba.

The bench spends most of its plant time in two places: the exact electrical
map of the motor at a frozen speed (:func:`transition_coefficients`) and the
power stage's inner current loop fused with the motor steps
(:func:`current_loop_period`, ten inner steps per 1 ms period at 10 kHz).
Both take numbers and return numbers, so they are compiled with numba's
``njit`` when numba is importable: the same source, run as machine code.
``DrivePlant.advance`` costs about 5 us a period with the compiled loop and
20 us in CPython (``benchmarks/bench_plant.py``). Without numba (or with
``NUMBA_DISABLE_JIT=1``) the plain Python functions run. The results are the
same to the last bit in the tests (``tests/emulator/test_exact_period.py``):
the compiled code keeps IEEE semantics (no ``fastmath``, so no reassociation
or FMA contraction), and numba's ``cmath.exp``, ``cmath.sqrt`` and complex
division give CPython's results on these inputs.

The model behind the arithmetic is documented where it is used:
:func:`emulator.motor.electrical_transition` (the map) and
:meth:`emulator.power_stage.PowerStage._run_exact` (the loop).
"""

from __future__ import annotations

import cmath

from dbc.jit import compiled as _compiled


@_compiled
def transition_coefficients(a11: float, g: float, gk_r: float, b_r: float, a_r: float,
                            omega_e: float, h: float) -> tuple:
    """Coefficients ``(p11, p12, p21, p22, g1, g2)`` of the exact electrical map (complex).

    ``A = [[a11, -gk_r c], [b_r, c]]`` with ``c = -a_r + j omega_e``;
    ``Phi = exp(A h)`` and ``Gamma = integral_0^h exp(A s) ds [g, 0]^T`` by
    Sylvester's formula over the two eigenvalues of ``A``.

    Parameters
    ----------
    a11 : float
        ``-(r_s + k_r b_r)/(sigma l_s)`` [1/s].
    g : float
        ``1/(sigma l_s)`` [1/H].
    gk_r : float
        ``g l_m/l_r`` [1/H].
    b_r : float
        ``r_r l_m/l_r`` [Ohm].
    a_r : float
        ``r_r/l_r`` [1/s].
    omega_e : float
        Electrical rotor speed ``p omega_m`` held over the step [rad/s].
    h : float
        Step [s].
    """
    c = complex(-a_r, omega_e)
    a12 = -gk_r * c
    a21 = b_r
    a22 = c
    half_tr = 0.5 * (a11 + a22)
    disc = cmath.sqrt(half_tr * half_tr - (a11 * a22 - a12 * a21))
    l1 = half_tr + disc
    l2 = half_tr - disc
    e1 = cmath.exp(l1 * h)
    e2 = cmath.exp(l2 * h)
    if abs(disc) > 1e-9 * abs(half_tr):
        # f(A) = (f(l1)(A - l2 I) - f(l2)(A - l1 I))/(l1 - l2)
        d = 1.0 / (l1 - l2)
        alpha = (l1 * e2 - l2 * e1) * d  # coefficient of I
        beta = (e1 - e2) * d  # coefficient of A
        f1 = (e1 - 1.0) / l1
        f2 = (e2 - 1.0) / l2
        gal = (l1 * f2 - l2 * f1) * d
        gbe = (f1 - f2) * d
    else:
        # Repeated eigenvalue: f(A) = f(l) I + f'(l)(A - l I).
        lam = half_tr
        e = cmath.exp(lam * h)
        beta = h * e
        alpha = e - lam * beta
        f0 = (e - 1.0) / lam
        gbe = (h * e - f0) / lam
        gal = f0 - lam * gbe
    return (alpha + beta * a11, beta * a12, beta * a21, alpha + beta * a22,
            (gal + gbe * a11) * g, gbe * a21 * g)


@_compiled
def current_loop_period(
    n_steps: int, substeps: int, h_inner: float, h: float,
    i_s: complex, psi: complex, w: float, theta0: float, load_torque: float,
    k_t: float, inv_j: float, f_v: float, p: float,
    a11: float, g: float, gk_r: float, b_r: float, a_r: float,
    kp: float, ki_h: float, v_max: float, v_ff: complex, i_ref: complex, x: complex,
    rot: complex, rot_step: complex, rot_half: complex,
) -> tuple:
    """The power stage's PI current loop and the motor over one control period.

    One electrical map serves the whole period, at the speed ``w_bar``
    predicted for the middle of the period; each step adds the first-order
    correction of the map in the speed (see ``PowerStage._run_exact``).

    Parameters
    ----------
    n_steps, substeps : int
        Inner (controller) steps in the period; motor steps per inner step.
    h_inner, h : float
        Inner step and motor step (``h_inner / substeps``) [s].
    i_s, psi : complex
        Stator current [A] and rotor flux [Wb], stationary frame, at the start.
    w, theta0 : float
        Mechanical speed [rad/s] and angle [rad] at the start.
    load_torque : float
        Load torque held over the period [N m].
    k_t, inv_j, f_v, p : float
        Torque constant [N m/(A Wb)], 1/J [1/(kg m^2)], viscous friction
        [N m s/rad], pole pairs.
    a11, g, gk_r, b_r, a_r : float
        Electrical constants, as in :func:`transition_coefficients`.
    kp, ki_h : float
        PI gains of the current controller, ``ki_h = ki * h_inner`` [V/A].
    v_max : float
        Voltage limit (vector magnitude) [V].
    v_ff, i_ref, x : complex
        Feed-forward voltage [V], current reference [A] and integrator state
        [V], commanded frame.
    rot, rot_step, rot_half : complex
        Frame at the first step, its rotation per inner step and per half inner step.

    Returns
    -------
    tuple
        ``(i_s, psi, w, theta, x, rot, v_dq, v_alphabeta, n_limited)`` at the
        end of the period; ``rot`` is the frame at the next inner step,
        ``n_limited`` the inner steps on the voltage limit.
    """
    te = k_t * (psi.real * i_s.imag - psi.imag * i_s.real)
    acc = (te - f_v * w - load_torque) * inv_j
    w_bar = w + 0.5 * acc * n_steps * h_inner
    p11, p12, p21, p22, g1, g2 = transition_coefficients(a11, g, gk_r, b_r, a_r, p * w_bar, h)
    # d Phi/dw = j p (h N + h**2/2 (A N + N A) + O(h**3)), A at w_bar, N = [[0, -gk_r], [0, 1]].
    c = complex(-a_r, p * w_bar)
    ca11, ca12, ca21, ca22 = a11, -gk_r * c, b_r, c
    h2 = 0.5 * h * h
    jp = 1j * p
    m11 = jp * h2 * (-gk_r * ca21)
    m12 = jp * (-h * gk_r + h2 * (ca12 - gk_r * (ca11 + ca22)))
    m21 = jp * h2 * ca21
    m22 = jp * (h + h2 * (2.0 * ca22 - gk_r * ca21))
    q = 0.5 * h * f_v * inv_j
    c0 = (1.0 - q) / (1.0 + q)
    c1h = 0.5 * h * inv_j / (1.0 + q)
    l0 = -2.0 * c1h * load_torque
    hh = 0.5 * h
    # Mid-step speed deviation from w_bar, w + h/2 (te - load - f_v w)/J - w_bar, as d0 + d1 w + d2 te.
    d2 = hh * inv_j
    d1 = 1.0 - d2 * f_v
    d0 = -w_bar - d2 * load_torque
    w_sum = 0.0  # sum of (w_start + w_end) over the steps: theta = theta0 + h/2 w_sum
    rot_c = rot.conjugate()  # frame at the step start, conjugated (stationary -> frame)
    rot_c_step = rot_step.conjugate()
    rot_mid = rot * rot_half  # frame at the step middle (frame -> stationary)
    n_lim = 0
    v = 0j
    v_ab = 0j
    for _ in range(n_steps):
        e = i_ref - i_s * rot_c
        v_u = kp * e + x + v_ff
        m = abs(v_u)
        if m > v_max:
            v = v_u * (v_max / m)
            n_lim += 1
            x += ki_h * e + (v - v_u)  # back-calculation anti-windup, as in PowerStage.voltage()
        else:
            v = v_u
            x += ki_h * e
        v_ab = v * rot_mid
        rot_c *= rot_c_step
        rot_mid *= rot_step
        for _ in range(substeps):
            dw = d0 + d1 * w + d2 * te
            i1 = (p11 + dw * m11) * i_s + (p12 + dw * m12) * psi + g1 * v_ab
            psi = (p21 + dw * m21) * i_s + (p22 + dw * m22) * psi + g2 * v_ab
            i_s = i1
            te1 = k_t * (psi.real * i_s.imag - psi.imag * i_s.real)
            w1 = c0 * w + c1h * (te + te1) + l0
            w_sum += w + w1
            w = w1
            te = te1
    return i_s, psi, w, theta0 + hh * w_sum, x, rot_c.conjugate(), v, v_ab, n_lim


#: True when the functions above run as machine code (numba importable and JIT not disabled)
COMPILED = hasattr(current_loop_period, "py_func")


def warm_up() -> None:
    """Compile (or load from the cache) both functions now, outside any timed loop.

    numba compiles on the first call; a plant calls this when it is built, so
    that a run's first period does not pay the compilation.
    """
    # any well-posed machine will do: the types, not the values, select the code
    current_loop_period(1, 1, 1e-4, 1e-4, 0j, 0j, 0.0, 0.0, 0.0, 1.0, 100.0, 0.0, 2.0,
                        -100.0, 10.0, 5.0, 1.0, 10.0, 1.0, 1.0, 100.0, 0j, 0j, 0j,
                        1 + 0j, 1 + 0j, 1 + 0j)


__all__ = ["COMPILED", "transition_coefficients", "current_loop_period", "warm_up"]
