"""``drive-emulator``: the plant node, the bench and the tools around the bus."""

from __future__ import annotations

import time

#: when the command started (perf_counter, s): a command's start-up time is
#: counted from here (the interpreter's own start before it is not)
STARTED = time.perf_counter()

import argparse  # noqa: E402 - after STARTED on purpose
import importlib  # noqa: E402
import sys  # noqa: E402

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
    "schema": ("emulator.schema", "print or write the JSON Schema of a scenario, preset, map or campaign file"),
    "compare": ("emulator.compare", "draw bench runs over each other with their KPIs side by side"),
    # a running bench, over the bus (docs/live-bench.md)
    "setpoint": ("emulator.live:setpoint", "change a running bench's set-points (BenchControl)"),
    "inject": ("emulator.live:inject", "start a fault in a running bench's runtime slot (BenchFault)"),
    "clear": ("emulator.live:clear", "clear a running bench's runtime fault slot(s) (BenchFault)"),
    "monitor": ("emulator.live:monitor", "a live decoded view of the drive, one line per 100 ms"),
}


def build_parser(prog: str, commands: dict[str, tuple[str, str]],
                 argv: list[str] | None = None) -> argparse.ArgumentParser:
    """Build a parser whose sub-commands are the importable modules of *commands*.

    Only the module of the sub-command named in *argv* is imported (every
    module when *argv* is None): a command's module may import what only it
    needs at the top (the design tools numpy's and scipy's numerics, the
    bench python-can), and a replay should not pay for the others. The other
    sub-commands get a parser with their help line only, which is all that
    ``drive-emulator --help`` shows of them.
    """
    chosen = _command_in(argv, commands)
    parser = argparse.ArgumentParser(prog=prog)
    parser.set_defaults(_started=STARTED)
    sub = parser.add_subparsers(dest="command", required=True)
    for name, (module_name, help_text) in commands.items():
        module_name, _, attribute = module_name.partition(":")
        p = sub.add_parser(name, help=help_text, description=help_text)
        if argv is not None and name != chosen:
            continue
        module = importlib.import_module(module_name)
        if attribute:
            module = getattr(module, attribute)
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
    parser = build_parser("drive-emulator", COMMANDS, argv)
    args = parser.parse_args(argv)
    try:
        return int(args._main(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
