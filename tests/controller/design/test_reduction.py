"""Glover's Hankel-norm approximation: Hankel error equals sigma_{k+1}."""

import control
import numpy as np
import pytest

from controller.design.reduction import (
    balanced_truncation,
    hankel_norm_approximation,
    hankel_singular_values,
    stable_antistable,
)


def _stable_random(n, seed):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n))
    A = A - (np.max(np.linalg.eigvals(A).real) + 0.5) * np.eye(n)
    return control.ss(A, rng.standard_normal((n, 1)), rng.standard_normal((1, n)), rng.standard_normal((1, 1)))


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("k", [1, 2, 3])
def test_hankel_error_is_next_singular_value(seed, k):
    G = _stable_random(6, seed)
    sv = hankel_singular_values(G)
    res = hankel_norm_approximation(G, k, match_dc=False)
    assert res.sys.nstates == k
    assert np.all(res.sys.poles().real < 0)
    err = hankel_singular_values(control.ss(G) - res.sys)
    assert err[0] == pytest.approx(sv[k], rel=1e-5)


def test_hankel_singular_values_match_slicot():
    """Against SLICOT AB09AD (square-root balancing in Fortran), an independent code.

    The eigenvalues of the Gramian product P Q are not a fair reference: they
    lose relative accuracy on the small values (1e-8 on the smallest here).
    Both codes compute sigma_i as singular values of a product of Gramian
    factors Lq' Lp, and singular values move by at most the norm of the
    perturbation (Weyl), about eps * ||Lq|| * ||Lp|| = eps * sqrt(||P|| ||Q||):
    the tolerance is a few hundred of those, absolute.
    """
    from scipy.linalg import solve_continuous_lyapunov
    from slycot import ab09ad

    n = 5
    G = _stable_random(n, 7)
    A, B, C = (np.asarray(x, float) for x in (G.A, G.B, G.C))
    *_, ref = ab09ad("C", "B", "N", n, 1, 1, A.copy(), B.copy(), C.copy(), nr=n, tol=0.0)
    P = solve_continuous_lyapunov(A, -B @ B.T)
    Q = solve_continuous_lyapunov(A.T, -C.T @ C)
    scale = np.finfo(float).eps * np.sqrt(np.linalg.norm(P, 2) * np.linalg.norm(Q, 2))
    got = hankel_singular_values(G)
    assert np.max(np.abs(got - np.sort(ref)[::-1])) <= 500 * n * scale
    # the test can fail: a Gramian off by a few per cent shows
    assert np.max(np.abs(1.02 * got - np.sort(ref)[::-1])) > 500 * n * scale


def test_linf_error_within_glover_bounds_and_balred_comparison():
    G = _stable_random(7, 3)
    sv = hankel_singular_values(G)
    h = hankel_norm_approximation(G, 3, match_dc=False)
    b = balanced_truncation(G, 3)
    assert b.linf_error <= 2 * np.sum(sv[3:]) * (1 + 1e-6)
    # Hankel-norm approximation: L-inf error of the stable part >= sigma_{k+1}
    assert h.linf_error >= sv[3] * (1 - 1e-6)


def test_kept_slow_pole_and_dc_match():
    """A near-integrator is kept exactly and the DC gain is matched."""
    G = control.ss(control.tf([5.0, 40.0], [1.0, 1e-3]) * control.tf([1.0], [1.0, 50.0])
                   * control.tf([1.0, 300.0], [1.0, 700.0]) * control.tf([1.0], [1e-3, 1.0]))
    res = hankel_norm_approximation(G, 2, keep_slow=0.1)
    assert np.min(np.abs(res.sys.poles() + 1e-3)) < 1e-9
    assert complex(res.sys(0.0)).real == pytest.approx(complex(G(0.0)).real, rel=1e-9)


def test_stable_antistable_split_reassembles():
    rng = np.random.default_rng(4)
    A = np.diag([-1.0, 2.0, -3.0]) + 0.3 * rng.standard_normal((3, 3))
    B, C = rng.standard_normal((3, 1)), rng.standard_normal((1, 3))
    As, Bs, Cs, Au, Bu, Cu = stable_antistable(A, B, C)
    assert np.all(np.linalg.eigvals(As).real < 0) and np.all(np.linalg.eigvals(Au).real >= 0)
    for w in (0.5, 4.0):
        s = 1j * w
        full = C @ np.linalg.solve(s * np.eye(3) - A, B)
        parts = Cs @ np.linalg.solve(s * np.eye(len(As)) - As, Bs) + Cu @ np.linalg.solve(s * np.eye(len(Au)) - Au, Bu)
        assert parts == pytest.approx(full, rel=1e-9)


def _mp_response(A, B, C, D, w, dps=40):
    """C (jωI - A)^{-1} B + D of a SISO realisation in mpmath at ``dps`` digits (the matrices taken as exact)."""
    import mpmath as mp

    with mp.workdps(dps):
        n = A.shape[0]
        M = mp.matrix(n, n)
        for i in range(n):
            for j in range(n):
                M[i, j] = -mp.mpf(float(A[i, j]))
            M[i, i] += mp.mpc(0, w)
        x = mp.lu_solve(M, mp.matrix([mp.mpf(float(v)) for v in B[:, 0]]))
        y = sum(mp.mpf(float(C[0, i])) * x[i] for i in range(n)) + mp.mpf(float(D[0, 0]))
        return complex(y)


def test_k1_reduction_error_matches_a_high_precision_evaluation():
    """The designed 16-state K1 (cond(A) ~ 1.4e14): the reported L∞ error against mpmath at 40 digits.

    python-control's own evaluation is off by ~5e-4 relative at the peak
    (0.026666 for 0.026654) and by ~5 % of the peak elsewhere on the grid;
    the reported figure must agree with the high-precision value to 1e-6.
    """
    import json
    from pathlib import Path

    import mpmath  # noqa: F401  (a test dependency in the lock: missing means a broken install, not a skip)
    from scipy.optimize import minimize_scalar

    data = json.loads((Path(__file__).resolve().parents[2] / "data" / "design" / "k1_full.json").read_text())
    A, B, C, D = (np.array(data[k], float) for k in "ABCD")
    K = control.ss(A, B, C, D)
    r = hankel_norm_approximation(K, 3, keep_slow=0.1)
    Kr = control.ss(r.sys)
    Ar, Br, Cr, Dr = (np.asarray(x, float) for x in (Kr.A, Kr.B, Kr.C, Kr.D))

    def err_mp(logw):
        w = 10.0 ** logw
        return abs(_mp_response(A, B, C, D, w) - _mp_response(Ar, Br, Cr, Dr, w))

    # locate the peak on a coarse log grid in high precision, then refine it (bounded Brent)
    lw = np.linspace(-4, 6, 41)
    e = [err_mp(x) for x in lw]
    k = int(np.argmax(e))
    res = minimize_scalar(lambda x: -err_mp(x), bounds=(lw[max(k - 1, 0)], lw[min(k + 1, 40)]),
                          method="bounded", options={"xatol": 1e-6})
    ref = max(-res.fun, max(e))
    assert r.linf_error == pytest.approx(ref, rel=1e-6)
