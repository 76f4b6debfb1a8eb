"""Commands for a running bench: ``setpoint``, ``inject``, ``clear`` and ``monitor``.

``setpoint``, ``inject`` and ``clear`` play the OPERATOR node: they send the
E2E-protected requests ``BenchControl`` and ``BenchFault``
(:mod:`emulator.control`, docs/live-bench.md) on any bus spec, and the plant
node of a running bench applies them from its next control period. ``monitor``
decodes the drive's traffic with the contract and prints one line every
100 ms: speed, torque, state, alarm, active controller, E2E errors.

Every bad input (an unknown kind or target, a parameter outside its range or
one that does not fit the frame, a bus that cannot be opened) is refused with
one line on stderr and exit status 2, before anything is sent.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from types import SimpleNamespace
from typing import Any

RPM_TO_RAD_S = 2.0 * math.pi / 60.0
#: gap between the frames of one request (a reset is 3 frames): the set-point
#: cycle, so that a realtime plant reads them in different periods
FRAME_GAP_S = 0.010
#: monitor line period, s
MONITOR_EVERY_S = 0.1


def _common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--bus", required=True, help="bus spec INTERFACE:CHANNEL[,key=value...]")
    parser.add_argument("--counter-file", metavar="FILE",
                        help="where the operator's alive counters are kept between calls "
                             "(default: drive-emulator/operator-counters.json in the user's "
                             "state folder; 'none': start at 0)")


def _fail(cmd: str, text: str) -> int:
    print(f"drive-emulator {cmd}: {text}", file=sys.stderr)
    return 2


def _send(cmd: str, args: argparse.Namespace, build) -> int:
    """Open the bus, build the frames with an :class:`OperatorTool`, send them, keep the counters."""
    from dbc import BusSpecError, load_contract
    from dbc.busspec import open_bus
    from emulator.control import ControlError, CounterStore, OperatorTool

    contract = load_contract()
    store = CounterStore(None if args.counter_file == "none" else
                         args.counter_file or CounterStore.default_path())
    tool = OperatorTool(contract, store.load(args.bus))
    try:
        frames = build(tool)
    except ControlError as exc:
        return _fail(cmd, str(exc))
    try:
        bus = open_bus(args.bus)
    except BusSpecError as exc:
        return _fail(cmd, str(exc))
    try:
        for i, f in enumerate(frames):
            if i:
                time.sleep(FRAME_GAP_S)
            f.timestamp = time.time()
            bus.send(f)
    except Exception as exc:  # python-can raises CanError and OSError subclasses
        return _fail(cmd, f"could not send on {args.bus}: {exc}")
    finally:
        bus.shutdown()
    try:
        store.save(args.bus, tool.counters())
    except OSError as exc:
        print(f"drive-emulator {cmd}: sent, but the counters could not be kept in "
              f"{store.path}: {exc}", file=sys.stderr)
    for f in frames:
        values = contract.decode(f)
        name = contract.name_of(f.arbitration_id)
        shown = " ".join(f"{k}={v:g}" for k, v in values.items() if k not in ("CRC",))
        print(f"{name} {shown}")
    return 0


# -- setpoint -----------------------------------------------------------------

def _setpoint_args(parser: argparse.ArgumentParser) -> None:
    _common(parser)
    parser.add_argument("--speed-rpm", type=float, help="new speed reference, rpm")
    parser.add_argument("--flux", type=float, help="new rotor flux reference, Wb")
    en = parser.add_mutually_exclusive_group()
    en.add_argument("--enable", dest="enable", action="store_const", const=True)
    en.add_argument("--disable", dest="enable", action="store_const", const=False)
    parser.add_argument("--reset", action="store_true",
                        help="request a safe-state reset (3 frames; honoured when the cause is gone)")
    parser.add_argument("--release", action="store_true",
                        help="back to the scenario's set-points")


def _setpoint_main(args: argparse.Namespace) -> int:
    if (args.speed_rpm is None and args.flux is None and args.enable is None
            and not args.reset and not args.release):
        return _fail("setpoint", "nothing to send: give --speed-rpm, --flux, --enable, "
                     "--disable, --reset or --release")
    speed = None if args.speed_rpm is None else args.speed_rpm * RPM_TO_RAD_S
    return _send("setpoint", args, lambda tool: tool.setpoint(
        speed=speed, flux=args.flux, enable=args.enable, reset=args.reset,
        release=args.release))


# -- inject -------------------------------------------------------------------

def _inject_args(parser: argparse.ArgumentParser) -> None:
    _common(parser)
    parser.add_argument("kind", help="fault kind (drive-emulator list faults)")
    parser.add_argument("params", nargs="*", metavar="KEY=VALUE",
                        help="the kind's parameter, in its TOML unit (e.g. sigma=10)")
    parser.add_argument("--target", help="MESSAGE or MESSAGE.SIGNAL (default EncoderFeedback.Speed "
                        "for signal faults, EncoderFeedback for frame faults)")
    parser.add_argument("--slot", type=int, default=0, help="runtime fault slot 0..3 (default 0)")
    parser.add_argument("--duration", type=float, default=0.0,
                        help="seconds the fault acts (default 0: until cleared)")


def _inject_main(args: argparse.Namespace) -> int:
    from emulator.control import ControlError
    from emulator.fault_injection import FAULT_KINDS, SIGNAL_FAULTS

    if args.kind not in FAULT_KINDS:
        return _fail("inject", f"unknown fault kind {args.kind!r} (one of {', '.join(FAULT_KINDS)})")
    params: dict[str, Any] = {}
    for item in args.params:
        key, eq, value = item.partition("=")
        if not eq or not key:
            return _fail("inject", f"parameter {item!r}: write KEY=VALUE (e.g. sigma=10)")
        params[key] = value
    target = args.target or ("EncoderFeedback.Speed" if args.kind in SIGNAL_FAULTS
                             else "EncoderFeedback")

    def build(tool):
        try:
            return [tool.inject(args.kind, target, params, slot=args.slot,
                                duration=args.duration)]
        except ValueError as exc:  # a number that does not parse
            raise ControlError(str(exc)) from None

    return _send("inject", args, build)


# -- clear --------------------------------------------------------------------

def _clear_args(parser: argparse.ArgumentParser) -> None:
    _common(parser)
    which = parser.add_mutually_exclusive_group(required=True)
    which.add_argument("--slot", type=int, help="runtime fault slot 0..3")
    which.add_argument("--all", action="store_true", help="every runtime slot")


def _clear_main(args: argparse.Namespace) -> int:
    return _send("clear", args, lambda tool: [tool.clear(None if args.all else args.slot)])


# -- monitor ------------------------------------------------------------------

def _monitor_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--bus", required=True, help="bus spec INTERFACE:CHANNEL[,key=value...]")
    stop = parser.add_mutually_exclusive_group()
    stop.add_argument("--count", type=int, help="stop after this many lines")
    stop.add_argument("--duration", type=float, help="stop after this many seconds")


class MonitorView:
    """The latest decoded values of the drive's traffic, and their one-line view.

    Frames are checked with a receiver of their own (E2E P01 per message), so
    that ``e2e_seen`` counts what this monitor saw fail; ``EcuStatus_E2EErrors``
    is the ECU's own count.
    """

    def __init__(self, contract: Any) -> None:
        self.contract = contract
        self.rx = contract.receiver(max_delta_counter=14)
        self.latest: dict[str, dict[str, float]] = {}
        self.frames = 0
        self.e2e_seen = 0
        self.operator = 0

    def take(self, msg: Any) -> None:
        self.frames += 1
        res = self.rx.check(msg)
        if res.name in ("BenchControl", "BenchFault"):
            self.operator += 1
        if res.usable:
            self.latest[res.name] = res.values
        elif res.name is not None:
            self.e2e_seen += 1

    def line(self) -> str:
        st = self.latest.get("EcuStatus", {})
        fb = self.latest.get("EncoderFeedback", {})
        fr = self.latest.get("DriveFrame", {})
        sp = self.latest.get("BenchSetpoint", {})
        states = ("INIT", "MAGNETISING", "RUN", "SAFE_STATE", "DISABLED")
        faults = ("NONE", "ENCODER_TIMEOUT", "CURRENT_TIMEOUT", "OVERSPEED", "OVERCURRENT",
                  "E2E_PERSISTENT")

        def num(d: dict, key: str, scale: float = 1.0, fmt: str = "7.1f") -> str:
            return format(d[key] * scale, fmt) if key in d else "-".rjust(len(format(0.0, fmt)))

        state = states[int(st["State"])] if "State" in st else "-"
        fault = faults[int(st["FaultCode"])] if "FaultCode" in st else "-"
        active = f"K{int(st['ActiveController'])}" if "ActiveController" in st else "-"
        alarm = ("ALARM" if st["Alarm"] else "ok") if "Alarm" in st else "-"
        e2e = int(st["E2EErrors"]) if "E2EErrors" in st else "-"
        return (f"speed {num(fb, 'Speed', 1 / RPM_TO_RAD_S)} rpm (ref "
                f"{num(sp, 'SpeedRef', 1 / RPM_TO_RAD_S)})  torque {num(fr, 'TorqueRef', 1, '6.2f')}"
                f" N.m  state {state:<11} fault {fault:<15} alarm {alarm:<5} active {active}  "
                f"E2E errors {e2e} (ECU) {self.e2e_seen} (here)  frames {self.frames}")


def _monitor_main(args: argparse.Namespace) -> int:
    from dbc import BusSpecError, load_contract
    from dbc.busspec import open_bus

    if args.count is not None and args.count < 1:
        return _fail("monitor", f"--count {args.count}: must be at least 1")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        return _fail("monitor", f"--duration {args.duration}: must be > 0 s")
    contract = load_contract()
    try:
        bus = open_bus(args.bus)
    except BusSpecError as exc:
        return _fail("monitor", str(exc))
    view = MonitorView(contract)
    lines = 0
    start = time.monotonic()
    next_line = start + MONITOR_EVERY_S
    try:
        while True:
            now = time.monotonic()
            if now >= next_line:
                print(view.line(), flush=True)
                lines += 1
                next_line += MONITOR_EVERY_S
                if args.count is not None and lines >= args.count:
                    return 0
            if args.duration is not None and now - start >= args.duration:
                return 0
            msg = bus.recv(timeout=max(next_line - time.monotonic(), 0.0))
            if msg is not None:
                view.take(msg)
    except KeyboardInterrupt:
        return 0
    finally:
        bus.shutdown()


#: the command objects emulator/cli.py registers (``module:attribute``)
setpoint = SimpleNamespace(add_arguments=_setpoint_args, main=_setpoint_main)
inject = SimpleNamespace(add_arguments=_inject_args, main=_inject_main)
clear = SimpleNamespace(add_arguments=_clear_args, main=_clear_main)
monitor = SimpleNamespace(add_arguments=_monitor_args, main=_monitor_main)
