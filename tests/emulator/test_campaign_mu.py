"""μ against the campaign: the windowed-gain estimator against systems whose H∞ norm is known.

The estimator must give at most the H∞ norm of a causal LTI system started
from rest, and come close to it for the worst-case input; the weighted-gain
pipeline (weights applied to r, ω, u, T_L as a trace holds them) must give
the gain of the design's own closed loop, computed independently from its
frequency response.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from emulator.campaign_mu import (MU_WINDOWS, Promise, delta_of, k1_windows, mu_summary,
                                  windowed_gain)

control = pytest.importorskip("control")


def _resonant(zeta: float, wn: float):
    """wn² / (s² + 2 ζ wn s + wn²): peak gain 1 / (2 ζ sqrt(1 - ζ²)) at wn sqrt(1 - 2 ζ²)."""
    return (control.tf([wn * wn], [1.0, 2 * zeta * wn, wn * wn]),
            1.0 / (2 * zeta * math.sqrt(1 - zeta * zeta)), wn * math.sqrt(1 - 2 * zeta * zeta))


def test_windowed_gain_is_below_the_norm_and_reaches_it_for_the_worst_sinusoid():
    sys, norm, w_peak = _resonant(0.1, 50.0)
    Ts = 1e-4
    t = np.arange(0.0, 20.0, Ts)
    worst = np.sin(w_peak * t)
    z = control.forced_response(sys, t, worst).outputs
    g = windowed_gain(worst, z, Ts)
    # the transient from rest costs energy of order 1/(ζ wn T) of the total
    assert g <= norm and g >= norm * (1 - 0.02)
    rng = np.random.default_rng(3)
    for _ in range(3):  # any other input from rest stays below the norm
        w = rng.standard_normal(len(t)) + np.sin(rng.uniform(1, 200) * t)
        assert windowed_gain(w, control.forced_response(sys, t, w).outputs, Ts) <= norm
    # a sinusoid far from the peak sees the system's gain there, not the norm (a well
    # damped system, whose start-up transient is small against the forced response)
    damped, _, _ = _resonant(0.7, 50.0)
    w = np.sin(250.0 * t)
    g_off = windowed_gain(w, control.forced_response(damped, t, w).outputs, Ts)
    assert g_off == pytest.approx(abs(damped(250j)), rel=0.02)


def test_windowed_gain_without_input_energy_is_none():
    assert windowed_gain(np.zeros(10), np.ones(10), 1e-3) is None


def _design_loop(preset_name: str):
    """The design's closed loop K1 + nominal plant: physical inputs [r, T_L] -> [ω, u]; and N's NP channel."""
    from controller.design.models import SpeedPlantUncertainty, generalized_plant
    from controller.preset import load_preset
    from emulator.campaign_mu import _k1_lti, design_weights

    preset = load_preset(preset_name)
    W = design_weights(preset)
    unc = SpeedPlantUncertainty(J=preset.motor.J, fv=preset.motor.fv)
    G = control.ss(control.tf([unc.k0], [1.0, unc.a0]), inputs="tq", outputs="omega", name="G")
    K = control.ss(_k1_lti(preset), inputs="e", outputs="u", name="K")
    e = control.summing_junction(["r", "-omega"], "e", name="e")
    tq = control.summing_junction(["u", "-tl"], "tq", name="tq")
    loop = control.interconnect([G, K, e, tq], inplist=["r", "tl"], outlist=["omega", "u"],
                                inputs=["r", "tl"], outputs=["omega", "u"])
    gp = generalized_plant(unc, W)
    N = gp.closed_loop(_k1_lti(preset))
    i, o = gp.channels("NP")
    return preset, W, loop, N, i, o


@pytest.mark.parametrize("preset_name,omega", [("designed", 20.0), ("designed", 0.0),
                                               ("paper-swapped", 8.8)])
def test_weighted_gain_of_the_design_loop_matches_its_frequency_response(preset_name, omega):
    """The worst-direction sinusoid at ω through the design's linear loop, weighted from the
    simulated r, ω, u, T_L at 1 ms as from a trace, gives σ̄(N_NP(jω)) and never more than the norm."""
    from controller.design.mu import frequency_response
    from emulator.campaign_mu import linear_norm, weighted_gain

    preset, W, loop, N, i, o = _design_loop(preset_name)
    H = frequency_response(N, [omega])[0][o][:, i]
    _, s, vh = np.linalg.svd(H)
    v = vh[0].conj()
    Ts = 1e-3
    t = np.arange(0.0, 40.0, Ts)
    # a smooth onset (raised cosine over 5 s): an abrupt start would put low-frequency
    # energy into the slow modes, where the gain is higher than at ω
    env = np.where(t < 5.0, 0.5 - 0.5 * np.cos(np.pi * t / 5.0), 1.0) if omega > 0 else 1.0
    wn = np.array([env * abs(v[j]) * np.cos(omega * t + np.angle(v[j])) for j in range(2)])
    r, tl = wn[0], W.Wd * wn[1]
    res = control.forced_response(loop, t, np.vstack([r, tl]))
    g, g_e = weighted_gain(r, res.outputs[0], res.outputs[1], tl, W, Ts)
    norm = linear_norm(preset, preset.motor.J, preset.motor.fv)
    assert g <= norm * (1 + 1e-9)
    assert g_e <= g
    # from rest, 40 s: the transient of the slow modes (We's and K's near-integrators)
    # costs a few per mille at ω = 0, less above
    assert g == pytest.approx(s[0], rel=0.01)


def test_k1_windows():
    t = np.round(np.arange(-0.3, 2.0, 1e-3), 9)
    load = np.where(t >= 0.5, 30.0, 0.0)
    active = np.where(t >= 1.7, 2, 1)
    w = k1_windows(t, load, active, onset=1.5)
    start, end = int(np.searchsorted(t, 0.0)), int(np.searchsorted(t, 1.5))
    assert w["rest"] == (start, end)
    assert t[w["load"][0]] == pytest.approx(0.499) and w["load"][1] == end
    # no fault: the switch ends K1's window; no load change: no load window
    w = k1_windows(t, np.zeros_like(t), active, onset=None)
    assert w["rest"] == (start, int(np.searchsorted(t, 1.7))) and "load" not in w


def test_delta_of_the_set_corners():
    # J + 20 %: k = 1/J falls by 1/6, e_k = 0.2 -> δk = -5/6; a = fv/J falls by 1/6 too
    dk, da = delta_of(0.012, 0.00027, 0.01, 0.00027)
    assert dk == pytest.approx(-5 / 6) and da == pytest.approx(-(1 / 6) / 0.3)
    dk, da = delta_of(0.01, 0.00027 * 1.3, 0.01, 0.00027)
    assert dk == pytest.approx(0.0, abs=1e-12) and da == pytest.approx(1.0)


def _row(key, fault, dk, gains):
    r = {"key": key, "preset": "p", "status": "completed", "fault.kind": fault, "fault.size": None,
         "mu.delta_k": dk, "mu.delta_a": 0.0, "mu.J": 0.01 + dk * 1e-4, "mu.fv": 0.00027}
    for w, g in zip(MU_WINDOWS, gains):
        r.update({f"mu.{w}.gain": g, f"mu.{w}.gain_e": g / 2, f"mu.{w}.t0": 0.0, f"mu.{w}.t1": 1.0})
    return r


def test_mu_summary_groups_runs_and_counts_those_over_the_bound():
    rows = [_row("a", "none", 0.5, (0.5, 0.9)), _row("b", "none", -0.5, (1.2, 0.3)),
            _row("c", "noise", 0.1, (0.4, 0.2)),
            _row("d", "none", 1.5, (9.0, 9.0)),  # outside the set of radius 1/0.8
            {"key": "e", "preset": "p", "status": "error"}]
    prom = Promise(rp=0.8, np_=0.7, rs=0.3, omega_rp=10.0, bound=0.8, radius=1 / 0.8, weights="design")
    s = mu_summary(rows, {"p": object()}, promise_of=lambda _p: prom,
                   linear_of=lambda _p, J, fv: 0.1 + J)["p"]
    assert s["outside_set"] == 1
    h = s["groups"]["healthy"]
    assert h["rest"]["runs"] == 2 and h["rest"]["worst_gain"] == 1.2 and h["rest"]["worst"]["key"] == "b"
    assert h["rest"]["over_bound"] == 1 and h["load"]["over_bound"] == 1
    assert h["load"]["worst"]["key"] == "a" and h["load"]["worst_gain_e"] == 0.45
    assert s["groups"]["faulted"]["rest"]["worst"]["key"] == "c"
    assert h["rest"]["worst_linear"] == pytest.approx(0.1 + 0.01 + 0.5e-4)
