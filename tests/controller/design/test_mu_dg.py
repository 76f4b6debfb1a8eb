"""The optimal D-G upper bound of mixed μ against references computed another way.

* complex structures with at most three blocks: the D-scaling bound is μ
  (Doyle 1982), so the bound must meet the verified lower bound (power
  iteration, a perturbation with det(I - MΔ) = 0);
* rank-one M = a b^H: μ is the gauge formula of Young / Chen, Fan and Nett
  (dense evaluation), and the D-G bound is exact for rank one;
* two real scalars: exact μ by a sign-change scan of Im δ2(δ1) and brentq;
  the D-G bound is not exact there, it must only stay above;
* the drive's RS structure (δk, δa real, one complex scalar): μ is the
  largest min(1/‖δ‖∞, |F(δ)|) over real δ (F the complex channel with the
  real loops closed), a dense grid gives a lower bound the upper bound must
  never go below.
"""

import numpy as np
import pytest
from scipy.optimize import brentq, minimize_scalar

from controller.design.mu import Block, BlockStructure, mu_lower, mu_upper
from controller.design.mu_dg import LMI_TOL, dg_upper_bound, lmi_residual


def _complex(rng, n, m):
    return rng.standard_normal((n, m)) + 1j * rng.standard_normal((n, m))


def _check_valid(M, st, r):
    assert r.residual <= LMI_TOL
    # independent of the stored residual: recompute, and and never worse than AB13MD
    assert lmi_residual(M, st, r.bound, r.d, r.g) <= LMI_TOL
    assert np.all(r.d > 0)
    # AB13MD's own scalings miss its LMI by up to ~3e-9 (relative) at times; a verified bound may sit that far above
    assert r.bound <= mu_upper(M, st)[0] * (1 + 1e-8)


@pytest.mark.parametrize("blocks", [
    (Block(1, 1), Block(1, 1), Block(1, 1)),
    (Block(1, 1), Block(2, 2)),
    (Block(2, 2), Block(1, 1), Block(1, 1)),
])
def test_complex_three_blocks_is_exact(blocks):
    st = BlockStructure(blocks)
    rng = np.random.default_rng(7 + len(blocks))
    for _ in range(4):
        M = _complex(rng, st.n_z, st.n_w)
        r = dg_upper_bound(M, st)
        _check_valid(M, st, r)
        lo, _ = mu_lower(M, st, upper=r.bound)
        assert lo <= r.bound * (1 + 1e-9)
        assert r.bound == pytest.approx(lo, rel=1e-3)


def _rank_one_mu(a, b, st):
    rows, cols = st.row_slices(), st.col_slices()
    z = [a[r][0] * np.conj(b[c][0]) for r, c, bl in zip(rows, cols, st.blocks) if bl.real]
    R = sum(np.linalg.norm(a[r]) * np.linalg.norm(b[c]) for r, c, bl in zip(rows, cols, st.blocks) if not bl.real)

    def f(x):
        return sum(abs(zi.real + x * zi.imag) for zi in z) + np.sqrt(1 + x * x) * R

    xs = np.linspace(-50, 50, 20001)
    k = int(np.argmin([f(x) for x in xs]))
    res = minimize_scalar(f, bounds=(xs[max(k - 1, 0)], xs[min(k + 1, len(xs) - 1)]), method="bounded",
                          options={"xatol": 1e-12})
    brk = [-zi.real / zi.imag for zi in z if zi.imag != 0]
    return min([res.fun, f(xs[k])] + [f(x) for x in brk])


@pytest.mark.parametrize("blocks", [
    (Block(real=True), Block(real=True), Block(1, 1)),
    (Block(real=True), Block(real=True), Block(1, 1), Block(2, 2)),
])
def test_rank_one_mixed_meets_the_formula(blocks):
    st = BlockStructure(blocks)
    rng = np.random.default_rng(3)
    for _ in range(3):
        a = _complex(rng, st.n_z, 1)[:, 0]
        b = _complex(rng, st.n_w, 1)[:, 0]
        M = np.outer(a, b.conj())
        ref = _rank_one_mu(a, b, st)
        r = dg_upper_bound(M, st)
        _check_valid(M, st, r)
        assert r.bound >= ref * (1 - 1e-9)
        assert r.bound == pytest.approx(ref, rel=2e-3)


def _real_pair_mu(M):
    m11, m22, dt = M[0, 0], M[1, 1], np.linalg.det(M)

    def d2(x):
        return (1 - m11 * x) / (m22 - dt * x)

    xs = np.linspace(-100, 100, 200001)
    im = np.imag(d2(xs))
    best = np.inf
    for k in np.nonzero(np.sign(im[:-1]) != np.sign(im[1:]))[0]:
        x = brentq(lambda t: np.imag(d2(t)), xs[k], xs[k + 1], xtol=1e-14)
        y = d2(x)
        if abs(y.imag) < 1e-9 * max(1, abs(y)):
            best = min(best, max(abs(x), abs(y.real)))
    return 0.0 if not np.isfinite(best) else 1.0 / best


