"""Structured singular value: mixed real/complex upper and lower bounds.

Upper bound
    SLICOT ``AB13MD`` through :func:`slycot.ab13md` (Fan, Tits and Doyle,
    1991: D and G scalings).  AB13MD needs square blocks, so a non-square
    full block (the fictitious performance block) is padded with zero rows
    or columns, which leaves mu unchanged.  AB13MD can stop far above the
    optimum of its own D-G problem; :mod:`controller.design.mu_dg` solves that
    problem to its optimum (``mu_sweep(..., tighten_upper=True)`` applies it
    where the gap to the lower bound exceeds the aim).

Lower bound
    Every bound returned comes with the perturbation that attains it, and
    ``det(I - M Δ) = 0`` holds for it, so it is a true lower bound, not an
    estimate.

    * Complex blocks only: the power iteration of Packard, Fan and Doyle
      (1988).  For any vector b the rank-one blocks
      :math:`\\Delta_i = b_i a_i^H / \\|a_i\\|^2` with :math:`a = M b` give
      :math:`M \\Delta a = a`, hence
      :math:`\\mu \\ge \\min_i \\|a_i\\| / \\|b_i\\|`; the iteration aligns b.
    * Real blocks only: :math:`\\mu = \\max_{\\Delta} \\rho_R(M \\Delta)`
      over the unit box (Young and Doyle); a grid over the box including
      the vertices.
    * Mixed: for a real direction s (grid of the box) and a level β, the
      real loops are closed with :math:`\\delta = s/\\beta` and the complex
      lower bound of the remaining matrix is compared with β; the largest
      level that passes is kept (scan and bisection).

Conventions: N maps w (inputs) to z (outputs); a block Δ_i maps its
``n_z`` outputs back to its ``n_w`` inputs.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

__all__ = [
    "CLIP_TOL",
    "Block",
    "BlockStructure",
    "MuPoint",
    "MuSweep",
    "mu_upper",
    "mu_lower",
    "mu_sweep",
    "frequency_response",
    "response_function",
]


#: Relative excess of a verified lower bound over AB13MD's upper bound that is
#: put down to round-off and clipped (lower := upper).
CLIP_TOL = 1e-6


@dataclass(frozen=True)
class Block:
    """One uncertainty block.

    Parameters
    ----------
    n_w : int
        Number of N inputs (columns) it drives.
    n_z : int
        Number of N outputs (rows) it reads.
    real : bool
        Real scalar (only 1x1) or complex full block.
    """

    n_w: int = 1
    n_z: int = 1
    real: bool = False

    def __post_init__(self):
        if self.n_w < 1 or self.n_z < 1:
            raise ValueError("block sizes must be positive")
        if self.real and (self.n_w, self.n_z) != (1, 1):
            raise ValueError("real blocks must be 1x1 scalars")

    @property
    def size(self) -> int:
        """Side of the square padded block."""
        return max(self.n_w, self.n_z)


@dataclass(frozen=True)
class BlockStructure:
    """Block-diagonal structure Δ = diag(Δ_1, ..., Δ_m)."""

    blocks: tuple

    @property
    def n_w(self) -> int:
        """Columns of M (inputs)."""
        return sum(b.n_w for b in self.blocks)

    @property
    def n_z(self) -> int:
        """Rows of M (outputs)."""
        return sum(b.n_z for b in self.blocks)

    @property
    def has_real(self) -> bool:
        return any(b.real for b in self.blocks)

    @property
    def has_complex(self) -> bool:
        return any(not b.real for b in self.blocks)

    def row_slices(self):
        """Slices of M's rows (z) per block."""
        out, i = [], 0
        for b in self.blocks:
            out.append(slice(i, i + b.n_z))
            i += b.n_z
        return out

    def col_slices(self):
        """Slices of M's columns (w) per block."""
        out, i = [], 0
        for b in self.blocks:
            out.append(slice(i, i + b.n_w))
            i += b.n_w
        return out

    def pad(self, M):
        """Square matrix for AB13MD: each block padded to ``size`` with zeros."""
        M = np.asarray(M, dtype=complex)
        n = sum(b.size for b in self.blocks)
        Z = np.zeros((n, n), dtype=complex)
        rs, cs = self.row_slices(), self.col_slices()
        ro = co = 0
        prow = []
        for b in self.blocks:
            prow.append((ro, co))
            ro += b.size
            co += b.size
        for i, bi in enumerate(self.blocks):
            for j, bj in enumerate(self.blocks):
                r0, c0 = prow[i][0], prow[j][1]
                Z[r0:r0 + bi.n_z, c0:c0 + bj.n_w] = M[rs[i], cs[j]]
        return Z


