"""Bus specs: one string for any python-can interface, ``INTERFACE:CHANNEL[,key=value...]``.

Examples: ``socketcan:vcan0``, ``virtual:bench``,
``pcan:PCAN_USBBUS1,bitrate=1000000``, ``virtual:bench,receive_own_messages=true``.

Option values are parsed to ``int`` (``1000000``, ``0x7FF``), ``float``
(``0.5``, ``1e6``) or ``bool`` (``true/false/yes/no/on/off``) when they look
like one, and stay strings otherwise.  The channel is always a string.

A spec that cannot be opened raises :class:`~dbc.errors.BusSpecError` with
one line that says what is missing and how to get it.  python-can's
``udp_multicast`` interface is refused: it leaves the host and is not a bus
the bench may use.
"""

from __future__ import annotations

import errno
import logging
import re
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dbc.errors import BusSpecError

__all__ = [
    "BusSpec",
    "parse_bus_spec",
    "parse_value",
    "socketcan_available",
    "check_bus_spec",
    "open_bus",
    "ARPHRD_CAN",
]

#: Linux link type of CAN interfaces (include/uapi/linux/if_arp.h).
ARPHRD_CAN = 280
#: Interfaces that may not be opened through a spec (see module docstring).
REFUSED_INTERFACES = frozenset({"udp_multicast"})

_SYS_CLASS_NET = Path("/sys/class/net")
_INT = re.compile(r"[+-]?(0[xX][0-9a-fA-F]+|0[bB][01]+|0[oO][0-7]+|\d+)")
_FLOAT = re.compile(r"[+-]?(\d+\.\d*|\.\d+|\d+)([eE][+-]?\d+)?")
_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_BOOLS = {"true": True, "yes": True, "on": True, "false": False, "no": False, "off": False}


def _vcan_hint(channel: str) -> str:
    return (f"create it with `drive-emulator vcan up {channel}` "
            f"(or `ip link add dev {channel} type vcan && ip link set {channel} up`), "
            f"or use `virtual:bench`")


@dataclass(frozen=True, slots=True)
class BusSpec:
    """A parsed bus spec.

    Attributes
    ----------
    interface : str
        python-can interface name (``socketcan``, ``virtual``, ``pcan``...).
    channel : str
        Channel as the interface names it.
    options : tuple of (str, value) pairs
        Extra keyword arguments for ``can.Bus``, in spec order.
    """

    interface: str
    channel: str
    options: tuple[tuple[str, Any], ...] = ()

    @property
    def kwargs(self) -> dict[str, Any]:
        """Keyword arguments for ``can.Bus`` (interface, channel and options)."""
        return {"interface": self.interface, "channel": self.channel, **dict(self.options)}

    def __str__(self) -> str:
        opts = "".join(f",{k}={_format_value(v)}" for k, v in self.options)
        return f"{self.interface}:{self.channel}{opts}"


def _format_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


def parse_value(text: str) -> int | float | bool | str:
    """Parse an option value: int, then float, then bool, else the string itself.

    >>> parse_value("1000000"), parse_value("0x10"), parse_value("2.5e-1"), parse_value("On")
    (1000000, 16, 0.25, True)
    >>> parse_value("PCAN_USBBUS1")
    'PCAN_USBBUS1'
    """
    if _INT.fullmatch(text):
        return int(text, 0) if not re.fullmatch(r"[+-]?0\d+", text) else int(text, 10)
    if _FLOAT.fullmatch(text):
        return float(text)
    lowered = text.lower()
    if lowered in _BOOLS:
        return _BOOLS[lowered]
    return text


def parse_bus_spec(text: str) -> BusSpec:
    """Parse ``INTERFACE:CHANNEL[,key=value...]``.

    Raises
    ------
    BusSpecError
        Malformed spec (no ``:``, empty part, bad or repeated key).
    """
    if not isinstance(text, str) or ":" not in text:
        raise BusSpecError(f"bus spec {text!r} is not INTERFACE:CHANNEL[,key=value...] "
                           f"(e.g. socketcan:vcan0, virtual:bench)")
    interface, rest = text.split(":", 1)
    interface = interface.strip().lower()
    parts = rest.split(",")
    channel = parts[0].strip()
    if not interface or not channel:
        raise BusSpecError(f"bus spec {text!r} needs both an interface and a channel")
    options: list[tuple[str, Any]] = []
    seen: set[str] = set()
    for part in parts[1:]:
        key, sep, value = part.partition("=")
        key = key.strip()
        if not sep or not _KEY.fullmatch(key):
            raise BusSpecError(f"bus spec {text!r}: option {part!r} is not key=value")
        if key in seen or key in ("interface", "channel", "bustype"):
            raise BusSpecError(f"bus spec {text!r}: option {key!r} given twice")
        seen.add(key)
        options.append((key, parse_value(value.strip())))
    return BusSpec(interface, channel, tuple(options))


