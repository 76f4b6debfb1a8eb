"""Mu bounds against independent computations."""

import itertools

import numpy as np
import pytest
from scipy.optimize import minimize

from controller.design.mu import Block, BlockStructure, mu_lower, mu_sweep, mu_upper


def _complex(rng, n, m):
    return rng.standard_normal((n, m)) + 1j * rng.standard_normal((n, m))


def _min_dscaled_sigma(M, sizes):
    """Independent: min over positive block scalars d of sigma_max(D M D^-1) (Nelder-Mead)."""

    def f(x):
        d = np.concatenate([np.full(s, np.exp(v)) for s, v in zip(sizes, np.r_[x, 0.0])])
        return np.linalg.svd(d[:, None] * M / d[None, :], compute_uv=False)[0]

    best = np.inf
    for x0 in (np.zeros(len(sizes) - 1), np.full(len(sizes) - 1, 0.5)):
        r = minimize(f, x0, method="Nelder-Mead", options={"xatol": 1e-10, "fatol": 1e-13, "maxiter": 4000})
        best = min(best, r.fun)
    return best


def test_single_full_block_is_sigma_max():
    rng = np.random.default_rng(0)
    for _ in range(10):
        M = _complex(rng, 3, 3)
        st = BlockStructure((Block(3, 3),))
        ub, _, _ = mu_upper(M, st)
        smax = np.linalg.svd(M, compute_uv=False)[0]
        assert ub == pytest.approx(smax, rel=1e-6)
        lb, delta = mu_lower(M, st)
        assert lb == pytest.approx(smax, rel=1e-6)


@pytest.mark.parametrize("sizes", [(1, 1), (1, 1, 1), (2, 1), (1, 2, 1)])
def test_upper_bound_exact_for_three_or_fewer_complex_blocks(sizes):
    """Exact D-scaling cases: AB13MD within 1 % of min_D sigma(D M D^-1), lower bound meets it."""
    rng = np.random.default_rng(sum(sizes) * 7 + len(sizes))
    n = sum(sizes)
    st = BlockStructure(tuple(Block(s, s) for s in sizes))
    for _ in range(8):
        M = _complex(rng, n, n)
        ub, _, _ = mu_upper(M, st)
        ref = _min_dscaled_sigma(M, sizes)
        assert ub == pytest.approx(ref, rel=1e-2)
        lb, delta = mu_lower(M, st)
        assert lb <= ub * (1 + 1e-9)
        assert lb == pytest.approx(ub, rel=1e-2)


def test_lower_bound_perturbation_is_destabilising_and_in_structure():
    rng = np.random.default_rng(5)
    st = BlockStructure((Block(real=True), Block(real=True), Block(1, 1), Block(3, 2)))
    for _ in range(5):
        M = _complex(rng, st.n_z, st.n_w)
        ub, _, _ = mu_upper(M, st)
        lb, delta = mu_lower(M, st, upper=ub)
        assert 0 < lb <= ub * (1 + 1e-9)
        assert abs(np.linalg.det(np.eye(st.n_w) - delta @ M)) < 1e-8
        # block structure and size 1/lb
        rs, cs = st.row_slices(), st.col_slices()
        mask = np.zeros(delta.shape, bool)
        for r, c, b in zip(rs, cs, st.blocks):
            mask[c, r] = True
            blk = delta[c, r]
            assert np.linalg.norm(blk, 2) <= 1 / lb * (1 + 1e-9)
            if b.real:
                assert abs(blk[0, 0].imag) < 1e-12
        assert np.all(delta[~mask] == 0)


def _brute_force_real_mu(M, n_grid=81):
    """mu of a real-only structure: largest real eigenvalue of M diag(delta) over a grid of the box."""
    best = 0.0
    grid = np.linspace(-1, 1, n_grid)
    for d in itertools.product(grid, repeat=M.shape[0]):
        lam = np.linalg.eigvals(M * np.asarray(d)[None, :])
        real = lam[np.abs(lam.imag) < 1e-9]
        if real.size:
            best = max(best, float(np.max(real.real)))
    return best


def test_real_only_structure_matches_brute_force():
    rng = np.random.default_rng(11)
    st = BlockStructure((Block(real=True), Block(real=True)))
    agree = 0
    for _ in range(6):
        M = rng.standard_normal((2, 2))
        ub, _, _ = mu_upper(M, st)
        lb, _ = mu_lower(M, st)
        bf = _brute_force_real_mu(M)
        # the brute force is itself a lower bound on the grid
        assert lb >= bf * (1 - 1e-9)
        assert ub >= bf * (1 - 1e-6)
        if ub == pytest.approx(bf, rel=1e-2):
            agree += 1
    # for 2x2 real matrices the D-G bound is tight
    assert agree == 6


def test_real_scalar_of_complex_number_has_mu_zero():
    st = BlockStructure((Block(real=True),))
    assert mu_upper(np.array([[0.3 + 0.4j]]), st)[0] == 0.0
    assert mu_upper(np.array([[-0.3 + 0j]]), st)[0] == pytest.approx(0.3)


def test_sweep_lower_never_above_upper():
    import control

    rng = np.random.default_rng(2)
    sys = control.rss(4, 3, 3)
    sys = control.ss(sys.A - 0.2 * np.eye(4), sys.B, sys.C, sys.D)
    st = BlockStructure((Block(real=True), Block(1, 1), Block(1, 1)))
    w = np.geomspace(1e-2, 1e2, 25)
    sw = mu_sweep(sys, st, w)
    assert np.all(sw.lower <= sw.upper * (1 + 1e-6))
    # the peak is refined between grid points: never below the grid's maximum,
    # and it is the upper bound at the reported frequency
    assert sw.peak_upper >= np.max(sw.upper)
    from controller.design.mu import frequency_response

    at_peak = mu_upper(frequency_response(sys, [sw.omega_peak])[0], st)[0]
    assert sw.peak_upper == pytest.approx(at_peak, rel=1e-9)
    assert sw.peak_lower <= sw.peak_upper * (1 + 1e-6)
    del rng


def test_nonsquare_full_block_padding_matches_sigma_max():
    rng = np.random.default_rng(9)
    M = _complex(rng, 2, 3)
    st = BlockStructure((Block(3, 2),))
    assert mu_upper(M, st)[0] == pytest.approx(np.linalg.svd(M, compute_uv=False)[0], rel=1e-6)