@dataclass(frozen=True)
class MuPoint:
    """Bounds of mu for one matrix.

    Attributes
    ----------
    upper : float
        Upper bound (AB13MD).
    lower : float
        Lower bound with its perturbation.
    d : ndarray
        D scaling per block (last block normalised to 1) from AB13MD.
    delta : ndarray
        A perturbation of norm 1/lower with det(I - M Δ) = 0 (zeros if lower is 0).
    """

    upper: float
    lower: float
    d: np.ndarray
    delta: np.ndarray


def mu_upper(M, structure: BlockStructure, x=None):
    """Upper bound of mu (SLICOT AB13MD, mixed real/complex).

    Parameters
    ----------
    M : (n_z, n_w) array_like
        Complex matrix.
    structure : BlockStructure
    x : ndarray, optional
        Warm start from a previous call (same structure).

    Returns
    -------
    bound : float
    d : ndarray
        D scale per block, normalised so that the last block's is 1.
    x : ndarray
        Warm start for the next call.
    """
    from slycot import ab13md

    Z = structure.pad(M)
    nblock = np.array([b.size for b in structure.blocks], dtype=int)
    itype = np.array([1 if b.real else 2 for b in structure.blocks], dtype=int)
    if Z.shape == (1, 1) and itype[0] == 1:
        # AB13MD returns 0 for a real scalar; mu is |Z| if Z is real, else 0.
        z = Z[0, 0]
        val = abs(z.real) if abs(z.imag) <= 1e-12 * max(abs(z), 1e-300) else 0.0
        return float(val), np.ones(1), x
    if x is None:
        bound, d, g, xout = ab13md(Z, nblock, itype)
    else:
        bound, d, g, xout = ab13md(Z, nblock, itype, x)
    starts = np.cumsum(np.r_[0, nblock[:-1]])
    dblk = np.abs(np.asarray(d)[starts])
    if dblk[-1] > 0:
        dblk = dblk / dblk[-1]
    return float(bound), dblk, xout


def mu_lower(M, structure: BlockStructure, upper: float | None = None, d_upper=None, warm_real=None):
    """Verified lower bound of mu with the perturbation that attains it.

    See :mod:`controller.design.mu_lower_bound` (mixed power iteration,
    closing the real loops, exact real roots).

    Parameters
    ----------
    M : (n_z, n_w) array_like
    structure : BlockStructure
    upper : float, optional
        Known upper bound (the search stops when it gets within 1e-6 of it).
    d_upper : array_like, optional
        D scaling of the upper bound per block (starts the power iteration).
    warm_real : array_like, optional
        Real-block values of a nearby solution (the previous frequency).

    Returns
    -------
    bound : float
    delta : (n_w, n_z) ndarray
        Perturbation with ||Δ_i|| <= 1/bound and det(I - M Δ) = 0 (zeros if bound is 0).
    """
    from .mu_lower_bound import mixed_lower_bound

    lb = mixed_lower_bound(M, structure, upper=upper, d_upper=d_upper, warm_real=warm_real)
    return lb.bound, lb.delta


def frequency_response(sys, omega):
    """Complex frequency response of an LTI system, shape (n_omega, ny, nu)."""
    import control

    sys = control.ss(sys)
    A, B, C, D = (np.asarray(x, dtype=float) for x in (sys.A, sys.B, sys.C, sys.D))
    n = A.shape[0]
    out = np.empty((len(omega), C.shape[0], B.shape[1]), dtype=complex)
    I = np.eye(n)
    for k, w in enumerate(omega):
        if n:
            out[k] = C @ np.linalg.solve(1j * w * I - A, B) + D
        else:
            out[k] = D
    return out