def test_two_real_scalars_stay_above_exact_mu():
    st = BlockStructure((Block(real=True), Block(real=True)))
    rng = np.random.default_rng(11)
    n_pos = 0
    for _ in range(12):
        M = _complex(rng, 2, 2)
        ref = _real_pair_mu(M)
        n_pos += ref > 0
        r = dg_upper_bound(M, st)
        _check_valid(M, st, r)
        assert r.bound >= ref * (1 - 1e-9)
    assert n_pos >= 3


def _rs_grid_mu(M, n=61, scales=60):
    """max over real δ1, δ2 (box scaled by s) of min(1/s, |F(δ)|): a lower bound of μ."""
    Mrr, Mrc, Mcr, Mcc = M[:2, :2], M[:2, 2], M[2, :2], M[2, 2]
    g = np.linspace(-1, 1, n)
    best = 0.0
    for s in np.geomspace(0.05, 200, scales):
        d1, d2 = np.meshgrid(g * s, g * s)
        X11, X12, X21, X22 = 1 - Mrr[0, 0] * d1, -Mrr[0, 1] * d2, -Mrr[1, 0] * d1, 1 - Mrr[1, 1] * d2
        det = X11 * X22 - X12 * X21
        with np.errstate(divide="ignore", invalid="ignore"):
            F = Mcc + Mcr[0] * d1 * (X22 * Mrc[0] - X12 * Mrc[1]) / det \
                + Mcr[1] * d2 * (-X21 * Mrc[0] + X11 * Mrc[1]) / det
        v = np.where(np.isfinite(F), np.minimum(1 / s, np.abs(F)), 0.0)
        best = max(best, float(np.max(v)))
    return best


def test_rs_structure_never_below_a_brute_force_lower_bound():
    st = BlockStructure((Block(real=True), Block(real=True), Block(1, 1)))
    rng = np.random.default_rng(5)
    for _ in range(8):
        M = _complex(rng, 3, 3)
        r = dg_upper_bound(M, st)
        _check_valid(M, st, r)
        assert r.bound >= _rs_grid_mu(M) * (1 - 1e-9)
        lo, _ = mu_lower(M, st, upper=r.bound)
        assert lo <= r.bound * (1 + 1e-9)


def test_drive_rs_matrix_where_ab13md_is_loose():
    """eq. 22 near 1.37 rad/s: AB13MD stops at about 3.5x the verified lower bound; the optimum meets it."""
    from controller.design.models import PAPER_K1_EQ22, generalized_plant, tf_from_coeffs
    from controller.design.mu import frequency_response

    gp = generalized_plant()
    i, o = gp.channels("RS")
    st = gp.structure("RS")
    M = frequency_response(gp.closed_loop(tf_from_coeffs(*PAPER_K1_EQ22)), [1.37])[0][o][:, i]
    ab = mu_upper(M, st)[0]
    lo, delta = mu_lower(M, st, upper=ab)
    assert ab > 2.0 * lo  # the looseness this module is for (test can fail if AB13MD improves)
    r = dg_upper_bound(M, st)
    _check_valid(M, st, r)
    assert lo <= r.bound * (1 + 1e-9)
    assert r.bound <= 1.02 * lo


def test_sweep_tightened_where_the_gap_exceeds_the_aim():
    """mu_sweep(tighten_upper=True) on eq. 22's RS channel, 1-4 rad/s: gaps within 2 %, bounds consistent."""
    from controller.design.models import PAPER_K1_EQ22, generalized_plant, tf_from_coeffs
    from controller.design.mu import frequency_response, mu_sweep

    gp = generalized_plant()
    i, o = gp.channels("RS")
    st = gp.structure("RS")
    w = np.geomspace(1.0, 4.0, 8)
    H = frequency_response(gp.closed_loop(tf_from_coeffs(*PAPER_K1_EQ22)), w)[:, o][:, :, i]
    old = mu_sweep(H, st, w)
    new = mu_sweep(H, st, w, tighten_upper=True)
    assert np.sum(old.upper - old.lower > 0.02 * old.upper) >= 4  # AB13MD loose here (can fail if it improves)
    assert new.n_upper_tightened >= 4
    assert np.all(new.upper <= old.upper * (1 + 1e-8))
    assert np.all(new.lower <= new.upper * (1 + 1e-6))
    assert np.all(new.upper - new.lower <= 0.02 * new.upper)
    for k in range(len(w)):
        # the upper bound never below an independently computed verified lower bound
        assert new.upper[k] >= mu_lower(H[k], st)[0] * (1 - 1e-9)


