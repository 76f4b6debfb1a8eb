"""``drive-ecu``: the ECU node, replay of recorded traffic, and the mu-synthesis toolchain."""

from __future__ import annotations

import sys

from emulator.cli import build_parser

COMMANDS = {
    "run": ("controller.node", "run the ECU node on a bus"),
    "replay": ("controller.replay", "feed a recorded CAN log into the ECU core and compare"),
    "analyze": ("controller.design.analyze", "margins and mu analysis of a preset"),
    "design": ("controller.design.synthesis", "D-K synthesis of the controllers and the FDI filter"),
}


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
