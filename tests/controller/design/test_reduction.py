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