def response_function(sys, rows=None, cols=None):
    """ω (rad/s) -> N(jω) restricted to ``rows`` x ``cols``, for refining a peak between grid points."""
    import control

    sys = control.ss(sys)
    A, B, C, D = (np.asarray(x, dtype=float) for x in (sys.A, sys.B, sys.C, sys.D))
    if rows is not None:
        C, D = C[rows], D[rows]
    if cols is not None:
        B, D = B[:, cols], D[:, cols]
    I = np.eye(A.shape[0])

    def at(w):
        if not A.shape[0]:
            return D.astype(complex)
        return C @ np.linalg.solve(1j * w * I - A, B) + D

    return at


@dataclass(frozen=True)
class MuSweep:
    """Mu bounds over a frequency grid.

    Attributes
    ----------
    omega : ndarray
        Frequencies (rad/s).
    upper, lower : ndarray
        Bounds per frequency (lower <= upper).
    d : ndarray
        D scales per frequency and block, shape (n_omega, n_blocks).
    peak_upper, peak_lower : float
        Peak of the upper bound, refined between grid points when the
        response is known (:func:`mu_sweep`), and the largest lower bound.
    omega_peak : float
        Frequency of the upper-bound peak.
    delta_peak : ndarray
        Worst-case perturbation found at the peak (from the lower bound;
        its norm is 1/lower there).
    n_clipped : int
        Frequencies where the verified lower bound exceeded the upper bound
        by at most ``CLIP_TOL`` (relative; round-off) and was set to it.
    n_upper_raised : int
        Frequencies where it exceeded the upper bound by more, so that the
        upper bound (AB13MD) was not valid there and was raised to it.
    n_upper_tightened : int
        Frequencies where the optimal D-G bound (:mod:`controller.design.mu_dg`,
        ``tighten_upper=True``) replaced AB13MD's.
    """

    omega: np.ndarray
    upper: np.ndarray
    lower: np.ndarray
    d: np.ndarray
    peak_upper: float
    peak_lower: float
    omega_peak: float
    omega_peak_lower: float
    delta_peak: np.ndarray
    n_clipped: int = 0
    n_upper_raised: int = 0
    n_upper_tightened: int = 0

    @property
    def gap(self) -> float:
        """Relative gap of the peaks, (upper - lower)/upper."""
        return float((self.peak_upper - self.peak_lower) / self.peak_upper) if self.peak_upper > 0 else 0.0

    def as_dict(self) -> dict:
        """JSON-ready summary."""
        return {
            "peak_upper": self.peak_upper,
            "peak_lower": self.peak_lower,
            "omega_peak": self.omega_peak,
            "omega_peak_lower": self.omega_peak_lower,
            "gap": self.gap,
        }


def _refine_peaks(response, structure, omega, up, n_peaks: int = 3, xtol: float = 1e-6,
                  within: float = 0.9):
    """Largest upper bound near the grid's local maxima (bounded Brent search on log10 ω).

    Each of the ``n_peaks`` highest interior local maxima of ``up`` that
    reach ``within`` times the grid's maximum is bracketed by its neighbours
    (a lower one cannot overtake it between two grid points of a smooth
    curve unless the grid is far too coarse); a maximum at a grid end stays
    there.  ``xtol`` is in log10 ω: 2.3e-6 relative in ω, far below what
    moves a smooth peak's value by 1e-9.
    Returns ``(omega, upper)`` of the best point found (the grid's if none is higher).
    """
    from scipy.optimize import minimize_scalar

    k_best = int(np.argmax(up))
    best_w, best_u = float(omega[k_best]), float(up[k_best])
    interior = [k for k in range(1, len(omega) - 1)
                if up[k] >= up[k - 1] and up[k] >= up[k + 1] and up[k] >= within * best_u]
    interior.sort(key=lambda k: -up[k])
    lw = np.log10(omega)
    for k in interior[:n_peaks]:
        res = minimize_scalar(lambda x: -mu_upper(response(10.0 ** x), structure)[0],
                              bounds=(lw[k - 1], lw[k + 1]), method="bounded", options={"xatol": xtol})
        if -res.fun > best_u:
            best_w, best_u = float(10.0 ** res.x), float(-res.fun)
    return best_w, best_u


