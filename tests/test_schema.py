"""The published JSON Schemas: in step with the loaders' models, and every shipped
file valid under them, checked by jsonschema (a validator that is not pydantic)."""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from pathlib import Path

import jsonschema
import pytest

from emulator.schema import KINDS, file_name, schema_text

REPO = Path(__file__).resolve().parents[1]
SCHEMA_DIR = REPO / "docs" / "schema"

SHIPPED = {
    "scenario": sorted((REPO / "emulator" / "scenarios").glob("*.toml"))
    + [REPO / "tests" / "data" / "scenarios" / "good-everything.toml",
       REPO / "tests" / "data" / "replay" / "frame-faults.toml"],
    "preset": sorted((REPO / "controller" / "presets").glob("*.toml")),
    "map": [REPO / "tests" / "data" / "replay" / "other_drive.toml"],
    "campaign": sorted((REPO / "emulator" / "campaigns").glob("*.toml")),
}


def published(kind: str) -> dict:
    return json.loads((SCHEMA_DIR / file_name(kind)).read_text(encoding="utf-8"))


@pytest.mark.parametrize("kind", list(KINDS))
def test_published_schema_is_the_models(kind):
    """docs/schema/ is what `drive-emulator schema --write docs/schema` makes today."""
    assert (SCHEMA_DIR / file_name(kind)).read_text(encoding="utf-8") == schema_text(kind), (
        f"docs/schema/{file_name(kind)} is stale: drive-emulator schema --write docs/schema")


@pytest.mark.parametrize("kind", list(KINDS))
def test_published_schema_is_a_valid_draft_2020_12_schema(kind):
    jsonschema.Draft202012Validator.check_schema(published(kind))


@pytest.mark.parametrize("kind, path", [(k, p) for k, paths in SHIPPED.items() for p in paths],
                         ids=lambda v: v.name if isinstance(v, Path) else v)
def test_every_shipped_file_validates_against_its_schema(kind, path):
    data = tomllib.loads(path.read_text(encoding="utf-8"))
    errors = list(jsonschema.Draft202012Validator(published(kind)).iter_errors(data))
    assert not errors, f"{path.name}: {[e.message for e in errors[:3]]}"


@pytest.mark.parametrize("kind", list(KINDS))
def test_schema_refuses_an_unknown_top_level_key(kind):
    """Not a vacuous schema: a shipped file with one stray key fails it."""
    data = tomllib.loads(SHIPPED[kind][0].read_text(encoding="utf-8"))
    data["no_such_key"] = 1
    errors = list(jsonschema.Draft202012Validator(published(kind)).iter_errors(data))
    assert any("no_such_key" in e.message for e in errors), [e.message for e in errors]


def test_taplo_config_points_at_the_published_files():
    config = tomllib.loads((REPO / ".taplo.toml").read_text(encoding="utf-8"))
    paths = {rule["schema"]["path"] for rule in config["rule"]}
    assert all((REPO / p).is_file() for p in paths), paths
    assert {Path(p).name for p in paths} == {file_name(k) for k in ("scenario", "preset", "campaign")}


def test_command_prints_a_schema_and_refuses_an_unknown_kind():
    run = [sys.executable, "-m", "emulator", "schema"]
    ok = subprocess.run(run + ["scenario"], capture_output=True, text=True, timeout=120)
    assert ok.returncode == 0, ok.stderr
    assert json.loads(ok.stdout) == published("scenario")
    bad = subprocess.run(run + ["scenarios"], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and bad.stdout == ""
    assert bad.stderr.strip() == ("schema: unknown file kind 'scenarios' "
                                  "(known: scenario, preset, map, campaign)")
