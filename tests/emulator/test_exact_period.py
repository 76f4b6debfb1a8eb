"""The plant kernel: its map against scipy's expm, its machine code against CPython.

emulator/exact_period.py promises that numba's machine code gives the same
numbers as the Python functions (no fastmath). The Python function is the
reference there (``py_func``, interpreted by CPython with its own complex
arithmetic), over random states, including periods on the voltage limit.
The electrical map itself is checked against ``scipy.linalg.expm`` of the
2x2 system, including the repeated-eigenvalue branch.
"""

from __future__ import annotations

import cmath
import os

import numpy as np
import pytest

from emulator import exact_period
from emulator.motor import Motor, MotorParams, MotorState
from emulator.power_stage import CurrentCommand, PowerStage, PowerStageParams



def _python(fn):
    """The function as CPython runs it (the compiled dispatcher keeps it as py_func)."""
    return getattr(fn, "py_func", fn)


def test_kernel_is_compiled():
    # numba is a dependency: without it the bench silently loses its 10x
    if os.environ.get("NUMBA_DISABLE_JIT", "0") == "0":
        assert exact_period.COMPILED


def _expm_reference(a11, g, gk_r, b_r, a_r, omega_e, h):
    from scipy.linalg import expm

    c = complex(-a_r, omega_e)
    A = np.array([[a11, -gk_r * c], [b_r, c]], dtype=complex)
    aug = np.zeros((3, 3), dtype=complex)
    aug[:2, :2] = A
    aug[0, 2] = g  # input [g, 0]: the voltage drives the stator current
    E = expm(aug * h)
    return E[0, 0], E[0, 1], E[1, 0], E[1, 1], E[0, 2], E[1, 2]


@pytest.mark.parametrize("omega_e", [0.0, 150.0, -331.4, 700.0])
def test_transition_against_expm(omega_e):
    m = Motor(MotorParams())
    g = m._inv_sls
    args = (m._a11, g, g * m._k_r, m._b_r, m._a_r, omega_e, 1e-4)
    np.testing.assert_allclose(exact_period.transition_coefficients(*args), _expm_reference(*args),
                               rtol=1e-10, atol=1e-14)


def test_transition_repeated_eigenvalue_against_expm():
    # a11 - c = 2 and c gk_r b_r = 1 make the discriminant exactly zero: the
    # Sylvester formula's repeated-eigenvalue branch (no real motor gets there)
    args = (-1.0, 2.0, -1.0 / 3.0, 1.0, 3.0, 0.0, 0.05)
    np.testing.assert_allclose(exact_period.transition_coefficients(*args), _expm_reference(*args),
                               rtol=1e-10, atol=1e-14)


def _random_transition_args(rng):
    p = MotorParams()
    m = Motor(p)
    g = m._inv_sls
    return (m._a11, g, g * m._k_r, m._b_r, m._a_r, float(rng.uniform(-700, 700)),
            float(rng.choice([1e-4, 5e-5])))


def test_transition_compiled_equals_python():
    rng = np.random.default_rng(7)
    for _ in range(200):
        args = _random_transition_args(rng)
        assert exact_period.transition_coefficients(*args) == \
            _python(exact_period.transition_coefficients)(*args)


def _period_args(rng, v_max):
    p = MotorParams()
    m = Motor(p, MotorState(
        i_s=complex(*rng.normal(0, 8, 2)), psi_r=cmath.rect(rng.uniform(0.2, 1.1),
                                                            rng.uniform(-3, 3)),
        omega_m=float(rng.uniform(-160, 160)), theta_m=float(rng.uniform(0, 6))))
    ps = PowerStage(PowerStageParams(v_dc=1000.0), p)
    ps.begin_period(CurrentCommand(isd_ref=float(rng.uniform(0, 7)), isq_ref=float(rng.uniform(-12, 12)),
                                   theta=float(rng.uniform(0, 6.28)),
                                   omega_frame=float(rng.uniform(-350, 350)), enable=True))
    ps._x = complex(*rng.normal(0, 50, 2))
    substeps = int(rng.choice([1, 2]))
    return (10, substeps, ps._h, ps._h / substeps, m.i_s, m.psi_r, m.omega_m, m.theta_m,
            float(rng.uniform(-33, 33)), m._k_t, m._inv_j, m._f_v, m._p, m._a11, m._inv_sls,
            m._inv_sls * m._k_r, m._b_r, m._a_r, ps._kp, ps._ki_h, v_max, ps._v_ff, ps._i_ref,
            ps._x, ps._rot, ps._rot_step, ps._rot_half)


@pytest.mark.parametrize("v_max", [707.0, 40.0])  # 40 V: most steps on the voltage limit
def test_period_compiled_equals_python(v_max):
    rng = np.random.default_rng(11)
    limited = 0
    for _ in range(100):
        args = _period_args(rng, v_max)
        got = exact_period.current_loop_period(*args)
        want = _python(exact_period.current_loop_period)(*args)
        assert got == want
        limited += want[-1]
    if v_max < 100:
        assert limited > 500  # the limited branch was exercised
