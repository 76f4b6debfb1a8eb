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


def build_parser(prog: str, commands: dict[str, tuple[str, str]],
                 argv: list[str] | None = None) -> argparse.ArgumentParser:
    """A parser whose sub-commands are the importable modules of *commands*.

    Only the module of the sub-command named in *argv* is imported (every
    module when *argv* is None): a command's module may import what only it
    needs at the top (the design tools numpy's and scipy's numerics, the
    bench python-can), and a replay should not pay for the others. The other
    sub-commands get a parser with their help line only, which is all that
    ``drive-ecu --help`` shows of them.

    The same few lines as in emulator/cli.py, kept apart on purpose: the two
    nodes share only the wire contract (dbc/), not code.
    """
    chosen = _command_in(argv, commands)
    parser = argparse.ArgumentParser(prog=prog)
    sub = parser.add_subparsers(dest="command", required=True)
    for name, (module_name, help_text) in commands.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        if argv is not None and name != chosen:
            continue
        module = importlib.import_module(module_name)
        module.add_arguments(p)
        p.set_defaults(_main=module.main)
    return parser


def _command_in(argv: list[str] | None, commands) -> str | None:
    """The sub-command *argv* names: its first word that does not start with ``-``."""
    for word in argv or ():
        if not word.startswith("-"):
            return word if word in commands else None
    return None


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    from dbc.logformats import defer_asammdf

    defer_asammdf()  # before anything imports can: 1.2 s of start-up, for .mf4 files only
    parser = build_parser("drive-ecu", COMMANDS, argv)
    args = parser.parse_args(argv)
    try:
        return int(args._main(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
