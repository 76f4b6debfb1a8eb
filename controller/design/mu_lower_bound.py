"""Verified lower bound of the mixed real/complex structured singular value.

A lower bound β is only ever returned together with a perturbation Δ in the
block structure with :math:`\\max_i \\|\\Delta_i\\| = 1/\\beta` and
:math:`I - M\\Delta` singular, checked (:func:`verify_perturbation`) before it
is accepted; μ(M) ≥ β then holds by the definition of μ, whatever the search
that found Δ.

Search (every stage only proposes perturbations):

1. **Mixed power iteration** of Young and Doyle (IEEE TAC 42(1), 1997), in
   the form of Newlin and Young's μ-Tools code: the fixed point
   :math:`Mb = \\beta a`, :math:`M^H z = \\beta w` with real scalars
   :math:`b_i = q_i a_i`, :math:`z_i = q_i w_i`, :math:`q_i\\in[-1,1]`, and
   complex full blocks aligned as in the power iteration of Packard and
   Doyle (its special case without real blocks).  Started from the right
   singular vector of :math:`D M D^{-1}` with the upper bound's D scaling,
   from that of M, and from a few seeded random vectors.
2. **Closing the real loops**: for real values δ of the real blocks the
   complex channels see
   :math:`F(\\delta) = M_{cc} + M_{cr}\\delta (I - M_{rr}\\delta)^{-1} M_{rc}`;
   a complex lower bound β_c of F with its Δ_c gives Δ = diag(δ, Δ_c) with
   det(I - MΔ) = det(I - M_rr δ) det(I - F Δ_c) = 0, so
   :math:`\\mu \\ge \\min(1/\\|\\delta\\|_\\infty, \\beta_c)`.
   This function of δ is maximised locally (Nelder–Mead) from the power
   iteration's δ = q/β, from the neighbouring frequency's δ and from the
   vertices of the box.
3. **Purely real sub-problem** (on M_rr): det(I - M diag(δ)) is affine in
   each δ_i, so with all but two parameters fixed the real solutions are the
   roots of a quadratic (exact for one or two real blocks; a local search
   over the others for more).  These give the bound where the real loop
   alone goes singular (Δ_c = 0), which the thin set of real eigenvalues
   otherwise hides from any sampling.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from .mu import BlockStructure

__all__ = ["LowerBound", "mixed_lower_bound", "verify_perturbation", "VERIFY_TOL"]

#: Largest accepted σ_min(I - MΔ) / (1 + ‖M‖‖Δ‖): a few hundred times the
#: unit round-off of the 6x6 products that form I - MΔ.
VERIFY_TOL = 1e-10

#: Relative gap to the upper bound at which the search stops: 20 times below
#: the 2 % the bounds are meant to meet, so that the local search (the costly
#: stage) only runs where the power iteration falls short.
REFINE_RTOL = 1e-3



@dataclass(frozen=True)
class LowerBound:
    """A verified lower bound.

    Attributes
    ----------
    bound : float
        μ(M) ≥ bound.
    delta : ndarray, shape (n_w, n_z)
        Perturbation in the structure, block norms ≤ 1/bound, I - MΔ singular.
    real_values : ndarray
        The real blocks' δ (the same numbers as in ``delta``).
    """

    bound: float
    delta: np.ndarray
    real_values: np.ndarray


@dataclass(frozen=True)
class _Parts:
    """Index sets of the real and complex channels of a structure."""

    rrow: np.ndarray
    rcol: np.ndarray
    crow: np.ndarray
    ccol: np.ndarray
    cslices_row: tuple
    cslices_col: tuple
    nz: int
    nw: int

    @classmethod
    def of(cls, st: BlockStructure) -> "_Parts":
        rs, cs = st.row_slices(), st.col_slices()
        rrow = np.array([rs[i].start for i, b in enumerate(st.blocks) if b.real], dtype=int)
        rcol = np.array([cs[i].start for i, b in enumerate(st.blocks) if b.real], dtype=int)
        crow, ccol, csr, csc = [], [], [], []
        for i, b in enumerate(st.blocks):
            if b.real:
                continue
            csr.append(slice(len(crow), len(crow) + b.n_z))
            csc.append(slice(len(ccol), len(ccol) + b.n_w))
            crow.extend(range(rs[i].start, rs[i].stop))
            ccol.extend(range(cs[i].start, cs[i].stop))
        return cls(rrow, rcol, np.array(crow, dtype=int), np.array(ccol, dtype=int),
                   tuple(csr), tuple(csc), st.n_z, st.n_w)

    @property
    def n_real(self) -> int:
        return len(self.rrow)

    @property
    def n_complex(self) -> int:
        return len(self.cslices_row)

    def assemble(self, delta_r, delta_c):
        """Full Δ (n_w x n_z) from the real values and the complex part."""
        D = np.zeros((self.nw, self.nz), dtype=complex)
        if self.n_real:
            D[self.rcol, self.rrow] = delta_r
        if delta_c is not None and self.n_complex:
            D[np.ix_(self.ccol, self.crow)] = delta_c
        return D


def verify_perturbation(M, structure: BlockStructure, delta, bound: float, tol: float = VERIFY_TOL) -> bool:
    """Whether Δ proves μ(M) ≥ bound.

    Checks that Δ is zero off the block diagonal, that real blocks are real,
    that every block norm is ≤ 1/bound (to 1e-12 relative) and that
    σ_min(I - MΔ) ≤ tol · (1 + ‖M‖ ‖Δ‖).
    """
    if not (bound > 0 and np.isfinite(bound)):
        return False
    M = np.asarray(M, dtype=complex)
    delta = np.asarray(delta, dtype=complex)
    mask = np.zeros(delta.shape, dtype=bool)
    for r, c, b in zip(structure.row_slices(), structure.col_slices(), structure.blocks):
        mask[c, r] = True
        blk = delta[c, r]
        if np.linalg.norm(blk, 2) > (1.0 / bound) * (1 + 1e-12):
            return False
        if b.real and abs(blk[0, 0].imag) > 0:
            return False
    if np.any(delta[~mask] != 0):
        return False
    X = np.eye(M.shape[0]) - M @ delta
    smin = np.linalg.svd(X, compute_uv=False)[-1]
    scale = 1.0 + np.linalg.norm(M, 2) * np.linalg.norm(delta, 2)
    return bool(smin <= tol * scale)


# --------------------------------------------------------------------------
# complex full blocks: Packard–Doyle power iteration


def _block_index(slices, n):
    """Block number of each row (or column)."""
    idx = np.empty(n, dtype=int)
    for k, sl in enumerate(slices):
        idx[sl] = k
    return idx


def _rank_one_perturbation(a, b, rows, cols, nw, nz):
    """Δ with Δ_i a_i = b_i per block (rank one, norm ‖b_i‖/‖a_i‖)."""
    delta = np.zeros((nw, nz), dtype=complex)
    for r, c in zip(rows, cols):
        na2 = float(np.vdot(a[r], a[r]).real)
        if na2 > 0:
            delta[c, r] = np.outer(b[c], a[r].conj()) / na2
    return delta


def _complex_power(M, rows, cols, starts, iters: int = 40, tol: float = 1e-9):
    """Power iteration for complex full blocks (Packard and Doyle).

    For any b, a = M b and the rank-one blocks Δ_i = b_i a_i^H/‖a_i‖² give
    M Δ a = a, hence μ ≥ min_i ‖a_i‖/‖b_i‖; the iteration aligns b so that
    this ratio is the same for every block.  Returns ``(bound, Δ, b)``: the
    best such bound over the iterates of all starts, its Δ, and the vector
    that attained it (a warm start for a nearby matrix).
    """
    nz, nw = M.shape
    m = len(rows)
    ri, ci = _block_index(rows, nz), _block_index(cols, nw)
    MH = M.conj().T
    best, best_ab = 0.0, None
    for b in starts:
        b = np.asarray(b, dtype=complex)
        nb = np.sqrt(np.vdot(b, b).real)
        if nb == 0:
            continue
        b = b / nb
        w = b
        prev = -1.0
        for _ in range(iters):
            a = M @ b
            na = np.sqrt(np.bincount(ri, np.abs(a) ** 2, minlength=m))
            nbk = np.sqrt(np.bincount(ci, np.abs(b) ** 2, minlength=m))
            used = nbk > 0
            if not np.any(used) or np.any(na[used] == 0):
                break
            lb = float(np.min(na[used] / nbk[used]))
            if lb > best:
                best, best_ab = lb, (a, b)
            nwk = np.sqrt(np.bincount(ci, np.abs(w) ** 2, minlength=m))
            with np.errstate(divide="ignore", invalid="ignore"):
                z = np.where(na[ri] > 0, nwk[ri] / na[ri], 0.0) * a
            w = MH @ z
            nrm = np.sqrt(np.vdot(w, w).real)
            if nrm == 0:
                break
            w = w / nrm
            nwk = np.sqrt(np.bincount(ci, np.abs(w) ** 2, minlength=m))
            with np.errstate(divide="ignore", invalid="ignore"):
                bn = np.where(nwk[ci] > 0, na[ci] / nwk[ci], 0.0) * w
            nrm = np.sqrt(np.vdot(bn, bn).real)
            if nrm == 0:
                break
            b = bn / nrm
            if abs(lb - prev) <= tol * lb:
                break
            prev = lb
    if best_ab is None:
        return 0.0, None, None
    return best, best_ab, best_ab[1]


def _complex_bound(F, rows, cols, starts_fn, iters):
    """Complex lower bound of F with a function building its Δ (built only if wanted).

    One full block: μ = σ̄(F), attained by Δ = v u^H / σ̄ (exact).  More:
    :func:`_complex_power` from ``starts_fn()``.
    """
    nz, nw = F.shape
    if len(rows) == 1:
        if F.shape == (1, 1):
            f = F[0, 0]
            if f == 0:
                return 0.0, None, None
            return abs(f), lambda: np.array([[1.0 / f]]), None
        U, sv, Vh = np.linalg.svd(F)
        if sv[0] == 0:
            return 0.0, None, None
        return float(sv[0]), lambda: np.outer(Vh[0].conj(), U[:, 0].conj()) / sv[0], None
    bound, ab, b = _complex_power(F, rows, cols, starts_fn(), iters=iters)
    if ab is None:
        return 0.0, None, None
    return bound, lambda: _rank_one_perturbation(ab[0], ab[1], rows, cols, nw, nz), b


def _complex_starts(M, rows, cols, d=None, b_warm=None, n_random: int = 1, rng=None):
    """Start vectors: warm start, the D-scaled and unscaled top right singular vectors, random ones."""
    nz, nw = M.shape
    starts = []
    if b_warm is not None:
        starts.append(b_warm)
    if d is not None:
        dz = np.concatenate([np.full(r.stop - r.start, di) for r, di in zip(rows, d)])
        dw = np.concatenate([np.full(c.stop - c.start, di) for c, di in zip(cols, d)])
        # sigma(Dz M Dw^-1): its right singular vector v gives b = Dw^-1 v
        _, _, Vh = np.linalg.svd(dz[:, None] * M / dw[None, :])
        starts.append(Vh[0].conj() / dw)
    _, _, Vh = np.linalg.svd(M)
    starts.append(Vh[0].conj())
    rng = np.random.default_rng(0) if rng is None else rng
    for _ in range(n_random):
        starts.append(rng.standard_normal(nw) + 1j * rng.standard_normal(nw))
    return starts


# --------------------------------------------------------------------------
# mixed power iteration (Young and Doyle)


def _mixed_power(M, structure: BlockStructure, b0, iters: int = 60):
    """Young–Doyle mixed power iteration from b0.

    Returns ``(beta, q)``: the iteration's estimate β and the real blocks'
    q ∈ [-1, 1], δ = q/β being the proposal.  Nothing here is a bound by
    itself; the caller closes the real loops with that δ and verifies.
    """
    rs, cs = structure.row_slices(), structure.col_slices()
    nz, nw = M.shape
    m = len(rs)
    ri, ci = _block_index(rs, nz), _block_index(cs, nw)
    rr = np.array([r.start for r, b in zip(rs, structure.blocks) if b.real], dtype=int)
    rc = np.array([c.start for c, b in zip(cs, structure.blocks) if b.real], dtype=int)
    step = max(nz, nw) / 4.0  # the μ-Tools choice of the real-block step
    MH = M.conj().T
    b = np.asarray(b0, dtype=complex)
    b = b / np.sqrt(np.vdot(b, b).real)
    y = b
    a = M @ b
    qb = np.real(np.conj(b[rc]) * a[rr])
    beta, hist = 0.0, []
    with np.errstate(divide="ignore", invalid="ignore"):
        for _ in range(iters):
            a = M @ b
            beta = np.sqrt(np.vdot(a, a).real)
            if beta == 0:
                break
            a = a / beta
            na = np.sqrt(np.bincount(ri, np.abs(a) ** 2, minlength=m))
            ny = np.sqrt(np.bincount(ci, np.abs(y) ** 2, minlength=m))
            ar, br = a[rr], b[rc]
            ratio = np.where(np.abs(ar) > 0, np.abs(br) / np.abs(ar), 1.0)
            qz = np.sign(qb) * ratio + step * np.real(np.conj(ar) * y[rc])
            qz = qz / np.maximum(np.abs(qz), 1.0)
            z = np.where(na[ri] > 0, ny[ri] / na[ri], 0.0) * a
            z[rr] = qz * y[rc]
            y = MH @ z
            bety = np.sqrt(np.vdot(y, y).real)
            if bety == 0:
                break
            y = y / bety
            ny = np.sqrt(np.bincount(ci, np.abs(y) ** 2, minlength=m))
            qb = np.sign(qz) * ratio + step * np.real(np.conj(ar) * y[rc])
            qb = qb / np.maximum(np.abs(qb), 1.0)
            bn = np.where(ny[ci] > 0, na[ci] / ny[ci], 0.0) * y
            bn[rc] = qb * ar
            nrm = np.sqrt(np.vdot(bn, bn).real)
            if nrm == 0 or not np.isfinite(nrm):
                break
            b = bn / nrm
            hist.append(beta)
            if len(hist) > 3 and abs(hist[-1] - hist[-3]) <= 1e-9 * beta:
                break
    return float(beta), qb


# --------------------------------------------------------------------------
# purely real sub-problem: exact roots of the multilinear determinant


def _det_coeffs(M, delta, i, j):
    """det(I - M diag(δ)) = p + q δ_i + r δ_j + s δ_i δ_j with the other δ fixed."""
    vals = {}
    for xi, xj in ((0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)):
        d = delta.astype(complex).copy()
        d[i], d[j] = xi, xj
        vals[(xi, xj)] = np.linalg.det(np.eye(len(d)) - M * d[None, :])
    p = vals[(0.0, 0.0)]
    q = vals[(1.0, 0.0)] - p
    r = vals[(0.0, 1.0)] - p
    s = vals[(1.0, 1.0)] - p - q - r
    return p, q, r, s


def _pair_roots(M, delta, i, j):
    """Real (δ_i, δ_j) with det(I - M diag(δ)) = 0, the other δ as given.

    Im((p + q x) conj(r + s x)) = 0 is a quadratic in x = δ_i; δ_j follows.
    If it vanishes identically (M real), the determinant is real and the
    candidates are the points of the curve with |δ_i| = |δ_j|, where
    max(|δ_i|, |δ_j|) is smallest along a Möbius branch.
    """
    p, q, r, s = _det_coeffs(M, delta, i, j)
    scale = max(abs(p), abs(q), abs(r), abs(s), 1e-300)
    poly = np.array([np.imag(q * np.conj(s)), np.imag(p * np.conj(s)) + np.imag(q * np.conj(r)),
                     np.imag(p * np.conj(r))])
    xs = []
    if np.max(np.abs(poly)) > 1e-13 * scale * scale:
        xs = [x.real for x in np.roots(np.trim_zeros(poly, "f")) if abs(x.imag) <= 1e-9 * max(1, abs(x))]
    else:
        for sign in (1.0, -1.0):
            # x (r + s x) = -sign (p + q x), i.e. δ_j = sign δ_i on the curve
            c2 = np.real(s) * sign
            c1 = (np.real(r) * sign + np.real(q))
            c0 = np.real(p)
            xs += [x.real for x in np.roots(np.trim_zeros(np.array([c2, c1, c0]), "f"))
                   if abs(x.imag) <= 1e-9 * max(1, abs(x))]
    out = []
    for x in xs:
        den = r + s * x
        if abs(den) == 0:
            continue
        yv = -(p + q * x) / den
        d = delta.astype(float).copy()
        d[i], d[j] = x, float(np.real(yv))
        out.append(d)
    return out


def _real_only(Mrr):
    """Candidates δ (real values) with det(I - Mrr diag(δ)) = 0 and small max |δ_i|."""
    r = Mrr.shape[0]
    if r == 1:
        m = Mrr[0, 0]
        if m != 0 and abs(m.imag) <= 1e-12 * abs(m):
            return [np.array([1.0 / m.real])]
        return []
    cands = []
    base = np.zeros(r)
    if r == 2:
        return _pair_roots(Mrr, base, 0, 1)

    # more than two real blocks: minimise max|δ| over the r - 2 free ones
    from scipy.optimize import minimize

    def best_for(free, i, j):
        d = base.copy()
        others = [k for k in range(r) if k not in (i, j)]
        d[others] = free
        roots = _pair_roots(Mrr, d, i, j)
        if not roots:
            return 1e30 * scale, None  # finite: Nelder–Mead compares differences
        norms = [np.max(np.abs(x)) for x in roots]
        k = int(np.argmin(norms))
        return norms[k], roots[k]

    scale = 1.0 / max(np.max(np.abs(Mrr)), 1e-300)
    for i, j in [(0, 1), (r - 2, r - 1)]:
        nfree = r - 2
        for x0 in itertools.product((-1.0, 0.0, 1.0), repeat=nfree):
            x0 = np.asarray(x0) * scale
            res = minimize(lambda f: best_for(f, i, j)[0], x0, method="Nelder-Mead",
                           options={"xatol": 1e-10 * scale, "fatol": 1e-12 * scale, "maxfev": 200 * nfree})
            v, d = best_for(res.x, i, j)
            if d is not None:
                cands.append(d)
    return cands


# --------------------------------------------------------------------------
# closing the real loops


def _closed(blocks, delta_r):
    """F(δ) seen by the complex channels with the real loops closed, or None if singular.

    ``blocks`` = (M_rr, M_rc, M_cr, M_cc).
    """
    Mrr, Mrc, Mcr, Mcc = blocks
    X = np.eye(len(delta_r)) - Mrr * delta_r[None, :]
    try:
        Y = np.linalg.solve(X, Mrc)
    except np.linalg.LinAlgError:
        return None
    if not np.all(np.isfinite(Y)):
        return None
    return Mcc + (Mcr * delta_r[None, :]) @ Y


class _Search:
    """Evaluations of the closed-real-loop bound, keeping the best verified one."""

    def __init__(self, M, structure, parts, d_upper):
        self.M, self.st, self.p = M, structure, parts
        self.crows, self.ccols = parts.cslices_row, parts.cslices_col
        self.d_c = None
        if d_upper is not None:
            self.d_c = np.asarray([d for d, b in zip(d_upper, structure.blocks) if not b.real])
        self.best = LowerBound(0.0, np.zeros((parts.nw, parts.nz), dtype=complex), np.zeros(parts.n_real))
        self.b_warm = None
        P = parts
        self.blocks = (M[np.ix_(P.rrow, P.rcol)], M[np.ix_(P.rrow, P.ccol)],
                       M[np.ix_(P.crow, P.rcol)], M[np.ix_(P.crow, P.ccol)])

    def offer(self, bound, delta_r, delta_c):
        """Accept (bound, Δ) if it is better and verifies."""
        if bound <= self.best.bound:
            return False
        D = self.p.assemble(delta_r, delta_c)
        if not verify_perturbation(self.M, self.st, D, bound):
            return False
        self.best = LowerBound(float(bound), D, np.asarray(delta_r, dtype=float).copy())
        return True

    def value(self, delta_r, iters=25, n_random=0, record=True):
        """min(1/max|δ|, complex bound of F(δ)), recorded if it verifies."""
        delta_r = np.asarray(delta_r, dtype=float)
        nr = np.max(np.abs(delta_r)) if delta_r.size else 0.0
        lim = np.inf if nr == 0 else 1.0 / nr
        F = _closed(self.blocks, delta_r)
        if F is None:
            return 0.0

        def starts():
            if self.b_warm is not None and not n_random:
                return [self.b_warm]  # inside a local search: F changes little between calls
            return _complex_starts(F, self.crows, self.ccols, d=self.d_c, b_warm=self.b_warm,
                                   n_random=n_random)

        bc, make_delta, bvec = _complex_bound(F, self.crows, self.ccols, starts, iters)
        if bvec is not None:
            self.b_warm = bvec
        if bc <= 0:
            return 0.0
        bound = min(lim, bc)
        if record and bound > self.best.bound:
            # the complex part has norm 1/bc <= 1/bound: already inside the ball
            self.offer(bound, delta_r, make_delta())
        return bound


def _grid_seed(blocks, n_real, hi, lo, n_side=None, n_scale=16):
    """Best δ of a grid of the box at scales 1/hi .. 1/lo, when the complex part is one full block.

    There the complex bound of F(δ) is exact and cheap (σ̄), so a vectorised
    grid finds the basin of the global maximum that the power iteration's
    δ may miss (where the real parameters dominate); the local search then
    starts from it.
    """
    Mrr, Mrc, Mcr, Mcc = blocks
    n_side = n_side or {1: 41, 2: 21, 3: 9}[n_real]
    g = np.linspace(-1.0, 1.0, n_side)
    T = np.array(list(itertools.product(g, repeat=n_real)))
    T = T[np.max(np.abs(T), axis=1) == 1.0]  # the box's surface: ‖δ‖∞ = scale
    S = np.geomspace(1.0 / hi, 1.0 / lo, n_scale)
    D = (S[:, None, None] * T[None]).reshape(-1, n_real)
    X = np.eye(n_real)[None] - Mrr[None] * D[:, None, :]
    ok = np.abs(np.linalg.det(X)) > 1e-12
    X[~ok] = np.eye(n_real)
    F = Mcc[None] + (Mcr[None] * D[:, None, :]) @ np.linalg.solve(X, np.broadcast_to(Mrc, (len(D),) + Mrc.shape))
    sv = np.linalg.svd(F, compute_uv=False)[:, 0]
    val = np.where(ok, np.minimum(sv, 1.0 / np.repeat(S, len(T))), 0.0)
    return D[int(np.argmax(val))]


def mixed_lower_bound(M, structure: BlockStructure, upper: float | None = None, d_upper=None,
                      warm_real=None, refine: bool = True, rtol: float = REFINE_RTOL,
                      rng=None) -> LowerBound:
    """Verified lower bound of μ(M) for real scalar and complex full blocks.

    Parameters
    ----------
    M : (n_z, n_w) array_like
    structure : BlockStructure
    upper : float, optional
        A known upper bound: the search stops once within ``rtol`` of it.
    d_upper : array_like, optional
        The upper bound's D scaling per block (one positive number each); the
        power iterations start from the top singular vector of D M D^-1.
    warm_real : array_like, optional
        Real values δ of a nearby problem (the previous frequency).
    refine : bool
        Run the local search over the real parameters (stage 2).
    rtol : float
        Relative gap to ``upper`` below which the search stops.
    rng : numpy.random.Generator, optional
        For the random start vectors (default: seeded, reproducible).

    Returns
    -------
    LowerBound
    """
    M = np.asarray(M, dtype=complex)
    parts = _Parts.of(structure)
    rng = np.random.default_rng(0) if rng is None else rng
    rs, cs = structure.row_slices(), structure.col_slices()
    search = _Search(M, structure, parts, d_upper)
    target = np.inf if upper is None else upper * (1 - rtol)

    def done():
        return search.best.bound >= target

    # purely real sub-problem: candidates where the real loop alone is singular
    if parts.n_real:
        Mrr = M[np.ix_(parts.rrow, parts.rcol)]
        for d in _real_only(Mrr):
            nr = np.max(np.abs(d))
            if nr > 0:
                search.offer(1.0 / nr, d, None)
    if not parts.n_complex:
        return search.best

    if not parts.n_real:
        bc, make_delta, _ = _complex_bound(
            M, list(rs), list(cs), lambda: _complex_starts(M, list(rs), list(cs), d=d_upper, n_random=2, rng=rng),
            iters=60)
        if bc > 0:
            search.offer(bc, np.zeros(0), make_delta())
        return search.best

    # stage 1: mixed power iteration, δ = q/β proposed; the complex bound with δ = 0
    search.value(np.zeros(parts.n_real), iters=40, n_random=1)
    proposals = []
    starts = _complex_starts(M, list(rs), list(cs), d=d_upper, n_random=1, rng=rng)
    for b0 in starts:
        beta, q = _mixed_power(M, structure, b0)
        if beta > 0 and np.all(np.isfinite(q)):
            proposals.append(q / beta)
    if warm_real is not None and len(warm_real) == parts.n_real:
        proposals.append(np.asarray(warm_real, dtype=float))
    for d in proposals:
        search.value(d, iters=40)
    if done() or not refine:
        return search.best

    # stage 2: batched level scan and pattern search over δ from the proposals,
    # the best so far, a grid of the box (one complex block) and its vertices
    hi = upper if upper is not None else float(np.linalg.svd(M, compute_uv=False)[0])
    seeds = proposals + ([search.best.real_values] if np.any(search.best.real_values) else [])
    if parts.n_complex == 1 and parts.n_real <= 3:
        seeds.append(_grid_seed(search.blocks, parts.n_real, hi, max(search.best.bound, 1e-3 * hi)))
    seeds += [np.asarray(v) / hi for v in itertools.product((-1.0, 1.0), repeat=parts.n_real)]
    ev = _BatchEval(tuple(x[None] for x in search.blocks), parts,
                    None if search.d_c is None else search.d_c[None])
    idx = np.array([0])
    X, f, data, m = _batch_stage2(ev, idx, np.array(seeds)[None], np.array([search.best.bound]),
                                  np.array([hi]), np.array([target]), rng)
    res = _verified_finals(ev, M[None], structure, parts, idx, X, f, data, m,
                           np.array([search.best.bound]))[0]
    if res is not None and res.bound > search.best.bound:
        search.best = res
    return search.best


# --------------------------------------------------------------------------
# stage 1 for a whole frequency sweep at once


def _membership(slices, n):
    """(n, m) 0/1 matrix: entry (i, k) = 1 if row/column i belongs to block k."""
    P = np.zeros((n, len(slices)))
    for k, sl in enumerate(slices):
        P[sl, k] = 1.0
    return P


def _top_right_vector(M, dz, dw):
    """Right singular vectors b = Dw^-1 v of Dz M Dw^-1 (batched)."""
    _, _, Vh = np.linalg.svd(dz[:, :, None] * M / dw[:, None, :])
    return Vh[:, 0, :].conj() / dw


def _batch_mixed_power(M, structure, b, iters):
    """:func:`_mixed_power` on a stack of matrices (K, n_z, n_w); returns (β, q) per matrix."""
    rs, cs = structure.row_slices(), structure.col_slices()
    K, nz, nw = M.shape
    Pr, Pc = _membership(rs, nz), _membership(cs, nw)
    ri, ci = _block_index(rs, nz), _block_index(cs, nw)
    rr = np.array([r.start for r, bl in zip(rs, structure.blocks) if bl.real], dtype=int)
    rc = np.array([c.start for c, bl in zip(cs, structure.blocks) if bl.real], dtype=int)
    step = max(nz, nw) / 4.0
    MH = np.conj(np.swapaxes(M, 1, 2))
    b = b / np.linalg.norm(b, axis=1, keepdims=True)
    y = b.copy()
    a = np.einsum("kij,kj->ki", M, b)
    qb = np.real(np.conj(b[:, rc]) * a[:, rr])
    beta = np.zeros(K)
    with np.errstate(divide="ignore", invalid="ignore"):
        for _ in range(iters):
            a = np.einsum("kij,kj->ki", M, b)
            beta = np.linalg.norm(a, axis=1)
            a = a / np.where(beta > 0, beta, 1.0)[:, None]
            na = np.sqrt((np.abs(a) ** 2) @ Pr)
            ny = np.sqrt((np.abs(y) ** 2) @ Pc)
            ar, br = a[:, rr], b[:, rc]
            ratio = np.where(np.abs(ar) > 0, np.abs(br) / np.abs(ar), 1.0)
            qz = np.sign(qb) * ratio + step * np.real(np.conj(ar) * y[:, rc])
            qz = qz / np.maximum(np.abs(qz), 1.0)
            z = np.where(na > 0, ny / na, 0.0)[:, ri] * a
            z[:, rr] = qz * y[:, rc]
            y = np.einsum("kij,kj->ki", MH, z)
            y = y / np.maximum(np.linalg.norm(y, axis=1, keepdims=True), 1e-300)
            ny = np.sqrt((np.abs(y) ** 2) @ Pc)
            qb = np.sign(qz) * ratio + step * np.real(np.conj(ar) * y[:, rc])
            qb = qb / np.maximum(np.abs(qb), 1.0)
            bn = np.where(ny > 0, na / ny, 0.0)[:, ci] * y
            bn[:, rc] = qb * ar
            b = bn / np.maximum(np.linalg.norm(bn, axis=1, keepdims=True), 1e-300)
    ok = np.isfinite(beta) & np.all(np.isfinite(qb), axis=1)
    return np.where(ok, beta, 0.0), np.where(ok[:, None], qb, 0.0)


def _batch_complex_power(F, rows, cols, b, iters):
    """:func:`_complex_power` on a stack; returns (bound, a, b) of the best iterate per matrix."""
    K, nz, nw = F.shape
    Pr, Pc = _membership(rows, nz), _membership(cols, nw)
    ri, ci = _block_index(rows, nz), _block_index(cols, nw)
    FH = np.conj(np.swapaxes(F, 1, 2))
    b = b / np.maximum(np.linalg.norm(b, axis=1, keepdims=True), 1e-300)
    w = b.copy()
    best = np.zeros(K)
    best_a = np.zeros((K, nz), dtype=complex)
    best_b = np.zeros((K, nw), dtype=complex)
    with np.errstate(divide="ignore", invalid="ignore"):
        for _ in range(iters):
            a = np.einsum("kij,kj->ki", F, b)
            na = np.sqrt((np.abs(a) ** 2) @ Pr)
            nb = np.sqrt((np.abs(b) ** 2) @ Pc)
            lb = np.min(np.where(nb > 0, na / np.where(nb > 0, nb, 1.0), np.inf), axis=1)
            lb = np.where(np.isfinite(lb) & np.all((na > 0) | (nb == 0), axis=1), lb, 0.0)
            better = lb > best
            best = np.where(better, lb, best)
            best_a[better], best_b[better] = a[better], b[better]
            nwk = np.sqrt((np.abs(w) ** 2) @ Pc)
            z = np.where(na > 0, nwk / na, 0.0)[:, ri] * a
            w = np.einsum("kij,kj->ki", FH, z)
            w = w / np.maximum(np.linalg.norm(w, axis=1, keepdims=True), 1e-300)
            nwk = np.sqrt((np.abs(w) ** 2) @ Pc)
            bn = np.where(nwk > 0, na / nwk, 0.0)[:, ci] * w
            b = bn / np.maximum(np.linalg.norm(bn, axis=1, keepdims=True), 1e-300)
    return best, best_a, best_b


def _verify_batch(H, structure, D, bound, tol: float = VERIFY_TOL):
    """:func:`verify_perturbation` for a stack (Δ built in the structure by the caller)."""
    ok = (bound > 0) & np.isfinite(bound)
    inv = 1.0 / np.where(ok, bound, 1.0)
    for r, c, b in zip(structure.row_slices(), structure.col_slices(), structure.blocks):
        blk = D[:, c, r]
        ok &= np.linalg.norm(blk, 2, axis=(1, 2)) <= inv * (1 + 1e-12)
        if b.real:
            ok &= blk[:, 0, 0].imag == 0
    n = H.shape[1]
    X = np.eye(n)[None] - H @ D
    smin = np.linalg.svd(X, compute_uv=False)[:, -1]
    scale = 1.0 + np.linalg.norm(H, 2, axis=(1, 2)) * np.linalg.norm(D, 2, axis=(1, 2))
    return ok & (smin <= tol * scale)


# --------------------------------------------------------------------------
# stage 2 on a stack: batched evaluation and a batched pattern search


#: Relative step (of ‖δ‖∞) below which a pattern search has converged: the
#: Nelder–Mead search it replaced stopped at 1e-9 in δ.
SEARCH_XTOL = 1e-9

#: Random directions added to the lattice ones in every round: the bound is
#: the minimum of 1/‖δ‖∞ and the complex bound, whose maximum lies on a ridge
#: that fixed directions cross but may not follow.
N_RANDOM_DIRECTIONS = 6

#: Evaluations per search and (2 + real parameter): 30 was the budget of the
#: sequential Nelder–Mead; the batched one costs little per evaluation, and
#: more evaluations converge the thin ridges of the RS sweeps (lower bounds
#: measured equal or higher at every frequency of the preset sweeps).
MAXFEV_PER_REAL = 120


def _stack_blocks(H, P):
    """(M_rr, M_rc, M_cr, M_cc) of a stack (K, n_z, n_w)."""
    return (H[:, P.rrow][:, :, P.rcol], H[:, P.rrow][:, :, P.ccol],
            H[:, P.crow][:, :, P.rcol], H[:, P.crow][:, :, P.ccol])


class _BatchEval:
    """min(1/‖δ‖∞, complex bound of F(δ)) for many δ of many matrices in one numpy call.

    The complex bound is exact for one complex full block (|f| or σ̄ of F)
    and the power iteration (:func:`_batch_complex_power`) for more, warm
    started from a given vector or from the top right singular vectors of
    D F D^-1 (upper bound's D) and of F.
    """

    def __init__(self, blocks, parts, d_c):
        self.blocks, self.p = blocks, parts
        self.single = parts.n_complex == 1
        self.scalar = self.single and len(parts.crow) == 1 and len(parts.ccol) == 1
        K = blocks[0].shape[0]
        d_c = np.ones((K, parts.n_complex)) if d_c is None else np.asarray(d_c, dtype=float)
        self.dzc = np.concatenate([np.repeat(d_c[:, [k]], r.stop - r.start, axis=1)
                                   for k, r in enumerate(parts.cslices_row)], axis=1)
        self.dwc = np.concatenate([np.repeat(d_c[:, [k]], c.stop - c.start, axis=1)
                                   for k, c in enumerate(parts.cslices_col)], axis=1)

    def __call__(self, idx, D, B=None, iters: int = 15):
        """Values (len(idx), m) of the δ in D (len(idx), m, n_real) and the data building Δ_c.

        Returns ``(vals, data)``; ``data`` holds, per flattened row
        j = i*m + s, what :meth:`delta_c` needs, and the warm-start vectors
        ``data["b"]`` (multi-block case, else None).
        """
        Mrr, Mrc, Mcr, Mcc = self.blocks
        Kp, m, n = D.shape
        N = Kp * m
        Df = D.reshape(N, n)
        rep = np.repeat(idx, m)
        X = np.eye(n)[None] - Mrr[rep] * Df[:, None, :]
        R = Mrc[rep]
        if n <= 2:
            # Cramer's rule: batched LAPACK on 1x1 and 2x2 systems costs mostly its overhead
            if n == 1:
                det = X[:, 0, 0]
            else:
                det = X[:, 0, 0] * X[:, 1, 1] - X[:, 0, 1] * X[:, 1, 0]
            ok = np.abs(det) > 1e-12
            inv = 1.0 / np.where(ok, det, 1.0)
            if n == 1:
                Y = R * inv[:, None, None]
            else:
                Y = np.empty_like(R)
                Y[:, 0] = (X[:, 1, 1, None] * R[:, 0] - X[:, 0, 1, None] * R[:, 1]) * inv[:, None]
                Y[:, 1] = (X[:, 0, 0, None] * R[:, 1] - X[:, 1, 0, None] * R[:, 0]) * inv[:, None]
        else:
            ok = np.abs(np.linalg.det(X)) > 1e-12
            X[~ok] = np.eye(n)
            Y = np.linalg.solve(X, R)
        F = Mcc[rep] + (Mcr[rep] * Df[:, None, :]) @ Y
        ok &= np.all(np.isfinite(F), axis=(1, 2))
        F[~ok] = 0.0
        data = {"F": F, "b": None}
        if self.scalar:
            c = np.abs(F[:, 0, 0])
        elif self.single:
            U, s, Vh = np.linalg.svd(F)
            c = s[:, 0]
            data.update(U=U[:, :, 0], s=s[:, 0], V=Vh[:, 0, :])
        else:
            P = self.p
            if B is None:
                c, a, b = _batch_complex_power(F, P.cslices_row, P.cslices_col,
                                               _top_right_vector(F, self.dzc[rep], self.dwc[rep]), iters)
                c2, a2, b2 = _batch_complex_power(F, P.cslices_row, P.cslices_col,
                                                  _top_right_vector(F, np.ones_like(self.dzc[rep]),
                                                                    np.ones_like(self.dwc[rep])), iters)
                better = c2 > c
                c[better], a[better], b[better] = c2[better], a2[better], b2[better]
            else:
                c, a, b = _batch_complex_power(F, P.cslices_row, P.cslices_col, B.reshape(N, -1), iters)
            data.update(a=a, b=b)
        nr = np.max(np.abs(Df), axis=1) if n else np.zeros(N)
        lim = np.where(nr > 0, 1.0 / np.where(nr > 0, nr, 1.0), np.inf)
        vals = np.where(ok & (c > 0), np.minimum(lim, c), 0.0)
        data["c"], data["lim"] = np.where(ok, c, 0.0), lim
        return vals.reshape(Kp, m), data

    def delta_c(self, data, j):
        """Complex part Δ_c (of norm 1/bound_c) of flattened row j."""
        P = self.p
        if self.scalar:
            return np.array([[1.0 / data["F"][j, 0, 0]]])
        if self.single:
            return np.outer(data["V"][j].conj(), data["U"][j].conj()) / data["s"][j]
        return _rank_one_perturbation(data["a"][j], data["b"][j], P.cslices_row, P.cslices_col,
                                      len(P.ccol), len(P.crow))


def _lattice_directions(n):
    """Directions of the pattern search: {-1, 0, 1}^n without 0 (n ≤ 3), else ±e_i and ±e_i ± e_j."""
    if n <= 3:
        L = np.array([v for v in itertools.product((-1.0, 0.0, 1.0), repeat=n) if any(v)])
    else:
        E = np.eye(n)
        L = [s * E[i] for i in range(n) for s in (1.0, -1.0)]
        L += [E[i] + s * E[j] for i in range(n) for j in range(i + 1, n) for s in (1.0, -1.0)]
        L = np.array(L + [-v for v in L[2 * n:]])
    return L / np.max(np.abs(L), axis=1, keepdims=True)


def _batch_stage2(ev, idx, seeds, best, hi, target, rng, rounds: int = 60, n_starts: int = 3):
    """Local search over the real parameters for the matrices ``idx`` at once.

    1. Every seed direction t = d/‖d‖∞ at 8 levels β in (best, hi]: δ = t/β
       (the scale that balances 1/‖δ‖∞ against the complex bound is not
       known in advance).
    2. From the ``n_starts`` best of those per matrix, a pattern search in δ:
       per round the lattice directions, ``N_RANDOM_DIRECTIONS`` fresh random
       ones and ±δ itself (the scale), at the step h‖δ‖∞ and h/4 of it, all
       evaluated in one call; the best neighbour is taken if it improves
       (h doubled, at most 0.2), else h is divided by 4, until h falls below
       ``SEARCH_XTOL`` or the matrix's bound reaches ``target``.

    Parameters
    ----------
    ev : _BatchEval
    idx : (K',) int array
        Matrices of ``ev`` to search.
    seeds : (K', S, n_real) array
        Proposed δ per matrix (zero rows are ignored).
    best, hi, target : (K',) arrays
        Best verified bound so far, the level scan's top (the upper bound),
        and the bound at which a matrix's search stops.

    Returns
    -------
    X, f, data, m : final δ (K', n_starts, n_real), their values, the
        evaluation data of ``X`` (for :meth:`_BatchEval.delta_c`; row
        i*n_starts + s) and n_starts.
    """
    Kp, S, n = seeds.shape
    nr = np.max(np.abs(seeds), axis=2)
    T = np.where(nr[:, :, None] > 0, seeds / np.where(nr > 0, nr, 1.0)[:, :, None], 0.0)
    lo = np.maximum(best, 1e-3 * hi)
    levels = np.geomspace(hi, lo, 8, axis=-1)  # (K', 8)
    D = np.concatenate([(T[:, :, None, :] / levels[:, None, :, None]).reshape(Kp, S * 8, n), seeds], axis=1)
    vals, data = ev(idx, D)
    vals[:, :S * 8][np.repeat(nr == 0, 8, axis=1)] = 0.0
    vals[:, S * 8:][nr == 0] = 0.0
    n_starts = min(n_starts, S * 9)
    order = np.argsort(-vals, axis=1)[:, :n_starts]
    X = np.take_along_axis(D, order[:, :, None], axis=1)
    f = np.take_along_axis(vals, order, axis=1)
    B = None
    if data["b"] is not None:
        bb = data["b"].reshape(Kp, S * 9, -1)
        B = np.take_along_axis(bb, order[:, :, None], axis=1)
    X, f, B = _batch_nelder_mead(ev, idx, X, f, B, target, maxfev=MAXFEV_PER_REAL * (2 + n))
    # one restart from a fresh simplex at each search's end (a collapsed simplex on a ridge
    # stops short of its top)
    X, f, B = _batch_nelder_mead(ev, idx, X, f, B, target, maxfev=MAXFEV_PER_REAL * (2 + n) // 2)
    # the box's corner through each final, on a fine scale grid: a maximum on the
    # kink |δ_i| = |δ_j| of ‖δ‖∞ is where the simplex collapses short of the top
    G = np.geomspace(0.97, 1.03, 61)
    Cc = (np.sign(X) * np.max(np.abs(X), axis=2, keepdims=True))[:, :, None, :] * G[None, None, :, None]
    Bc = None if B is None else np.repeat(B, len(G), axis=1)
    vc, _ = ev(idx, Cc.reshape(Kp, n_starts * len(G), n), Bc)
    vc = vc.reshape(Kp, n_starts, len(G))
    kc = np.argmax(vc, axis=2)
    vb = np.take_along_axis(vc, kc[:, :, None], axis=2)[:, :, 0]
    better = vb > f
    X = np.where(better[:, :, None], np.take_along_axis(Cc, kc[:, :, None, None], axis=2)[:, :, 0, :], X)
    # the finals once more for their Δ_c (from the warm vectors: the same values or higher)
    f2, data = ev(idx, X, B)
    return X, np.maximum(f2, 0.0), data, n_starts


def _batch_nelder_mead(ev, idx, X0, f0, B0, target, maxfev):
    """Nelder–Mead (scipy's coefficients and stopping rule) maximising the bound, many searches at once.

    Search s of matrix i starts from X0[i, s] with the simplex of the
    search it replaces (steps of 0.05‖δ‖∞ along the axes); every step
    (reflection; expansion or contraction; shrink) is one batched
    evaluation of all searches that need it.  A matrix's searches stop once
    one of them reaches ``target[i]``.  Returns the best vertex per search,
    its value and warm vector.
    """
    Kp, S, n = X0.shape
    P = Kp * S
    owner = np.repeat(np.arange(Kp), S)
    sim = np.empty((P, n + 1, n))
    x0 = X0.reshape(P, n)
    sim[:, 0] = x0
    step = 0.05 * np.max(np.abs(x0), axis=1)
    sim[:, 1:] = x0[:, None, :] + step[:, None, None] * np.eye(n)[None]
    Bw = None if B0 is None else B0.reshape(P, -1)
    fs = np.empty((P, n + 1))
    fs[:, 0] = -f0.reshape(P)
    v, dat = ev(idx[owner], sim[:, 1:], None if Bw is None else np.repeat(Bw[:, None], n, axis=1))
    fs[:, 1:] = -v
    Bs = None if Bw is None else np.concatenate([Bw[:, None], dat["b"].reshape(P, n, -1)], axis=1)
    nfev = np.full(P, n + 1)
    xatol = SEARCH_XTOL * np.max(np.abs(x0), axis=1)
    fatol = 1e-10 * np.maximum(f0.reshape(P), 1e-300)

    def evaluate(rows, pts):
        bw = None if Bs is None else Bs[rows, :1].repeat(pts.shape[1], axis=1)
        v, d = ev(idx[owner[rows]], pts, bw)
        return -v, (None if Bs is None else d["b"].reshape(len(rows), pts.shape[1], -1))

    for _ in range(10 * maxfev):
        order = np.argsort(fs, axis=1)
        sim = np.take_along_axis(sim, order[:, :, None], axis=1)
        fs = np.take_along_axis(fs, order, axis=1)
        if Bs is not None:
            Bs = np.take_along_axis(Bs, order[:, :, None], axis=1)
        conv = (np.max(np.abs(sim[:, 1:] - sim[:, :1]), axis=(1, 2)) <= xatol) & \
               (np.max(np.abs(fs[:, :1] - fs[:, 1:]), axis=1) <= fatol)
        reached = np.zeros(Kp, dtype=bool)
        np.logical_or.at(reached, owner, -fs[:, 0] >= target[owner])
        act = np.nonzero(~conv & (nfev < maxfev) & ~reached[owner] & (fs[:, 0] < 0))[0]
        if not len(act):
            break
        s_, f_ = sim[act], fs[act]
        xbar = np.mean(s_[:, :-1], axis=1)
        xr = 2 * xbar - s_[:, -1]
        fr, br = evaluate(act, xr[:, None])
        fr = fr[:, 0]
        nfev[act] += 1
        expand = fr < f_[:, 0]
        middle = ~expand & (fr < f_[:, -2])
        outside = ~expand & ~middle & (fr < f_[:, -1])
        inside = ~expand & ~middle & ~outside
        x2 = np.where(expand[:, None], 3 * xbar - 2 * s_[:, -1],
                      np.where(outside[:, None], 1.5 * xbar - 0.5 * s_[:, -1], 0.5 * xbar + 0.5 * s_[:, -1]))
        need2 = np.nonzero(~middle)[0]
        f2 = np.full(len(act), np.inf)
        b2 = None
        if len(need2):
            ff, bb = evaluate(act[need2], x2[need2][:, None])
            f2[need2] = ff[:, 0]
            nfev[act[need2]] += 1
            if bb is not None:
                b2 = np.zeros_like(br)
                b2[need2] = bb
        new_x, new_f = xr.copy(), fr.copy()
        new_b = br
        take2 = (expand & (f2 < fr)) | (outside & (f2 <= fr)) | (inside & (f2 < f_[:, -1]))
        new_x[take2], new_f[take2] = x2[take2], f2[take2]
        if new_b is not None and b2 is not None:
            new_b = np.where(take2[:, None, None], b2, br)
        shrink = (outside | inside) & ~take2
        keep = ~shrink
        rows = act[keep]
        sim[rows, -1], fs[rows, -1] = new_x[keep], new_f[keep]
        if Bs is not None:
            Bs[rows, -1] = new_b[keep, 0]
        sh = act[shrink]
        if len(sh):
            pts = sim[sh, :1] + 0.5 * (sim[sh, 1:] - sim[sh, :1])
            ff, bb = evaluate(sh, pts)
            sim[sh, 1:], fs[sh, 1:] = pts, ff
            nfev[sh] += n
            if Bs is not None:
                Bs[sh, 1:] = bb
    k = np.argmin(fs, axis=1)
    X = sim[np.arange(P), k].reshape(Kp, S, n)
    f = -fs[np.arange(P), k].reshape(Kp, S)
    B = None if Bs is None else Bs[np.arange(P), k].reshape(Kp, S, -1)
    return X, f, B


def _verified_finals(ev, M, structure, parts, idx, X, f, data, m, floor):
    """Per matrix the best final that verifies and beats ``floor``, else None."""
    Kp = len(idx)
    out = [None] * Kp
    order = np.argsort(-f, axis=1)
    pending = np.arange(Kp)
    for rank in range(m):
        if not len(pending):
            break
        js = order[pending, rank]
        cand = f[pending, js] > floor[pending]
        pending = pending[cand]
        js = js[cand]
        if not len(pending):
            break
        Ds = []
        for i, j in zip(pending, js):
            Ds.append(parts.assemble(X[i, j], ev.delta_c(data, i * m + j)))
        Ds = np.array(Ds)
        ok = _verify_batch(M[idx[pending]], structure, Ds, f[pending, js])
        for t, i in enumerate(pending):
            if ok[t]:
                out[i] = LowerBound(float(f[i, js[t]]), Ds[t], X[i, js[t]].copy())
        pending = pending[~ok]
    return out


def sweep_lower_bounds(H, structure: BlockStructure, upper, d_upper, rtol: float = REFINE_RTOL,
                       iters: int = 60):
    """Verified lower bounds for a stack of matrices (one frequency sweep).

    Stage 1 (both power iterations and the closing of the real loops) runs
    on all matrices at once.  Where it stays more than ``rtol`` below
    ``upper``, the exact real roots run per matrix and the local search
    (:func:`_batch_stage2`) on all those matrices at once, seeded with
    stage 1's δ, the neighbouring frequencies' stage-1 δ, a grid of the box
    (one complex block) and its vertices.  Structures without real or
    without complex blocks go to :func:`mixed_lower_bound` per matrix.

    Parameters
    ----------
    H : (K, n_z, n_w) ndarray
    structure : BlockStructure
    upper : (K,) array_like
        Upper bounds.
    d_upper : (K, n_blocks) array_like
        Their D scalings.

    Returns
    -------
    list of LowerBound
    """
    H = np.asarray(H, dtype=complex)
    K, nz, nw = H.shape
    upper = np.asarray(upper, dtype=float)
    d_upper = np.asarray(d_upper, dtype=float)
    rs, cs = structure.row_slices(), structure.col_slices()
    parts = _Parts.of(structure)
    dz = np.concatenate([np.repeat(d_upper[:, [k]], r.stop - r.start, axis=1) for k, r in enumerate(rs)], axis=1)
    dw = np.concatenate([np.repeat(d_upper[:, [k]], c.stop - c.start, axis=1) for k, c in enumerate(cs)], axis=1)
    stage1 = [None] * K
    if parts.n_real and parts.n_complex:
        P = parts
        Mrr = H[:, P.rrow][:, :, P.rcol]
        Mrc = H[:, P.rrow][:, :, P.ccol]
        Mcr = H[:, P.crow][:, :, P.rcol]
        Mcc = H[:, P.crow][:, :, P.ccol]
        cstruct_d = d_upper[:, [k for k, b in enumerate(structure.blocks) if not b.real]]
        dzc = np.concatenate([np.repeat(cstruct_d[:, [k]], r.stop - r.start, axis=1)
                              for k, r in enumerate(P.cslices_row)], axis=1)
        dwc = np.concatenate([np.repeat(cstruct_d[:, [k]], c.stop - c.start, axis=1)
                              for k, c in enumerate(P.cslices_col)], axis=1)
        best = np.zeros(K)
        best_real = np.zeros((K, P.n_real))
        best_a = np.zeros((K, len(P.crow)), dtype=complex)
        best_b = np.zeros((K, len(P.ccol)), dtype=complex)
        # the per-matrix search's starts: D-scaled and unscaled singular vectors, one seeded random vector
        rng = np.random.default_rng(0)
        starts = [_top_right_vector(H, dz, dw), _top_right_vector(H, np.ones_like(dz), np.ones_like(dw)),
                  np.broadcast_to(rng.standard_normal(nw) + 1j * rng.standard_normal(nw), (K, nw)).copy()]
        proposals = [np.zeros((K, P.n_real))]
        for b0 in starts:
            beta, q = _batch_mixed_power(H, structure, b0, iters)
            proposals.append(np.where(beta[:, None] > 0, q / np.where(beta > 0, beta, 1.0)[:, None], 0.0))
        for dr in proposals:
            X = np.eye(P.n_real)[None] - Mrr * dr[:, None, :]
            ok = np.abs(np.linalg.det(X)) > 1e-12
            X[~ok] = np.eye(P.n_real)
            F = Mcc + (Mcr * dr[:, None, :]) @ np.linalg.solve(X, Mrc)
            bc, a, b = _batch_complex_power(F, P.cslices_row, P.cslices_col,
                                            _top_right_vector(F, dzc, dwc), iters)
            nr = np.max(np.abs(dr), axis=1)
            bound = np.where(ok, np.minimum(bc, np.where(nr > 0, 1.0 / np.where(nr > 0, nr, 1.0), np.inf)), 0.0)
            better = bound > best
            best[better], best_real[better] = bound[better], dr[better]
            best_a[better], best_b[better] = a[better], b[better]
        D = np.zeros((K, nw, nz), dtype=complex)
        if P.n_real:
            D[:, P.rcol, P.rrow] = best_real
        for r, c in zip(P.cslices_row, P.cslices_col):
            ar, bc_ = best_a[:, r], best_b[:, c]
            na2 = np.sum(np.abs(ar) ** 2, axis=1)
            blk = bc_[:, :, None] * ar.conj()[:, None, :] / np.where(na2 > 0, na2, 1.0)[:, None, None]
            D[np.ix_(np.arange(K), P.ccol[c], P.crow[r])] = blk
        ok = _verify_batch(H, structure, D, best)
        stage1 = [LowerBound(float(best[k]), D[k], best_real[k]) if ok[k] else None for k in range(K)]
    if not (parts.n_real and parts.n_complex):
        return [s if s is not None and s.bound >= upper[k] * (1 - rtol) else
                mixed_lower_bound(H[k], structure, upper=upper[k], d_upper=d_upper[k], rtol=rtol)
                for k, s in enumerate(stage1)]
    out = [s if s is not None else LowerBound(0.0, np.zeros((nw, nz), dtype=complex), np.zeros(P.n_real))
           for s in stage1]
    # stage 1 within rtol of the upper bound: done (the real-only roots cannot beat
    # the upper bound by more than round-off)
    need = np.array([k for k in range(K) if out[k].bound < upper[k] * (1 - rtol)], dtype=int)
    if not len(need):
        return out
    for k in need:
        for d in _real_only(Mrr[k]):
            nr = np.max(np.abs(d))
            if nr > 0 and 1.0 / nr > out[k].bound:
                D = P.assemble(d, None)
                if verify_perturbation(H[k], structure, D, 1.0 / nr):
                    out[k] = LowerBound(float(1.0 / nr), D, np.asarray(d, dtype=float).copy())
    best_k = np.array([out[k].bound for k in need])
    hi = upper[need]
    target = upper[need] * (1 - rtol)
    ev = _BatchEval((Mrr, Mrc, Mcr, Mcc), P, cstruct_d)
    seeds = [pr[need] for pr in proposals[1:]] + [best_real[need], best_real[np.maximum(need - 1, 0)],
                                                  best_real[np.minimum(need + 1, K - 1)],
                                                  np.array([o.real_values for o in (out[k] for k in need)])]
    if P.n_complex == 1 and P.n_real <= 3:
        seeds.append(_batch_grid_seed(ev, need, P.n_real, hi, np.maximum(best_k, 1e-3 * hi)))
    seeds += [np.broadcast_to(np.asarray(v), (len(need), P.n_real)) / hi[:, None]
              for v in itertools.product((-1.0, 1.0), repeat=P.n_real)]
    X, f, data, m = _batch_stage2(ev, need, np.stack(seeds, axis=1), best_k, hi, target, rng)
    res = _verified_finals(ev, H, structure, P, need, X, f, data, m, best_k)
    for i, k in enumerate(need):
        if res[i] is not None and res[i].bound > out[k].bound:
            out[k] = res[i]
    # second pass seeded with the neighbours' results (what the sequential search
    # had as its warm start), where a neighbour's δ does better than our own
    again = [k for k in need if out[k].bound < upper[k] * (1 - rtol)]
    if again:
        again = np.array(again, dtype=int)
        R = np.array([o.real_values for o in out])
        nb = np.stack([R[np.maximum(again - 1, 0)], R[np.minimum(again + 1, K - 1)], R[again]], axis=1)
        best2 = np.array([out[k].bound for k in again])
        X, f, data, m = _batch_stage2(ev, again, nb, best2, upper[again], upper[again] * (1 - rtol), rng)
        res = _verified_finals(ev, H, structure, P, again, X, f, data, m, best2)
        for i, k in enumerate(again):
            if res[i] is not None and res[i].bound > out[k].bound:
                out[k] = res[i]
    return out


def _batch_grid_seed(ev, idx, n_real, hi, lo, n_scale: int = 16, chunk: int = 40000):
    """:func:`_grid_seed` for the matrices ``idx`` of ``ev`` at once: the best δ per matrix."""
    n_side = {1: 41, 2: 21, 3: 9}[n_real]
    g = np.linspace(-1.0, 1.0, n_side)
    T = np.array(list(itertools.product(g, repeat=n_real)))
    T = T[np.max(np.abs(T), axis=1) == 1.0]
    S = np.geomspace(1.0 / hi, 1.0 / lo, n_scale, axis=-1)  # (K', n_scale)
    G = n_scale * len(T)
    per = max(1, chunk // G)
    out = np.zeros((len(idx), n_real))
    for c0 in range(0, len(idx), per):
        sl = slice(c0, c0 + per)
        D = (S[sl, :, None, None] * T[None, None]).reshape(-1, G, n_real)
        v, _ = ev(idx[sl], D)
        out[sl] = D[np.arange(D.shape[0]), np.argmax(v, axis=1)]
    return out
