"""Preset ranges (controller.preset.preset_ranges): a value inside its range builds an ECU
core that steps without raising and sends commands inside the DBC and the preset's
limits, with the safe state reached within its stated bounds; a value outside is
refused at load time, one line naming the file, the key, the value and the range."""

from __future__ import annotations

import copy
import math
import tomllib

import pytest
from hypothesis import HealthCheck, Phase, assume, given, settings
from hypothesis import strategies as st

from controller.core import EcuCore
from controller.preset import (
    CONTROL_PERIODS,
    MAX_FEEDBACK_TIMEOUT_PERIODS,
    PRESET_DIR,
    SAFE_STOP_TIME,
    PresetError,
    parse_preset,
    preset_ranges,
)
from controller.safety import EcuState
from dbc import load_contract

CONTRACT = load_contract()
DEFAULT_DOC = tomllib.loads((PRESET_DIR / "default.toml").read_text(encoding="utf-8"))
PAPER_DOC = tomllib.loads((PRESET_DIR / "paper.toml").read_text(encoding="utf-8"))
RANGES = preset_ranges()
SETTINGS = settings(max_examples=40, deadline=None,
                    # no shrinking: the draws are labelled and printed; shrinking a
                    # 10 000-period ramp takes minutes
                    phases=[Phase.explicit, Phase.reuse, Phase.generate],
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
#: keys held as integers (the rest are floats)
INT_KEYS = {"motor.p", "foc.encoder_counts_per_rev", "foc.encoder_counter_bits",
            "safety.feedback_timeout_periods", "safety.max_delta_counter",
            "safety.freshness_window_periods"}


def _sig(message, name):
    return next(s for s in CONTRACT.message(message).signals if s.name == name)


def _set(doc, key, value):
    *tables, last = key.split(".")
    for t in tables:
        doc = doc.setdefault(t, {})
    doc[last] = value


def _refused(doc, key):
    with pytest.raises(PresetError) as info:
        parse_preset(doc, source="bad.toml")
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith(f"bad.toml: {key}"), msg
    return msg


# ---------------------------------------------------------------- the findings of issue 16

@pytest.mark.parametrize("key, value, words", [
    # a protection switched off
    ("safety.torque_ramp_rate", 1e-300, "zero torque"),
    ("safety.feedback_timeout_periods", 2**63 - 1, "safe state"),
    ("safety.current_trip", 40.0, "can never fire"),
    ("safety.speed_max", 400.0, "can never fire"),
    ("limits.current_max", 40.0, "DriveCommand"),
    # validated, but could not be built or made step() raise
    ("ftc.hold_time", 1e308, "day"),
    ("fdi.evaluation.window", 1e308, "window/Ts"),
    ("safety.max_delta_counter", 15, "alive counter"),
    ("motor.Lm", 1e308, "machine"),
    ("motor.Rr", 1e308, "machine"),
])
def test_the_issue_16_settings_are_refused_with_the_range_and_why(key, value, words):
    doc = copy.deepcopy(DEFAULT_DOC)
    _set(doc, key, value)
    msg = _refused(doc, key)
    assert f"{value if isinstance(value, int) else format(value, 'g')} is outside" in msg, msg
    assert words in msg, msg


def test_a_residual_matrix_entry_of_1e308_is_refused():
    doc = copy.deepcopy(DEFAULT_DOC)
    doc["fdi"]["residual"]["B"][0][0] = 1e308
    assert "outside" in _refused(doc, "fdi.residual.B")


def test_a_transfer_function_that_normalises_beyond_the_bound_is_refused():
    doc = copy.deepcopy(PAPER_DOC)
    doc["speed_controller"]["K1"]["den"][0] = 1e-9   # den[0] -> 1: num becomes 5.8e14
    msg = _refused(doc, "speed_controller.K1")
    assert "realised coefficient" in msg, msg


def test_the_ramp_bound_follows_torque_max():
    doc = copy.deepcopy(DEFAULT_DOC)
    _set(doc, "limits.torque_max", 20.0)
    _set(doc, "safety.torque_ramp_rate", 20.0 / SAFE_STOP_TIME)
    assert parse_preset(copy.deepcopy(doc), "ok.toml").safety.torque_ramp_rate == 20.0
    _set(doc, "limits.torque_max", 21.0)
    msg = _refused(doc, "safety.torque_ramp_rate")
    assert "limits.torque_max / 1 s = 21" in msg, msg


def test_trips_are_bounded_by_the_dbc_fields_not_by_literals():
    speed, phase = _sig("EncoderFeedback", "Speed"), _sig("PhaseCurrents", "Ia")
    isd = _sig("DriveCommand", "IsdRef")
    assert RANGES["safety.speed_max"].hi == pytest.approx(speed.maximum - speed.scale)
    assert RANGES["safety.current_trip"].hi == pytest.approx(phase.maximum - phase.scale)
    assert RANGES["limits.current_max"].hi == isd.maximum
    assert RANGES["safety.max_delta_counter"].hi == _sig("EncoderFeedback", "Counter").maximum


def _numeric_keys(doc, prefix=""):
    for k, v in doc.items():
        key = f"{prefix}.{k}" if prefix else k
        if isinstance(v, dict):
            yield from _numeric_keys(v, key)
        elif isinstance(v, (int, float)) and not isinstance(v, bool):
            yield key


@pytest.mark.parametrize("name", ["default", "designed", "paper", "paper-swapped"])
def test_every_number_of_the_shipped_presets_has_a_declared_range(name):
    doc = tomllib.loads((PRESET_DIR / f"{name}.toml").read_text(encoding="utf-8"))
    keys = set(_numeric_keys(doc))
    assert keys and keys <= set(RANGES), sorted(keys - set(RANGES))


# ---------------------------------------------------------------- inside the ranges

def _value_in(bound, key, values):
    lo = bound.lo(values) if callable(bound.lo) else bound.lo
    hi = bound.hi
    if key in INT_KEYS:
        return st.one_of(st.just(int(lo)), st.just(int(hi)), st.integers(int(lo), int(hi)))
    inner_lo = math.nextafter(lo, math.inf) if bound.lo_open else lo
    return st.one_of(st.just(inner_lo), st.just(hi),
                     st.floats(inner_lo, hi, allow_nan=False, allow_infinity=False))


#: drawn in this order, so a bound that depends on another key sees it
DRAWN = [k for k in RANGES if k != "safety.torque_ramp_rate"] + ["safety.torque_ramp_rate"]


def _fed_periods(core, n, t0, Ts, speed, position, currents, feed, until_off=False):
    """Step *core* n periods, with feedback frames if *feed*; the signals and DriveCommands.

    With *until_off* it stops at the first period that sends Enable = 0 and
    torque 0 (the safe state's end).
    """
    enc, cur = CONTRACT.transmitter("EncoderFeedback"), CONTRACT.transmitter("PhaseCurrents")
    rx = CONTRACT.receiver(names=["DriveCommand"])
    out = []
    for k in range(n):
        t = t0 + k * Ts
        frames = [] if not feed else [
            enc.pack({"Speed": speed, "Position": (position + 7 * k) % 65536, "Edges": 0},
                     timestamp=t),
            cur.pack(dict(zip(("Ia", "Ib", "Ic"), currents)), timestamp=t)]
        res = core.step(t, frames)
        cmd = next(f for f in res.frames if f.arbitration_id == CONTRACT.frame_id("DriveCommand"))
        out.append((core.state, res.signals, rx.check(cmd)))
        if until_off and out[-1][2].values.get("Enable") == 0 and res.signals.torque_ref == 0.0:
            break
    return out


@SETTINGS
@given(st.data())
def test_any_preset_inside_the_ranges_builds_steps_and_stops(data):
    doc = copy.deepcopy(DEFAULT_DOC)
    values: dict[str, float] = {}
    for key in DRAWN:
        v = data.draw(_value_in(RANGES[key], key, values), label=key)
        values[key] = v
        _set(doc, key, v)
    assume(values["motor.Lm"] ** 2 < values["motor.Ls"] * values["motor.Lr"])
    if data.draw(st.booleans(), label="integrated_speed"):
        doc["foc"] = {k: v for k, v in doc["foc"].items() if k != "angle_source"}
    # one coefficient of the residual generator's input matrix at any size the bound allows
    doc["fdi"]["residual"]["B"][0][1] = data.draw(st.sampled_from([1e12, -1e12, 0.0, 3.7]),
                                                  label="residual B[0][1]")
    preset = parse_preset(doc, source="drawn.toml")
    Ts = data.draw(st.sampled_from(CONTROL_PERIODS), label="Ts")
    core = EcuCore(preset, CONTRACT, Ts)
    lim, sp = preset.limits, preset.safety
    speed_sig, phase_sig = _sig("EncoderFeedback", "Speed"), _sig("PhaseCurrents", "Ia")
    speed = data.draw(st.floats(speed_sig.minimum, speed_sig.maximum), label="speed")
    phase = st.floats(phase_sig.minimum / 2, phase_sig.maximum / 2)
    ia, ib = data.draw(phase, label="ia"), data.draw(phase, label="ib")
    # balanced (the machine's own) or any three values (a sensor fault)
    ic = data.draw(st.one_of(st.just(-(ia + ib)), phase), label="ic")
    n_run = 12
    fed = _fed_periods(core, n_run, -2 * Ts, Ts, speed, 1000, (ia, ib, ic), True)
    # then the feedback stops: the watchdog, the safe-state ramp, pulses off, all within
    # feedback_timeout_periods + SAFE_STOP_TIME/Ts (+ the period that sends the zero)
    bound = sp.feedback_timeout_periods + math.ceil(SAFE_STOP_TIME / Ts * (1 + 1e-9)) + 2
    stop = _fed_periods(core, bound, (n_run - 2) * Ts, Ts, 0.0, 0, (0.0, 0.0, 0.0), False,
                        until_off=True)
    isd_sig, isq_sig = _sig("DriveCommand", "IsdRef"), _sig("DriveCommand", "IsqRef")
    torque_sig, flux_sig = _sig("DriveFrame", "TorqueRef"), _sig("DriveFrame", "FluxRef")
    for state, sig, cmd in fed + stop:
        assert all(math.isfinite(x) for x in sig), sig
        assert cmd.usable, cmd
        # the values the ECU computed, before the transmitter would clamp them
        for value, field in ((sig.isd_ref, isd_sig), (sig.isq_ref, isq_sig),
                             (sig.torque_ref, torque_sig), (sig.flux_ref, flux_sig)):
            assert field.minimum <= value <= field.maximum, (field.name, value)
        assert math.hypot(sig.isd_ref, sig.isq_ref) <= lim.current_max * (1 + 1e-12)
        assert abs(sig.torque_ref) <= lim.torque_max * (1 + 1e-12)
        if state in (EcuState.INIT, EcuState.DISABLED):
            assert cmd.values["Enable"] == 0, state
    # the end: never started (INIT, pulses off throughout) or the safe state, torque off
    state, sig, cmd = stop[-1]
    assert state in (EcuState.SAFE_STATE, EcuState.INIT), state
    assert cmd.values["Enable"] == 0 and sig.torque_ref == 0.0, (len(stop), bound)


# ---------------------------------------------------------------- just outside

def _outside(data, key):
    bound = RANGES[key]
    lo = bound.lo(
        {"limits.torque_max": DEFAULT_DOC["limits"]["torque_max"]}) if callable(bound.lo) else bound.lo
    above = data.draw(st.booleans(), label="above")
    if key in INT_KEYS:
        gap = data.draw(st.integers(1, 3), label="gap")
        return int(bound.hi) + gap if above else int(lo) - gap
    rel = data.draw(st.floats(0.0, 1e-6), label="relative gap")
    if above:
        return math.nextafter(bound.hi, math.inf) + abs(bound.hi) * rel
    edge = lo if bound.lo_open else math.nextafter(lo, -math.inf)
    return edge - abs(lo) * rel


@SETTINGS
@given(st.data(), st.sampled_from(sorted(RANGES)))
def test_a_value_just_outside_its_range_is_refused_naming_the_key(data, key):
    doc = copy.deepcopy(DEFAULT_DOC)
    value = _outside(data, key)
    _set(doc, key, value)
    msg = _refused(doc, key)
    assert "is outside" in msg, msg


def test_the_bounds_refused_here_are_the_documented_ones():
    text = (PRESET_DIR.parents[1] / "docs" / "safety.md").read_text(encoding="utf-8")
    section = text[text.index("## Configuration limits"):]
    for key in ("safety.torque_ramp_rate", "safety.feedback_timeout_periods",
                "safety.speed_max", "safety.current_trip", "limits.current_max",
                "safety.max_delta_counter"):
        assert f"`{key}`" in section, key
    assert f"{MAX_FEEDBACK_TIMEOUT_PERIODS} periods" in section


@pytest.mark.parametrize("name", ["default", "designed", "paper", "paper-swapped"])
def test_the_shipped_presets_keep_their_name_through_the_checks(name):
    doc = tomllib.loads((PRESET_DIR / f"{name}.toml").read_text(encoding="utf-8"))
    assert parse_preset(doc, source=f"{name}.toml").name == name
