"""``drive-ecu``: the ECU node, replay of recorded traffic, and the mu-synthesis toolchain."""

from __future__ import annotations

import argparse
import importlib
import sys

COMMANDS = {
    "run": ("controller.node", "run the ECU node on a bus"),
    "replay": ("controller.replay", "feed a recorded CAN log into the ECU core and compare"),
    "analyze": ("controller.design.analyze", "margins and mu analysis of a preset"),
    "design": ("controller.design.synthesis", "D-K synthesis of the controllers and the FDI filter"),
}


def build_parser(prog: str, commands: dict[str, tuple[str, str]]) -> argparse.ArgumentParser:
    """A parser whose sub-commands are the importable modules of *commands*.

    The same few lines as in emulator/cli.py, kept apart on purpose: the two
    nodes share only the wire contract (dbc/), not code.
    """
    parser = argparse.ArgumentParser(prog=prog)
    sub = parser.add_subparsers(dest="command", required=True)
    for name, (module_name, help_text) in commands.items():
        module = importlib.import_module(module_name)
        p = sub.add_parser(name, help=help_text, description=help_text)
        module.add_arguments(p)
        p.set_defaults(_main=module.main)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser("drive-ecu", COMMANDS)
    args = parser.parse_args(argv)
    try:
        return int(args._main(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