def test_drive_rs_near_dc_nearly_real_matrix():
    """eq. 22 at 1e-3 rad/s: M nearly real (|Im M11| ~ 3e-7 |M11|), the optimum at d_k = 0 with finite G.

    Reference: with the complex block left open (δc = 0), μ of the real pair
    (δk, δa) is exact by a sign-change scan (:func:`_real_pair_mu`) and is a
    lower bound of μ for the RS structure; the verified upper bound must
    stay above it and, once the affine (D, G) form is solved, within 1 % of
    it (the scaled search alone stopped at 0.19-0.20, 11 % above).
    """
    from controller.design.models import PAPER_K1_EQ22, generalized_plant, tf_from_coeffs
    from controller.design.mu import frequency_response

    gp = generalized_plant()
    i, o = gp.channels("RS")
    st = gp.structure("RS")
    M = frequency_response(gp.closed_loop(tf_from_coeffs(*PAPER_K1_EQ22)), [1e-3])[0][o][:, i]
    ref = _real_pair_mu(M[:2, :2])
    assert 0.17 < ref < 0.18
    lo, _ = mu_lower(M, st, upper=0.2)
    assert lo >= ref * (1 - 1e-6)  # the mixed lower bound finds at least the real pair's μ
    scaled = dg_upper_bound(M, st)  # no target: the scaled search only
    assert scaled.bound >= 1.05 * ref  # the looseness fixed here (can fail if that search improves)
    r = dg_upper_bound(M, st, target=1.005 * lo)
    _check_valid(M, st, r)
    assert r.bound >= lo * (1 - 1e-9)
    assert r.bound <= 1.01 * ref


# --------------------------------------------------------------- branch and bound

def test_branch_and_bound_two_real_scalars_meets_exact_mu():
    """Two real scalars: the D-G bound stays well above exact μ; branch and bound brings it within 1.5 %."""
    from controller.design.mu_bnb import bnb_upper_bound

    st = BlockStructure((Block(real=True), Block(real=True)))
    rng = np.random.default_rng(11)
    loose = 0
    for _ in range(12):
        M = _complex(rng, 2, 2)
        ref = _real_pair_mu(M)
        if ref == 0.0:
            continue
        up = mu_upper(M, st)[0]
        lo, _ = mu_lower(M, st, upper=up)
        loose += up > 1.05 * ref
        r = bnb_upper_bound(M, st, lo, up)
        assert r.bound >= ref * (1 - 1e-9)  # valid
        assert r.bound <= up * (1 + 1e-12)
        assert r.bound <= ref * 1.015 or up <= ref * 1.015
    assert loose >= 2  # the D-G gap the branch and bound is for (can fail if AB13MD improves)


def test_branch_and_bound_rs_structure_random():
    """δ1, δ2 real and one complex scalar: gaps up to 40 % of the D-G bound closed to the 1 % aim, never below brute force."""
    from controller.design.mu_bnb import bnb_upper_bound

    st = BlockStructure((Block(real=True), Block(real=True), Block(1, 1)))
    rng = np.random.default_rng(2024)
    before, after = [], []
    for _ in range(30):
        M = _complex(rng, 3, 3)
        up = mu_upper(M, st)[0]
        lo, _ = mu_lower(M, st, upper=up)
        lo = min(lo, up)
        before.append((up - lo) / up)
        if before[-1] <= 0.01:
            after.append(before[-1])
            continue
        ref = _rs_grid_mu(M)
        r = bnb_upper_bound(M, st, lo, up, rtol=0.01)
        assert r.bound >= ref * (1 - 1e-9)  # valid against an independent search
        assert lo <= r.bound <= up * (1 + 1e-12)
        after.append((r.bound - lo) / r.bound)
        # started from a lower bound far too low, the levels below μ must fail
        # to be proved: what is returned is still above the brute force
        low = bnb_upper_bound(M, st, 0.6 * lo, up, rtol=0.01)
        assert low.levels >= 2 and low.bound >= ref * (1 - 1e-9)
    assert max(before) > 0.10 and sum(g > 0.02 for g in before) >= 3  # the gaps this is for
    assert max(after) <= 0.02
    assert np.median(after) <= 0.005


def test_sweep_tightened_by_branch_and_bound_where_dg_is_not_enough():
    """mu_sweep(tighten_upper=True) on random RS-like matrices: every gap within the 2 % aim after branch and bound."""
    from controller.design.mu import mu_sweep

    st = BlockStructure((Block(real=True), Block(real=True), Block(1, 1)))
    rng = np.random.default_rng(2024)
    H = np.array([_complex(rng, 3, 3) for _ in range(30)])
    gap = []
    for M in H:
        up = mu_upper(M, st)[0]
        gap.append((up - min(mu_lower(M, st, upper=up)[0], up)) / up)
    pick = np.argsort(gap)[-5:]  # the five loosest: D-G leaves 6-40 % there
    Hs = H[pick]
    w = np.arange(1.0, len(pick) + 1.0)
    dg_only = [dg_upper_bound(M, st).bound for M in Hs]
    new = mu_sweep(Hs, st, w, tighten_upper=True)
    assert np.all(new.upper - new.lower <= 0.02 * new.upper)
    assert np.any(new.upper < np.array(dg_only) * 0.95)  # beyond what D-G alone gives
    for k, M in enumerate(Hs):
        assert new.upper[k] >= _rs_grid_mu(M) * (1 - 1e-9)
