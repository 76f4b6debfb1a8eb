"""DG-K pieces against independent computations.

* the LMI form of the mixed bound (our Nelder-Mead) against SLICOT AB13MD
  (Fan-Tits-Doyle's D, G form), on random matrices: two formulations, two
  solvers, one number;
* the scaled plant against the same scaling applied by hand to the closed
  loop's frequency response;
* the stable fit against a rational function it must reproduce exactly;
* the RP peak of the shipped designs against the nominal H∞ floor.
"""

from __future__ import annotations

import numpy as np
import pytest

from controller.design import dgk
from controller.design.models import SpeedPlantUncertainty, generalized_plant
from controller.design.mu import Block, BlockStructure, frequency_response, mu_lower, mu_upper

MIXED = BlockStructure((Block(1, 1, real=True), Block(1, 1, real=True), Block(1, 1),
                        Block(2, 2)))


@pytest.mark.parametrize("seed", range(12))
def test_lmi_form_equals_ab13md(seed):
    rng = np.random.default_rng(seed)
    M = rng.normal(size=(5, 5)) + 1j * rng.normal(size=(5, 5))
    if seed % 3 == 0:
        M[:2, :2] = M[:2, :2].real  # nearly real corner: the G scalings matter most
    upper, d, _ = mu_upper(M, MIXED)
    beta, x, y = dgk.lmi_scalings(M, MIXED, d0=d)
    assert beta == pytest.approx(upper, rel=1e-3)
    lower, _ = mu_lower(M, MIXED, upper=upper)
    assert beta >= lower * (1 - 1e-9)
    assert x[-1] == 1.0 and len(y) == 2
    # the returned scalings certify beta: the LMI, written out here from the
    # blocks (x on z_i and w_i, y between the real blocks' w and z), holds
    xz = np.array([x[0], x[1], x[2], 1.0, 1.0])
    E = np.zeros((5, 5))
    E[0, 0], E[1, 1] = y
    F = M.conj().T @ np.diag(xz) @ M + 1j * (E @ M - M.conj().T @ E.T) \
        - (beta * (1 + 1e-6)) ** 2 * np.diag(xz)
    assert np.linalg.eigvalsh(F).max() <= 1e-9 * np.linalg.norm(M) ** 2


def test_g_scalings_lower_the_bound_below_complex_mu():
    """Real blocks facing imaginary gains: a real δ cannot make 1 - 2j δ singular.

    For a 1x1 real block, mu(m) = |m| if m is real and 0 otherwise, while the
    complex mu is |m|; with gains 2j and 1.5j on the real blocks the mixed
    bound must fall far below the complex one, and only the G scalings get it there.
    """
    rng = np.random.default_rng(3)
    M = np.diag([2.0j, 1.5j, 0.3, 0.2, 0.2]) + 0.02 * rng.normal(size=(5, 5))
    complex_st = BlockStructure((Block(1, 1), Block(1, 1), Block(1, 1), Block(2, 2)))
    mu_c, _, _ = mu_upper(M, complex_st)
    beta, _, y = dgk.lmi_scalings(M, MIXED)
    assert mu_c > 1.9
    assert beta < 0.5
    assert beta == pytest.approx(mu_upper(M, MIXED)[0], rel=1e-2)
    assert np.all(np.abs(y) > 0)  # without G (y = 0) the LMI form is the complex bound


def test_fit_stable_reproduces_a_rational_function():
    import control

    omega = np.geomspace(1e-2, 1e3, 80)
    poles = np.array([0.1, 3.0, 50.0])
    true = control.tf([2.0, 7.0, 1.0], np.poly([-0.1, -3.0]).real) + control.tf([5.0], [1.0, 50.0])
    values = np.array([complex(np.squeeze(true(1j * w))) for w in omega])
    fit = dgk.fit_stable(omega, values, poles)
    got = np.array([complex(np.squeeze(fit(1j * w))) for w in omega])
    assert np.max(np.abs(got - values) / np.abs(values)) < 1e-8
    assert np.all(np.real(control.poles(fit)) < 0)


