"""dbc.progress: plain lines when stderr is not a terminal, a tqdm bar when it is; analyze's sweep counts."""

from __future__ import annotations

import io
import os
import re

import numpy as np

from dbc.progress import Progress, Stages

LINE = re.compile(r"^analyze: (\d+)/(\d+) frequencies \((\d+) %\), (\d+) s$")


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def test_plain_lines_on_stderr_not_stdout_increasing_to_the_total(capsys):
    clock = Clock()
    total = 120
    with Progress("analyze", total, "frequencies", every=5.0, clock=clock) as p:
        for k in range(1, total + 1):
            clock.t += 0.25  # 30 s in all: a line at most every 5 s
            p.update(k, total)
    out, err = capsys.readouterr()
    assert out == ""
    lines = err.splitlines()
    counts = [int(LINE.match(line).group(1)) for line in lines]
    assert all(int(LINE.match(line).group(2)) == total for line in lines)
    assert counts == sorted(set(counts))  # strictly increasing
    assert counts[-1] == total
    # at most one line per 5 s of 30 s, plus the first and the last
    assert 2 <= len(lines) <= 30 / 5 + 2
    assert LINE.match(lines[-1]).group(3) == "100"


def test_delay_keeps_short_work_silent(capsys):
    clock = Clock()
    with Progress("replay", None, "frames", delay=2.0, clock=clock) as p:
        clock.t = 1.0
        p.update(500)
    assert capsys.readouterr() == ("", "")


def test_terminal_mode_when_stderr_is_a_tty():
    import fcntl
    import select
    import struct
    import termios

    master, slave = os.openpty()
    # a fresh pty is 0 columns wide; a real terminal has a width
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 80, 0, 0))
    try:
        with open(slave, "w", closefd=False) as tty:
            p = Progress("analyze", 10, "frequencies", stream=tty)
            assert p.terminal
            for k in range(1, 11):
                p.update(k)
            assert p._bar is not None and p._bar.n == 10  # drawn by tqdm
            p.close()
        # one read of a pty can return only the first chunk of what was
        # written (a clean-clone CI run saw only the 0/10 bar), so read
        # until the final bar is in or nothing more comes for 5 s
        text = ""
        while "10/10" not in text and select.select([master], [], [], 5.0)[0]:
            text += os.read(master, 65536).decode("utf-8", "replace")
        assert "\r" in text and "10/10" in text  # a bar redrawn in place, not lines
    finally:
        os.close(master)
        os.close(slave)
    plain = Progress("analyze", 10, "frequencies", stream=io.StringIO())
    assert not plain.terminal


def test_analyze_sweep_reports_every_grid_frequency():
    from controller.design.analyze import analyze_controller
    from controller.design.models import PAPER_K1_EQ22, tf_from_coeffs

    omega = np.geomspace(1e-2, 1e4, 17)
    n_grid = sum(1 for _ in omega)  # counted from the grid, not from the sweep
    seen: dict[str, list[tuple[int, int]]] = {}
    analyze_controller(tf_from_coeffs(*PAPER_K1_EQ22), "K1", omega=omega,
                       counts=lambda label, done, total: seen.setdefault(label, []).append((done, total)))
    assert set(seen) == {"K1 μ RS", "K1 μ NP", "K1 μ RP"}
    for calls in seen.values():
        assert all(total == n_grid for _, total in calls)
        done = [d for d, _ in calls]
        assert done == sorted(done) and done[-1] == n_grid


def test_stages_one_display_per_label(capsys):
    with Stages("drive-ecu design", "steps") as st:
        st("K1 D-K", 1, 2)
        st("K1 D-K", 2, 2)
        st("K1 DG-K", 1, 1)
    out, err = capsys.readouterr()
    assert out == ""
    assert err.splitlines()[-1].startswith("drive-ecu design: K1 DG-K: 1/1 steps (100 %)")
    assert "drive-ecu design: K1 D-K: 2/2 steps (100 %)" in err
