"""DESIGN finding 1: which of the paper's eq. 22 / eq. 23 is K1 (nominal) and which is K2.

The numbers come from python-control margins and from a closed loop of the
ECU's own speed-loop code (the discretised controller with its torque limit
and anti-windup, :class:`controller.speed_control.SpeedController`) around an
independent exact-ZOH model of ``J w' = T - T_L - fv w`` with the encoder's
M-method quantisation (2 pi/8192 per 1 ms = 0.767 rad/s).

Run as a script to regenerate docs/controller-labels.md from these numbers::

    python tests/controller/test_controller_labels.py
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import control as ct
import numpy as np
import pytest

from controller.preset import load_preset
from controller.speed_control import ContinuousLti, DiscreteLti, SpeedController

TS = 1e-3
J, FV = 0.01, 0.00027
SPEED_REF = 1450.0 * math.pi / 30.0
T_LOAD = 32.9
SIGMA = 10.0
EQ22 = ([15.84, 116.0, 2.573], [1.0, 88.16, 3.604, 0.03654])
EQ23 = ([8.478, 7.833e4, 5.761e5], [1.0, 890.5, 2.834e5, 5305.0])
RPM = 30.0 / math.pi

# python-control falls back to its frd method for these high-order loops and says so.
pytestmark = pytest.mark.filterwarnings("ignore:stability_margins:UserWarning")


def margins(numden):
    """Continuous margins of G K with G = (1/J)/(s + fv/J) (GM dB, PM deg, w_pc, w_gc rad/s)."""
    G = ct.tf([1.0 / J], [1.0, FV / J])
    gm, pm, wpc, wgc = ct.margin(G * ct.tf(*numden))
    return (20 * math.log10(gm) if np.isfinite(gm) else math.inf), pm, wpc, wgc


def discrete_margins(numden):
    """Margins of the sampled loop: Tustin K times ZOH G at Ts (what the ECU runs)."""
    G = ct.sample_system(ct.tf([1.0 / J], [1.0, FV / J]), TS, method="zoh")
    K = ct.sample_system(ct.tf(*numden), TS, method="tustin")
    gm, pm, _, wgc = ct.margin(G * K)
    return (20 * math.log10(gm) if np.isfinite(gm) else math.inf), pm, wgc


def closed_loop(numden, torque_max, t_end=5.0, t_load=1.0, t_noise=3.0, seed=1):
    """Speed step from rest at t = 0, rated load at t_load, sensor noise from t_noise."""
    ctrl = SpeedController(DiscreteLti.from_continuous(ContinuousLti.from_tf(*numden), TS))
    a = FV / J
    ea = math.exp(-a * TS)
    g = (1 - ea) / (a * J)
    q = 2 * math.pi / 8192
    rng = np.random.default_rng(seed)
    n = int(round(t_end / TS))
    w = 0.0
    pos = 0.0
    last = 0
    rows = np.empty((n, 3))
    for k in range(n):
        t = k * TS
        cnt = math.floor(pos / q)
        y = (cnt - last) * q / TS
        last = cnt
        if t >= t_noise:
            y += rng.normal(0.0, SIGMA)
        u = ctrl.step(SPEED_REF - y, torque_max)
        rows[k] = (t, w, u)
        tl = T_LOAD if t >= t_load else 0.0
        w_next = ea * w + g * (u - tl)
        pos += 0.5 * (w + w_next) * TS   # exact enough: w is nearly linear over 1 ms
        w = w_next
    return rows


def figures(numden, torque_max):
    r = closed_loop(numden, torque_max)
    t, w, u = r.T
    load = (t >= 1.0) & (t < 3.0)
    i_min = np.argmax(load) + np.argmin(w[load])
    settled = (t >= 2.5) & (t < 3.0)
    noisy = t >= 3.5
    return {
        "min_speed_rpm": w[i_min] * RPM,
        "dip_rpm": (SPEED_REF - w[i_min]) * RPM,
        "t_min": t[i_min] - 1.0,
        "ss_error_rpm": (SPEED_REF - w[settled].mean()) * RPM,
        "torque_std": u[noisy].std(),
        "speed_std_rpm": w[noisy].std() * RPM,
        "torque_peak": np.abs(u[load]).max(),
    }


@pytest.fixture(scope="module")
def numbers():
    tmax = load_preset("default").limits.torque_max
    return {name: {"margins": margins(nd), "dmargins": discrete_margins(nd),
                   "loop": figures(nd, tmax)}
            for name, nd in (("eq22", EQ22), ("eq23", EQ23))}


def test_margins_match_design_finding(numbers):
    gm23, pm23, _, _ = numbers["eq23"]["margins"]
    gm22, pm22, _, _ = numbers["eq22"]["margins"]
    assert gm23 == pytest.approx(30.8, abs=0.3) and pm23 == pytest.approx(70.7, abs=0.5)
    assert math.isinf(gm22) and pm22 == pytest.approx(56.9, abs=0.5)
    # Table 1 printed Kmu1 at 31 dB: that is eq. 23, not eq. 22.
    assert abs(gm23 - 31.0) < 1.0


def test_eq23_rejects_load_eq22_rejects_noise(numbers):
    l22 = numbers["eq22"]["loop"]
    l23 = numbers["eq23"]["loop"]
    # Load: eq. 23 keeps far more speed (DESIGN: ~590 rpm vs ~124 rpm).
    assert 500 < l23["min_speed_rpm"] < 700
    assert l22["min_speed_rpm"] < 250
    # Noise: eq. 22 passes far less of it into the torque (DESIGN: ~0.4 vs ~1.1 N m).
    assert l22["torque_std"] == pytest.approx(0.4, abs=0.15)
    assert l23["torque_std"] == pytest.approx(1.1, abs=0.3)
    assert l22["torque_std"] < 0.5 * l23["torque_std"]


def test_presets_follow_the_computed_assignment(numbers):
    for name in ("paper-swapped", "paper"):
        p = load_preset(name)
        np.testing.assert_allclose(p.K1.sys.dcgain(), ContinuousLti.from_tf(*EQ23).dcgain())
        np.testing.assert_allclose(p.K2.sys.dcgain(), ContinuousLti.from_tf(*EQ22).dcgain())


def render(numbers) -> str:
    def row(name, label):
        gm, pm, wpc, wgc = numbers[name]["margins"]
        dgm, dpm, dwgc = numbers[name]["dmargins"]
        lp = numbers[name]["loop"]
        gm_s = "inf" if math.isinf(gm) else f"{gm:.1f}"
        dgm_s = "inf" if math.isinf(dgm) else f"{dgm:.1f}"
        return (f"| {label} | {gm_s} | {pm:.1f} | {wgc:.1f} | {dgm_s} | {dpm:.1f} | "
                f"{lp['min_speed_rpm']:.0f} | {lp['t_min'] * 1e3:.0f} | {lp['ss_error_rpm']:.2f} | "
                f"{lp['torque_peak']:.1f} | {lp['torque_std']:.2f} | {lp['speed_std_rpm']:.1f} |")

    l22 = numbers["eq22"]["loop"]
    l23 = numbers["eq23"]["loop"]
    return f"""# Which published controller is K1? (DESIGN finding 1)

