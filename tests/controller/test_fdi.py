"""Residual generators and evaluation: load decoupling, the paper filter's drift, RMS."""

from __future__ import annotations

import math

import numpy as np
import scipy.signal

from controller.fdi import Fdi, ResidualEvaluator
from controller.preset import EvaluationSpec, load_preset
from controller.speed_control import ContinuousLti, Discretisation

TS = 1e-3
J, FV = 0.01, 0.00027


def _mechanics(torque, load, J_true=J, fv_true=FV):
    """Exact ZOH discretisation of J w' = T - T_L - fv w (independent of the ECU code)."""
    a = fv_true / J_true
    ea = math.exp(-a * TS)
    g = (1 - ea) / (a * J_true)
    w = 0.0
    out = np.empty(len(torque))
    for k, (tq, tl) in enumerate(zip(torque, load)):
        out[k] = w
        w = ea * w + g * (tq - tl)
    return out


def _residuals(preset_name, y, u):
    p = load_preset(preset_name)
    fdi = Fdi(p.fdi, TS, p.method)
    # Output from the speed of t_k, then the state update with the torque
    # held over [t_k, t_{k+1}] (core convention).
    rows = []
    for a, b in zip(y, u):
        rows.append(fdi.step(float(a)))
        fdi.update(float(b))
    return np.array(rows), p


def _load_step_run(n=4000, J_true=J, fv_true=FV, load_on=True):
    t = np.arange(n) * TS
    torque = 5.0 + 30.0 * (t >= 0.5) + 2.0 * np.sin(2 * np.pi * 3 * t)
    load = 32.9 * (t >= 1.0) * load_on
    return t, _mechanics(torque, load, J_true, fv_true), torque


def _load_part(preset_name, **kw):
    """Residual with the load minus the same run without it: the load's own contribution
    (the generators are linear), free of the discretisation error of the unloaded run."""
    t, y1, u = _load_step_run(**kw)
    _, y0, _ = _load_step_run(load_on=False, **kw)
    out1, p = _residuals(preset_name, y1, u)
    out0, _ = _residuals(preset_name, y0, u)
    return t, out1[:, 0] - out0[:, 0], out1, p


def test_observer_residual_is_decoupled_from_the_load():
    t, r_load, out, p = _load_part("paper-swapped")
    # The load step excites a transient that the observer absorbs ...
    assert np.max(np.abs(r_load[(t > 1.0) & (t < 1.1)])) > 1e-2
    # ... and its contribution returns to zero with the load still present.
    assert np.max(np.abs(r_load[t > 1.5])) < 1e-6
    # Evaluated in the noise band, the whole run stays far below the threshold.
    assert np.max(out[:, 1]) < 0.35 * p.fdi.threshold
    assert not out[:, 2].any()


def test_observer_residual_insensitive_to_J_fv_change():
    t, y, u = _load_step_run(J_true=1.2 * J, fv_true=1.3 * FV)
    out, p = _residuals("paper-swapped", y, u)
    assert np.max(out[:, 1]) < 0.35 * p.fdi.threshold


def test_paper_residual_drifts_with_the_load():
    # DESIGN finding 3, implemented literally: r = F (y - G u) with the load unmodelled.
    t, r_load, out, p = _load_part("paper", n=6000)
    assert np.max(np.abs(r_load[t < 1.0])) == 0.0
    assert abs(r_load[-1]) > 100 * p.fdi.threshold       # the load alone: far above
    assert abs(r_load[-1]) > abs(r_load[np.searchsorted(t, 3.0)])   # and still growing
    assert out[-1, 2]                                      # so the alarm is up


def test_default_fdi_sees_sensor_noise_not_quantisation():
    rng = np.random.default_rng(7)
    n = 3000
    y_true = np.full(n, 151.84)
    u = np.full(n, 32.9 + FV * 151.84)
    # M-method quantisation: 2 pi/8192/1 ms = 0.767 rad/s steps, dithering.
    q = 2 * math.pi / 8192 / TS
    y_q = np.floor(y_true / q + rng.uniform(0, 1, n)) * q
    y_noisy = y_q + rng.normal(0, 10.0, n) * (np.arange(n) >= 2000)
    out, p = _residuals("paper-swapped", y_noisy, u)
    level = out[:, 1]
    k0 = 2000
    assert np.max(level[500:k0]) < p.fdi.threshold / 2
    first = k0 + int(np.argmax(level[k0:] >= p.fdi.threshold))
    assert level[first] >= p.fdi.threshold and (first - k0) * TS < 0.05
    assert np.min(level[k0 + 25:]) > p.fdi.threshold


def test_moving_rms_matches_numpy():
    ev = ResidualEvaluator(EvaluationSpec("rms", 0.02), TS, Discretisation.TUSTIN)
    x = np.random.default_rng(2).normal(size=300)
    got = np.array([ev.step(float(v)) for v in x])
    padded = np.concatenate([np.zeros(19), x])
    ref = np.sqrt(np.convolve(padded**2, np.ones(20) / 20, mode="valid"))
    np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-12)


def test_filter_then_abs_matches_scipy_bilinear():
    num, den = [1.0, 0.0, 0.0], [1.0, 1414.2, 1e6]
    ev = ResidualEvaluator(EvaluationSpec("abs", 0.02, ContinuousLti.from_tf(num, den)),
                           TS, Discretisation.TUSTIN)
    x = np.random.default_rng(4).normal(size=200)
    got = np.array([ev.step(float(v)) for v in x])
    b, a = scipy.signal.bilinear(num, den, fs=1 / TS)
    np.testing.assert_allclose(got, np.abs(scipy.signal.lfilter(b, a, x)), rtol=1e-7, atol=1e-10)


def test_disabled_fdi_suppresses_alarm_but_computes_level():
    p = load_preset("paper-swapped")
    fdi = Fdi(p.fdi, TS, p.method)
    outs = []
    for k in range(50):
        outs.append(fdi.step(100.0 * (k % 2), enabled=False))
        fdi.update(0.0)
    assert max(o.level for o in outs) > p.fdi.threshold
    assert not any(o.alarm for o in outs)
