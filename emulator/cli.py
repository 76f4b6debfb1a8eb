"""``drive-emulator``: the plant node, the bench and the tools around the bus."""

from __future__ import annotations

import argparse
import importlib
import sys

#: sub-command -> module (or ``module:attribute``) exposing ``add_arguments(parser)``
#: and ``main(args) -> int``
COMMANDS = {
    "run": ("emulator.node", "run the plant node on a bus"),
    "bench": ("emulator.bench", "run a scenario end to end and write the report"),
    "campaign": ("emulator.campaign", "many bench runs over uncertainty x faults on Dask"),
    "review": ("emulator.review", "turn a recorded CAN log into a Rerun recording"),
    "dbc-report": ("dbc.report", "print the message table and the bus load"),
    "vcan": ("dbc.vcan", "create or remove a virtual SocketCAN interface"),
    "list": ("emulator.listing", "list the shipped scenarios, presets, fault kinds or DBC messages"),
    # a running bench, over the bus (docs/live-bench.md)
    "setpoint": ("emulator.live:setpoint", "change a running bench's set-points (BenchControl)"),
    "inject": ("emulator.live:inject", "start a fault in a running bench's runtime slot (BenchFault)"),
    "clear": ("emulator.live:clear", "clear a running bench's runtime fault slot(s) (BenchFault)"),
    "monitor": ("emulator.live:monitor", "a live decoded view of the drive, one line per 100 ms"),
}


def build_parser(prog: str, commands: dict[str, tuple[str, str]]) -> argparse.ArgumentParser:
    """Build a parser whose sub-commands are the importable modules of *commands*."""
    parser = argparse.ArgumentParser(prog=prog)
    sub = parser.add_subparsers(dest="command", required=True)
    for name, (module_name, help_text) in commands.items():
        module_name, _, attribute = module_name.partition(":")
        module = importlib.import_module(module_name)
        if attribute:
            module = getattr(module, attribute)
        p = sub.add_parser(name, help=help_text, description=help_text)
        module.add_arguments(p)
        p.set_defaults(_main=module.main)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser("drive-emulator", COMMANDS)
    args = parser.parse_args(argv)
    try:
        return int(args._main(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
