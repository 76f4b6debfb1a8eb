"""Residual generators (μ and H∞): load decoupling, fault sensitivity, robustness to δk, δa."""

import control
import numpy as np
import pytest

from controller.design.fdi import ResidualSpec, residual_plant, residualize_fast


def test_residual_plant_channels():
    spec = ResidualSpec()
    P = residual_plant(spec)
    assert P.input_labels == ["w_L", "w_t", "f", "d_u", "r"]
    assert P.output_labels == ["z", "y", "u"]
    s = 1j * 50.0
    H = np.asarray(P(s))
    G = (1 / spec.J) / (s + spec.fv / spec.J)
    # y from the load: -G T_L with T_L = c_L eps/(s + eps) w_L
    assert H[1, 0] == pytest.approx(-G * spec.c_L * spec.eps / (s + spec.eps), rel=1e-9)
    assert H[1, 2] == pytest.approx(1.0)
    assert H[0, 2] == pytest.approx(-s / (s + spec.omega_h), rel=1e-9)


def test_shipped_residual_rejects_constant_load_and_passes_the_fault_band():
    from controller.design.analyze import _lti_from_spec
    from controller.preset import load_preset

    p = load_preset("designed")
    F = _lti_from_spec(type("S", (), {"sys": p.fdi.residual})())
    Fc = control.ss(F)
    assert np.all(Fc.poles().real < 0)
    E = _lti_from_spec(type("S", (), {"sys": p.fdi.evaluation.filter})())
    # a constant load: y, u constant with u = T_L + fv*y -> residual through the
    # evaluation filter is exactly 0 at DC (zero of the high-pass)
    assert abs(complex(E(0.0))) == 0.0
    # consistent data (no fault) in the loop band: y = G u -> small residual
    spec = ResidualSpec()
    for w in (1.0, 10.0, 50.0):
        s = 1j * w
        G = (1 / spec.J) / (s + spec.fv / spec.J)
        h = np.asarray(Fc(s)).reshape(-1)
        assert abs(h[0] * G + h[1]) < 0.1
    # the sensor fault above 300 rad/s passes with gain 0.39..0.46 (the H-inf trade-off, gamma 0.54)
    for w in (600.0, 2000.0):
        h = np.asarray(Fc(1j * w)).reshape(-1)
        assert 0.3 < abs(h[0]) < 1.0


def test_residualize_fast_keeps_dc_and_slow_modes():
    sys = control.ss(control.tf([1.0, 3.0], [1.0, 10.0]) * control.tf([1.0], [1e-6, 1.0]))
    red = residualize_fast(sys, 1e4)
    assert red.nstates == 1
    assert complex(red(0.0)) == pytest.approx(complex(sys(0.0)), rel=1e-9)
    assert complex(red(1j)) == pytest.approx(complex(sys(1j)), rel=1e-4)


def test_mu_residual_plant_channels():
    """The μ problem's channels against the mechanics written out by hand."""
    from controller.design.fdi import mu_residual_plant
    from controller.design.models import SpeedPlantUncertainty

    spec = ResidualSpec()
    unc = SpeedPlantUncertainty()
    gp = mu_residual_plant(spec, unc)
    P = gp.P
    assert P.input_labels == ["w_k", "w_a", "w_L", "f", "d_u", "r"]
    assert P.output_labels == ["z_k", "z_a", "z", "y", "u"]
    s = 1j * 20.0
    H = np.asarray(P(s))
    k0, a0 = 1 / spec.J, spec.fv / spec.J
    # J dω/dt = (1 + e_k δk)(u - T_L) - fv (1 + e_a δa) ω, with w_k = δk (u - T_L), w_a = δa ω
    assert H[3, 0] == pytest.approx(k0 * unc.e_k / (s + a0), rel=1e-9)
    assert H[3, 1] == pytest.approx(-a0 * unc.e_a / (s + a0), rel=1e-9)
    assert H[3, 4] == pytest.approx(k0 * spec.c_u / (s + a0), rel=1e-9)
    assert H[0, 4] == pytest.approx(spec.c_u, rel=1e-12)  # z_k = u - T_L
    assert H[0, 2] == pytest.approx(-spec.c_L * spec.eps / (s + spec.eps), rel=1e-9)
    assert H[1, 4] == pytest.approx(H[3, 4], rel=1e-12)  # z_a = ω
    assert H[2, 3] == pytest.approx(-s / (s + spec.omega_h), rel=1e-9)
    assert H[2, 5] == pytest.approx(1.0)
    assert [b.real for b in gp.structure("RP").blocks] == [True, True, False]


def test_shipped_mu_residual_is_robust_and_beats_the_hinf_filter():
    """RP μ with δk, δa real: below 1 for the shipped filter, and lower than the H∞ design's."""
    from controller.design.analyze import _lti_from_spec
    from controller.design.fdi import residual_plant, residual_rp_mu
    from controller.preset import load_preset

    spec = ResidualSpec()
    shipped = _lti_from_spec(type("S", (), {"sys": load_preset("designed").fdi.residual})())
    Fh, _, _, _ = control.hinfsyn(residual_plant(spec), 2, 1)
    hinf = residualize_fast(control.ss(Fh), spec.fast)
    mu_shipped, mu_hinf = residual_rp_mu(shipped, spec), residual_rp_mu(hinf, spec)
    assert mu_shipped < 1.0
    assert mu_shipped < 0.95 * mu_hinf
