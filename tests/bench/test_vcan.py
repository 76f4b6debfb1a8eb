"""Tests over a real SocketCAN bus (vcan0), each node in its own process.

Run them with ``make test-vcan``: ``tools/run-with-vcan.sh`` runs pytest on the
host when its kernel has vcan, and inside a small QEMU guest (vcan0 up)
otherwise. Plain ``make test`` deselects the ``vcan`` marker.

Inside the guest Python runs several times slower than on the host and a frame
round trip between two processes takes a few milliseconds: these tests prove
function over real SocketCAN, never timing. Timeouts are generous for that.

To add a test: take the ``vcan_channel`` fixture (it skips, with the reason,
where no vcan0 can be opened) and start the processes with ``start_node`` /
``finish_node`` (or ``subprocess`` directly).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.vcan

CHANNEL = os.environ.get("VCAN_CHANNEL", "vcan0")
REPO_ROOT = Path(__file__).resolve().parents[2]
#: Generous: Python in the TCG guest is slow, and the guest shares its CPU.
NODE_TIMEOUT_S = float(os.environ.get("VCAN_NODE_TIMEOUT", "600"))


# ----------------------------------------------------------------- fixtures


@pytest.fixture(scope="session")
def vcan_channel() -> str:
    """The SocketCAN channel name, once a socketcan bus has been opened on it."""
    if not sys.platform.startswith("linux"):
        pytest.skip("SocketCAN needs Linux; run through `make test-vcan`")
    if not Path("/sys/class/net", CHANNEL).exists():
        pytest.skip(
            f"no {CHANNEL} on this kernel; run through `make test-vcan` "
            "(tools/run-with-vcan.sh brings one up, in a QEMU guest if need be)"
        )
    import can

    try:
        bus = can.Bus(interface="socketcan", channel=CHANNEL)
    except (OSError, can.CanError) as exc:
        pytest.skip(f"cannot open socketcan:{CHANNEL}: {exc}")
    bus.shutdown()
    return CHANNEL


def start_node(*args: str, env: dict[str, str] | None = None) -> subprocess.Popen:
    """Starts ``python <args>`` from the repository root, text pipes."""
    return subprocess.Popen(
        [sys.executable, *args],
        cwd=REPO_ROOT,
        env={**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})},
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def wait_for_line(proc: subprocess.Popen, expected: str, timeout: float = NODE_TIMEOUT_S) -> None:
    """Reads proc's stdout until a line equal to ``expected`` (readiness handshake)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if line.strip() == expected:
            return
        if not line and proc.poll() is not None:
            break
    proc.kill()
    out, err = proc.communicate()
    pytest.fail(f"node never printed {expected!r} (exit {proc.returncode}):\n{out}\n{err}")


def finish_node(proc: subprocess.Popen, timeout: float = NODE_TIMEOUT_S) -> str:
    """Waits for proc; fails the test on a non-zero exit. Returns the rest of stdout."""
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        pytest.fail(f"node did not finish within {timeout:.0f} s:\n{out}\n{err}")
    if proc.returncode != 0:
        pytest.fail(f"node exited {proc.returncode}:\n{out}\n{err}")
    return out


# ------------------------------------------------------- smoke: frame exchange

SMOKE_FRAMES = 100
SMOKE_IDS = (0x5A0, 0x5A7)  # 11-bit range used only by this test
SMOKE_EXT_BASE = 0x15A0000  # 29-bit ids used only by this test


def smoke_frame(i: int) -> tuple[int, bool, bytes]:
    """Frame i of the smoke exchange: (arbitration id, extended, data)."""
    extended = i % 10 == 9
    arb = SMOKE_EXT_BASE + i if extended else SMOKE_IDS[0] + i % 8
    dlc = i % 9
    data = bytes([i, 0xFF - i, 0xA5, 0x5A, i ^ 0x3C, 0x00, 0xFF, i >> 1][:dlc])
    return arb, extended, data


def _receive(channel: str, count: int, timeout: float) -> int:
    import can

    filters = [
        {"can_id": SMOKE_IDS[0], "can_mask": 0x7F8, "extended": False},
        {"can_id": SMOKE_EXT_BASE, "can_mask": 0x1FFFFF00, "extended": True},
    ]
    got = []
    with can.Bus(interface="socketcan", channel=channel, can_filters=filters) as bus:
        print("READY", flush=True)
        deadline = time.monotonic() + timeout
        while len(got) < count and time.monotonic() < deadline:
            msg = bus.recv(timeout=1.0)
            if msg is not None:
                got.append([msg.arbitration_id, msg.is_extended_id, msg.data.hex()])
    print(json.dumps(got), flush=True)
    return 0 if len(got) == count else 1


def _send(channel: str, count: int) -> int:
    import can

    with can.Bus(interface="socketcan", channel=channel) as bus:
        for i in range(count):
            arb, extended, data = smoke_frame(i)
            msg = can.Message(arbitration_id=arb, is_extended_id=extended, data=data)
            for _attempt in range(100):  # ENOBUFS when the tx queue is full
                try:
                    bus.send(msg, timeout=1.0)
                    break
                except can.CanOperationError:
                    time.sleep(0.01)
            else:
                print(f"could not send frame {i}", file=sys.stderr)
                return 1
    return 0


def test_two_processes_exchange_frames(vcan_channel: str) -> None:
    receiver = start_node(__file__, "receive", vcan_channel, str(SMOKE_FRAMES))
    wait_for_line(receiver, "READY")
    sender = start_node(__file__, "send", vcan_channel, str(SMOKE_FRAMES))
    finish_node(sender)
    received = json.loads(finish_node(receiver).strip().splitlines()[-1])

    expected = [[arb, ext, data.hex()] for arb, ext, data in map(smoke_frame, range(SMOKE_FRAMES))]
    assert len(received) == SMOKE_FRAMES
    assert received == expected  # content, order, ids, DLCs


# --------------------------------------------------------------- node entry


def _main(argv: list[str]) -> int:
    role, channel, count = argv[0], argv[1], int(argv[2])
    if role == "receive":
        return _receive(channel, count, NODE_TIMEOUT_S)
    if role == "send":
        return _send(channel, count)
    raise SystemExit(f"unknown role {role!r}")


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
