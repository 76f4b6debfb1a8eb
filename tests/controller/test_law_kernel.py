"""The compiled control law against the object path, bit for bit.

controller/law_kernel.py promises the signals of ``EcuCore(law="python")``
(the objects of foc, speed_control, fdi, ftc and safety) to the last bit,
both as numba's machine code and as its Python source run by CPython. Here
three cores take the same inputs: random feedback sequences (missing and
stale frames, implausible ones, set-point, mode and enable changes, reset
requests, overspeed and overcurrent trips, alarms) on every shipped preset
and on a variant that switches on the branches the shipped ones leave off,
and the inputs the columnar replay gives the core for the golden log. Every
EcuSignals field and status_due must be ``==``; the coverage of each run
(states, controllers, alarms, reasons) is asserted too, so that a run that
never reaches a branch cannot pass for one that does.
"""

from __future__ import annotations

import argparse
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

import controller.core as core_module
from controller import law_kernel, replay
from controller.core import EcuCore
from controller.ftc import ActiveController, ControllerMode, SwitchReason
from controller.preset import load_preset, parse_preset
from controller.safety import EcuState, FaultCode
from dbc import FrameStatus, load_contract

REPO = Path(__file__).resolve().parents[2]
GOLDEN = REPO / "tests" / "data" / "replay" / "golden-short-noise.log.gz"
CONTRACT = load_contract()
TS = 1e-3


def test_kernel_is_compiled():
    # numba is a dependency: without it the ECU silently loses the kernel's speed
    import os

    if os.environ.get("NUMBA_DISABLE_JIT", "0") == "0":
        assert law_kernel.COMPILED


def test_enum_values_match_the_intenums():
    k = law_kernel
    assert [k.INIT, k.MAGNETISING, k.RUN, k.SAFE_STATE, k.DISABLED] == \
        [int(s) for s in (EcuState.INIT, EcuState.MAGNETISING, EcuState.RUN,
                          EcuState.SAFE_STATE, EcuState.DISABLED)]
    assert [k.FAULT_NONE, k.ENCODER_TIMEOUT, k.CURRENT_TIMEOUT, k.OVERSPEED, k.OVERCURRENT] == \
        [int(f) for f in (FaultCode.NONE, FaultCode.ENCODER_TIMEOUT, FaultCode.CURRENT_TIMEOUT,
                          FaultCode.OVERSPEED, FaultCode.OVERCURRENT)]
    assert [k.R_NONE, k.R_BELOW, k.R_HOLDING, k.R_HOLD_ELAPSED, k.R_CLEAR_ELAPSED, k.R_FORCED,
            k.R_SAFE_STATE] == [int(r) for r in SwitchReason]
    assert [k.MODE_FTC, k.MODE_FORCE_K1, k.MODE_FORCE_K2] == [int(m) for m in ControllerMode]
    assert k.STATUS_EVERY == core_module.STATUS_EVERY
    assert k.N_SIGNALS == len(core_module.EcuSignals._fields)


def test_torque_limit_power_is_cpythons(python_source):
    # the core writes rest ** 0.5: CPython calls the C library's pow, which
    # differs from sqrt (numba's own ** 0.5) in about one argument in a thousand
    rng = np.random.default_rng(1)
    P = np.zeros(law_kernel.P_FIXED)
    P[law_kernel.P_CURRENT_MAX] = 30.0
    P[law_kernel.P_PSI_MIN] = 0.05
    P[law_kernel.P_K_T] = 1.0
    P[law_kernel.P_TORQUE_MAX] = 1e9  # never the smaller one here
    args = [(float(rng.uniform(0.0, 1.5)), float(rng.uniform(0.0, 30.0))) for _ in range(20000)]
    expected = []
    for psi, i_sd in args:
        rest = 900.0 - i_sd * i_sd
        expected.append(1.0 * max(psi, 0.05) * (rest ** 0.5 if rest > 0.0 else 0.0))
    sqrt_form = [1.0 * max(psi, 0.05) * math.sqrt(900.0 - i * i) for psi, i in args]
    assert sqrt_form != expected  # the case exists
    assert [law_kernel.torque_limit(P, *a) for a in args] == expected
    assert [python_source.torque_limit(P, *a) for a in args] == expected


