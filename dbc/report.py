"""``drive-emulator dbc-report``: the message table and the bus load at 500 kbit/s and 1 Mbit/s.

The load uses worst-case bit stuffing (see :mod:`dbc.busload`).  Simulation
artifacts (SimSync) are shown in their own section and left out of the
drive's 60 % budget.
"""

from __future__ import annotations

import argparse
from typing import TextIO

__all__ = ["add_arguments", "main", "format_report", "REPORT_BITRATES"]

#: Bitrates (bit/s) the report always shows.
REPORT_BITRATES: tuple[float, ...] = (500e3, 1e6)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the options of ``dbc-report``."""
    parser.add_argument("--dbc", default=None, metavar="PATH",
                        help="DBC file (default: the drive.dbc shipped with the package)")
    parser.add_argument("--control-period-ms", type=float, default=1.0, metavar="MS",
                        help="control period in ms; cycle times scale with it (default 1)")
    parser.add_argument("--check", action="store_true",
                        help="exit with status 1 if the drive set exceeds the budget at 1 Mbit/s")


def _rate(bps: float) -> str:
    return f"{bps / 1e3:8.2f}"


def format_report(contract, control_period: float = 1e-3) -> str:
    """The report text for *contract* at *control_period* (s)."""
    from dbc.busload import LOAD_BUDGET, bus_load, frame_bits

    loads = [bus_load(contract, br, control_period) for br in REPORT_BITRATES]
    lines = [
        f"Message set of {contract.path.name}, control period {control_period * 1e3:g} ms",
        f"frame length: worst-case bit stuffing, 8n + 47 + floor((34 + 8n - 1)/4) bits "
        f"(11-bit id; {frame_bits(8)} bits for 8 bytes)",
        "",
    ]
    header = (f"{'message':<16} {'id':>6} {'dlc':>3} {'sender':<9} {'cycle ms':>8} "
              f"{'E2E id':>7} {'bits':>4} {'kbit/s':>8} "
              + " ".join(f"{'@' + _label(br):>9}" for br in REPORT_BITRATES))
    rule = "-" * len(header)

    def row(i: int) -> str:
        first = loads[0].messages[i]
        spec = contract.message(first.name)
        cycle = "-" if first.cycle_time is None else f"{first.cycle_time * 1e3:g}"
        e2e = "-" if spec.data_id is None else f"{spec.data_id}"
        pct = " ".join(f"{load.messages[i].load * 100:8.2f}%" for load in loads)
        return (f"{first.name:<16} {f'0x{first.frame_id:03X}':>6} {first.length:>3} "
                f"{','.join(spec.senders):<9} {cycle:>8} {e2e:>7} {first.bits:>4} "
                f"{_rate(first.bits_per_second)} {pct}")

    drive = [i for i, m in enumerate(loads[0].messages) if not m.artifact]
    artifacts = [i for i, m in enumerate(loads[0].messages) if m.artifact]
    lines += ["Drive message set", header, rule, *(row(i) for i in drive), rule]
    lines.append(f"{'total (drive)':<60} {_rate(loads[0].drive_load * loads[0].bitrate)} "
                 + " ".join(f"{load.drive_load * 100:8.2f}%" for load in loads))
    if artifacts:
        lines += ["", "Simulation artifacts (lockstep only, not in the drive's budget)",
                  header, rule, *(row(i) for i in artifacts), rule]
        lines.append(f"{'total (artifacts)':<60} "
                     f"{_rate(loads[0].artifact_load * loads[0].bitrate)} "
                     + " ".join(f"{load.artifact_load * 100:8.2f}%" for load in loads))
        lines.append(f"{'total (all)':<60} {_rate(loads[0].total_load * loads[0].bitrate)} "
                     + " ".join(f"{load.total_load * 100:8.2f}%" for load in loads))
    lines.append("")
    for load in loads:
        verdict = "within" if load.within_budget else "OVER"
        lines.append(f"drive set at {_label(load.bitrate)}: {load.drive_load * 100:.2f} % "
                     f"({verdict} the {LOAD_BUDGET * 100:.0f} % budget)")
    return "\n".join(lines)


def _label(bitrate: float) -> str:
    return f"{bitrate / 1e6:g} Mbit/s" if bitrate >= 1e6 else f"{bitrate / 1e3:g} kbit/s"


def main(args: argparse.Namespace, out: TextIO | None = None) -> int:
    """Print the report; with ``--check``, 1 if the drive set is over budget at 1 Mbit/s."""
    import sys

    from dbc import DbcError, load_contract
    from dbc.busload import bus_load

    stream = sys.stdout if out is None else out
    period = args.control_period_ms * 1e-3
    if period <= 0:
        print("dbc-report: --control-period-ms must be positive", file=sys.stderr)
        return 2
    try:
        contract = load_contract(args.dbc)
    except DbcError as exc:
        print(f"dbc-report: {exc}", file=sys.stderr)
        return 2
    print(format_report(contract, period), file=stream)
    if args.check and not bus_load(contract, 1e6, period).within_budget:
        return 1
    return 0