def mu_sweep(N, structure: BlockStructure, omega, lower: bool = True, response=None,
             tighten_upper: bool = False, gap_aim: float = 0.02,
             progress: Callable[[int, int], None] | None = None) -> MuSweep:
    """Upper and lower bounds of mu of N(jω) on a frequency grid, the peak refined between grid points.

    Parameters
    ----------
    N : control.LTI or ndarray
        System (n_z x n_w) or precomputed response of shape (n_omega, n_z, n_w).
    structure : BlockStructure
    omega : array_like
        Frequencies (rad/s), increasing.
    lower : bool
        Also compute the lower bound (slower for mixed structures).
    response : callable, optional
        ω -> N(jω) (see :func:`response_function`); built from N if N is a
        system.  Without it (N an array) the peak is the grid's.
    tighten_upper : bool
        Where the relative gap (upper - lower)/upper after AB13MD exceeds
        ``gap_aim``, solve the D-G scaling problem to its optimum
        (:func:`controller.design.mu_dg.dg_upper_bounds`, verified by its
        LMI) and keep the smaller bound; where a gap above ``gap_aim`` is
        left with real blocks, branch and bound over the real parameters
        (:func:`controller.design.mu_bnb.bnb_upper_bound`).  Needs ``lower``.  About 0.05-0.25 s
        per such frequency (benchmarks/bench_design.py), so off by default.
    gap_aim : float
        Relative gap above which ``tighten_upper`` works on a frequency.
    progress : callable, optional
        ``progress(done, len(omega))``: the number of grid frequencies whose
        bounds are final, after each one is (without ``lower``: each upper
        bound; with it: all but those left to tighten once the batched lower
        bounds are in, then each one whose D-G bound is solved). The last call is
        ``(len(omega), len(omega))``; the refinement of the peak between grid
        points comes after it.

    Returns
    -------
    MuSweep
        ``peak_upper``/``omega_peak`` are the refined peak (a bounded search on
        log ω around the highest local maxima of the grid), ``peak_lower`` the
        larger of the grid's lower bounds and the lower bound at that peak.
    """
    omega = np.asarray(omega, dtype=float)
    if response is None and not isinstance(N, np.ndarray):
        response = response_function(N)
    H = N if isinstance(N, np.ndarray) else frequency_response(N, omega)
    nb = len(structure.blocks)
    up = np.zeros(len(omega))
    lo = np.zeros(len(omega))
    dd = np.ones((len(omega), nb))
    deltas = []
    clipped = raised = 0
    n = len(omega)
    tell = progress if progress is not None else (lambda done, total: None)
    for k in range(n):
        # no warm start: AB13MD is fast on these sizes and a stale x can stall it
        up[k], dd[k], _ = mu_upper(H[k], structure)
        if not lower:
            tell(k + 1, n)
    if lower:
        from .mu_lower_bound import sweep_lower_bounds

        for k, lb in enumerate(sweep_lower_bounds(H, structure, up, dd)):
            lo[k], delta = lb.bound, lb.delta
            if lo[k] > up[k]:
                # the lower bound is verified by its perturbation; above the upper
                # bound by round-off it is clipped, beyond that AB13MD's bound is
                # not valid here and is raised to the verified value
                if lo[k] <= up[k] * (1 + CLIP_TOL):
                    lo[k] = up[k]
                    clipped += 1
                else:
                    up[k] = lo[k]
                    raised += 1
            deltas.append(delta)
    tightened = 0
    if lower and tighten_upper:
        tightened = _tighten(H, structure, up, lo, gap_aim, deltas, tell)
    elif lower:
        tell(n, n)
    kp = int(np.argmax(up))
    kl = int(np.argmax(lo)) if lower else kp
    delta_peak = deltas[kp] if lower else np.zeros((structure.n_w, structure.n_z))
    peak_u, w_peak = float(up[kp]), float(omega[kp])
    peak_l, w_peak_l = (float(lo[kl]) if lower else float("nan")), float(omega[kl])
    if response is not None and len(omega) >= 3:
        w_peak, peak_u = _refine_peaks(response, structure, omega, up)
        if lower and tighten_upper and w_peak != float(omega[kp]):
            # the refined peak is AB13MD's; where that is loose the tightened grid may top it
            from .mu_dg import dg_upper_bound

            Mp = response(w_peak)
            lb_p = mu_lower(Mp, structure, upper=peak_u)[0]
            if peak_u - lb_p > gap_aim * peak_u:
                tight = dg_upper_bound(Mp, structure, target=lb_p * 1.005).bound
                if tight - lb_p > gap_aim * tight and structure.has_real:
                    from .mu_bnb import bnb_upper_bound

                    tight = min(tight, bnb_upper_bound(Mp, structure, lb_p, tight, rtol=0.5 * gap_aim).bound)
                peak_u = max(min(peak_u, tight), float(up[kp]), lb_p)
                if peak_u == float(up[kp]):
                    w_peak = float(omega[kp])
        if lower and w_peak != float(omega[kp]):
            from .mu_lower_bound import mixed_lower_bound

            Mp = response(w_peak)
            u_p, d_p, _ = mu_upper(Mp, structure)
            lb = mixed_lower_bound(Mp, structure, upper=u_p, d_upper=d_p,
                                   warm_real=None)
            delta_peak = lb.delta
            if lb.bound > peak_u * (1 + CLIP_TOL):
                peak_u = lb.bound  # AB13MD not valid there (as in the grid loop)
            if lb.bound > peak_l:
                peak_l, w_peak_l = min(lb.bound, peak_u), w_peak
    return MuSweep(omega=omega, upper=up, lower=lo, d=dd, peak_upper=peak_u, peak_lower=peak_l,
                   omega_peak=w_peak, omega_peak_lower=w_peak_l,
                   delta_peak=delta_peak, n_clipped=clipped, n_upper_raised=raised,
                   n_upper_tightened=tightened)