def test_fsum_port_is_math_fsum(python_source):
    # sums whose naive result is off: cancellation, wide exponents, many terms
    rng = np.random.default_rng(5)
    n = 40
    P = np.zeros(law_kernel.P_FIXED)
    P[law_kernel.P_RMS_BUF] = 0
    P[law_kernel.P_FSUM_PARTIALS] = n
    P[law_kernel.P_FDI_WINDOW] = n
    fsum = law_kernel.fsum_window
    for _ in range(300):
        v = rng.standard_normal(n) * 10.0 ** rng.integers(-20, 20, n)
        v[rng.integers(0, n)] = -v.sum()
        S = np.concatenate([v, np.zeros(n + 2)])
        assert fsum(P, S) == math.fsum(v.tolist())
        assert python_source.fsum_window(P, S) == math.fsum(v.tolist())


# --------------------------------------------------------------- the three laws

@pytest.fixture(scope="module")
def python_source():
    """controller/law_kernel.py loaded afresh with ``dbc.jit.compiled`` the identity: its source, run by CPython."""
    import importlib.util
    import sys

    import dbc.jit

    spec = importlib.util.spec_from_file_location("law_kernel_python_source", law_kernel.__file__)
    mod = importlib.util.module_from_spec(spec)
    saved = dbc.jit.compiled
    dbc.jit.compiled = lambda fn: fn
    sys.modules[spec.name] = mod  # its dataclass looks its module up
    try:
        spec.loader.exec_module(mod)
    finally:
        dbc.jit.compiled = saved
        del sys.modules[spec.name]
    assert not mod.COMPILED and not hasattr(mod.law_period, "py_func")
    return mod


def _cores(preset, python_source, window=0):
    """The object path, the compiled kernel, the kernel's Python source: three cores alike."""
    python_core = EcuCore(preset, CONTRACT, TS, freshness_window=window, law="kernel")
    python_core._law_period = python_source.law_period
    python_core.law = "kernel source"
    return (EcuCore(preset, CONTRACT, TS, freshness_window=window, law="python"),
            EcuCore(preset, CONTRACT, TS, freshness_window=window, law="kernel"),
            python_core)


def _run_equal(cores, inputs):
    """Step every core on *inputs*; assert the signals and status_due equal; the reference signals."""
    ref, *others = cores
    out = []
    for k, args in enumerate(inputs):
        sig, due = ref.step_checked(*args)
        for other in others:
            s2, d2 = other.step_checked(*args)
            if s2 != sig or d2 != due:
                diff = [(f, a, b) for f, a, b in zip(sig._fields, sig, s2) if a != b]
                raise AssertionError(f"period {k} ({other.law}): {diff}, due {due} {d2}")
            # == on floats would take 0.0 for -0.0: the bits too
            assert np.array(s2).tobytes() == np.array(sig).tobytes(), k
        out.append(sig)
    # the state read by hello(), the properties and the tests agrees too
    hello = ref.hello(1.0).data  # each core's first EcuStatus: the same alive counter
    for other in others:
        assert other.state is ref.state and other.fault_code is ref.fault_code
        assert other.reason is ref.reason and other.ftc.active is ref.ftc.active
        assert other.torque_ref == ref.torque_ref
        assert other.torque_applied == ref.torque_applied
        assert other.safety.refused_resets == ref.safety.refused_resets
        assert other.safety.encoder.missing == ref.safety.encoder.missing
        assert other.safety.currents.seen == ref.safety.currents.seen
        assert other.speed.k1.torque == ref.speed.k1.torque
        assert other.speed.k2.x == ref.speed.k2.runner.x
        assert other.speed.bump == ref.speed.bump
        assert other.hello(1.0).data == hello
    return out


# ----------------------------------------------------------------- random inputs

