"""``drive-emulator list scenarios|presets|faults|messages``: what ships, one line each.

Each line is a name and what it is, read from where the rest of the code reads
it: the scenario files' ``description`` key (``emulator/scenarios``), the
presets' ``description`` key or, without one, their first comment line
(``controller/presets``), the fault kinds the scenario loader accepts
(``emulator.fault_injection.FAULT_KINDS``: parameters, their defaults and
units) and the messages of ``dbc/drive.dbc`` (identifier, sender, cycle time,
comment). Names are what ``--scenario`` and ``--preset`` take.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Callable, TextIO

#: category -> the function that returns its lines (filled below)
CATEGORIES: dict[str, Callable[[], list[str]]] = {}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the argument of ``list``."""
    # no argparse ``choices``: an unknown category gets one line, not the usage text
    parser.add_argument("category", metavar="CATEGORY",
                        help="scenarios, presets, faults or messages")


def _columns(rows: list[tuple[str, ...]]) -> list[str]:
    """Rows aligned on every column but the last."""
    if not rows:
        return []
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]) - 1)]
    return ["  ".join([c.ljust(w) for c, w in zip(r, widths)] + [r[-1]]).rstrip() for r in rows]


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _toml_description(path: Path) -> str:
    """The ``description`` key of a TOML file, else its first comment line."""
    import tomllib

    raw = path.read_text(encoding="utf-8")
    try:
        description = tomllib.loads(raw).get("description", "")
    except tomllib.TOMLDecodeError as exc:
        return f"(not readable: {exc})"
    if isinstance(description, str) and description.strip():
        return _one_line(description)
    for line in raw.splitlines():
        if line.startswith("#"):
            return _one_line(line.lstrip("#"))
    return ""


def scenario_lines() -> list[str]:
    """One line per shipped scenario: name and ``description``."""
    from emulator.scenario import SCENARIO_DIR, list_scenarios

    return _columns([(n, _toml_description(SCENARIO_DIR / f"{n}.toml")) for n in list_scenarios()])


def preset_dir() -> Path:
    """The shipped presets' folder, found without importing the ECU's numerics."""
    from importlib import resources

    return Path(str(resources.files("controller").joinpath("presets")))


def preset_names() -> list[str]:
    """Names of the shipped presets, sorted (what ``--preset NAME`` resolves)."""
    return sorted(p.stem for p in preset_dir().glob("*.toml"))


def preset_lines() -> list[str]:
    """One line per shipped preset: name and description (or first comment)."""
    d = preset_dir()
    return _columns([(n, _toml_description(d / f"{n}.toml")) for n in preset_names()])


def _param(name: str, spec: tuple, unit: str) -> str:
    from emulator.scenario import REQUIRED

    _, default, _ = spec
    if default is REQUIRED:
        given = "required"
    elif default is None or default == ():
        given = "optional"
    else:
        given = f"default {default!r}"
    return f"{name} [{unit}] ({given})"


def fault_lines() -> list[str]:
    """One line per fault kind: layer, parameters with unit and default, effect."""
    from emulator.fault_injection import FAULT_KINDS

    rows = []
    for kind, spec in FAULT_KINDS.items():
        params = ", ".join(_param(p, s, spec.units[p]) for p, s in spec.params.items())
        where = "signal (needs signal =)" if spec.layer == "signal" else "frame"
        rows.append((kind, where, params, spec.summary))
    return _columns(rows)


def message_lines(dbc: str | Path | None = None) -> list[str]:
    """One line per DBC message: id, name, sender, cycle time, comment."""
    import cantools

    from dbc import default_dbc_path

    db = cantools.database.load_file(str(dbc or default_dbc_path()))
    rows = []
    for m in sorted(db.messages, key=lambda m: m.frame_id):
        cycle = f"{m.cycle_time} ms" if m.cycle_time else "event"
        rows.append((f"0x{m.frame_id:03X}", m.name, ",".join(m.senders) or "-", cycle,
                     _one_line(m.comment or "")))
    return _columns(rows)


CATEGORIES.update(scenarios=scenario_lines, presets=preset_lines, faults=fault_lines,
                  messages=message_lines)


def main(args: argparse.Namespace, out: TextIO | None = None) -> int:
    """Print the category's lines; 2 with one line on stderr for an unknown category."""
    stream = out or sys.stdout
    lister = CATEGORIES.get(args.category)
    if lister is None:
        print(f"drive-emulator list: unknown category {args.category!r} "
              f"(have: {', '.join(CATEGORIES)})", file=sys.stderr)
        return 2
    for line in lister():
        print(line, file=stream)
    return 0
