"""Discretisation of K1/K2 against python-control, anti-windup, bump measurement."""

from __future__ import annotations

import control as ct
import numpy as np
import pytest

from controller.preset import load_preset
from controller.speed_control import (
    ContinuousLti,
    Discretisation,
    DiscreteLti,
    LtiRunner,
    SpeedController,
    SpeedControllerPair,
    tracking_gain,
)

TS = 1e-3
EQ22 = ([15.84, 116.0, 2.573], [1.0, 88.16, 3.604, 0.03654])
EQ23 = ([8.478, 7.833e4, 5.761e5], [1.0, 890.5, 2.834e5, 5305.0])


def _run(sys: DiscreteLti, u: np.ndarray) -> np.ndarray:
    r = LtiRunner(sys)
    return np.array([r.step1((float(x),)) for x in u])


@pytest.mark.parametrize("numden", [EQ22, EQ23], ids=["eq22", "eq23"])
@pytest.mark.parametrize("method", [Discretisation.TUSTIN, Discretisation.ZOH])
def test_discretisation_matches_control_sample_system(numden, method):
    num, den = numden
    ours = DiscreteLti.from_continuous(ContinuousLti.from_tf(num, den), TS, method)
    ref = ct.sample_system(ct.tf(num, den), TS, method=method.value)
    rng = np.random.default_rng(3)
    u = rng.normal(size=400)
    t = np.arange(u.size) * TS
    y_ref = ct.forced_response(ref, T=t, U=u).outputs
    y = _run(ours, u)
    np.testing.assert_allclose(y, y_ref, rtol=1e-7, atol=1e-9 * np.max(np.abs(y_ref)))


def test_tustin_frequency_response_close_to_continuous_below_crossover():
    num, den = EQ23
    d = DiscreteLti.from_continuous(ContinuousLti.from_tf(num, den), TS)
    A, B, C, D = (np.asarray(x) for x in (d.Ad, d.Bd, d.Cd, d.Dd))
    for w in (1.0, 30.0, 100.0):
        z = np.exp(1j * w * TS)
        hd = (C @ np.linalg.solve(z * np.eye(3) - A, B) + D)[0, 0]
        hc = np.polyval(num, 1j * w) / np.polyval(den, 1j * w)
        assert abs(hd - hc) / abs(hc) < 0.01


def test_saturation_and_anti_windup_recovery():
    # An integrator-like controller (pole near 0) driven by a large error.
    sys = DiscreteLti.from_continuous(ContinuousLti.from_tf([10.0, 50.0], [1.0, 1e-3]), TS)
    clamp = SpeedController(sys, anti_windup=True)
    free = SpeedController(sys, anti_windup=False)
    for _ in range(2000):
        assert abs(clamp.step(20.0, 70.0)) <= 70.0
        free.step(20.0, 70.0)
    assert free.torque_unsat > 5 * clamp.torque_unsat
    # After the error reverses, the clamped one leaves saturation first.
    n_clamp = n_free = None
    for k in range(5000):
        if clamp.step(-1.0, 70.0) < 70.0 and n_clamp is None:
            n_clamp = k
        if free.step(-1.0, 70.0) < 70.0 and n_free is None:
            n_free = k
    assert n_clamp is not None and (n_free is None or n_clamp < n_free)


def test_bump_is_torque_step_at_switch():
    p = load_preset("default")
    pair = SpeedControllerPair(DiscreteLti.from_continuous(p.K1.sys, TS),
                               DiscreteLti.from_continuous(p.K2.sys, TS))
    for _ in range(50):
        pair.step(1.0, 100.0, 1)
    t2 = pair.step(1.0, 100.0, 2)
    assert pair.bump == pytest.approx(t2 - pair.k1.torque)
    assert pair.k1.torque != pytest.approx(t2)
    # Both controllers ran on the same error all the time.
    ref1 = _run(DiscreteLti.from_continuous(p.K1.sys, TS), np.ones(51))
    assert pair.k1.torque == pytest.approx(ref1[-1])


