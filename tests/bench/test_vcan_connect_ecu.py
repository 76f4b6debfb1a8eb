"""docs/connect-an-ecu.md's can-utils session, run on a real SocketCAN vcan0.

Part of ``make test-vcan``; alone: ``bash tools/run-with-vcan.sh
.venv/bin/python -m pytest -q -m vcan tests/bench/test_vcan_connect_ecu.py``
(in the QEMU guest where the host kernel has no vcan; it skips without
can-utils' cansend and candump). The commands are
taken from the page itself, not copied here: ``drive-emulator run`` as the
plant (``python -m emulator``, the environment's interpreter), ``candump
vcan0`` as terminal 2, and the page's ``cansend`` frames, each sent once the
plant's frames the page shows before it are on the bus. Then the plant's
check table must be the page's, with exit 0; the same session without
``--check-deadline 60`` must report the two late periods and exit 3.

Nothing is timed: the waits are hang guards, generous for the guest.
"""

from __future__ import annotations

import importlib.util
import os
import queue
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.vcan

CHANNEL = "vcan0"  # the page's channel: the session is the page's, word for word
REPO_ROOT = Path(__file__).resolve().parents[2]
#: an identifier neither the plant nor the DBC uses (the vcan smoke test's range)
PROBE_ID = "5A0"
#: hang guard for one step of the session (a Python start-up in the guest takes ~30 s)
STEP_TIMEOUT_S = float(os.environ.get("VCAN_NODE_TIMEOUT", "600"))


