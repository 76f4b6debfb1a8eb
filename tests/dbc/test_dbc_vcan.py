"""``vcan up|down``: commands issued and the one-line messages of each failure."""

from __future__ import annotations

import argparse

import pytest

from dbc import VcanError
from dbc.vcan import RunResult, add_arguments, main, vcan_down, vcan_up


class FakeIp:
    """Records commands and answers with canned results (no root, no kernel needed)."""

    def __init__(self, answers=None):
        self.calls = []
        self.answers = answers or {}

    def __call__(self, argv):
        self.calls.append(list(argv))
        return self.answers.get(argv[2], RunResult(0, ""))


def _net(tmp_path, name, link_type):
    (tmp_path / name).mkdir()
    (tmp_path / name / "type").write_text(f"{link_type}\n")


def test_up_creates_then_sets_up(tmp_path) -> None:
    ip = FakeIp()
    text = vcan_up("vcan0", run=ip, sys_class_net=tmp_path)
    assert ip.calls == [["ip", "link", "add", "dev", "vcan0", "type", "vcan"],
                        ["ip", "link", "set", "vcan0", "up"]]
    assert "socketcan:vcan0" in text


def test_up_existing_only_sets_up(tmp_path) -> None:
    _net(tmp_path, "vcan0", 280)
    ip = FakeIp()
    vcan_up("vcan0", run=ip, sys_class_net=tmp_path)
    assert ip.calls == [["ip", "link", "set", "vcan0", "up"]]


def test_kernel_without_vcan_is_said_plainly(tmp_path) -> None:
    # what `ip` prints on this project's CI kernel (checked by hand: rc 2)
    ip = FakeIp({"add": RunResult(2, "Error: Unknown device type.\n")})
    with pytest.raises(VcanError) as info:
        vcan_up("vcan0", run=ip, sys_class_net=tmp_path)
    text = str(info.value)
    assert "\n" not in text
    assert "this kernel has no vcan support" in text and "virtual:bench" in text
    assert len(ip.calls) == 1  # did not go on to `set up`


def test_other_failures_are_one_line(tmp_path) -> None:
    cases = [
        (RunResult(2, "RTNETLINK answers: Operation not permitted"), "needs root"),
        (RunResult(127, "ip: command not found"), "not installed"),
        (RunResult(2, "RTNETLINK answers: Operation not supported"), "no vcan support"),
        (RunResult(9, ""), "status 9"),
    ]
    for result, expected in cases:
        with pytest.raises(VcanError, match=expected) as info:
            vcan_up("vcan1", run=FakeIp({"add": result}), sys_class_net=tmp_path)
        assert "\n" not in str(info.value)


def test_refuses_non_can_and_bad_names(tmp_path) -> None:
    _net(tmp_path, "eth0", 1)
    ip = FakeIp()
    with pytest.raises(VcanError, match="not a CAN interface"):
        vcan_up("eth0", run=ip, sys_class_net=tmp_path)
    with pytest.raises(VcanError, match="refusing"):
        vcan_down("eth0", run=ip, sys_class_net=tmp_path)
    for bad in ("", "a" * 16, "../x", "vcan 0"):
        with pytest.raises(VcanError, match="not a valid interface name"):
            vcan_up(bad, run=ip, sys_class_net=tmp_path)
    assert ip.calls == []


def test_down(tmp_path) -> None:
    ip = FakeIp()
    assert "nothing to do" in vcan_down("vcan0", run=ip, sys_class_net=tmp_path)
    _net(tmp_path, "vcan0", 280)
    assert vcan_down("vcan0", run=ip, sys_class_net=tmp_path) == "vcan0 removed"
    assert ip.calls == [["ip", "link", "delete", "dev", "vcan0"]]


def test_real_host_up_either_works_or_says_why(capsys) -> None:
    # On a kernel without vcan (this project's CI) this exercises the real
    # error path of `ip`; on a host with vcan and root it creates and removes
    # a test interface.
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    rc = main(parser.parse_args(["up", "dbctest0"]))
    captured = capsys.readouterr()
    if rc == 0:
        assert main(parser.parse_args(["down", "dbctest0"])) == 0
    else:
        lines = captured.err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("vcan up dbctest0: ")
        assert any(s in lines[0] for s in ("no vcan support", "needs root", "not installed"))
