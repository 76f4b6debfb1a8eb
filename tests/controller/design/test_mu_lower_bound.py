"""The mixed-μ lower bound against references computed another way.

* rank-one M = a b^H: det(I - a b^H Δ) = 1 - Σ_i b_i^H Δ_i a_i, and the
  reachable values of that sum form a zonotope (real blocks: segments
  δ_i b̄_i a_i) plus a disk (complex blocks: radius ρ‖a_i‖‖b_i‖); the gauge of
  that set at 1 gives (Young; Chen, Fan and Nett)
  μ = min_x Σ_real |Re z_i + x Im z_i| + sqrt(1 + x²) Σ_complex ‖a_i‖‖b_i‖,
  z_i = a_i b̄_i, minimised here by dense evaluation and a bounded search;
* purely real blocks: det(I - M diag(δ)) = 0 found by a sign-change scan of
  Im δ_2(δ_1) with brentq (the code solves a quadratic);
* two real scalars and one complex scalar (the drive's RS structure): μ is
  the largest min(1/‖δ‖∞, |F(δ)|) over real δ, F the complex channel with
  the real loops closed, searched on a dense grid.
"""

import numpy as np
import pytest
from scipy.optimize import brentq, minimize_scalar

from controller.design.mu import Block, BlockStructure, mu_sweep, mu_upper
from controller.design.mu_lower_bound import mixed_lower_bound, verify_perturbation


def _complex(rng, n, m):
    return rng.standard_normal((n, m)) + 1j * rng.standard_normal((n, m))


def _rank_one_mu(a, b, st):
    rows, cols = st.row_slices(), st.col_slices()
    z = [a[r][0] * np.conj(b[c][0]) for r, c, bl in zip(rows, cols, st.blocks) if bl.real]
    R = sum(np.linalg.norm(a[r]) * np.linalg.norm(b[c]) for r, c, bl in zip(rows, cols, st.blocks) if not bl.real)

    def f(x):
        return sum(abs(zi.real + x * zi.imag) for zi in z) + np.sqrt(1 + x * x) * R

    xs = np.linspace(-50, 50, 200001)
    k = int(np.argmin([f(x) for x in xs[::100]])) * 100
    res = minimize_scalar(f, bounds=(xs[max(k - 100, 0)], xs[min(k + 100, len(xs) - 1)]), method="bounded",
                          options={"xatol": 1e-12})
    # the minimum of a sum of |linear| terms may sit at a breakpoint
    brk = [-zi.real / zi.imag for zi in z if zi.imag != 0]
    return min([res.fun, f(xs[k])] + [f(x) for x in brk])


@pytest.mark.parametrize("blocks", [
    (Block(real=True), Block(real=True), Block(1, 1), Block(2, 2)),
    (Block(real=True), Block(1, 1), Block(2, 1)),
    (Block(real=True), Block(real=True), Block(real=True)),
    (Block(real=True), Block(real=True), Block(1, 1)),
])
def test_rank_one_matches_the_analytic_formula(blocks):
    st = BlockStructure(blocks)
    rng = np.random.default_rng(len(blocks) + 10 * sum(b.real for b in blocks))
    for _ in range(3):
        a = _complex(rng, st.n_z, 1)[:, 0]
        b = _complex(rng, st.n_w, 1)[:, 0]
        M = np.outer(a, b.conj())
        ref = _rank_one_mu(a, b, st)
        ub, d, _ = mu_upper(M, st)
        lb = mixed_lower_bound(M, st, upper=ub, d_upper=d)
        assert verify_perturbation(M, st, lb.delta, lb.bound)
        assert lb.bound <= ref * (1 + 1e-9)
        assert lb.bound == pytest.approx(ref, rel=2e-3)


def _real_pair_mu(M, span=60.0, n=60001):
    """Two real scalars: min max(|δ1|, |δ2|) over det(I - M diag(δ)) = 0 by a scan of Im δ2(δ1)."""
    m11, m22, dt = M[0, 0], M[1, 1], np.linalg.det(M)

    def d2(x):
        return (1 - m11 * x) / (m22 - dt * x)

    xs = np.linspace(-span, span, n)
    im = np.imag(d2(xs))
    best = np.inf
    for k in np.nonzero(np.sign(im[:-1]) != np.sign(im[1:]))[0]:
        x = brentq(lambda t: np.imag(d2(t)), xs[k], xs[k + 1], xtol=1e-14)
        y = d2(x)
        if abs(y.imag) < 1e-9 * max(1, abs(y)):  # not a pole of δ2
            best = min(best, max(abs(x), abs(y.real)))
    return 0.0 if not np.isfinite(best) else 1.0 / best


