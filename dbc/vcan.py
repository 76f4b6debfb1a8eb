"""``drive-emulator vcan up|down NAME``: create or remove a virtual SocketCAN interface.

``up`` runs ``ip link add dev NAME type vcan`` (skipped if NAME already is a
CAN interface) and ``ip link set NAME up``; ``down`` runs ``ip link delete
dev NAME``.  Both need root (CAP_NET_ADMIN) and a kernel with the ``vcan``
module.  Failures come back as one plain line: most often the kernel has no
vcan support (containers, CI sandboxes), in which case the bench runs on
python-can's in-process ``virtual`` bus instead, or in a QEMU guest with a
CAN-enabled kernel (``docs/design.md``, "Real SocketCAN where the
host kernel has none").
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from dbc.busspec import socketcan_available
from dbc.errors import VcanError

__all__ = ["add_arguments", "main", "vcan_up", "vcan_down", "RunResult", "explain_failure"]

_SYS_CLASS_NET = Path("/sys/class/net")
# Linux interface names: at most 15 characters (IFNAMSIZ - 1), no '/' or spaces.
_NAME = re.compile(r"[A-Za-z0-9_.-]{1,15}")


@dataclass(frozen=True, slots=True)
class RunResult:
    """What one command did: its exit status and its error output."""

    returncode: int
    stderr: str


Runner = Callable[[Sequence[str]], RunResult]


def run_command(argv: Sequence[str]) -> RunResult:
    """Run *argv* and return its status and stderr (the default :data:`Runner`)."""
    if shutil.which(argv[0]) is None:
        return RunResult(127, f"{argv[0]}: command not found")
    proc = subprocess.run(list(argv), capture_output=True, text=True, check=False, timeout=30)
    return RunResult(proc.returncode, (proc.stderr or proc.stdout).strip())


def explain_failure(argv: Sequence[str], result: RunResult, name: str) -> str:
    """One line saying why *argv* failed and what to do about it."""
    err = " ".join(result.stderr.split())
    low = err.lower()
    cmd = " ".join(argv)
    if result.returncode == 127 or "command not found" in low:
        return (f"`{argv[0]}` is not installed (package iproute2); it is needed to "
                f"manage {name}")
    if "unknown device type" in low or ("not supported" in low and "add" in argv):
        return (f"this kernel has no vcan support (`{cmd}` says: {err}); use the in-process "
                f"bus `virtual:bench`, or a QEMU guest with a CAN-enabled kernel "
                f"(tools/run-with-vcan.sh; docs/design.md)")
    if "operation not permitted" in low or "permission denied" in low:
        return f"`{cmd}` needs root (CAP_NET_ADMIN): run it with sudo ({err})"
    if "cannot find device" in low:
        return f"interface {name!r} does not exist ({err})"
    return f"`{cmd}` failed with status {result.returncode}: {err or 'no message'}"


def _check_name(name: str) -> None:
    if not _NAME.fullmatch(name) or name in (".", ".."):
        raise VcanError(f"{name!r} is not a valid interface name (1..15 of A-Z a-z 0-9 _ . -)")


def _run(argv: Sequence[str], name: str, run: Runner) -> None:
    result = run(argv)
    if result.returncode != 0:
        raise VcanError(explain_failure(argv, result, name))


def vcan_up(name: str, run: Runner = run_command, sys_class_net: Path = _SYS_CLASS_NET) -> str:
    """Create (if needed) and bring up the vcan interface *name*.

    Returns
    -------
    str
        What was done, one line.

    Raises
    ------
    VcanError
        One line: no vcan in the kernel, no permission, no ``ip``, or
        *name* exists but is not a CAN interface.
    """
    _check_name(name)
    created = False
    if not socketcan_available(name, sys_class_net):
        if (sys_class_net / name).exists():
            raise VcanError(f"{name!r} exists but is not a CAN interface; pick another name")
        _run(["ip", "link", "add", "dev", name, "type", "vcan"], name, run)
        created = True
    _run(["ip", "link", "set", name, "up"], name, run)
    return f"{name} {'created and ' if created else ''}up (use the bus spec socketcan:{name})"


def vcan_down(name: str, run: Runner = run_command, sys_class_net: Path = _SYS_CLASS_NET) -> str:
    """Remove the vcan interface *name* (nothing to do if it does not exist).

    Raises
    ------
    VcanError
        One line: no permission, no ``ip``, or *name* is not a CAN interface
        (refused, so that a typo cannot delete a real network device).
    """
    _check_name(name)
    if not (sys_class_net / name).exists():
        return f"{name} does not exist; nothing to do"
    if not socketcan_available(name, sys_class_net):
        raise VcanError(f"{name!r} is not a CAN interface; refusing to delete it")
    _run(["ip", "link", "delete", "dev", name], name, run)
    return f"{name} removed"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the arguments of ``vcan``."""
    parser.add_argument("action", choices=("up", "down"), help="create and bring up, or remove")
    parser.add_argument("name", nargs="?", default="vcan0", help="interface name (default vcan0)")


def main(args: argparse.Namespace) -> int:
    """Run ``vcan up|down``; 0 on success, 1 with one line on stderr otherwise."""
    action = vcan_up if args.action == "up" else vcan_down
    try:
        print(action(args.name))
    except VcanError as exc:
        print(f"vcan {args.action} {args.name}: {exc}", file=sys.stderr)
        return 1
    return 0