def test_tracking_makes_the_switch_bumpless_for_integrating_controllers():
    """Two near-integrating controllers: without tracking the idle one never builds up the
    torque the load needs, so the switch steps the torque; with tracking it takes over."""
    from controller.speed_control import (ContinuousLti, DiscreteLti, SpeedControllerPair,
                                          tracking_gain)

    Ts = 1e-3
    k1 = DiscreteLti.from_continuous(ContinuousLti.from_tf([2.0, 40.0], [1.0, 1e-3]), Ts)
    k2 = DiscreteLti.from_continuous(ContinuousLti.from_tf([0.5, 5.0], [1.0, 1e-3]), Ts)
    # the tracking loop's poles are where they were placed
    gain = tracking_gain(k2, 20.0)
    A, C = np.array(k2.Ad), np.array(k2.Cd)
    np.testing.assert_allclose(np.linalg.eigvals(A - np.outer(gain, C[0])), np.exp(-20.0 * Ts),
                               rtol=1e-9)

    def bump(tracking: float) -> float:
        pair = SpeedControllerPair(k1, k2, tracking_bandwidth=tracking)
        J, T_load, w = 0.01, 30.0, 0.0
        for k in range(4000):
            active = 1 if k < 3000 else 2
            torque = pair.step(-w, 100.0, active)
            w += Ts * (torque - T_load) / J
        return abs(pair.bump)

    assert bump(0.0) > 10.0      # the idle K2 sat near zero: a 30 N·m class step
    assert bump(20.0) < 0.05 * bump(0.0)


@pytest.mark.parametrize("n", [0, 1, 2, 3, 4])
@pytest.mark.parametrize("m", [1, 2])
def test_unrolled_runner_paths_are_bit_identical_to_the_generic_loop(n, m):
    # The float-argument paths are unrolled for 2 and 3 states; they must add
    # in the generic loop's order, so every output and state is the same bits.
    rng = np.random.default_rng(10 * n + m)
    sys = DiscreteLti(
        tuple(tuple(rng.normal(scale=0.5, size=n)) for _ in range(n)),
        tuple(tuple(rng.normal(size=m)) for _ in range(n)),
        (tuple(rng.normal(size=n)),) if n else (),
        (tuple(rng.normal(size=m)),), 1e-3, Discretisation.TUSTIN)
    generic = LtiRunner(sys)
    fast = LtiRunner(sys)
    fused = LtiRunner(sys)
    gain = tuple(rng.normal(size=n))
    for u in rng.normal(scale=100.0, size=(200, m)):
        u = tuple(float(v) for v in u)
        if m == 1:
            y = fast.output_scalar(u[0])
            fast.update_scalar(u[0])
            assert fused.step_scalar(u[0]) == y
        else:
            y = fast.output_pair(*u)
            fast.update_pair(*u)
            fused.step1(u)
        assert y == generic.step1(u)
        for r in (fast, fused):
            r.add_scaled(gain, u[0])
        generic.x = [x + g * u[0] for x, g in zip(generic.x, gain)]
        assert fast.x == generic.x
        assert fused.x == generic.x


# --- the numpy conversions against scipy.signal (the ECU's start-up imports no scipy)


def _preset_tfs():
    import tomllib
    from pathlib import Path

    found = []

    def walk(node):
        if isinstance(node, dict):
            if "num" in node and "den" in node:
                found.append((node["num"], node["den"]))
            for v in node.values():
                walk(v)

    for f in sorted(Path(__file__).resolve().parents[2].joinpath("controller", "presets").glob("*.toml")):
        walk(tomllib.loads(f.read_text()))
    return found


def _random_tfs(count=40, seed=3):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        n = int(rng.integers(1, 5))
        out.append((list(rng.standard_normal(int(rng.integers(1, n + 2)))),
                    [float(rng.uniform(0.5, 2.0))] + list(rng.standard_normal(n))))
    return out


EDGE_TFS = [([0.0], [1.0, 2.0]), ([0.0, 0.0, 1.0], [1.0, 2.0, 3.0]), ([2.0], [0.0, 1.0, 2.0]),
            ([3.0], [2.0]), ([1.0, 2.0, 3.0], [4.0, 5.0, 6.0])]


