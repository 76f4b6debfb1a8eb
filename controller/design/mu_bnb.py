"""Branch and bound over the real parameters: an upper bound of mixed μ that closes the D-G gap.

The D-G upper bound (AB13MD, :mod:`controller.design.mu_dg`) is exact for
complex structures of up to three blocks, but with real scalars in the
structure it can lie far above μ: on random matrices with two real
scalars and one complex scalar (the drive's RS structure) it leaves gaps
up to 43 % where a dense search over the real parameters lands on the
verified lower bound. The remedy the literature gives (Newlin and Young,
"Mixed μ problems and branch and bound techniques", 1997) is to cut the
box of the real parameters into pieces, on each of which the D-G bound is
much tighter, and this module does that.

A test level α is proved, μ(M) < α, when no perturbation Δ in the unit
structured ball makes ``det(I - (M/α) Δ)`` zero. On a sub-box of the real
parameters with centre c and half-widths r (the complex blocks keep their
whole unit ball), write Δ = Δ_c + R Δ' with Δ' in the unit ball; then

.. math::

    I - \\tfrac{1}{α} M Δ = A \\,\\bigl(I - A^{-1} \\tfrac{1}{α} M R\\, Δ'\\bigr),
    \\qquad A = I - \\tfrac{1}{α} M Δ_c ,

so the sub-box holds no singular perturbation if A is nonsingular and
μ(A^{-1} M R / α) < 1. That is checked with AB13MD's D and G scalings on
the LMI of the D-G bound (:func:`controller.design.mu_dg.lmi_residual` at
β = 1 - :data:`BOX_MARGIN`), so a box is cleared only by a certificate
checked here, whatever AB13MD reports. A box that is not cleared is cut in
two across its widest real parameter. A level is proved when every box is
cleared; when the box budget runs out first the level is not proved (μ
may or may not be above it) and the bound stays where it was.

The levels tried start at ``lower / (1 - rtol)`` (the bound that meets the
gap aim at once) and move up geometrically towards the D-G bound while a
level cannot be proved, then back down by bisection between the last level
that failed and the last one proved. Every bound returned is therefore
either the D-G bound given or a proved level: valid whatever the lower
bound was.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .mu import BlockStructure
from .mu_dg import ab13md_scalings, lmi_residual

__all__ = ["BnbBound", "bnb_upper_bound", "BOX_MARGIN"]

#: A box is cleared when the LMI holds at β = 1 - BOX_MARGIN on its recentred
#: matrix: room for the round-off of forming A^{-1} M R / α (relative 1e-6
#: is far above cond(A)·eps for the matrices met here) and of the eigenvalues.
BOX_MARGIN = 1e-6


@dataclass(frozen=True)
class BnbBound:
    """Result of :func:`bnb_upper_bound`.

    Attributes
    ----------
    bound : float
        Upper bound of μ: a level proved by branch and bound, or the upper
        bound given when no lower level was proved.
    levels : int
        Levels α tried.
    boxes : int
        Sub-boxes examined over all levels (one AB13MD call and one LMI check each).
    proved : bool
        Whether *bound* is a level proved here (False: the bound given is returned).
    """

    bound: float
    levels: int
    boxes: int
    proved: bool


class _Boxes:
    """The recentred matrices of one M and structure, and the box test for a level."""

    def __init__(self, M, structure: BlockStructure):
        self.M = np.asarray(M, dtype=complex)
        self.structure = structure
        rows, cols = structure.row_slices(), structure.col_slices()
        real = [i for i, b in enumerate(structure.blocks) if b.real]
        # a real scalar block is 1x1: one row (z) and one column (w) of M
        self.real_row = np.array([rows[i].start for i in real], dtype=int)
        self.real_col = np.array([cols[i].start for i in real], dtype=int)
        self.n_real = len(real)
        self.boxes = 0

    def cleared(self, alpha: float, centre, half) -> bool | None:
        """True if the box (centre, half-widths) holds no singular Δ at level α; None if A is singular."""
        st = self.structure
        self.boxes += 1
        Dc = np.zeros((st.n_w, st.n_z), dtype=complex)
        Dc[self.real_col, self.real_row] = centre
        Ms = self.M / alpha
        A = np.eye(st.n_z) - Ms @ Dc
        R = np.ones(st.n_w)
        R[self.real_col] = half
        try:
            Mb = np.linalg.solve(A, Ms * R[None, :])
        except np.linalg.LinAlgError:
            return None  # Δ_c itself is singular: μ(M) >= α
        if not np.all(np.isfinite(Mb)):
            return None
        _, d, g = ab13md_scalings(st.pad(Mb), st)
        if not (np.all(np.isfinite(d)) and np.all(d > 0) and np.all(np.isfinite(g))):
            return False
        return lmi_residual(Mb, st, 1.0 - BOX_MARGIN, d, g) < 0.0

    def level_proved(self, alpha: float, max_boxes: int) -> bool:
        """Whether μ(M) < α is proved within *max_boxes* boxes (depth first)."""
        n = self.n_real
        stack = [(-np.ones(n), np.ones(n))]
        used = 0
        while stack:
            lo, hi = stack.pop()
            used += 1
            if used > max_boxes:
                return False
            centre, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
            ok = self.cleared(alpha, centre, half)
            if ok is None:
                return False
            if ok:
                continue
            j = int(np.argmax(half))
            left_hi, right_lo = hi.copy(), lo.copy()
            left_hi[j] = right_lo[j] = centre[j]
            stack.append((right_lo, hi))
            stack.append((lo, left_hi))
        return True


def bnb_upper_bound(M, structure: BlockStructure, lower: float, upper: float, rtol: float = 0.01,
                    max_boxes: int = 400, max_levels: int = 8) -> BnbBound:
    """Tighten a mixed-μ upper bound by branch and bound over the real parameters.

    Parameters
    ----------
    M : (n_z, n_w) array_like
        Complex matrix.
    structure : BlockStructure
        With at least one real block (without one, *upper* is returned as it is).
    lower : float
        A verified lower bound of μ(M); the first level tried is ``lower / (1 - rtol)``.
    upper : float
        A valid upper bound (AB13MD's or the optimal D-G one); returned when
        nothing lower is proved.
    rtol : float
        Relative gap (upper - lower)/upper at which the search stops.
    max_boxes : int
        Box budget of one level; a level not proved within it counts as failed.
    max_levels : int
        Levels tried at most.

    Returns
    -------
    BnbBound
    """
    boxes = _Boxes(M, structure)
    if boxes.n_real == 0 or not (lower > 0.0) or upper <= lower:
        return BnbBound(float(upper), 0, 0, False)
    hi, failed = float(upper), float(lower)
    alpha = lower / (1.0 - rtol)
    levels = 0
    proved = False
    while levels < max_levels and alpha < hi:
        levels += 1
        if boxes.level_proved(alpha, max_boxes):
            hi, proved = alpha, True
            if (hi - lower) <= rtol * hi * (1.0 + 1e-9):
                break
        else:
            failed = alpha
        # up while nothing is proved, then bisect between the failed and the proved level
        alpha = np.sqrt(failed * hi)
        if hi - failed <= 0.25 * rtol * hi:
            break
    return BnbBound(hi, levels, boxes.boxes, proved)
