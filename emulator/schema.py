"""``drive-emulator schema scenario|preset|map|campaign``: the JSON Schema of a file kind.

Each of the bench's TOML file kinds is a pydantic model (the loaders validate
with it); its JSON Schema is what TOML editors use to complete and check a
file (Taplo / Even Better TOML: the repository's ``.taplo.toml`` maps the
shipped folders to ``docs/schema/``). ``--write FOLDER`` writes all four
files, as ``docs/schema/`` is made::

    drive-emulator schema scenario > scenario.schema.json
    drive-emulator schema --write docs/schema
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from pathlib import Path
from typing import Any

#: file kind -> (module, model class); each module has SCHEMA_TITLE and SCHEMA_DESCRIPTION
KINDS: dict[str, tuple[str, str]] = {
    "scenario": ("emulator.scenario_model", "ScenarioFile"),
    "preset": ("controller.preset_model", "PresetFile"),
    "map": ("controller.replay_map_model", "MappingFile"),
    "campaign": ("emulator.campaign_model", "CampaignFile"),
}


def schema_of(kind: str) -> dict[str, Any]:
    """The published JSON Schema (draft 2020-12) of the file kind *kind*."""
    from dbc.toml_model import json_schema

    module_name, class_name = KINDS[kind]
    module = importlib.import_module(module_name)
    return json_schema(getattr(module, class_name), module.SCHEMA_TITLE, module.SCHEMA_DESCRIPTION)


def schema_text(kind: str) -> str:
    """:func:`schema_of` as the files of ``docs/schema/`` hold it (sorted keys, 2-space indent)."""
    return json.dumps(schema_of(kind), indent=2, ensure_ascii=False) + "\n"


def file_name(kind: str) -> str:
    return f"{kind}.schema.json"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the arguments of ``schema``."""
    parser.add_argument("kind", metavar="KIND", nargs="?",
                        help=f"one of {', '.join(KINDS)}")
    parser.add_argument("--write", metavar="FOLDER", type=Path,
                        help="write every kind's schema as FOLDER/KIND.schema.json")


def main(args: argparse.Namespace, stdout=None, stderr=None) -> int:
    stdout = stdout or sys.stdout
    stderr = stderr or sys.stderr
    if args.write is None and args.kind is None:
        print(f"schema: name a file kind ({', '.join(KINDS)}) or give --write FOLDER", file=stderr)
        return 2
    if args.kind is not None and args.kind not in KINDS:
        print(f"schema: unknown file kind {args.kind!r} (known: {', '.join(KINDS)})", file=stderr)
        return 2
    if args.write is None:
        stdout.write(schema_text(args.kind))
        return 0
    kinds = [args.kind] if args.kind else list(KINDS)
    try:
        args.write.mkdir(parents=True, exist_ok=True)
        for kind in kinds:
            path = args.write / file_name(kind)
            path.write_text(schema_text(kind), encoding="utf-8")
            print(f"schema: wrote {path}", file=stderr)
    except OSError as exc:
        print(f"schema: cannot write into {args.write}: {exc.strerror or exc}", file=stderr)
        return 1
    return 0