@pytest.mark.parametrize("num, den", _preset_tfs() + _random_tfs() + EDGE_TFS)
def test_realisation_and_tustin_equal_scipy_bit_for_bit(num, den):
    """Same operations as scipy.signal's tf2ss and bilinear cont2discrete, so equal to the bit
    (both call LAPACK's gesv on the same matrices; a different sequence would show here)."""
    import warnings

    import scipy.signal

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # scipy's BadCoefficients on leading zeros
        ref = scipy.signal.tf2ss(num, den)
    sys = ContinuousLti.from_tf(num, den)
    for got, want in zip(sys.arrays(), ref):
        np.testing.assert_array_equal(got, np.atleast_2d(want))
    d = DiscreteLti.from_continuous(sys, 1e-3, Discretisation.TUSTIN)
    ref_d = scipy.signal.cont2discrete(ref, 1e-3, method="bilinear")[:4]
    for got, want in zip((d.Ad, d.Bd, d.Cd, d.Dd), ref_d):
        np.testing.assert_array_equal(np.array(got), want)


@pytest.mark.parametrize("num, den", _random_tfs(10, seed=5))
def test_zoh_matches_scipy(num, den):
    import scipy.signal

    sys = ContinuousLti.from_tf(num, den)
    d = DiscreteLti.from_continuous(sys, 1e-3, Discretisation.ZOH)
    ref = scipy.signal.cont2discrete(tuple(sys.arrays()), 1e-3, method="zoh")[:4]
    for got, want in zip((d.Ad, d.Bd, d.Cd, d.Dd), ref):
        np.testing.assert_allclose(np.array(got), want, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("name", ["default", "designed", "paper", "paper-swapped"])
@pytest.mark.parametrize("which", ["K1", "K2"])
def test_tracking_gain_places_the_poles_and_equals_scipy(name, which):
    """The gain against scipy.signal.place_poles, and its poles against the request.

    The pole check is independent of both codes, and stated as a backward
    error, which needs no eigenvalue conditioning (K2's eigenvector matrix has
    cond ~4e9, so eig() of the closed loop moves its poles by 1e-5): each
    requested pole p is an exact eigenvalue of a matrix within
    100 n eps ||M|| of M = Ad - L Cd, i.e. sigma_min(p I - M) <= 100 n eps ||M||.
    """
    import scipy.signal

    preset = load_preset(name)
    d = DiscreteLti.from_continuous(getattr(preset, which).sys, 1e-3, preset.method)
    bw = 20.0
    L = np.array(tracking_gain(d, bw))
    A, C = np.array(d.Ad), np.array(d.Cd)
    n = A.shape[0]
    want = np.exp(-bw * 1e-3 * (1.0 + 0.5 * np.arange(n)))
    ref = scipy.signal.place_poles(A.T, C.T, want).gain_matrix.T[:, 0]
    np.testing.assert_allclose(L, ref, rtol=1e-14, atol=0.0)
    M = A - np.outer(L, C[0])
    bound = 100 * n * np.finfo(float).eps * np.linalg.norm(M, 2)
    for p in want:
        assert np.linalg.svd(p * np.eye(n) - M, compute_uv=False)[-1] <= bound


def test_ecu_start_up_imports_no_scipy():
    """``drive-ecu run`` builds the core from a preset without scipy (a start-up cost of
    seconds on a host and a minute in a slow guest). Checked in a fresh interpreter."""
    import subprocess
    import sys

    # as controller/cli.py does first: python-can would import asammdf (and
    # pandas, pyarrow) at `import can` where the [mf4] extra is installed
    code = ("import sys; from dbc.logformats import defer_asammdf; defer_asammdf();"
            "import controller.node, controller.core, controller.preset, dbc;"
            "from controller.core import EcuCore; from controller.preset import load_preset;"
            "EcuCore(load_preset('default'), dbc.load_contract(), 1e-3);"
            "heavy = sorted(m for m in sys.modules if m.split('.')[0] in "
            "('scipy', 'control', 'matplotlib', 'slycot', 'pyarrow', 'rerun'));"
            "print(' '.join(heavy))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
