"""The scenario file's typed model (emulator.scenario_model.ScenarioFile) and its JSON Schema.

The schema is checked by ``jsonschema``, a validator that is not the code that
wrote it, against every shipped scenario; the did-you-mean and the key paths
against real file kinds.
"""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path

import pytest
from jsonschema import Draft202012Validator

from dbc import load_contract
from dbc.toml_model import json_schema, validate_file
from emulator.fault_injection import FAULT_KINDS
from emulator.scenario import SCENARIO_DIR, ScenarioError, load_scenario, parse_scenario
from emulator.scenario_model import (SCHEMA_DESCRIPTION, SCHEMA_TITLE, ScenarioFile,
                                     scenario_context)

SHIPPED = sorted(SCENARIO_DIR.glob("*.toml"))
DATA = Path(__file__).resolve().parents[1] / "data" / "scenarios"
CONTRACT = load_contract()


def _doc(path: Path) -> dict:
    return tomllib.loads(path.read_text(encoding="utf-8"))


@pytest.fixture(scope="module")
def validator():
    schema = json_schema(ScenarioFile, SCHEMA_TITLE, SCHEMA_DESCRIPTION)
    Draft202012Validator.check_schema(schema)
    return Draft202012Validator(schema)


@pytest.mark.parametrize("path", SHIPPED + [DATA / "good-everything.toml"], ids=lambda p: p.stem)
def test_every_shipped_scenario_validates_into_the_model_and_against_its_schema(path, validator):
    assert SHIPPED, "no shipped scenarios found"
    doc = _doc(path)
    model = validate_file(ScenarioFile, doc, path, error=ScenarioError,
                          context=scenario_context(CONTRACT))
    assert model.duration == doc["duration"] and len(model.faults) == len(doc.get("faults", []))
    # without a context the default contract's bounds apply: the same model
    assert ScenarioFile.model_validate(doc) == model
    errors = [e.message for e in validator.iter_errors(doc)]
    assert errors == [], errors


def test_the_schema_refuses_what_the_loader_refuses(validator):
    # independent of pydantic's own check: the published schema says the same
    base = _doc(SCENARIO_DIR / "paper-test2.toml")
    cases = []
    for patch in ({"durration": 3.0}, {"duration": -1.0}, {"seed": 1.5}):
        cases.append({**base, **patch})
    bad_kind = copy.deepcopy(base)
    bad_kind["faults"][0]["kind"] = "jitter"
    cases.append(bad_kind)
    both = copy.deepcopy(base)
    both["setpoints"]["speed_ref"] = 10.0   # as well as speed_ref_rpm
    cases.append(both)
    extra_param = copy.deepcopy(base)
    extra_param["faults"][0]["mean"] = 1.0
    cases.append(extra_param)
    for doc in cases:
        assert not validator.is_valid(doc), doc
        with pytest.raises(ScenarioError):
            parse_scenario(doc, Path("x.toml"), contract=CONTRACT)


def test_the_schema_lists_every_fault_kind_with_its_parameters():
    schema = ScenarioFile.model_json_schema()
    defs = schema["$defs"]
    kinds = {}
    for definition in defs.values():
        kind = definition.get("properties", {}).get("kind", {}).get("const")
        if kind in FAULT_KINDS:
            kinds[kind] = definition
    assert set(kinds) == set(FAULT_KINDS)
    for kind, definition in kinds.items():
        params = set(FAULT_KINDS[kind].params)
        assert params <= set(definition["properties"]), kind
        assert definition["additionalProperties"] is False, kind
        assert {"message", "start"} <= set(definition["required"]), kind


def test_the_schema_carries_the_contracts_bounds():
    props = ScenarioFile.model_json_schema()["properties"]
    speed = next(s for s in CONTRACT.message("BenchSetpoint").signals if s.name == "SpeedRef")
    setpoints = ScenarioFile.model_json_schema()["$defs"]["SetpointsTable"]["properties"]
    assert setpoints["speed_ref"]["maximum"] == min(abs(speed.minimum), abs(speed.maximum))
    assert props["duration"]["maximum"] == 86400.0


@pytest.mark.parametrize("text, expected", [
    ('duraton = 2.0', "x.toml: duraton: unknown key (did you mean 'duration'?; allowed: "),
    ('[motor]\nr_ss = 1.0', "x.toml: motor.r_ss: unknown key (did you mean 'r_s'?; allowed: "),
    ('[setpoints]\nspeed_ref_rmp = 10.0',
     "x.toml: setpoints.speed_ref_rmp: unknown key (did you mean 'speed_ref_rpm'?; allowed: "),
    ('[[faults]]\nkind = "noise"\nmessage = "EncoderFeedback"\nsignal = "Speed"\nstart = 1.0\n'
     'sigma = 1.0\nsigmaa = 2.0',
     "x.toml: faults[0].sigmaa: unknown key (did you mean 'sigma'?; allowed: "),
])
def test_a_misspelt_key_names_the_closest_known_key(text, expected):
    base = 'duration = 2.0\nseed = 0\n[setpoints]\nspeed_ref = 10.0\nflux_ref = 1.0\n'
    doc = tomllib.loads(base)
    extra = tomllib.loads(text)
    for key, value in extra.items():
        if isinstance(value, dict) and isinstance(doc.get(key), dict):
            doc[key].update(value)
        else:
            doc[key] = value
    with pytest.raises(ScenarioError) as err:
        parse_scenario(doc, Path("x.toml"), contract=CONTRACT)
    assert str(err.value).startswith(expected), str(err.value)


def test_a_misspelt_key_in_a_shipped_file(tmp_path):
    text = (SCENARIO_DIR / "paper-test2.toml").read_text(encoding="utf-8")
    assert "\npremagnetisation" in text
    bad = tmp_path / "paper-test2.toml"
    bad.write_text(text.replace("\npremagnetisation", "\npremagnetization"), encoding="utf-8")
    with pytest.raises(ScenarioError) as err:
        load_scenario(bad, contract=CONTRACT)
    assert str(err.value).startswith(
        "paper-test2.toml: premagnetization: unknown key (did you mean 'premagnetisation'?")
