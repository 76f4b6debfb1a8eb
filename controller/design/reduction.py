"""Controller order reduction: Glover's optimal Hankel-norm approximation.

Implemented after Glover (1984) in the form of Zhou, Doyle and Glover,
*Robust and Optimal Control* (1996), Theorem 8.6.  With a balanced
realization whose Gramian is :math:`\\Sigma = \\mathrm{diag}(\\Sigma_1,
\\sigma_{k+1} I_r)`,

.. math::

    \\Gamma = \\Sigma_1^2 - \\sigma_{k+1}^2 I, \\quad
    \\hat A = \\Gamma^{-1}(\\sigma_{k+1}^2 A_{11}^T + \\Sigma_1 A_{11} \\Sigma_1
              - \\sigma_{k+1} C_1^T U B_1^T), \\\\
    \\hat B = \\Gamma^{-1}(\\Sigma_1 B_1 + \\sigma_{k+1} C_1^T U), \\quad
    \\hat C = C_1 \\Sigma_1 + \\sigma_{k+1} U B_1^T, \\quad
    \\hat D = D - \\sigma_{k+1} U,

with :math:`U` unitary, :math:`B_2 = -C_2^T U`.  :math:`\\hat G` has k
stable poles; its stable part is the optimal Hankel-norm approximation of
order k (Hankel error exactly :math:`\\sigma_{k+1}`).  Unstable poles of G
are kept unchanged (only the stable part is reduced).  The feed-through is
then chosen to match the DC gain of G (a speed controller's low-frequency
gain sets the steady-state error); for a strictly proper G the constant is
dropped and the output scaled to the DC gain instead, so that the roll-off
demanded by a rising control weight survives the reduction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ReductionResult", "hankel_norm_approximation", "balanced_truncation",
           "hankel_singular_values", "stable_antistable", "linf_error", "frequency_response_lu"]


@dataclass(frozen=True)
class ReductionResult:
    """A reduced model and its errors.

    Attributes
    ----------
    sys : control.StateSpace
        Reduced system.
    hankel_sv : ndarray
        Hankel singular values of the stable part of the original.
    linf_error : float
        max over ω of |G(jω) - G_r(jω)|: the check grid's maximum refined
        between its neighbours, evaluated by :func:`frequency_response_lu`.
    bound : float
        Glover's L∞ bound 2·Σ_{i>k} σ_i for balanced truncation, Σ_{i>k} σ_i
        for the Hankel-norm approximation with the optimal constant (ours
        matches DC instead, so the bound is indicative).
    method : str
    """

    sys: object
    hankel_sv: np.ndarray
    linf_error: float
    bound: float
    method: str


def stable_antistable(A, B, C, alpha: float = 0.0):
    """Split (A, B, C) into the part with Re(p) < -alpha and the rest (real Schur + Sylvester).

    Parameters
    ----------
    A, B, C : ndarray
    alpha : float
        Poles with real part >= -alpha go to the second part.

    Returns
    -------
    tuple
        ``(As, Bs, Cs, Au, Bu, Cu)``.
    """
    from scipy.linalg import schur, solve_sylvester

    if A.shape[0] == 0:
        e = np.zeros((0, 0))
        return e, B, C, e, B, C
    T, Q, ns = schur(A, output="real", sort=lambda re, im: re < -alpha)
    Bt, Ct = Q.T @ B, C @ Q
    T11, T12, T22 = T[:ns, :ns], T[:ns, ns:], T[ns:, ns:]
    if ns == A.shape[0] or ns == 0:
        X = np.zeros((ns, A.shape[0] - ns))
    else:
        X = solve_sylvester(T11, -T22, -T12)
    B1, B2 = Bt[:ns], Bt[ns:]
    C1, C2 = Ct[:, :ns], Ct[:, ns:]
    return T11, B1 - X @ B2, C1, T22, B2, C1 @ X + C2


def _balance(A, B, C):
    from scipy.linalg import eigh, solve_continuous_lyapunov, svd

    Wc = solve_continuous_lyapunov(A, -B @ B.T)
    Wo = solve_continuous_lyapunov(A.T, -C.T @ C)

    def factor(W):
        # symmetric square-root factor, robust to round-off indefiniteness
        lam, V = eigh(0.5 * (W + W.T))
        floor = 1e-300 + 1e-15 * max(lam.max(), 0.0)
        return V * np.sqrt(np.maximum(lam, floor))

    R, L = factor(Wc), factor(Wo)
    U, s, Vh = svd(L.T @ R)
    S = np.diag(s ** -0.5)
    T = R @ Vh.T @ S
    Ti = S @ U.T @ L.T
    return Ti @ A @ T, Ti @ B, C @ T, s


def hankel_singular_values(sys):
    """Hankel singular values of the stable part of ``sys`` (descending)."""
    import control

    s = control.ss(sys)
    As, Bs, Cs, *_ = stable_antistable(np.asarray(s.A, float), np.asarray(s.B, float),
                                       np.asarray(s.C, float))
    if As.shape[0] == 0:
        return np.zeros(0)
    return _balance(As, Bs, Cs)[3]


def frequency_response_lu(sys, omega):
    """Frequency response C (jωI - A)^{-1} B + D by an LU solve per frequency, shape (n_omega, ny, nu).

    Why not ``sys(1j*omega)``: python-control's evaluation goes through a
    Hessenberg/Schur form, which on the designed 16-state K1 (cond(A) about
    1.4e14, poles from -0.1 to -7.4e9 rad/s) is off by up to 5 % of the
    reduction error's peak; the direct solve agrees with a 50-digit
    mpmath evaluation to 5e-8 of it (tests/controller/design/test_reduction.py).

    Parameters
    ----------
    sys : control.StateSpace
    omega : array_like
        Frequencies (rad/s).
    """
    A, B, C, D = (np.asarray(x, float) for x in (sys.A, sys.B, sys.C, sys.D))
    omega = np.asarray(omega, float)
    if A.shape[0] == 0:
        return np.broadcast_to(D.astype(complex), (len(omega),) + D.shape).copy()
    M = 1j * omega[:, None, None] * np.eye(A.shape[0])[None] - A[None]
    X = np.linalg.solve(M, np.broadcast_to(B.astype(complex), (len(omega),) + B.shape))
    return C[None] @ X + D[None]


def linf_error(G, Gr, omega):
    """max over ω of |G(jω) - G_r(jω)| (largest entry), the grid's maximum refined between its neighbours.

    Parameters
    ----------
    G, Gr : control.StateSpace
    omega : array_like
        Check grid (rad/s), increasing.

    Returns
    -------
    (float, float)
        The error and the frequency (rad/s) where it is attained.
    """
    from scipy.optimize import minimize_scalar

    omega = np.asarray(omega, float)

    def err(w):
        e = frequency_response_lu(G, w) - frequency_response_lu(Gr, w)
        return np.max(np.abs(e.reshape(len(w), -1)), axis=1)

    e = err(omega)
    k = int(np.argmax(e))
    best, w_best = float(e[k]), float(omega[k])
    if 0 < k < len(omega) - 1:
        lw = np.log10(omega)
        r = minimize_scalar(lambda x: -err(np.array([10.0 ** x]))[0], bounds=(lw[k - 1], lw[k + 1]),
                            method="bounded", options={"xatol": 1e-10})
        if -r.fun > best:
            best, w_best = float(-r.fun), float(10.0 ** r.x)
    return best, w_best


def _linf_grid(G, Gr, omega):
    return linf_error(G, Gr, omega)[0]


def _match_dc(sys, ref, strictly_proper: bool = False):
    """Match the DC gain of ``ref``: by the feed-through, or (strictly proper) by scaling C."""
    import control

    A, B, C, D = (np.asarray(x, float) for x in (sys.A, sys.B, sys.C, sys.D))
    if strictly_proper:
        sys = control.ss(A, B, C, np.zeros_like(D))
        g_ref = float(np.real(np.asarray(ref(0.0)).reshape(-1)[0]))
        g = float(np.real(np.asarray(sys(0.0)).reshape(-1)[0]))
        return control.ss(A, B, C * (g_ref / g), np.zeros_like(D)) if g != 0 else sys
    try:
        g_ref = float(np.real(np.asarray(ref(0.0)).reshape(-1)[0]))
        g = float(np.real(np.asarray(sys(0.0)).reshape(-1)[0]))
    except (ZeroDivisionError, np.linalg.LinAlgError):
        return sys
    if not (np.isfinite(g_ref) and np.isfinite(g)):
        return sys
    return control.ss(A, B, C, D + (g_ref - g))


def hankel_norm_approximation(sys, order: int, omega=None, match_dc: bool = True,
                              keep_slow: float = 0.0) -> ReductionResult:
    """Optimal Hankel-norm approximation of a SISO/MIMO system (Glover).

    Parameters
    ----------
    sys : control.LTI
        Continuous-time system; unstable poles are kept.
    order : int
        Order of the result (including the kept unstable poles).
    omega : array_like, optional
        Grid for the reported L∞ error (default 1e-4 .. 1e6 rad/s).
    match_dc : bool
        Replace the optimal constant by the one matching the DC gain.
    keep_slow : float
        Poles with real part >= -keep_slow are kept exactly (with the
        unstable ones), e.g. a near-integrator whose huge Hankel singular
        value would otherwise spend the reduction's accuracy at DC.

    Returns
    -------
    ReductionResult
    """
    import control

    s = control.ss(sys)
    A, B, C, D = (np.asarray(x, float) for x in (s.A, s.B, s.C, s.D))
    As, Bs, Cs, Au, Bu, Cu = stable_antistable(A, B, C, alpha=keep_slow)
    nu = Au.shape[0]
    k = order - nu
    if k < 0:
        raise ValueError(f"order {order} below the number of unstable poles {nu}")
    Ab, Bb, Cb, sv = _balance(As, Bs, Cs)
    n = Ab.shape[0]
    if k >= n:
        red = control.ss(A, B, C, D)
        return ReductionResult(red, sv, 0.0, 0.0, "hankel")
    sig = sv[k]
    # multiplicity r of sigma_{k+1}
    r = int(np.sum(np.abs(sv - sig) <= 1e-9 * sig))
    idx2 = [i for i in range(n) if abs(sv[i] - sig) <= 1e-9 * sig]
    idx1 = [i for i in range(n) if i not in idx2]
    perm = idx1 + idx2
    Ab = Ab[np.ix_(perm, perm)]
    Bb, Cb = Bb[perm], Cb[:, perm]
    S1 = np.diag(sv[idx1])
    m1 = len(idx1)
    A11 = Ab[:m1, :m1]
    B1, B2 = Bb[:m1], Bb[m1:]
    C1, C2 = Cb[:, :m1], Cb[:, m1:]
    # U with B2 = -C2^T U (least squares; exact for a balanced realization)
    U = -np.linalg.pinv(C2.T) @ B2
    Gam = S1 @ S1 - sig ** 2 * np.eye(m1)
    Ah = np.linalg.solve(Gam, sig ** 2 * A11.T + S1 @ A11 @ S1 - sig * C1.T @ U @ B1.T)
    Bh = np.linalg.solve(Gam, S1 @ B1 + sig * C1.T @ U)
    Ch = C1 @ S1 + sig * U @ B1.T
    Dh = D - sig * U
    Ash, Bsh, Csh, *_ = stable_antistable(Ah, Bh, Ch)
    # add back the unstable part of the original
    Ar = np.block([[Ash, np.zeros((Ash.shape[0], nu))], [np.zeros((nu, Ash.shape[0])), Au]])
    Br = np.vstack([Bsh, Bu])
    Cr = np.hstack([Csh, Cu])
    red = control.ss(Ar, Br, Cr, Dh)
    if match_dc:
        # a strictly proper original (the H-infinity controller against a
        # rising Wu) stays strictly proper: the optimal constant is dropped
        red = _match_dc(red, s, strictly_proper=bool(np.allclose(D, 0.0)))
    omega = np.geomspace(1e-4, 1e6, 600) if omega is None else np.asarray(omega, float)
    del r
    return ReductionResult(red, sv, _linf_grid(s, red, omega), float(np.sum(sv[k + len(idx2):]) + sig),
                           "hankel")


def balanced_truncation(sys, order: int, omega=None) -> ReductionResult:
    """Balanced truncation with :func:`control.balred` (comparison)."""
    import control

    s = control.ss(sys)
    red = control.balred(s, order, method="truncate")
    sv = hankel_singular_values(s)
    omega = np.geomspace(1e-4, 1e6, 600) if omega is None else np.asarray(omega, float)
    return ReductionResult(red, sv, _linf_grid(s, red, omega), float(2 * np.sum(sv[order:])), "balred")
