"""Worst-case perturbations (robstab / wcgain) checked against independent constructions."""

import argparse
import math

import control
import numpy as np
import pytest

from controller.design import analyze
from controller.design.models import SpeedPlantUncertainty, generalized_plant
from controller.design.worst_case import (
    allpass_matching,
    perturbed_performance_loop,
    perturbed_physical_loop,
    physical_perturbation,
    stability_margin,
    worst_case_gain,
)

GRID = np.geomspace(1e-3, 1e5, 60)


@pytest.fixture(scope="module")
def designed_k1():
    from controller.design.synthesis import K1_SPEC
    from controller.preset import load_preset

    p = load_preset("designed")
    unc = SpeedPlantUncertainty(J=p.motor.J, fv=p.motor.fv)
    return analyze._lti_from_spec(p.K1), unc, K1_SPEC.weights


@pytest.fixture(scope="module")
def k1_worst(designed_k1):
    K, unc, W = designed_k1
    return worst_case_gain(K, unc, W, omega=GRID)


@pytest.mark.parametrize("seed", range(6))
def test_allpass_matches_the_value_and_is_flat(seed):
    rng = np.random.default_rng(seed)
    v = complex(*rng.normal(size=2)) * rng.uniform(0.1, 3.0)
    w0 = 10.0 ** rng.uniform(-2, 3)
    num, den = allpass_matching(v, w0)
    at = lambda w: np.polyval(num, 1j * w) / np.polyval(den, 1j * w)  # noqa: E731
    assert at(w0) == pytest.approx(v, rel=1e-12, abs=1e-12)
    for w in np.geomspace(1e-3, 1e5, 9):
        assert abs(at(w)) == pytest.approx(abs(v), rel=1e-12)
    assert np.all(np.real(np.roots(den)) < 0) if len(den) > 1 else True


def test_allpass_real_values_are_constants():
    assert allpass_matching(-0.7, 5.0) == ((-0.7,), (1.0,))
    assert allpass_matching(0.3 + 0.2j, 0.0) == ((0.3605551275463989,), (1.0,))


@pytest.mark.parametrize("eq", ["eq22", "eq23"])
def test_lft_equals_the_loop_built_from_physical_parts(designed_k1, eq):
    """F_u(N, Δ) of the generalized plant against plant k/(s+a), actuator 1 + Wp Δp, K, weights.

    With the paper's third-order controllers: the designed K1's 16-state
    realisation (cond(A) about 1e14) evaluates to about 1e-6 relative in two
    realisations of the same loop, which would hide a wrong mapping of that size.
    """
    from controller.design.models import PAPER_K1_EQ22, PAPER_K2_EQ23, tf_from_coeffs

    _, unc, W = designed_k1
    K = tf_from_coeffs(*(PAPER_K1_EQ22 if eq == "eq22" else PAPER_K2_EQ23))
    rng = np.random.default_rng(3)
    for _ in range(3):
        dk, da = rng.uniform(-1, 1, 2)
        dp = complex(*rng.normal(size=2))
        dp /= max(1.0, abs(dp))
        pert = physical_perturbation(unc, dk, da, dp, 10.0 ** rng.uniform(-1, 3))
        lft = perturbed_performance_loop(K, unc, W, pert)
        phys = perturbed_physical_loop(K, pert)  # [r, T_L] -> [omega, u]
        for w in (0.05, 3.0, 90.0, 2e3):
            s = 1j * w
            P = np.asarray(phys(s)).reshape(2, 2)
            We = complex(W.tf("We")(s))
            Wu = complex(W.tf("Wu")(s))
            # inputs r and d (T_L = Wd d); outputs We (r - omega), Wu u
            expect = np.array([[We * (1 - P[0, 0]), -We * P[0, 1] * W.Wd],
                               [Wu * P[1, 0], Wu * P[1, 1] * W.Wd]])
            got = np.asarray(lft(s)).reshape(2, 2)
            # both are evaluated as (sI - A)^-1 of realisations that carry Wu's
            # pole at 1.9e8 rad/s: the relative error is about eps ||A|| / dist(jω,
            # eig A); and 1 - P[0, 0] cancels where the loop gain is high, so the
            # tolerance is relative to the terms, not to their difference
            A = control.ss(lft).A
            cond = np.linalg.norm(A, 2) / np.min(np.abs(s - np.linalg.eigvals(A)))
            rtol = 100 * np.finfo(float).eps * max(cond, 1.0)
            scale = np.array([[abs(We) * (1 + abs(P[0, 0])), abs(We * P[0, 1]) * W.Wd],
                              [abs(Wu * P[1, 0]), abs(Wu * P[1, 1]) * W.Wd]])
            assert rtol < 1e-3  # the check still tells a wrong mapping (1e-2 and more) apart
            assert np.all(np.abs(got - expect) <= rtol * scale)


