"""The campaign file's model: shipped campaigns against it and its JSON Schema, and its one-line messages."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest
from jsonschema import Draft202012Validator

from dbc.toml_model import json_schema, validate_file
from emulator.campaign_file import CAMPAIGN_DIR, CampaignError, Distribution, load_campaign
from emulator.campaign_model import SCHEMA_DESCRIPTION, SCHEMA_TITLE, CampaignFile, Normal, Uniform

SHIPPED = sorted(CAMPAIGN_DIR.glob("*.toml"))

BASE = 'scenario = "short-noise"\n'


def test_there_are_shipped_campaigns():
    assert {p.stem for p in SHIPPED} >= {"smoke", "paper-robustness", "paper-robustness-mu"}


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_shipped_campaign_validates_into_the_model_as_written(path):
    data = tomllib.loads(path.read_text(encoding="utf-8"))
    model = validate_file(CampaignFile, data, path, error=CampaignError)
    # the model holds what the file says, key for key (nothing dropped or coerced)
    assert model.model_dump(include=set(data)) == data


@pytest.fixture(scope="module")
def validator():
    schema = json_schema(CampaignFile, SCHEMA_TITLE, SCHEMA_DESCRIPTION)
    Draft202012Validator.check_schema(schema)
    return Draft202012Validator(schema)


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_shipped_campaign_validates_against_the_published_schema(path, validator):
    data = tomllib.loads(path.read_text(encoding="utf-8"))
    assert [e.message for e in validator.iter_errors(data)] == []


@pytest.mark.parametrize("text", [
    BASE + "sampels = 3",                                              # unknown key
    BASE + "samples = 0",                                              # bound
    BASE + 'sampler = "halton"',                                       # enumeration
    BASE + "presets = []",                                             # at least one preset
    BASE + '[grid]\n"duration" = []',                                  # at least one value
    BASE + '[grid]\n"motor..j" = [1.0]',                               # not a key path
    BASE + '[sample]\n"motor.j" = {dist = "normal", low = 1.0, high = 2.0}',  # the dist's parameters
    BASE + '[sample]\n"motor.j" = {dist = "normal", mean = 1.0, sd = 0.0}',
    BASE + '[sample]\n"motor.j" = {dist = "log-uniform", low = 0.0, high = 2.0}',
    BASE + '[sample]\n"motor.j" = {dist = "triangular", low = 0.0, high = 2.0}',
])
def test_the_schema_refuses_what_the_model_refuses(text, validator):
    # the shipped files passing says nothing unless the schema can refuse a file
    data = tomllib.loads(text)
    assert not validator.is_valid(data)
    with pytest.raises(CampaignError):
        validate_file(CampaignFile, data, "c.toml", error=CampaignError)


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "my-campaign.toml"
    path.write_text(text, encoding="utf-8")
    return path


def message(tmp_path: Path, text: str) -> str:
    with pytest.raises(CampaignError) as info:
        load_campaign(write(tmp_path, text))
    return str(info.value)


def test_misspelt_campaign_key_names_the_key_it_is_closest_to(tmp_path):
    text = message(tmp_path, BASE + "presest = [\"default\"]\n")
    assert text == ("my-campaign.toml: presest: unknown key (did you mean 'presets'?; allowed: "
                    "description, grid, presets, sample, sampler, samples, scenario, seed)")


def test_wrong_distribution_parameter_names_the_dists_parameters(tmp_path):
    # mean/sd are normal's parameters; low/high those of the uniform ones
    text = message(tmp_path, BASE + '[sample]\n"motor.j" = {dist = "normal", low = 0.01, high = 0.012}\n')
    assert text.startswith('my-campaign.toml: sample."motor.j".low: unknown key (allowed: dist, mean, sd)')
    text = message(tmp_path, BASE + '[sample]\n"motor.j" = {dist = "log-uniform", low = 0.01, hihg = 0.012}\n')
    assert text.startswith("my-campaign.toml: sample.\"motor.j\".hihg: unknown key (did you mean 'high'?; "
                           "allowed: dist, high, low)")


@pytest.mark.parametrize("text, expected", [
    ("", "scenario: missing"),
    ("scenario = 3", "scenario: must be a string, not an integer"),
    (BASE + 'presets = "default"', "presets: must be an array, not a string"),
    (BASE + "presets = []", "presets: needs at least 1 item(s), has 0"),
    (BASE + "presets = [1]", "presets[0]: must be a string, not an integer"),
    (BASE + "samples = 0", "samples: 0 must be >= 1"),
    (BASE + "samples = true", "samples: must be an integer, not true/false"),
    (BASE + "samples = 2.0", "samples: must be an integer, not a float"),
    (BASE + 'sampler = "halton"', "sampler: 'halton' is not one of 'sobol' or 'lhs'"),
    (BASE + "seed = -1", "seed: -1 must be >= 0"),
    (BASE + "grid = 3", "grid: must be a table, not an integer"),
    (BASE + '[grid]\n"duration" = 1.2', 'grid.duration: must be an array, not a float'),
    (BASE + '[grid]\n"duration" = []', "grid.duration: needs at least 1 item(s), has 0"),
    (BASE + '[grid]\n"motor..j" = [1.0]',
     "grid.\"motor..j\": 'motor..j' is not a key path (keys joined by '.', indices as [i])"),
    (BASE + '[sample]\n"preset.fdi.[0]" = {dist = "normal", mean = 1.0, sd = 1.0}',
     "sample.\"preset.fdi.[0]\": 'preset.fdi.[0]' is not a key path (keys joined by '.', indices as [i])"),
    (BASE + '[sample]\n"motor.j" = 0.01', 'sample."motor.j": must be a table, not a float'),
    (BASE + '[sample]\n"motor.j" = {low = 0.01, high = 0.012}', 'sample."motor.j": missing dist'),
    (BASE + '[sample]\n"motor.j" = {dist = "beta", low = 0.01, high = 0.012}',
     "sample.\"motor.j\": unknown dist 'beta' (allowed: 'uniform', 'log-uniform', 'normal')"),
    (BASE + '[sample]\n"motor.j" = {dist = "uniform", low = 0.01}', 'sample."motor.j".high: missing'),
    (BASE + '[sample]\n"motor.j" = {dist = "uniform", low = 0.012, high = 0.012}',
     'sample."motor.j".high: must be above low (0.012), not 0.012'),
    (BASE + '[sample]\n"motor.j" = {dist = "uniform", low = 0.01, high = inf}',
     'sample."motor.j".high: must be finite, not inf'),
    (BASE + '[sample]\n"motor.j" = {dist = "uniform", low = 0.01, high = true}',
     'sample."motor.j".high: must be a number, not true/false'),
    (BASE + '[sample]\n"motor.j" = {dist = "log-uniform", low = 0.0, high = 0.012}',
     'sample."motor.j".low: 0 must be > 0'),
    (BASE + '[sample]\n"motor.j" = {dist = "normal", mean = 0.011, sd = -0.001}',
     'sample."motor.j".sd: -0.001 must be > 0'),
    (BASE + '[grid]\n"motor.j" = [0.01]\n[sample]\n"motor.j" = {dist = "normal", mean = 0.011, sd = 0.001}',
     "sample: 'motor.j' is already a grid axis"),
])
def test_each_malformed_campaign_names_file_key_path_and_expectation(tmp_path, text, expected):
    assert message(tmp_path, text) == f"my-campaign.toml: {expected}"


def test_what_lies_in_other_files_is_still_checked_by_the_loader(tmp_path):
    assert message(tmp_path, 'scenario = "no-such"') == "my-campaign.toml: scenario: no scenario 'no-such'"
    assert message(tmp_path, BASE + 'presets = ["no-such"]').startswith(
        "my-campaign.toml: presets: preset 'no-such': no such shipped preset")
    # an axis's target: a missing table on the way is the campaign's, a new last key the scenario loader's
    assert message(tmp_path, BASE + '[grid]\n"motr.j" = [0.01]') == \
        "my-campaign.toml: axis motr.j: motr does not exist in the base"
    assert message(tmp_path, BASE + '[grid]\n"motor.jj" = [0.01]').startswith(
        "my-campaign.toml: run 0 (default, motor.jj = 0.01): short-noise.toml: motor.jj: unknown key")


def test_runtime_distribution_keeps_the_files_parameters():
    uniform = Distribution.of(Uniform(dist="uniform", low=2.0, high=6.0))
    assert (uniform.dist, uniform.a, uniform.b) == ("uniform", 2.0, 6.0)
    assert uniform.at(0.25) == pytest.approx(2.0 + 0.25 * 4.0, rel=1e-15)
    normal = Distribution.of(Normal(dist="normal", mean=32.93, sd=1.0))
    assert (normal.a, normal.b) == (32.93, 1.0)
    # the median of a normal is its mean; Φ(1) = 0.8413447... puts mean + sd there
    assert normal.at(0.5) == pytest.approx(32.93, rel=1e-12)
    assert normal.at(0.8413447460685429) == pytest.approx(33.93, rel=1e-9)


def test_smoke_campaign_loads_with_its_sampled_axes_as_written():
    camp = load_campaign("smoke")
    assert camp.sample == (("motor.j", Distribution("uniform", 0.01, 0.012)),
                           ("motor.f_v", Distribution("uniform", 0.00027, 0.000351)))
    assert (camp.samples, camp.sampler, camp.seed, camp.presets) == (2, "sobol", 1, ("default",))
    assert len(camp.runs) == 1 * 3 * 2
