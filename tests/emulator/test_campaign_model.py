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
    # an axis's target: a key of the scenario model that the base has no table for is
    # the campaign's too (the base has one load part)
    assert message(tmp_path, BASE + '[grid]\n"load[3].t" = [0.5]') == \
        "my-campaign.toml: axis load[3].t: load[3] does not exist in the base"
    # a rule across keys is the scenario loader's, on the run that breaks it
    assert message(tmp_path, BASE + '[grid]\n"faults[0].start" = [9.0]').startswith(
        "my-campaign.toml: run 0 (default, faults[0].start = 9): short-noise.toml: faults[0].start: "
        "9 s is outside the run")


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


# -- axis paths against the scenario and preset models, at load (before any run) ------

@pytest.mark.parametrize("text, expected", [
    # a top key of the scenario, a key of a nested table, a fault parameter under the
    # tagged union (the base's faults[0] is a noise fault), a load part's key
    ('[grid]\n"motr.j" = [0.01]',
     "grid.\"motr.j\": unknown key 'motr' of the scenario (did you mean 'motor'?)"),
    ('[grid]\n"motor.jj" = [0.01]', "grid.\"motor.jj\": unknown key 'jj' of [motor] (did you mean 'j'?)"),
    ('[grid]\n"setpoints.speed_ref_rmp" = [1000.0]',
     "grid.\"setpoints.speed_ref_rmp\": unknown key 'speed_ref_rmp' of [setpoints] "
     "(did you mean 'speed_ref_rpm'?)"),
    ('[sample]\n"faults[0].sigmaa" = {dist = "uniform", low = 1.0, high = 2.0}',
     "sample.\"faults[0].sigmaa\": unknown key 'sigmaa' of faults[0] (kind = 'noise') "
     "(did you mean 'sigma'?)"),
    ('[sample]\n"load[0].torqe" = {dist = "normal", mean = 30.0, sd = 1.0}',
     "sample.\"load[0].torqe\": unknown key 'torqe' of load[0] (kind = 'step') (did you mean 'torque'?)"),
    # a key of another fault kind is no key of the base's noise fault
    ('[grid]\n"faults[0].offset" = [3.0]',
     "grid.\"faults[0].offset\": unknown key 'offset' of faults[0] (kind = 'noise') (allowed: "
     "intermittent, kind, message, name, sigma, signal, start, stop)"),
    # a table value that sets kind: its keys are the new kind's
    ('[grid]\n"faults[0]" = ["none", {kind = "bias", offest = 3.0}]',
     "grid.\"faults[0]\"[1]: unknown key 'offest' of faults[0] (kind = 'bias') (did you mean 'offset'?)"),
    # the preset's keys after preset.
    ('[sample]\n"preset.fdi.thresold" = {dist = "uniform", low = 1.0, high = 2.0}',
     "sample.\"preset.fdi.thresold\": unknown key 'thresold' of [fdi] (did you mean 'threshold'?)"),
    ('[grid]\n"preset.ftcc.hold_time" = [1.0]',
     "grid.\"preset.ftcc.hold_time\": unknown key 'ftcc' of the preset (did you mean 'ftc'?)"),
    ('[grid]\n"duration.s" = [1.0]', "grid.\"duration.s\": 's': duration is not a table"),
])
def test_misspelt_axis_path_is_refused_at_load_naming_the_axis(tmp_path, text, expected):
    assert message(tmp_path, BASE + text) == f"my-campaign.toml: {expected}"


@pytest.mark.parametrize("text, expected", [
    ('[grid]\n"motor.j" = [0.01, "0.012"]', 'grid."motor.j"[1]: must be a number, not a string'),
    ('[grid]\n"faults[0]" = ["none", {kind = "bias", offset = "3"}]',
     'grid."faults[0]"[1].offset: must be a number, not a string'),
    ('[grid]\n"seed" = [1, 2.5]', "grid.seed[1]: must be an integer, not a float"),
    ('[sample]\n"seed" = {dist = "uniform", low = 1, high = 9}',
     "sample.seed.low: must be an integer, not a float (a sampled axis gives floats)"),
    ('[grid]\n"expect" = [[{check = "false_alarms == 0", coment = "x"}]]',
     "grid.expect[0][0].coment: unknown key (did you mean 'comment'?; allowed: check, comment)"),
])
def test_axis_value_of_the_wrong_type_is_refused_at_load_naming_the_value(tmp_path, text, expected):
    assert message(tmp_path, BASE + text) == f"my-campaign.toml: {expected}"


def test_axis_value_out_of_its_keys_range_is_refused_at_the_axis(tmp_path):
    # the same range the scenario loader applies (scenario_ranges), said at the axis
    from dbc import load_contract
    from emulator.scenario import scenario_ranges

    problem = scenario_ranges(load_contract())["motor.j"].problem(-1.0)
    assert problem
    assert message(tmp_path, BASE + '[grid]\n"motor.j" = [0.01, -1.0]') == \
        f'my-campaign.toml: grid."motor.j"[1]: {problem}'


def test_partial_fault_tables_and_none_still_load(tmp_path):
    # a table without kind keeps the base's kind (noise: sigma is its key); "none" is not typed
    path = tmp_path / "ok.toml"
    path.write_text(BASE + '[grid]\n"faults[0]" = ["none", {sigma = 2.0}, {kind = "bias", offset = 3.0}]\n'
                    '"parameter_changes" = ["none"]\n', encoding="utf-8")
    camp = load_campaign(path)
    kinds = [[f["kind"] for f in r.scenario.get("faults", [])] for r in camp.runs]
    assert kinds == [[], ["noise"], ["bias"]]
    assert camp.runs[2].scenario["faults"][0]["offset"] == 3.0
    assert "sigma" not in camp.runs[2].scenario["faults"][0]


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_every_shipped_campaign_loads_with_its_axes_checked(path):
    camp = load_campaign(path)
    assert camp.runs and set(camp.axis_paths) == set(tomllib.loads(path.read_text())["grid"]) | \
        set(tomllib.loads(path.read_text()).get("sample", {}))


def test_the_axis_messages_docs_file_schemas_shows_are_the_loaders(tmp_path):
    # docs/file-schemas.md shows paper-robustness with a misspelt sampled axis, then a
    # misspelt fault parameter: those lines are what loading such a file says
    doc = (Path(__file__).resolve().parents[2] / "docs" / "file-schemas.md").read_text(encoding="utf-8")
    shown = [line for line in doc.splitlines() if line.startswith("paper-robustness.toml: ")]
    assert len(shown) == 2
    text = (CAMPAIGN_DIR / "paper-robustness.toml").read_text(encoding="utf-8")
    for edited, line in ((text.replace('"motor.j" =', '"motor.jj" ='), shown[0]),
                         (text + '"faults[0].sigmaa" = {dist = "uniform", low = 1.0, high = 2.0}\n',
                          shown[1])):
        assert edited != text
        path = tmp_path / "paper-robustness.toml"
        path.write_text(edited, encoding="utf-8")
        with pytest.raises(CampaignError) as info:
            load_campaign(path)
        assert str(info.value) == line