def _doc():
    """tests/emulator/test_connect_ecu_doc.py: the page's session parser."""
    path = REPO_ROOT / "tests" / "emulator" / "test_connect_ecu_doc.py"
    spec = importlib.util.spec_from_file_location("connect_ecu_doc", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def can_utils() -> None:
    if not Path("/sys/class/net", CHANNEL).exists():
        pytest.skip(f"no {CHANNEL} on this kernel; run through `make test-vcan`")
    for tool in ("cansend", "candump"):
        if shutil.which(tool) is None:
            pytest.skip(f"{tool} (can-utils) is not installed")


class _Lines:
    """A process's stdout lines, read by a thread (readline must not block the test)."""

    def __init__(self, proc: subprocess.Popen) -> None:
        self.q: queue.Queue[str] = queue.Queue()
        self.seen: list[str] = []

        def pump():
            for line in proc.stdout:
                self.q.put(line.rstrip("\n"))

        threading.Thread(target=pump, daemon=True).start()

    def wait_for(self, expected: list[str], timeout: float = STEP_TIMEOUT_S) -> None:
        """Until the next lines are *expected* (compared word by word: candump pads)."""
        end = time.monotonic() + timeout
        for want in expected:
            while True:
                try:
                    line = self.q.get(timeout=max(end - time.monotonic(), 0.01))
                except queue.Empty:
                    pytest.fail(f"never saw {want!r}; saw {self.seen}")
                self.seen.append(line)
                if line.split():
                    break
            assert line.split() == want.split(), (line, want, self.seen)


def _plant(words: list[str]) -> subprocess.Popen:
    assert words[0] == "drive-emulator"
    return subprocess.Popen([sys.executable, "-m", "emulator", *words[1:]], cwd=REPO_ROOT,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"},
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _wait_for_stderr_line(proc: subprocess.Popen, start: str) -> None:
    end = time.monotonic() + STEP_TIMEOUT_S
    while time.monotonic() < end:
        line = proc.stderr.readline()
        if line.startswith(start):
            return
        if not line and proc.poll() is not None:
            break
    proc.kill()
    pytest.fail(f"the plant never printed {start!r}: {proc.communicate()}")


def _session(doc, run_words: list[str]) -> tuple[int, str]:
    """The page's session with *run_words* as terminal 1's command; (exit status, stdout)."""
    session = doc.session()
    dump_words = next(w for w, _ in session if w[0] == "candump")
    if shutil.which("stdbuf"):
        dump_words = ["stdbuf", "-oL", *dump_words]  # a line as each frame comes, into a pipe
    sends = [w for w, _ in session if w[0] == "cansend"]
    # what candump prints over the session: the page's lines, then the frames sent after
    # the last of them (the page does not show those)
    shown = [line for _, output in session for line in output if doc._CANDUMP.match(line)]
    expected = [line.split() for line in shown]
    for words in sends:
        if _as_candump(words[2]).split() not in expected:
            expected.append(_as_candump(words[2]).split())
    at = [expected.index(_as_candump(w[2]).split()) for w in sends] + [len(expected)]
    candump = subprocess.Popen(dump_words, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True)
    plant = None
    try:
        dump = _Lines(candump)
        # candump listens once it shows a frame: one on an identifier of no one's, sent
        # before the plant starts (so the plant never sees it)
        probe = f"{PROBE_ID}#00"
        end = time.monotonic() + STEP_TIMEOUT_S
        while not any(line.split()[:2] == [CHANNEL, PROBE_ID] for line in dump.seen):
            assert time.monotonic() < end, "candump never showed the probe frame"
            subprocess.run(["cansend", CHANNEL, probe], check=True, timeout=STEP_TIMEOUT_S)
            try:
                dump.seen.append(dump.q.get(timeout=2.0))
            except queue.Empty:
                pass
        time.sleep(0.5)
        while not dump.q.empty():  # a second probe's line, if the first was only slow
            dump.seen.append(dump.q.get())
        plant = _plant(run_words)
        _wait_for_stderr_line(plant, "drive-emulator: lockstep on socketcan:vcan0, waiting")
        for j, words in enumerate(sends):
            subprocess.run(words, check=True, timeout=STEP_TIMEOUT_S)
            # the frame just sent, then what the plant sends before the next answer is due
            dump.wait_for([" ".join(w) for w in expected[at[j]:at[j + 1]]])
        out, err = plant.communicate(timeout=STEP_TIMEOUT_S)
        return plant.returncode, out + err
    finally:
        if plant is not None and plant.poll() is None:
            plant.kill()
        candump.terminate()
        candump.wait(10)


def _as_candump(frame: str) -> str:
    ident, _, data = frame.partition("#")
    pairs = " ".join(data[i:i + 2] for i in range(0, len(data), 2))
    return f"{CHANNEL}  {ident}   [{len(data) // 2}]  {pairs}"


def test_the_pages_session_passes_the_check(can_utils):
    doc = _doc()
    session = doc.session()
    if os.geteuid() == 0:
        up = next(w for w, _ in session if w[:2] == ["drive-emulator", "vcan"])
        assert subprocess.run([sys.executable, "-m", "emulator", *up[1:]], cwd=REPO_ROOT,
                              timeout=STEP_TIMEOUT_S).returncode == 0
    run_words = next(w for w, _ in session if w[:2] == ["drive-emulator", "run"]
                     and "socketcan:vcan0" in w)
    status, out = _session(doc, run_words)
    shown_status = next(o for w, o in session if w[0] == "echo")
    assert status == int(shown_status[0]) == 0, out
    block = next(b for b in doc.re.findall(r"```console\n(.*?)```", doc.TEXT, doc.re.S)
                 if "ECU check: passed" in b)
    for line in block.splitlines():
        if line.startswith((" startup", " valid", "ECU check:", "drive-emulator: 2 periods")):
            assert line in out.splitlines(), (line, out)


def test_the_same_session_with_the_contracts_deadline_fails_on_late_periods(can_utils):
    doc = _doc()
    run_words = next(w for w, _ in doc.session() if w[:2] == ["drive-emulator", "run"]
                     and "socketcan:vcan0" in w)
    i = run_words.index("--check-deadline")
    status, out = _session(doc, run_words[:i] + run_words[i + 2:])
    assert status == 3, out
    assert any(line.split()[:2] == ["!late_response", "2"] for line in out.splitlines()), out
    assert "ECU check: FAILED, 2 violation(s) (rows marked !)" in out