def socketcan_available(channel: str, sys_class_net: Path = _SYS_CLASS_NET) -> bool:
    """True if *channel* is a CAN network interface on this host.

    Checks that ``/sys/class/net/<channel>`` exists and its ``type`` is 280
    (ARPHRD_CAN); the bench uses this to choose ``socketcan:vcan0`` or the
    in-process ``virtual`` bus.  Never raises.
    """
    if not channel or "/" in channel or channel in (".", ".."):
        return False
    try:
        return int((sys_class_net / channel / "type").read_text().strip()) == ARPHRD_CAN
    except (OSError, ValueError):
        return False


def check_bus_spec(spec: str | BusSpec, sys_class_net: Path = _SYS_CLASS_NET) -> BusSpec:
    """Parse *spec* and check what can be checked without opening it.

    Raises
    ------
    BusSpecError
        Unknown or refused interface, or a SocketCAN channel that does not
        exist or is not a CAN interface.
    """
    import can  # heavy-ish; only when a bus is really wanted

    parsed = parse_bus_spec(spec) if isinstance(spec, str) else spec
    if parsed.interface in REFUSED_INTERFACES:
        raise BusSpecError(f"interface {parsed.interface!r} is not used by this project "
                           f"(use socketcan or virtual)")
    if parsed.interface not in can.interfaces.VALID_INTERFACES:
        raise BusSpecError(f"unknown python-can interface {parsed.interface!r} "
                           f"(have: {', '.join(sorted(can.interfaces.VALID_INTERFACES - REFUSED_INTERFACES))})")
    if parsed.interface == "socketcan":
        ch = parsed.channel
        node = sys_class_net / ch
        if not node.exists():
            raise BusSpecError(f"SocketCAN interface {ch!r} does not exist: {_vcan_hint(ch)}")
        if not socketcan_available(ch, sys_class_net):
            raise BusSpecError(f"{ch!r} is a network interface but not a CAN one "
                               f"(link type is not {ARPHRD_CAN})")
    return parsed


def open_bus(spec: str | BusSpec, **overrides: Any) -> Any:
    """Open a python-can bus from a spec.

    Parameters
    ----------
    spec : str or BusSpec
        ``INTERFACE:CHANNEL[,key=value...]``.
    **overrides
        Keyword arguments that win over the spec's options (e.g.
        ``receive_own_messages=True`` in tests).

    Returns
    -------
    can.BusABC
        The open bus; the caller shuts it down.

    Raises
    ------
    BusSpecError
        One line saying what is missing (interface, driver, channel, kernel
        support) and how to get it.
    """
    import can

    parsed = check_bus_spec(spec)
    kwargs = {**parsed.kwargs, **overrides}
    try:
        with _held_driver_warnings() as held:
            bus = can.Bus(**kwargs)
        held.pass_on()
        return bus
    except can.CanInterfaceNotImplementedError as exc:
        raise BusSpecError(f"{parsed}: interface not usable here: {_one_line(exc)}") from exc
    except OSError as exc:
        if parsed.interface == "socketcan" and exc.errno == errno.EAFNOSUPPORT:
            raise BusSpecError(f"{parsed}: this kernel has no SocketCAN (AF_CAN not supported); "
                               f"use `virtual:bench`") from exc
        raise BusSpecError(f"{parsed}: cannot open: {_one_line(exc)}") from exc
    except (can.CanError, ImportError, ValueError, TypeError) as exc:
        raise BusSpecError(f"{parsed}: cannot open: {_one_line(exc)}") from exc


class _HeldRecords(logging.Handler):
    """Log records of python-can held back while a bus is being opened."""

    def __init__(self) -> None:
        super().__init__(logging.DEBUG)
        self.records: list[logging.LogRecord] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(record)

    def pass_on(self) -> None:
        """Pass the held records on, as if they had never been held."""
        for record in self.records:
            logging.getLogger(record.name).handle(record)
        self.records.clear()


@contextmanager
def _held_driver_warnings():
    # python-can's interface modules log warnings when they are imported
    # (pcan: "uptime library not available ..."). When the bus then cannot be
    # opened, the one-line BusSpecError says what matters and the warning is
    # noise before it; when it opens, the caller gets the warnings afterwards.
    logger = logging.getLogger("can")
    held = _HeldRecords()
    propagate = logger.propagate
    logger.addHandler(held)
    logger.propagate = False
    try:
        yield held
    finally:
        logger.removeHandler(held)
        logger.propagate = propagate


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text or type(exc).__name__
