"""Optimal D-G scaling upper bound of mixed μ (Fan, Tits and Doyle, 1991), solved to its optimum.

For a padded square matrix M and the structure Δ = diag(δ_i I (real), Δ_j (complex)),
μ(M) ≤ β if there are D = diag(d_i I) > 0 (commuting with Δ) and G = diag(g_i)
real, nonzero only on the real blocks, with

.. math::

    F_\\beta(D, G) = M^H D M + j(G M - M^H G) - \\beta^2 D \\preceq 0 .

For fixed (D, G) the smallest such β² is the largest eigenvalue of the
pencil (M^H D M + j(GM - M^H G), D): every (D, G) gives a valid bound, the
optimum over (D, G) is the Fan-Tits-Doyle bound.  SLICOT AB13MD aims at it
but stops far from it on the drive's RS matrices (eq. 22 at 1.37 rad/s:
AB13MD 0.1602, the optimum 0.0460, the verified lower bound 0.0460), so it
is solved here properly.

Method: in the scaled variables M_t = D^{1/2} M D^{-1/2}, G_t = G D^{-1}
the bound for given scalings is β² = λ_max(M_t^H M_t + j(G_t M_t - M_t^H G_t)).
It is minimised over (log d, G_t) by SLSQP (box bounds) on a soft maximum of the
eigenvalues (log-sum-exp with a rising sharpness; λ_max itself is not
smooth where eigenvalues meet, which is where the optimum sits), started
from AB13MD's scalings and from the previous matrix's optimum.  The
scaled variables matter: on the drive's RS matrices the optimum lies at
d_k -> 0 with G_t -> ∞ (a real loop that the bound drops), which the
affine (D, G) form reaches only through badly scaled matrices.  The
search stays in a box (|log d| <= Y_MAX, |G_t| <= H_MAX times AB13MD's
level).  The bound returned is the λ_max at the scalings found plus a
round-off margin (ROUND_MARGIN·n·‖H‖₂), so it is valid whatever the
optimiser did; :func:`lmi_residual` checks it independently on the
unscaled LMI, and AB13MD's bound is kept where it is smaller.

Where that search stops above the target (a verified lower bound times
1.005), the D-G problem is solved again in the affine form: for fixed β,
λ_max(F_β(D, G)) is convex in (D, G) (Σ d = 1), and Kelley cutting planes
with an LP (scipy's HiGHS) either find D, G with F_β ≺ 0 or prove there is
none in the box; a bisection on β from the target up.  This is what
closes the near-DC gap of eq. 22/23 (ω <= 0.012 rad/s, M nearly real): the
optimum there lies on d_k = 0 with finite G, which the scaled form only
approaches as Gt = G/D -> ∞ (outside its box, and where round-off eats
the bound).  At 1e-3 rad/s: scaled search 0.2000, affine form 0.1778
(asked for 1.0001 times the lower bound; where between that and 0.1778 the
D-G optimum lies is not pinned down), verified lower bound 0.1774, the real
pair's exact μ with the complex block open 0.1773.

Not exact: for mixed structures the D-G bound can exceed μ.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["DGBound", "dg_upper_bound", "dg_upper_bounds", "lmi_residual", "ab13md_scalings"]

#: Relative round-off margin added to a bound's β² (times n and ‖H‖₂ of the scaled pencil).
ROUND_MARGIN = 64 * np.finfo(float).eps

#: Largest relative LMI residual (:func:`lmi_residual`) accepted for a bound:
#: a few hundred n·eps, round-off of forming and diagonalising F.
LMI_TOL = 1e-12

#: Box of the scalings' search: |log d_i| <= Y_MAX, |Gt_i| <= H_MAX (Gt relative to AB13MD's level).
Y_MAX = 40.0
H_MAX = 1e6

#: scipy.optimize.minimize method of the search (bounded, gradient-based).
OPT_METHOD = "SLSQP"  # L-BFGS-B reached the same bounds 10x slower here


@dataclass(frozen=True)
class DGBound:
    """A verified D-G upper bound.

    Attributes
    ----------
    bound : float
        Upper bound of μ (same units as M, i.e. none).
    d : ndarray
        Diagonal of D on the padded matrix (length n), > 0.
    g : ndarray
        Diagonal of G on the padded matrix (zero on complex blocks).
    residual : float
        λ_max of D^{-1/2} F_bound(D, G) D^{-1/2} / ‖D^{-1/2}(M^H D M) D^{-1/2}‖;
        ≤ 0 for a valid bound (checked to be ≤ 1e-12).
    """

    bound: float
    d: np.ndarray
    g: np.ndarray
    residual: float


def _layout(structure):
    """Per padded index: block number; real flags per block; block sizes."""
    sizes = np.array([b.size for b in structure.blocks], dtype=int)
    real = np.array([b.real for b in structure.blocks], dtype=bool)
    blk = np.repeat(np.arange(len(sizes)), sizes)
    return sizes, real, blk


def ab13md_scalings(Z, structure):
    """AB13MD on the padded matrix Z: (bound, d, g) with D = diag(d), the LMI's D (slycot's d squared)."""
    from slycot import ab13md

    sizes, real, _ = _layout(structure)
    bound, d, g, _ = ab13md(np.asarray(Z, complex), sizes, np.where(real, 1, 2))
    return float(bound), np.asarray(d, float) ** 2, np.asarray(g, float)


def lmi_residual(M, structure, bound, d, g):
    """Normalised λ_max of F_bound(D, G) (≤ 0 when the bound holds).

    Parameters
    ----------
    M : array_like
        The (unpadded) matrix.
    structure : BlockStructure
    bound : float
    d, g : ndarray
        Diagonals on the padded matrix.

    Returns
    -------
    float
        λ_max(D^{-1/2} F D^{-1/2}) divided by ‖D^{-1/2} M^H D M D^{-1/2}‖₂
        (a relative figure: round-off is of order n·eps).
    """
    Z = structure.pad(M)
    d = np.asarray(d, float)
    g = np.asarray(g, float)
    A = Z.conj().T @ (d[:, None] * Z)
    Gz = g[:, None] * Z
    F = A + 1j * (Gz - Gz.conj().T) - bound ** 2 * np.diag(d)
    s = 1.0 / np.sqrt(d)
    Fs = s[:, None] * F * s[None, :]
    As = s[:, None] * A * s[None, :]
    return float(np.linalg.eigvalsh(0.5 * (Fs + Fs.conj().T))[-1] / max(np.linalg.norm(As, 2), 1e-300))


def _scaled_objective(Z, blk, real_idx, n_blocks, fixed):
    """Smoothed λ_max of H = Mt^H Mt + j(Gt Mt - Mt^H Gt), Mt = D^{1/2} Z D^{-1/2}, and its gradient.

    Variables v = (y, h): y = log d of the free blocks (the fixed block's is 0),
    h = Gt on the real scalars.  With p = None the exact λ_max (no gradient).
    """
    free = [b for b in range(n_blocks) if b != fixed]
    nf = len(free)
    masks = [(blk == b) for b in free]

    def parts(v):
        yb = np.zeros(n_blocks)
        yb[free] = v[:nf]
        y = yb[blk]
        Mt = Z * np.exp(0.5 * (y[:, None] - y[None, :]))
        gt = np.zeros(Z.shape[0])
        gt[real_idx] = v[nf:]
        GM = gt[:, None] * Mt
        H = Mt.conj().T @ Mt + 1j * (GM - GM.conj().T)
        return Mt, gt, 0.5 * (H + H.conj().T)

    def f(v, p):
        Mt, gt, H = parts(v)
        lam, V = np.linalg.eigh(H)
        if p is None:
            return lam[-1], H
        e = np.exp(p * (lam - lam[-1]))
        val = lam[-1] + np.log(e.sum()) / p
        wgt = e / e.sum()
        W = (V * wgt) @ V.conj().T
        Q = W @ (Mt.conj().T + 1j * np.diag(gt))
        r = np.diag(Mt @ Q) - np.diag(Q @ Mt)
        gy = [float(np.real(r[m].sum())) for m in masks]
        a = np.diag(Mt @ W)
        gh = (-2.0 * np.imag(a))[real_idx]
        return val, np.r_[gy, gh]

    return f, nf


def _optimise_one(Z, structure, target=None, p_levels=(100.0, 1e4), maxiter=60, warm=None):
    """Minimise the scaled pencil's λ_max from AB13MD's scalings (SLSQP on a soft max, p rising).

    ``warm`` = (y, Gt) of a neighbouring matrix (the previous frequency) is a
    second start, kept when it is the better one.
    Returns (beta, d, g, beta_ab, d_ab, g_ab, (y, Gt)): the best β found with
    its LMI scalings (D = diag(d), G = diag(g) on Z), AB13MD's answer, and
    the warm start for the next matrix.
    """
    from scipy.optimize import minimize

    sizes, real, blk = _layout(structure)
    nb = len(sizes)
    cplx = np.nonzero(~real)[0]
    fixed = int(cplx[-1]) if len(cplx) else 0
    real_idx = np.array([int(np.nonzero(blk == i)[0][0]) for i in range(nb) if real[i]], dtype=int)
    b_ab, d_ab, g_ab = ab13md_scalings(Z, structure)
    if b_ab <= 0:
        return b_ab, d_ab, g_ab, b_ab, d_ab, g_ab, warm
    Zs = Z / b_ab
    f, nf = _scaled_objective(Zs, blk, real_idx, nb, fixed)
    first = [int(np.nonzero(blk == b)[0][0]) for b in range(nb)]
    dfix = d_ab[first[fixed]]
    y0 = np.log(np.maximum(np.array([d_ab[first[b]] for b in range(nb) if b != fixed]) / dfix, 1e-300))
    h0 = (g_ab / d_ab)[real_idx] / b_ab
    # box: the optimum may lie at d_i -> 0 or |Gt| -> inf (a real loop dropped),
    # approached closely enough inside it; outside it round-off eats the bound
    bounds = [(-Y_MAX, Y_MAX)] * nf + [(-H_MAX, H_MAX)] * len(real_idx)
    v = np.clip(np.r_[y0, h0], [b[0] for b in bounds], [b[1] for b in bounds])
    lam_best, _ = f(v, None)
    v_best = v
    if warm is not None:
        vw = np.clip(np.r_[warm[0], warm[1] / b_ab], [b[0] for b in bounds], [b[1] for b in bounds])
        lam_w, _ = f(vw, None)
        if lam_w < lam_best:
            lam_best, v_best = lam_w, vw
    for P in p_levels:
        scale = max(abs(lam_best), 1e-12)
        res = minimize(f, v_best, args=(P / scale,), jac=True, method=OPT_METHOD, bounds=bounds,
                       options={"maxiter": maxiter, "ftol": 1e-15})
        lam, _ = f(res.x, None)
        if lam < lam_best:
            lam_best, v_best = lam, res.x
        if target is not None and np.sqrt(max(lam_best, 0.0)) * b_ab <= target:
            break
    lam, H = f(v_best, None)
    # round-off margin of a Hermitian eigenvalue: a few n·eps·‖H‖
    lam_up = lam + ROUND_MARGIN * H.shape[0] * np.linalg.norm(H, 2)
    beta = b_ab * np.sqrt(max(lam_up, 0.0))
    yb = np.zeros(nb)
    yb[[b for b in range(nb) if b != fixed]] = v_best[:nf]
    d = np.exp(yb[blk])
    gt = np.zeros(Z.shape[0])
    gt[real_idx] = v_best[nf:]
    g = b_ab * gt * d  # G = Gt D on the unnormalised matrix
    return beta, d, g, b_ab, d_ab, g_ab, (v_best[:nf], b_ab * v_best[nf:])


#: Cutting-plane iterations per feasibility test of the affine solve (:func:`_affine_feasible`).
AFFINE_ITERS = 300

#: Bisection steps of the affine solve between the target and the scaled search's bound.
AFFINE_STEPS = 8

#: Box of G in the affine solve, relative to β² of the normalised matrix (Σ d = 1, ‖M/β_hi‖ ~ 1).
AFFINE_G_MAX = 1e4

#: Smallest d in the affine solve (Σ d = 1): the optimum may sit on d_i = 0; D must stay > 0.
AFFINE_D_MIN = 1e-14


def _affine_feasible(Z, blk, real, beta, x0, iters=AFFINE_ITERS):
    """Is F_beta(D, G) ≺ 0 for some D, G?  Kelley cutting planes on the convex λ_max in the affine form.

    φ(d, g) = λ_max(Z^H D Z + j(GZ - Z^H G) - β² D) is convex in (d, g)
    (λ_max of an affine matrix function); with Σ d = 1, d ≥ AFFINE_D_MIN
    and |g| ≤ AFFINE_G_MAX·β² each cut φ(x_k) + s_k·(x - x_k) is a global
    under-estimate, so the LP over the cuts either finds x with φ(x) < 0
    or proves φ > 0 on the whole box.  This form reaches the optimum at
    d_i = 0 with finite G that the scaled form only approaches as Gt -> ∞.

    Returns (d, g) per padded index with φ < 0, or None (proved infeasible in
    the box, or not decided in ``iters`` cuts).
    """
    from scipy.optimize import linprog

    nb = len(real)
    rb = np.nonzero(real)[0]
    n = Z.shape[0]
    Fd, Fg = [], []
    for b in range(nb):
        e = (blk == b).astype(float)
        Fd.append(Z.conj().T @ (e[:, None] * Z) - beta ** 2 * np.diag(e))
    for b in rb:
        e = (blk == b).astype(float)
        EZ = e[:, None] * Z
        Fg.append(1j * (EZ - EZ.conj().T))
    basis = Fd + Fg
    nx = len(basis)
    gmax = AFFINE_G_MAX * beta ** 2
    bounds = [(AFFINE_D_MIN, 1.0)] * nb + [(-gmax, gmax)] * len(rb) + [(None, None)]
    x = np.clip(np.asarray(x0, float), [b[0] for b in bounds[:-1]], [b[1] for b in bounds[:-1]])
    A, rhs = [], []
    a_eq = np.r_[np.ones(nb), np.zeros(len(rb)), 0.0][None, :]
    for _ in range(iters):
        F = sum(xi * Bi for xi, Bi in zip(x, basis))
        lam, V = np.linalg.eigh(0.5 * (F + F.conj().T))
        if lam[-1] < 0:
            return x[:nb][blk], _g_of(x[nb:], rb, blk, n)
        v = V[:, -1]
        s = np.array([np.real(v.conj() @ Bi @ v) for Bi in basis])
        A.append(np.r_[s, -1.0])
        rhs.append(s @ x - lam[-1])
        r = linprog(np.r_[np.zeros(nx), 1.0], A_ub=np.array(A), b_ub=np.array(rhs), A_eq=a_eq, b_eq=[1.0],
                    bounds=bounds, method="highs")
        if r.status != 0 or r.x[-1] > 0:
            return None  # the cuts' minimum is > 0: no (D, G) in the box
        x = r.x[:nx]
    return None


def _g_of(gv, rb, blk, n):
    g = np.zeros(n)
    for val, b in zip(gv, rb):
        g[blk == b] = val
    return g


def _affine_solve(Z, structure, beta_hi, target, d0, g0):
    """Bisection on β between ``target`` and ``beta_hi`` with :func:`_affine_feasible`.

    Returns (beta, d, g) of the smallest β shown feasible, or None.  Starts
    with the target itself (one test when the bound can meet it).
    """
    sizes, real, blk = _layout(structure)
    nb = len(sizes)
    first = [int(np.nonzero(blk == b)[0][0]) for b in range(nb)]
    Zs = Z / beta_hi
    dv = np.array([d0[i] for i in first], float)
    dv = dv / dv.sum()
    gv = np.array([g0[first[b]] for b in np.nonzero(real)[0]], float) / (beta_hi * d0[first].sum())
    lo, hi = target / beta_hi, 1.0
    best = None
    x0 = np.r_[dv, gv]
    for k in range(AFFINE_STEPS + 1):
        b = lo if k == 0 else 0.5 * (lo + hi)
        got = _affine_feasible(Zs, blk, real, b, x0)
        if got is not None:
            d, g = got
            hi, best = b, (b * beta_hi, d, g * beta_hi)
            x0 = np.r_[d[first], g[[first[i] for i in np.nonzero(real)[0]]]]
            if k == 0:
                break
        else:
            lo = b
    return best


def dg_upper_bounds(H, structure, targets=None, warm_start=True, progress=None, affine_above=1.0):
    """Optimal D-G upper bounds of μ for a stack of matrices, AB13MD first.

    Parameters
    ----------
    H : (n_batch, n_z, n_w) array_like
        Matrices (e.g. N(jω) on a frequency grid, in order: neighbours warm-start each other).
    structure : BlockStructure
    targets : array_like, optional
        Per matrix, a level at which to stop (e.g. a verified lower bound
        times 1.005): once the bound is there, further work cannot pay.
    warm_start : bool
        Also start from the previous matrix's optimum.
    progress : callable, optional
        ``progress(done, n_batch)`` after each matrix.
    affine_above : float
        The affine cutting-plane solve runs where the scaled search's bound
        exceeds ``affine_above`` times the target (it is the slower one,
        0.1-2 s per matrix; a caller aiming at a gap may skip it below that).

    Returns
    -------
    list of DGBound
        The smaller valid one of AB13MD's bound and the optimised bound;
        a bound is valid when its LMI residual (:func:`lmi_residual`) is
        at most ``LMI_TOL``.
    """
    H = np.asarray(H, complex)
    out = []
    warm = None
    for k, M in enumerate(H):
        Z = structure.pad(M)
        tgt = None if targets is None else float(targets[k])
        beta, d, g, b_ab, d_ab, g_ab, w_next = _optimise_one(Z, structure, target=tgt,
                                                             warm=warm if warm_start else None)
        warm = w_next
        cand = []
        if b_ab > 0:
            cand.append((beta, d, g))
            if tgt is not None and beta > tgt * affine_above:
                # the scaled search stopped short: the convex affine form (nearly real M,
                # optimum at d_i = 0 with finite G) by cutting planes and bisection
                aff = _affine_solve(Z, structure, beta, tgt, d, g)
                if aff is not None:
                    cand.append(aff)
        cand.append((b_ab, d_ab, g_ab))
        # AB13MD's scalings miss its own LMI by up to ~3e-9 (relative): its bound raised by 1e-8 passes
        cand.append((b_ab * (1 + 1e-8), d_ab, g_ab))
        chosen = None
        for bnd, dd, gg in sorted(cand, key=lambda c: c[0]):
            res = lmi_residual(M, structure, bnd, dd, gg) if bnd > 0 else 0.0
            if res <= LMI_TOL:
                chosen = DGBound(float(bnd), np.asarray(dd), np.asarray(gg), float(res))
                break
        if chosen is None:  # neither verifies: AB13MD's bound as SLICOT returned it
            chosen = DGBound(float(b_ab), d_ab, g_ab, float(lmi_residual(M, structure, b_ab, d_ab, g_ab)))
        out.append(chosen)
        if progress is not None:
            progress(k + 1, len(H))
    return out


def dg_upper_bound(M, structure, target=None):
    """Optimal D-G upper bound of μ for one matrix (see :func:`dg_upper_bounds`)."""
    return dg_upper_bounds(np.asarray(M, complex)[None], structure,
                           None if target is None else [target])[0]
