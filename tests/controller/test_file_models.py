"""The preset and replay-map models: every shipped file validates into its model and
against the published JSON Schema (checked by jsonschema, not by the code that wrote
it), and a misspelt key is named with the key it is closest to."""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path

import pytest
from jsonschema import Draft202012Validator

from controller import preset_model, replay_map_model
from controller.preset import PRESET_DIR, PresetError, load_preset, preset_ranges
from controller.preset_model import PresetFile
from controller.replay_map import MappingError, load_mapping
from controller.replay_map_model import MappingFile
from dbc.toml_model import json_schema, validate_file

REPLAY_DATA = Path(__file__).resolve().parents[1] / "data" / "replay"
PRESETS = sorted(PRESET_DIR.glob("*.toml"))
#: the replay data folder also holds scenarios: a map is the file with [feedback]
MAPS = sorted(p for p in REPLAY_DATA.glob("*.toml")
              if "feedback" in tomllib.loads(p.read_text(encoding="utf-8")))


def _doc(path: Path) -> dict:
    return tomllib.loads(path.read_text(encoding="utf-8"))


def _validator(module, model) -> Draft202012Validator:
    schema = json_schema(model, module.SCHEMA_TITLE, module.SCHEMA_DESCRIPTION)
    Draft202012Validator.check_schema(schema)
    return Draft202012Validator(schema)


def test_the_shipped_files_are_found():
    assert {p.stem for p in PRESETS} >= {"default", "designed", "paper", "paper-swapped"}
    assert [p.name for p in MAPS] == ["other_drive.toml"]


@pytest.mark.parametrize("path", PRESETS, ids=lambda p: p.stem)
def test_every_shipped_preset_validates_into_its_model_and_its_schema(path):
    doc = _doc(path)
    model = validate_file(PresetFile, doc, path, error=PresetError)
    assert model.limits.torque_max == doc["limits"]["torque_max"]
    errors = [e.message for e in _validator(preset_model, PresetFile).iter_errors(doc)]
    assert errors == []


@pytest.mark.parametrize("path", MAPS, ids=lambda p: p.stem)
def test_every_shipped_map_validates_into_its_model_and_its_schema(path):
    doc = _doc(path)
    model = validate_file(MappingFile, doc, path, error=MappingError)
    assert model.feedback.speed.signal == doc["feedback"]["speed"]["signal"]
    errors = [e.message for e in _validator(replay_map_model, MappingFile).iter_errors(doc)]
    assert errors == []


@pytest.mark.parametrize("edit", [
    lambda d: d["ftc"].update(hold_tiem=3.0),                  # unknown key
    lambda d: d["safety"].update(speed_max=400.0),             # beyond the DBC's Speed field
    lambda d: d["safety"].update(feedback_timeout_periods=1.5),  # not an integer
    lambda d: d["fdi"]["evaluation"].update(norm="max"),       # not one of the norms
    lambda d: d["speed_controller"].update(tracking_bandwidth=0.5),  # neither 0 nor [1, 50]
    lambda d: d["speed_controller"]["K1"].update(A=[[1.0]]),   # both forms
    lambda d: d.pop("limits"),                                 # a required table
])
def test_the_preset_schema_refuses_what_the_loader_refuses(edit):
    doc = _doc(PRESET_DIR / "default.toml")
    edit(doc)
    assert list(_validator(preset_model, PresetFile).iter_errors(doc))
    with pytest.raises(PresetError):
        validate_file(PresetFile, copy.deepcopy(doc), "bad.toml", error=PresetError)


@pytest.mark.parametrize("edit", [
    lambda d: d["feedback"]["ia"].update(sigal="X"),
    lambda d: d["feedback"].pop("ib"),
    lambda d: d.update(control_period=0.0),
    lambda d: d["setpoints"]["enable"].update(value=1.0),      # a constant and a signal
])
def test_the_map_schema_refuses_what_the_loader_refuses(edit):
    doc = _doc(MAPS[0])
    edit(doc)
    assert list(_validator(replay_map_model, MappingFile).iter_errors(doc))
    with pytest.raises(MappingError):
        validate_file(MappingFile, copy.deepcopy(doc), "bad.toml", error=MappingError)


def test_the_schema_bounds_are_the_preset_ranges():
    schema = json_schema(PresetFile, "t", "d")
    ranges = preset_ranges()
    safety = schema["$defs"]["Safety"]["properties"]
    assert safety["speed_max"]["maximum"] == ranges["safety.speed_max"].hi
    assert safety["speed_max"]["minimum"] == ranges["safety.speed_max"].lo
    # the bound that follows limits.torque_max: its lowest, at the smallest torque_max
    assert safety["torque_ramp_rate"]["minimum"] == pytest.approx(
        ranges["limits.torque_max"].lo / 1.0)
    window = schema["$defs"]["Evaluation"]["properties"]["window"]
    assert window["exclusiveMinimum"] == 0.0 and window["maximum"] == ranges[
        "fdi.evaluation.window"].hi


def test_a_misspelt_preset_key_names_the_key_it_is_closest_to(tmp_path):
    text = (PRESET_DIR / "paper.toml").read_text(encoding="utf-8")
    bad = tmp_path / "typo.toml"
    bad.write_text(text.replace("hold_time = 2.0", "hold_tiem = 2.0", 1), encoding="utf-8")
    with pytest.raises(PresetError) as info:
        load_preset(bad)
    assert str(info.value) == ("typo.toml: ftc.hold_tiem: unknown key (did you mean "
                               "'hold_time'?; allowed: clear_time, hold_time)")


def test_a_misspelt_map_key_names_the_key_it_is_closest_to(tmp_path):
    text = MAPS[0].read_text(encoding="utf-8")
    bad = tmp_path / "typo.toml"
    bad.write_text(text.replace('signal = "CurrentV"', 'sigal = "CurrentV"', 1), encoding="utf-8")
    with pytest.raises(MappingError) as info:
        load_mapping(bad)
    assert str(info.value).startswith(
        "typo.toml: feedback.ib.sigal: unknown key (did you mean 'signal'?; "
        "allowed: message, offset, scale, signal)")


def test_a_constant_feedback_is_refused_at_its_key(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[feedback.speed]\nvalue = 3.0\n', encoding="utf-8")
    with pytest.raises(MappingError) as info:
        load_mapping(bad)
    assert str(info.value).startswith("bad.toml: feedback.speed.value: a constant value is "
                                      "allowed for set-points only")