def test_scaled_plant_matches_scaling_by_hand():
    """F_l(P̂, K)(jω) = (A N + B) D^-1 with N = F_l(P, K)(jω), for static and dynamic scalings."""
    import control

    from controller.design.models import PAPER_K2_EQ23, tf_from_coeffs
    from controller.design.synthesis import K1_SPEC

    gp = generalized_plant(SpeedPlantUncertainty(), K1_SPEC.weights)
    K = tf_from_coeffs(*PAPER_K2_EQ23)
    a = [control.tf([2.0, 1.0], [1.0, 4.0]), control.tf([0.5], [1.0]), control.tf([1.0, 30.0], [1.0, 3.0])]
    d = [control.tf([3.0, 2.0], [1.0, 1.0]), control.tf([1.5], [1.0]), control.tf([2.0, 10.0], [1.0, 5.0])]
    b = [control.tf([0.7], [1.0, 2.0]), control.tf([-0.2, 0.1], [1.0, 9.0])]
    beta = 0.8
    Phat = dgk.dg_scaled_plant(gp, a, b, d, beta)
    omega = np.array([0.03, 1.0, 40.0, 900.0])
    i, o = gp.channels("RP")
    N = frequency_response(gp.closed_loop(K), omega)[:, o][:, :, i]
    Nhat = frequency_response(Phat.lft(control.ss(K), nu=1, ny=1), omega)
    for k, w in enumerate(omega):
        s = 1j * w

        def val(sys):
            return complex(np.squeeze(sys(s)))

        A = np.diag([val(x) for x in a] + [1.0, 1.0])
        D = np.diag([val(x) for x in d] + [beta, beta])
        B = np.zeros((5, 5), complex)
        B[0, 0], B[1, 1] = val(b[0]), val(b[1])
        want = (A @ N[k] + B) @ np.linalg.inv(D)
        np.testing.assert_allclose(Nhat[k], want, rtol=1e-7, atol=1e-9)


def test_shipped_designs_respect_the_performance_floor():
    from controller.design.analyze import _lti_from_spec, analyze_controller
    from controller.design.synthesis import K1_SPEC, K2_SPEC
    from controller.preset import load_preset

    preset = load_preset("designed")
    unc = SpeedPlantUncertainty()
    for spec, K in ((K1_SPEC, preset.K1), (K2_SPEC, preset.K2)):
        gp = generalized_plant(unc, spec.weights, with_fault=spec.with_fault)
        floor = dgk.performance_floor(gp)
        a = analyze_controller(_lti_from_spec(K), spec.name, unc=unc, weights=spec.weights,
                               with_fault=spec.with_fault, omega=np.geomspace(1e-3, 1e5, 80),
                               lower=False)
        assert 0.0 < floor <= a.np_.peak_upper * (1 + 1e-6) <= a.rp.peak_upper * (1 + 1e-6)


def test_scaled_plant_refuses_a_structure_it_cannot_scale():
    import control

    from controller.design.synthesis import K1_SPEC

    gp = generalized_plant(SpeedPlantUncertainty(), K1_SPEC.weights)
    one = control.tf([1.0], [1.0])
    with pytest.raises(ValueError, match="2 real blocks but 1"):
        dgk.dg_scaled_plant(gp, [one] * 3, [one], [one] * 3, 1.0)


def test_dgk_never_keeps_a_worse_controller():
    from controller.design.dk import dk_iteration
    from controller.design.synthesis import K2_SPEC

    gp = generalized_plant(SpeedPlantUncertainty(), K2_SPEC.weights, with_fault=True)
    omega = np.geomspace(1e-3, 1e5, 40)
    start = dk_iteration(gp, omega=omega, max_iter=2)
    res = dgk.dgk_iteration(gp, start.K, omega=omega, max_iter=1)
    assert res.log[0].iteration == 0 and len(res.log) >= 2
    assert res.best.mu_peak_mixed == min(s.mu_peak_mixed for s in res.log)
    # the result is judged by the closed loop of what it returns
    i, o = gp.channels("RP")
    from controller.design.mu import mu_sweep

    H = frequency_response(gp.closed_loop(res.K), omega)[:, o][:, :, i]
    assert mu_sweep(H, gp.structure("RP"), omega, lower=False).peak_upper == \
        pytest.approx(res.best.mu_peak_mixed, rel=1e-9)
