"""D-K iteration, D fits and the designed preset."""

import control
import numpy as np
import pytest

from controller.design.dk import dk_iteration, fit_magnitude, scaled_plant
from controller.design.models import PerformanceWeights, generalized_plant


def test_fit_magnitude_recovers_a_minimum_phase_function():
    w = np.geomspace(1e-2, 1e3, 80)
    D = control.tf([2.0, 6.0], [1.0, 30.0]) * control.tf([1.0, 0.5], [1.0, 0.1])
    mag = np.abs(np.asarray(D(1j * w)).reshape(-1))
    fit = fit_magnitude(w, mag, order=2)
    got = np.abs(np.asarray(fit(1j * w)).reshape(-1))
    assert np.max(np.abs(np.log(got / mag))) < 1e-3
    assert np.all(np.real(fit.poles()) < 0) and np.all(np.real(fit.zeros()) < 0)


def test_scaled_plant_is_d_p_dinv():
    gp = generalized_plant()
    D = (control.tf([1.0, 2.0], [1.0, 5.0]), control.tf([3.0], [1.0]), control.tf([1.0, 10.0], [2.0, 1.0]))
    PD = scaled_plant(gp, D)
    for w in (0.2, 30.0):
        s = 1j * w
        P = np.asarray(gp.P(s))
        d = np.array([complex(x(s)) for x in D])
        left = np.r_[d, np.ones(P.shape[0] - 3)]
        right = np.r_[1 / d, np.ones(P.shape[1] - 3)]
        assert np.asarray(PD(s)) == pytest.approx(left[:, None] * P * right[None, :], rel=1e-7)


def test_dk_lowers_mu_and_bounds_it_by_gamma():
    """Two iterations on a coarse grid: mu drops, and mu <= gamma (complex structure)."""
    W = PerformanceWeights(We=((1 / 3.0, 25.0), (1.0, 25e-4)))
    gp = generalized_plant(weights=W)
    res = dk_iteration(gp, omega=np.geomspace(1e-3, 1e5, 30), max_iter=2, rel_tol=0.0)
    assert len(res.log) == 2
    first, second = res.log
    assert second.mu_peak < 0.8 * first.mu_peak
    for step in res.log:
        assert step.mu_peak <= step.gamma * (1 + 1e-3)
        # the mixed (real δk, δa) bound is never above the complex one
        assert step.mu_peak_mixed <= step.mu_peak * (1 + 1e-6)
    assert res.best.mu_peak == min(s.mu_peak for s in res.log)


def test_designed_preset_loads_and_meets_the_screen():
    """The shipped preset: RP mu < 1 for K1 and K2 (design weights), 1 kHz screen targets."""
    from controller.design.analyze import _lti_from_spec, analyze_controller
    from controller.design.checks import load_step_check
    from controller.design.synthesis import K1_SPEC, K2_SPEC
    from controller.preset import load_preset

    p = load_preset("designed")
    K1, K2 = _lti_from_spec(p.K1), _lti_from_spec(p.K2)
    w = np.geomspace(1e-3, 1e5, 60)
    for K, spec in ((K1, K1_SPEC), (K2, K2_SPEC)):
        assert K.nstates == 3
        a = analyze_controller(K, weights=spec.weights, with_fault=spec.with_fault, omega=w, lower=False)
        assert a.closed_loop_stable
        assert a.rp.peak_upper < 1.0
    c1, c2 = load_step_check(K1), load_step_check(K2)
    assert abs(c1.mean_error_rpm) < 1.0 and abs(c2.mean_error_rpm) < 1.0
    assert c1.torque_peak < 66.0
    # K2 is the low-noise controller
    assert c2.noise_speed_std_rpm < c1.noise_speed_std_rpm
    assert c2.noise_torque_std < c1.noise_torque_std
