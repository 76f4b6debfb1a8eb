"""Every file a loader is given either loads or raises the loader's own error type,
with one line naming the file: binary and UTF-16 text, deep nesting, huge numbers."""

from __future__ import annotations

from pathlib import Path

import pytest

from controller.preset import PRESET_DIR, PresetError, load_preset
from controller.replay_map import MappingError, load_mapping
from dbc import load_contract
from emulator.scenario import SCENARIO_DIR, ScenarioError, load_scenario

DATA = Path(__file__).resolve().parents[1] / "data"
GOOD = {
    "preset": (PRESET_DIR / "default.toml", load_preset, PresetError),
    "mapping": (DATA / "replay" / "other_drive.toml", load_mapping, MappingError),
    "scenario": (SCENARIO_DIR / "short-noise.toml",
                 lambda p: load_scenario(p, load_contract()), ScenarioError),
}


def _damaged(kind: str, text: str) -> bytes:
    if kind == "utf-16":
        return text.encode("utf-16")
    if kind == "binary":
        return bytes(range(256)) * 4
    if kind == "latin-1":
        return ("# Ã©tÃ© " + "\xe9\n" + text).encode("latin-1", errors="replace")
    if kind == "nested":
        depth = 100_000
        return (text + "\nnested = " + "[" * depth + "]" * depth + "\n").encode()
    raise AssertionError(kind)


@pytest.mark.parametrize("loader", sorted(GOOD))
@pytest.mark.parametrize("kind", ["utf-16", "binary", "latin-1", "nested"])
def test_damaged_files_raise_the_loaders_own_error(tmp_path, loader, kind):
    good, load, error = GOOD[loader]
    path = tmp_path / f"damaged{good.suffix}"
    path.write_bytes(_damaged(kind, good.read_text()))
    with pytest.raises(error) as info:
        load(path)
    text = str(info.value)
    assert "\n" not in text and path.name in text


@pytest.mark.parametrize("value", ["1e308", "1e30", "86401.0"])
def test_durations_are_bounded(tmp_path, value):
    text = (SCENARIO_DIR / "short-noise.toml").read_text()
    path = tmp_path / "long.toml"
    path.write_text(text.replace("duration = 3.5", f"duration = {value}", 1))
    with pytest.raises(ScenarioError, match=r"duration.*86400"):
        load_scenario(path, load_contract())