def test_purely_real_blocks_on_complex_matrices_are_not_zero():
    """The old search returned 0 here: the real-eigenvalue set is thin."""
    st = BlockStructure((Block(real=True), Block(real=True)))
    rng = np.random.default_rng(3)
    positive = 0
    for _ in range(6):
        M = _complex(rng, 2, 2)
        ref = _real_pair_mu(M)
        ub, d, _ = mu_upper(M, st)
        lb = mixed_lower_bound(M, st, upper=ub, d_upper=d)
        if ref == 0:  # no real root at all: μ = 0 (one of the six)
            assert lb.bound == 0
            continue
        positive += 1
        assert verify_perturbation(M, st, lb.delta, lb.bound)
        assert lb.bound == pytest.approx(ref, rel=1e-6)
        assert lb.bound <= ub * (1 + 1e-6)
    assert positive >= 5


def test_three_real_blocks_positive_and_verified():
    st = BlockStructure((Block(real=True),) * 3)
    rng = np.random.default_rng(4)
    for _ in range(3):
        M = _complex(rng, 3, 3)
        ub, d, _ = mu_upper(M, st)
        lb = mixed_lower_bound(M, st, upper=ub, d_upper=d)
        assert lb.bound > 0.2 * ub
        assert verify_perturbation(M, st, lb.delta, lb.bound)
        # fixing δ3 = 0 leaves two real blocks: the three-block μ is at least that
        assert lb.bound >= _real_pair_mu(M[:2, :2]) * (1 - 1e-6)


def _rs_brute(M, n=121):
    """max over real δ of min(1/‖δ‖∞, |F(δ)|) for diag(δ1, δ2 real; Δ complex scalar), on a grid."""
    Mrr, Mrc, Mcr, Mcc = M[:2, :2], M[:2, 2], M[2, :2], M[2, 2]
    g = np.linspace(-1, 1, n)
    best = 0.0
    for s in np.geomspace(0.1, 100, 120):
        d1, d2 = np.meshgrid(g * s, g * s)
        X11, X12, X21, X22 = 1 - Mrr[0, 0] * d1, -Mrr[0, 1] * d2, -Mrr[1, 0] * d1, 1 - Mrr[1, 1] * d2
        det = X11 * X22 - X12 * X21
        y1 = (X22 * Mrc[0] - X12 * Mrc[1]) / det
        y2 = (-X21 * Mrc[0] + X11 * Mrc[1]) / det
        F = Mcc + Mcr[0] * d1 * y1 + Mcr[1] * d2 * y2
        best = max(best, float(np.max(np.minimum(1 / s, np.abs(F)))))
    return best


def test_drive_rs_structure_against_grid_search():
    """eq. 23's RS matrix where AB13MD's bound is loose: the lower bound is at or above a dense search."""
    from controller.design.models import PAPER_K2_EQ23, generalized_plant, tf_from_coeffs
    from controller.design.mu import frequency_response

    gp = generalized_plant()
    w = np.array([1.8, 30.0])
    H = frequency_response(gp.closed_loop(tf_from_coeffs(*PAPER_K2_EQ23)), w)
    i, o = gp.channels("RS")
    st = gp.structure("RS")
    for k in range(len(w)):
        M = H[k][np.ix_(o, i)]
        ub, d, _ = mu_upper(M, st)
        lb = mixed_lower_bound(M, st, upper=ub, d_upper=d)
        ref = _rs_brute(M)
        assert verify_perturbation(M, st, lb.delta, lb.bound)
        assert lb.bound >= ref * (1 - 2e-3)
        assert lb.bound <= ub * (1 + 1e-6)


def test_random_mixed_gap_small():
    st = BlockStructure((Block(real=True), Block(real=True), Block(1, 1), Block(2, 2)))
    rng = np.random.default_rng(21)
    gaps = []
    for _ in range(3):
        M = _complex(rng, st.n_z, st.n_w)
        ub, d, _ = mu_upper(M, st)
        lb = mixed_lower_bound(M, st, upper=ub, d_upper=d)
        assert verify_perturbation(M, st, lb.delta, lb.bound)
        gaps.append((ub - lb.bound) / ub)
    assert max(gaps) >= -1e-6
    assert np.median(gaps) <= 0.02
    assert max(gaps) <= 0.10