def test_destabilizing_perturbation_puts_a_pole_on_the_axis(designed_k1):
    K, unc, W = designed_k1
    sm = stability_margin(K, unc, W, omega=GRID)
    assert sm.lower <= sm.upper * (1 + 1e-9)
    assert 1.0 < sm.lower < math.inf  # the design is robustly stable over the set
    p = sm.destabilizing
    assert p.size == pytest.approx(sm.upper, rel=1e-9)
    poles = perturbed_physical_loop(K, p).poles()
    near = poles[np.argmin(np.abs(poles - 1j * sm.omega))]
    assert abs(near - 1j * sm.omega) < 1e-5 * sm.omega
    # 2 % smaller it is stable (the bounds meet, so nothing smaller destabilises)
    assert sm.upper / sm.lower < 1.001
    smaller = physical_perturbation(unc, 0.98 * p.delta_k, 0.98 * p.delta_a, 0.98 * p.delta_p, p.omega)
    assert np.all(np.real(perturbed_physical_loop(K, smaller).poles()) < 0)


def test_worst_case_gain_bounds_hold_against_random_members(designed_k1, k1_worst):
    """No random member of the set beats the upper bound; the search finds the best of them."""
    K, unc, W = designed_k1
    wc = k1_worst
    assert wc.nominal <= wc.lower * (1 + 1e-9) <= wc.upper * (1 + 1e-9)
    assert wc.perturbation.size <= 1 + 1e-9
    loop = perturbed_performance_loop(K, unc, W, wc.perturbation)
    assert float(control.norm(loop, p="inf")) == pytest.approx(wc.lower, rel=1e-6)
    rng = np.random.default_rng(7)
    best = 0.0
    for _ in range(25):
        dk, da = rng.choice([-1.0, 1.0], 2) if rng.uniform() < 0.5 else rng.uniform(-1, 1, 2)
        dp = np.exp(1j * rng.uniform(-np.pi, np.pi)) * rng.uniform(0.5, 1.0)
        pert = physical_perturbation(unc, dk, da, dp, 10.0 ** rng.uniform(-2, 3))
        g = float(control.norm(perturbed_performance_loop(K, unc, W, pert), p="inf"))
        assert g <= wc.upper * (1 + 1e-6)
        best = max(best, g)
    assert wc.lower >= best * (1 - 1e-6)


def test_skewed_mu_upper_bound_against_a_brute_force_at_one_frequency(designed_k1, k1_worst):
    """At the critical frequency: max over a dense (δk, δa, phase) grid <= the per-frequency bound."""
    from controller.design.mu import response_function
    from controller.design.worst_case import _channel_gain, _skewed_gamma

    K, unc, W = designed_k1
    gp = generalized_plant(unc, W)
    i, o = gp.channels("RP")
    M = response_function(gp.closed_loop(K), rows=o, cols=i)(k1_worst.omega)
    side = np.linspace(-1, 1, 21)
    gk, ga, gt = np.meshgrid(side, side, np.linspace(-np.pi, np.pi, 72), indexing="ij")
    brute = float(_channel_gain(M, 3, gk, ga, gt).max())
    bound = _skewed_gamma(M, gp.structure("RP"), 3, 0.5 * brute)
    assert brute <= bound * (1 + 1e-4)
    assert bound <= k1_worst.upper * (1 + 1e-4)


def _main(argv, capsys):
    parser = argparse.ArgumentParser()
    analyze.add_arguments(parser)
    rc = analyze.main(parser.parse_args(argv))
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def test_scenario_out_writes_a_bench_scenario_of_the_worst_case(tmp_path, capsys):
    from emulator.scenario import load_scenario

    path = tmp_path / "worst.toml"
    rc, out, err = _main(["--preset", "designed", "--points", "40", "--scenario-out", str(path)], capsys)
    assert rc == 0, err
    assert "worst-case gain" in out and "robust stability margin" in out
    sc = load_scenario(path)
    text = path.read_text()
    line = next(ln for ln in text.splitlines() if ln.startswith("# delta_k"))
    dk = float(line.split("=")[1].split(",")[0])
    da = float(line.split("=")[2].split(":")[0])
    unc = SpeedPlantUncertainty()
    assert sc.motor.j == pytest.approx(1.0 / (unc.k0 * (1 + unc.e_k * dk)), rel=1e-6)
    assert sc.motor.f_v == pytest.approx(unc.a0 * (1 + unc.e_a * da) * sc.motor.j, rel=1e-6)
    assert sc.setpoints.controller_mode == "FORCE_K1"


@pytest.mark.parametrize("target, reason", [("nofolder/x.toml", "no folder"), ("x.txt", "ends in .toml")])
def test_scenario_out_bad_path_is_refused_before_the_analysis(tmp_path, capsys, target, reason):
    rc, out, err = _main(["--preset", "designed", "--scenario-out", str(tmp_path / target)], capsys)
    assert rc == 2
    assert reason in err and "μ RS" not in err and len(err.strip().splitlines()) == 1


def test_scenario_out_needs_a_preset(tmp_path, capsys):
    rc, _, err = _main(["--paper", "--scenario-out", str(tmp_path / "x.toml")], capsys)
    assert rc == 2 and "--preset" in err