def random_inputs(preset, seed, n=900, t0=-0.05):
    """step_checked arguments of *n* periods: a drive pushed through every state and decision."""
    rng = np.random.default_rng(seed)
    sp = preset.safety
    cpr = preset.foc.encoder_counts_per_rev
    speed = 0.0
    pos = 0.0
    sref = 100.0
    flux = 1.0
    enable = 1.0
    mode = 0.0
    fdi_en = 1.0
    reset_left = 0
    noise = 0.0
    drop_until = -1
    enable_at = -1
    noisy_from = int(rng.integers(200, n - 250))  # one sure sensor-fault spell of 200 periods
    # a FORCE_K1 and a FORCE_K2 spell of 60 periods each, somewhere after the start
    forced = {int(m): int(rng.integers(100, n - 60)) // 10 * 10 for m in (1, 2)}
    spike_at = set(rng.integers(150, n, 2).tolist())
    oc_at = set(rng.integers(150, n, 1).tolist())
    out = []
    for k in range(n):
        t = round(k * TS + t0, 9)
        if rng.random() < 0.01:
            noise = float(rng.choice([0.0, 2.0, 20.0, 20.0]))  # the sensor fault comes and goes
        speed += 0.05 * (sref - speed) + rng.normal(0.0, 0.3)
        sigma = 20.0 if noisy_from <= k < noisy_from + 200 else noise
        meas = speed + rng.normal(0.0, sigma)
        if k in spike_at:
            meas = sp.speed_max * 1.5
        pos = (pos + speed * TS * cpr / (2 * math.pi)) % 65536
        count = float(int(pos))
        if rng.random() < 0.01:
            count = float(int(rng.integers(0, 65536)))  # a position jump
        fresh_c, fresh_f = k % 15, k % 16
        encoder = (round(meas, 2), count, fresh_c, fresh_f)
        if rng.random() < 0.01:
            encoder = (encoder[0], count, (k + 7) % 15, (k + 3) % 16)  # stale
        w = 331.4 * t
        amp = float(rng.uniform(1.0, 20.0))
        ia = amp * math.cos(w)
        ib = amp * math.cos(w - 2.0 * math.pi / 3.0)
        ic = -ia - ib + rng.normal(0.0, 0.01)
        if k in oc_at:
            ia, ib, ic = sp.current_trip * 1.2, -sp.current_trip * 0.6, -sp.current_trip * 0.6
        if rng.random() < 0.01:
            ic += 10.0  # current-sum violation
        currents = (ia, ib, ic, fresh_c, fresh_f)
        if rng.random() < 0.003:
            drop_until = k + int(rng.integers(1, 2 * sp.feedback_timeout_periods))
        lost = k <= drop_until
        if lost or rng.random() < 0.05:
            encoder = None
        if (lost and rng.random() < 0.5) or rng.random() < 0.05:
            currents = None
        setpoints = ()
        if k % 10 == 0:
            u = rng.random()
            if k >= enable_at:
                enable = 1.0  # a disabled spell lasts 20..60 periods
            if u < 0.15:
                sref = float(rng.uniform(-200.0, 200.0))
            elif u < 0.2:
                flux = float(rng.uniform(0.3, 1.2))
            elif u < 0.23:
                enable = 0.0
                enable_at = k + int(rng.integers(20, 60))
            elif u < 0.3:
                mode = float(rng.choice([0, 0, 1, 2]))
            elif u < 0.33:
                fdi_en = 0.0 if fdi_en and rng.random() < 0.5 else 1.0
            elif u < 0.5:
                reset_left = int(rng.integers(3, 6))
            for m, start in forced.items():
                if k == start:
                    mode = float(m)
                elif k == start + 60:
                    mode = 0.0
            reset = 1.0 if reset_left > 0 else 0.0
            reset_left -= 1
            setpoints = ((sref, flux, enable, mode, fdi_en, reset),)
        rejects = (FrameStatus.WRONG_CRC,) if rng.random() < 0.02 else ()
        out.append((t, None if encoder is None else encoder,
                    None if currents is None else currents, setpoints, rejects))
    return out


def _preset(name, **changes):
    """A shipped preset with a short alarm hold (30 ms: the random runs switch to K2) and *changes*."""
    doc = tomllib.loads((REPO / "controller" / "presets" / f"{name}.toml").read_text())
    doc.setdefault("ftc", {})["hold_time"] = 0.03
    for key, value in changes.items():
        section, field = key.split("__")
        doc.setdefault(section, {})[field] = value
    return parse_preset(doc, f"{name}.toml")


PRESETS = {name: (lambda name=name: _preset(name))
           for name in ("default", "designed", "paper", "paper-swapped")}
# the branches the shipped presets leave off: orientation by the speed
# observer in K2 mode, the estimated FDI torque, a clear time, no anti-windup
PRESETS["variant"] = lambda: _preset(
    "paper", foc__orientation_speed="observer_when_k2", fdi__torque_input="estimated",
    ftc__clear_time=0.02, speed_controller__anti_windup="none",
    speed_controller__tracking_bandwidth=15.0)


def _coverage(sigs):
    return {
        "states": {int(s.state) for s in sigs},
        "active": {int(s.active_controller) for s in sigs},
        "alarm": {s.alarm for s in sigs},
        "reasons": {int(s.switch_reason) for s in sigs},
        "faults": {int(s.fault_code) for s in sigs},
        "enable": {s.enable for s in sigs},
        # both controllers on the same torque limit (else two controllers never agree to the bit)
        "limited": any(s.torque_k1 == s.torque_k2 != 0.0 for s in sigs),
    }


@pytest.mark.parametrize("preset_name", sorted(PRESETS))
def test_random_inputs_bit_for_bit(preset_name, python_source):
    preset = PRESETS[preset_name]()
    sigs = []
    for seed in (1, 2, 3):  # fresh cores for each seed
        sigs += _run_equal(_cores(preset, python_source), random_inputs(preset, seed))
    cov = _coverage(sigs)
    # the runs went through the states and decisions (else they prove little)
    assert cov["states"] == {int(s) for s in EcuState} - {int(EcuState.INIT)}, cov
    assert cov["active"] == {1, 2}, cov
    assert cov["alarm"] == {0.0, 1.0}, cov
    assert cov["enable"] == {0.0, 1.0}, cov
    assert {int(SwitchReason.FORCED_BY_BENCH), int(SwitchReason.ALARM_HOLD_ELAPSED),
            int(SwitchReason.RESIDUAL_ABOVE_THRESHOLD_HOLDING)} <= cov["reasons"], cov
    if PRESETS[preset_name]().ftc.clear_time is not None:
        assert int(SwitchReason.CLEAR_TIME_ELAPSED) in cov["reasons"], cov
    assert len(cov["faults"]) >= 3, cov
    assert cov["limited"], cov


def test_random_inputs_realtime_freshness_window(python_source):
    # the realtime node's window (stale frames re-anchored) takes the same law
    preset = load_preset("default")
    cores = _cores(preset, python_source, preset.safety.freshness_window_periods)
    _run_equal(cores, random_inputs(preset, 11, n=600))


# --------------------------------------------------------------------- golden log

def _golden_inputs(tmp_path, monkeypatch):
    """The step_checked calls of the columnar replay of the golden log, and its core."""
    calls = []
    seen = {}
    original = EcuCore.step_checked

    def recording(self, *args):
        seen["core"] = self
        calls.append(args)
        return original(self, *args)

    monkeypatch.setattr(EcuCore, "step_checked", recording)
    parser = argparse.ArgumentParser()
    replay.add_arguments(parser)
    code = replay.main(parser.parse_args([str(GOLDEN), "--out", str(tmp_path / "out")]))
    monkeypatch.setattr(EcuCore, "step_checked", original)
    assert code == 0 and len(calls) == 3800
    return seen["core"], calls


def test_golden_log_bit_for_bit(tmp_path, monkeypatch, python_source):
    core, calls = _golden_inputs(tmp_path, monkeypatch)
    window = core._fresh_enc.window
    cores = _cores(core.preset, python_source, window)
    sigs = _run_equal(cores, calls)
    # the log's story: magnetising, run, the alarm, the switch to K2 near 3 s
    assert sigs[0].state == float(EcuState.MAGNETISING)
    assert sigs[-1].active_controller == float(ActiveController.K2)
    assert max(s.alarm for s in sigs) == 1.0


def test_warm_up_compiles_the_signature_the_periods_use(tmp_path, monkeypatch):
    # a period whose argument types differ from the warm-up's would compile
    # a second specialisation in the middle of a run (seconds, in a realtime loop)
    if not law_kernel.COMPILED:
        pytest.skip("numba disabled: nothing is compiled")
    preset = load_preset("default")
    core = EcuCore(preset, CONTRACT, TS, law="kernel")
    warm = set(law_kernel.law_period.signatures)
    assert warm
    for args in random_inputs(preset, 4, n=600):
        core.step_checked(*args)
    _golden_inputs(tmp_path, monkeypatch)  # the columnar replay's core
    # and step() on packed frames, as the node runs it
    stepped = EcuCore(preset, CONTRACT, TS, law="kernel")
    tx = {n: CONTRACT.transmitter(n) for n in ("EncoderFeedback", "PhaseCurrents", "BenchSetpoint")}
    for k in range(30):
        t = k * TS - 0.01
        frames = [tx["EncoderFeedback"].pack({"Position": 3 * k, "Speed": 20.0, "Edges": 3},
                                             timestamp=t),
                  tx["PhaseCurrents"].pack({"Ia": 2.0, "Ib": -1.0, "Ic": -1.0}, timestamp=t)]
        if k % 10 == 0:
            frames.append(tx["BenchSetpoint"].pack(
                {"SpeedRef": 20.0, "FluxRef": 1.0, "Enable": 1, "ResetSafeState": 0,
                 "ControllerMode": 2, "FdiEnable": 1}, timestamp=t))
        stepped.step(t, frames)
    assert stepped.state is EcuState.RUN and stepped.ftc.active is ActiveController.K2
    assert set(law_kernel.law_period.signatures) == warm