def test_sweep_bounds_ordered_and_every_delta_verified():
    import control

    rng = np.random.default_rng(8)
    A = rng.standard_normal((4, 4))
    A -= (np.max(np.linalg.eigvals(A).real) + 0.3) * np.eye(4)
    sys = control.ss(A, rng.standard_normal((4, 4)), rng.standard_normal((4, 4)), rng.standard_normal((4, 4)))
    st = BlockStructure((Block(real=True), Block(1, 1), Block(1, 1), Block(1, 1)))
    w = np.geomspace(1e-1, 1e1, 6)
    sw = mu_sweep(sys, st, w)
    assert np.all(sw.lower <= sw.upper)
    assert np.all(sw.lower > 0)
    assert sw.n_upper_raised == 0
    from controller.design.mu import frequency_response

    H = frequency_response(sys, w)
    kp = int(np.argmax(sw.upper))
    assert verify_perturbation(H[kp], st, sw.delta_peak, sw.lower[kp] * (1 - 1e-12))


def test_refined_peak_does_not_depend_on_the_grid():
    """eq. 23's RP peak (an interior maximum near 9 rad/s): 50 and 400 grid points agree to 1e-4."""
    from controller.design.models import PAPER_K2_EQ23, generalized_plant, tf_from_coeffs
    from controller.design.mu import frequency_response, response_function

    gp = generalized_plant()
    N = gp.closed_loop(tf_from_coeffs(*PAPER_K2_EQ23))
    i, o = gp.channels("RP")
    st = gp.structure("RP")
    peaks = []
    for n in (50, 400):
        w = np.geomspace(2.0, 50.0, n)
        H = frequency_response(N, w)[:, o][:, :, i]
        sw = mu_sweep(H, st, w, lower=False, response=response_function(N, rows=o, cols=i))
        grid_peak = float(np.max(sw.upper))
        assert sw.peak_upper >= grid_peak
        peaks.append((sw.peak_upper, sw.omega_peak, grid_peak))
    (p50, w50, g50), (p400, w400, g400) = peaks
    assert p50 == pytest.approx(p400, rel=1e-4)
    assert w50 == pytest.approx(w400, rel=1e-2)
    # the 50-point grid alone misses the peak by more than the refined values differ
    assert abs(g50 - p400) > abs(p50 - p400)


def test_batched_search_at_least_a_dense_grid_on_random_mixed_structures():
    """The batched search against a brute-force grid of the real parameters.

    δ1, δ2 real, one complex scalar: μ is the largest min(1/‖δ‖∞, |F(δ)|), so
    a dense grid (121² directions x 120 scales) is a lower estimate of μ that
    any good search must reach; 2e-3 allows for the grid's spacing.  One real
    scalar and one 2x1 complex block: μ is the largest min(1/|δ|, σ̄(F(δ))),
    a 1-D grid of 200001 points.
    """
    rng = np.random.default_rng(77)
    st = BlockStructure((Block(real=True), Block(real=True), Block(1, 1)))
    for _ in range(4):
        M = _complex(rng, 3, 3)
        ub, d, _ = mu_upper(M, st)
        lb = mixed_lower_bound(M, st, upper=ub, d_upper=d)
        assert verify_perturbation(M, st, lb.delta, lb.bound)
        assert lb.bound >= min(_rs_brute(M), ub) * (1 - 2e-3)
    st = BlockStructure((Block(real=True), Block(1, 2)))
    x = np.linspace(-50, 50, 200001)
    for _ in range(4):
        M = _complex(rng, 3, 2)
        ub, d, _ = mu_upper(M, st)
        lb = mixed_lower_bound(M, st, upper=ub, d_upper=d)
        assert verify_perturbation(M, st, lb.delta, lb.bound)
        # F(δ) = M_cc + M_cr δ (1 - M_rr δ)^-1 M_rc, a 2x1 block: σ̄ is its 2-norm
        F = M[1:, 1:][None] + (M[1:, :1][None] * x[:, None, None]) * (M[:1, 1:][None] / (1 - M[0, 0] * x)[:, None, None])
        val = np.minimum(1 / np.abs(x), np.linalg.norm(F, axis=(1, 2)))
        assert lb.bound >= min(float(np.max(val)), ub) * (1 - 2e-3)
