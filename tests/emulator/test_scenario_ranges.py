"""Scenario ranges (emulator.scenario.scenario_ranges): every number of a scenario has a
physical range, checked at load time; a value just outside is refused, one line naming
the file, the key, the value and the range; the extremes inside load."""

from __future__ import annotations

import copy
import math
import tomllib
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dbc import load_contract
from emulator.scenario import (
    SCENARIO_DIR,
    ScenarioError,
    fault_param_range,
    parse_scenario,
    scenario_ranges,
)

CONTRACT = load_contract()
RANGES = scenario_ranges(CONTRACT)
SETTINGS = settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
BASE = tomllib.loads((SCENARIO_DIR / "paper-test2.toml").read_text(encoding="utf-8"))
INT_KEYS = {"seed", "motor.p", "encoder.lines", "encoder.counter_bits", "encoder.delay_periods"}


def _doc_with(key, value):
    doc = copy.deepcopy(BASE)
    if key == "load.torque":
        doc["load"] = [{"kind": "step", "t": 1.0, "torque": value}]
    elif key == "load.coefficient":
        doc["load"] = [{"kind": "speed_proportional", "coefficient": value}]
    elif key == "current_sensor.offset":
        doc.setdefault("current_sensor", {})["offset"] = [0.0, value, 0.0]
    else:
        *tables, last = key.split(".")
        d = doc
        for t in tables:
            d = d.setdefault(t, {})
        d[last] = value
    if key in ("motor.j", "motor.f_v"):   # the file's changes are factors of these
        doc["parameter_changes"] = []
    if key == "duration":   # keep the file's times inside the run
        doc.pop("expect", None)
        doc["faults"], doc["load"], doc["parameter_changes"] = [], [], []
        doc["setpoints"].pop("speed_changes", None)
    return doc


def _parse(doc):
    return parse_scenario(doc, Path("x.toml"), contract=CONTRACT)


@pytest.mark.parametrize("key, value", [
    ("power_stage.f_inner", 1e9),                 # 1e9 inner steps a second: unbounded run
    ("encoder.delay_periods", 10**12),            # a 1e12-sample delay buffer
    ("current_sensor.full_scale", 100.0),         # beyond what PhaseCurrents carries
    ("load.torque", 1e308),
    ("load.coefficient", -1.0),                   # a load that feeds energy in
    ("motor.j", 1e308),
    ("control_period", 0.05),
    ("encoder.lines", 20000),                     # a revolution no longer fits Position
])
def test_values_the_old_loader_took_are_refused_with_the_range(key, value):
    with pytest.raises(ScenarioError) as err:
        _parse(_doc_with(key, value))
    msg = str(err.value)
    shown = {"load.torque": "load[0].torque", "load.coefficient": "load[0].coefficient",
             "current_sensor.offset": "current_sensor.offset[1]"}.get(key, key)
    assert msg.startswith(f"x.toml: {shown}: ") and "is outside" in msg, msg


def test_fault_parameters_are_bounded_by_the_signals_dbc_range():
    speed = next(s for s in CONTRACT.message("EncoderFeedback").signals if s.name == "Speed")
    assert fault_param_range("noise", "sigma", speed).hi == pytest.approx(
        speed.maximum - speed.minimum)
    doc = copy.deepcopy(BASE)
    doc["faults"][0]["sigma"] = 1e6
    with pytest.raises(ScenarioError, match=r"faults\[0\]\.sigma: 1e\+06 is outside"):
        _parse(doc)


@pytest.mark.parametrize("name", sorted(p.stem for p in SCENARIO_DIR.glob("*.toml")))
def test_every_number_of_the_shipped_scenarios_is_inside_its_range(name):
    assert _parse(tomllib.loads((SCENARIO_DIR / f"{name}.toml").read_text(encoding="utf-8")))


def _outside(data, key):
    b = RANGES[key]
    above = data.draw(st.booleans(), label="above")
    if key in INT_KEYS:
        return int(b.hi) + data.draw(st.integers(1, 3)) if above else int(b.lo) - data.draw(
            st.integers(1, 3))
    rel = data.draw(st.floats(0.0, 1e-6), label="relative gap")
    if above:
        return math.nextafter(b.hi, math.inf) + abs(b.hi) * rel
    return math.nextafter(b.lo, -math.inf) - abs(b.lo) * rel


@SETTINGS
@given(st.data(), st.sampled_from(sorted(RANGES)))
def test_a_value_just_outside_its_range_is_refused_naming_the_key(data, key):
    value = _outside(data, key)
    with pytest.raises(ScenarioError) as err:
        _parse(_doc_with(key, value))
    shown = {"load.torque": "load[0].torque", "load.coefficient": "load[0].coefficient",
             "current_sensor.offset": "current_sensor.offset[1]"}.get(key, key)
    assert str(err.value).startswith(f"x.toml: {shown}: "), str(err.value)


@SETTINGS
@given(st.data(), st.sampled_from(sorted(set(RANGES) - {"duration", "premagnetisation",
                                                        "control_period", "power_stage.f_inner",
                                                        "power_stage.bandwidth_hz"})))
def test_the_extremes_inside_a_range_load(data, key):
    b = RANGES[key]
    if key in INT_KEYS:
        value = data.draw(st.sampled_from([int(b.lo), int(b.hi)]))
    else:
        value = data.draw(st.one_of(st.sampled_from([b.lo, b.hi]), st.floats(b.lo, b.hi)))
    doc = _doc_with(key, value)
    if key.startswith("motor.l_"):   # keep the leakage relation l_m^2 < l_s l_r
        doc["motor"].update({"l_s": 10.0, "l_r": 10.0, "l_m": 1e-5})
        doc["motor"][key.split(".")[1]] = value
        if key == "motor.l_m":
            doc["motor"].update({"l_s": 10.0, "l_r": 10.0})
            doc["motor"]["l_m"] = min(value, 9.99)
    scenario = _parse(doc)
    assert scenario.duration > 0