Generated by `python tests/controller/test_controller_labels.py`; the same
numbers are asserted by that test module. Do not edit by hand.

Plant: G(s) = k/(s + a), k = 1/J = {1 / J:.0f}, a = fv/J = {FV / J:.3f} rad/s.
Closed loop: the ECU's own speed-controller code (Tustin at Ts = {TS * 1e3:.0f} ms,
torque limit {load_preset("default").limits.torque_max:.0f} N·m with clamping anti-windup) around an exact-ZOH
mechanical model with M-method speed quantisation (0.767 rad/s); speed
reference {SPEED_REF:.2f} rad/s (1450 rpm) stepped from rest at t = 0, rated load
{T_LOAD} N·m at t = 1 s, speed-sensor noise N(0, σ = {SIGMA:.0f} rad/s) from t = 3 s.
Continuous margins with `control.margin(G*K)`; discrete margins of
ZOH(G)·Tustin(K).

| controller | GM (dB) | PM (°) | ω_gc (rad/s) | GM_d (dB) | PM_d (°) | min speed after load (rpm) | at (ms after step) | steady error (rpm) | peak torque (N·m) | torque std under noise (N·m) | speed std under noise (rpm) |
|---|---|---|---|---|---|---|---|---|---|---|---|
{row("eq23", "eq. 23 (printed Kμ2)")}
{row("eq22", "eq. 22 (printed Kμ1)")}

Paper, Table 1: Kμ1 66.5° / 31 dB, Kμ2 66.8° / 44.4 dB.

## Decision

- The printed Kμ1 row (31 dB) matches **eq. 23** ({numbers["eq23"]["margins"][0]:.1f} dB), not eq. 22
  (infinite gain margin).
- Under the rated load step eq. 23 holds the speed at {l23["min_speed_rpm"]:.0f} rpm at the
  lowest, eq. 22 lets it fall to {l22["min_speed_rpm"]:.0f} rpm: eq. 23 is the
  disturbance-rejecting controller, the role the paper's text gives Kμ1.
- Under the sensor noise eq. 22 puts {l22["torque_std"]:.2f} N·m (std) into the torque
  reference against {l23["torque_std"]:.2f} N·m for eq. 23: eq. 22 removes the noise ripple,
  the role the text gives Kμ2.

So the labels of eq. 22 and eq. 23 are taken as swapped: **K1 (nominal) =
eq. 23, K2 (sensor-fault mode) = eq. 22**, in both the `paper` and the
`paper-swapped` presets (`controller/presets/*.toml`, with labels that say which
equation each one is). Neither controller has an integrator (DESIGN finding
2): the steady speed error under rated load stays at a few tenths of an rpm
to a few rpm.
"""


if __name__ == "__main__":
    root = Path(__file__).resolve().parents[2]
    tmax = load_preset("default").limits.torque_max
    nums = {name: {"margins": margins(nd), "dmargins": discrete_margins(nd),
                   "loop": figures(nd, tmax)} for name, nd in (("eq22", EQ22), ("eq23", EQ23))}
    out = root / "docs" / "controller-labels.md"
    out.write_text(render(nums), encoding="utf-8")
    print(f"wrote {out.relative_to(root)}")
    sys.exit(0)
