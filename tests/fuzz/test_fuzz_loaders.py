"""The scenario, preset and mapping loaders on random text and random values: a file
either loads or raises the loader's own error (one line), never another exception."""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from controller.preset import PRESET_DIR, PresetError, load_preset, parse_preset
from controller.replay_map import MappingError, load_mapping
from dbc import load_contract
from emulator.scenario import SCENARIO_DIR, ScenarioError, load_scenario, parse_scenario

CONTRACT = load_contract()
MAP = Path(__file__).resolve().parents[1] / "data" / "replay" / "other_drive.toml"
SETTINGS = settings(max_examples=60, deadline=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture,
                                           HealthCheck.too_slow])
LOADERS = {
    "scenario": (lambda p: load_scenario(p, CONTRACT), ScenarioError, ".toml"),
    "preset": (load_preset, PresetError, ".toml"),
    "mapping": (load_mapping, MappingError, ".toml"),
}

toml_ish = st.lists(st.one_of(
    st.from_regex(r"[a-z_]{1,10} = [-+0-9.eE_infa]{0,12}", fullmatch=True),
    st.from_regex(r"\[{1,2}[a-z_.]{0,12}\]{1,2}", fullmatch=True),
    st.from_regex(r'[a-z_]{1,8} = "[^"\n]{0,10}"', fullmatch=True),
    st.from_regex(r"[a-z_]{1,8} = \[[0-9, .\[\]]{0,20}", fullmatch=True),
    st.text(max_size=30),
), max_size=15).map("\n".join)


@SETTINGS
@given(st.sampled_from(sorted(LOADERS)), st.one_of(toml_ish, st.binary(max_size=200)))
def test_random_files_load_or_raise_the_loaders_error(tmp_path_factory, which, content):
    load, error, suffix = LOADERS[which]
    path = tmp_path_factory.mktemp("fuzz") / f"random{suffix}"
    if isinstance(content, str):
        content = content.encode("utf-8", errors="surrogatepass")
    path.write_bytes(content)
    try:
        load(path)
    except error as exc:
        assert "\n" not in str(exc)


values = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(-10**20, 10**20),
              st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8)),
    lambda inner: st.one_of(st.lists(inner, max_size=4),
                            st.dictionaries(st.text(max_size=6), inner, max_size=4)),
    max_leaves=12,
)


def _paths(doc, prefix=()):
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield prefix + (k,)
            yield from _paths(v, prefix + (k,))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            yield prefix + (i,)
            yield from _paths(v, prefix + (i,))


def _set(doc, path, value):
    for key in path[:-1]:
        doc = doc[key]
    doc[path[-1]] = value


SCENARIO_DOC = tomllib.loads((SCENARIO_DIR / "paper-test2.toml").read_text())
PRESET_DOC = tomllib.loads((PRESET_DIR / "default.toml").read_text())


@SETTINGS
@given(st.data(), values)
def test_random_values_in_a_good_scenario(data, value):
    doc = copy.deepcopy(SCENARIO_DOC)
    path = data.draw(st.sampled_from(list(_paths(doc))))
    if value is None:  # TOML has no null: a missing key instead
        _delete(doc, path)
    else:
        _set(doc, path, value)
    try:
        parse_scenario(doc, source=SCENARIO_DIR / "fuzzed.toml", contract=CONTRACT)
    except ScenarioError as exc:
        assert "\n" not in str(exc)


@SETTINGS
@given(st.data(), values)
def test_random_values_in_a_good_preset(data, value):
    doc = copy.deepcopy(PRESET_DOC)
    path = data.draw(st.sampled_from(list(_paths(doc))))
    if value is None:
        _delete(doc, path)
    else:
        _set(doc, path, value)
    try:
        parse_preset(doc, source="fuzzed.toml")
    except PresetError as exc:
        assert "\n" not in str(exc)


def _delete(doc, path):
    for key in path[:-1]:
        doc = doc[key]
    del doc[path[-1]]