def _tighten(H, structure, up, lo, gap_aim, deltas, tell=lambda done, total: None):
    """Replace AB13MD's bound by the optimal D-G one where the gap exceeds ``gap_aim`` (in place).

    Returns the number of frequencies whose upper bound changed.  The new
    bound is verified by its LMI; it is kept only where smaller, and never
    below the verified lower bound (where it would be, by round-off, it is
    set to it).  Where the gap still exceeds the aim, the lower bound is
    searched again in full (the sweep's lighter search away from the peak
    is what falls short there on the shipped presets) and kept if higher,
    with its perturbation.  Where the gap then still exceeds the aim and
    the structure has real blocks, the upper bound is tightened by branch
    and bound over the real parameters (:mod:`controller.design.mu_bnb`),
    aiming at half the gap aim; a level is kept only where it was proved.
    """
    from .mu_bnb import bnb_upper_bound
    from .mu_dg import dg_upper_bounds
    from .mu_lower_bound import mixed_lower_bound

    sel = np.nonzero(up - lo > gap_aim * up)[0]
    total = len(up)
    # the frequencies without a gap are final now, each of the others once its
    # D-G bound is (the D-G problems are the slow part, 0.05-0.25 s each); the
    # full lower-bound searches after them are few and counted at the end
    done0 = total - len(sel)
    tell(done0, total)
    if not len(sel):
        return 0
    # the affine solve only where the scaled search leaves more than the aim:
    # up > lo / (1 - gap_aim) with the target lo * 1.005
    dg = dg_upper_bounds(H[sel], structure, targets=lo[sel] * 1.005,
                         progress=lambda j, _m: tell(min(done0 + j, total - 1), total),
                         affine_above=1.0 / (1.005 * (1.0 - gap_aim)))
    changed = set()
    for k, r in zip(sel, dg):
        if r.bound < up[k]:
            up[k] = max(r.bound, lo[k])
            changed.add(k)
    n = len(changed)
    for k in sel:
        if up[k] - lo[k] > gap_aim * up[k]:
            lb = mixed_lower_bound(H[k], structure, upper=up[k])
            if lb.bound > lo[k]:
                if lb.bound > up[k] * (1 + CLIP_TOL):
                    up[k] = lb.bound  # both verified: cannot happen beyond round-off, but never report upper < lower
                lo[k] = min(lb.bound, up[k])
                deltas[k] = lb.delta
        if up[k] - lo[k] > gap_aim * up[k] and structure.has_real:
            # what is left is the D-G bound's own conservatism with real
            # blocks: branch and bound over the real parameters
            bb = bnb_upper_bound(H[k], structure, lo[k], up[k], rtol=0.5 * gap_aim)
            if bb.proved and bb.bound < up[k]:
                up[k] = max(bb.bound, lo[k])
                n += k not in changed
    tell(total, total)
    return n
