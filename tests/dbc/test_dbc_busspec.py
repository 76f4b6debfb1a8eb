"""Bus specs: parsing, the SocketCAN presence check, and the one-line errors."""

from __future__ import annotations

import logging
import can
import pytest

from dbc import BusSpecError
from dbc.busspec import BusSpec, check_bus_spec, open_bus, parse_bus_spec, parse_value, socketcan_available


def test_parse_examples() -> None:
    assert parse_bus_spec("socketcan:vcan0") == BusSpec("socketcan", "vcan0")
    assert parse_bus_spec("virtual:bench") == BusSpec("virtual", "bench")
    spec = parse_bus_spec("pcan:PCAN_USBBUS1,bitrate=1000000")
    assert spec.kwargs == {"interface": "pcan", "channel": "PCAN_USBBUS1", "bitrate": 1000000}
    assert str(spec) == "pcan:PCAN_USBBUS1,bitrate=1000000"
    spec = parse_bus_spec("slcan:/dev/ttyACM0@115200, tty_baudrate=115200 ,fd=off,sjw=0.5")
    assert spec.channel == "/dev/ttyACM0@115200"
    assert dict(spec.options) == {"tty_baudrate": 115200, "fd": False, "sjw": 0.5}
    assert parse_bus_spec("socketcand:vcan0,host=10.0.0.1,port=29536").kwargs["host"] == "10.0.0.1"


@pytest.mark.parametrize("text, value", [
    ("1000000", 1000000), ("-3", -3), ("0x7FF", 0x7FF), ("010", 10), ("1e6", 1e6),
    ("0.25", 0.25), ("true", True), ("No", False), ("ON", True), ("vcan0", "vcan0"),
    ("", ""), ("0x", "0x"),
])
def test_parse_value(text, value) -> None:
    got = parse_value(text)
    assert got == value and type(got) is type(value)


@pytest.mark.parametrize("text", ["vcan0", ":vcan0", "socketcan:", "virtual:a,b", "virtual:a,=1",
                                  "virtual:a,x=1,x=2", "virtual:a,channel=b", "virtual:a,1x=2"])
def test_malformed_specs(text) -> None:
    with pytest.raises(BusSpecError):
        parse_bus_spec(text)


def _fake_net(tmp_path, name, link_type):
    (tmp_path / name).mkdir()
    (tmp_path / name / "type").write_text(f"{link_type}\n")


def test_socketcan_available(tmp_path) -> None:
    _fake_net(tmp_path, "vcan0", 280)
    _fake_net(tmp_path, "eth0", 1)
    assert socketcan_available("vcan0", tmp_path)
    assert not socketcan_available("eth0", tmp_path)
    assert not socketcan_available("vcan9", tmp_path)
    assert not socketcan_available("../vcan0", tmp_path)
    assert not socketcan_available("", tmp_path)


def test_loopback_is_not_can_on_this_host() -> None:
    # lo exists on every Linux host and is ARPHRD_LOOPBACK (772)
    assert not socketcan_available("lo")


def test_missing_vcan_gives_one_line_with_the_fix(tmp_path) -> None:
    with pytest.raises(BusSpecError) as info:
        check_bus_spec("socketcan:vcan0", tmp_path)
    text = str(info.value)
    assert "\n" not in text
    assert "'vcan0' does not exist" in text
    assert "drive-emulator vcan up vcan0" in text and "ip link add dev vcan0 type vcan" in text
    _fake_net(tmp_path, "eth0", 1)
    with pytest.raises(BusSpecError, match="not a CAN"):
        check_bus_spec("socketcan:eth0", tmp_path)
    assert isinstance(info.value, OSError)


def test_unknown_and_refused_interfaces() -> None:
    with pytest.raises(BusSpecError, match="unknown python-can interface 'nosuch'"):
        open_bus("nosuch:x")
    with pytest.raises(BusSpecError, match="not used"):
        check_bus_spec("udp_multicast:224.0.0.1")


def test_missing_driver_is_one_line() -> None:
    # pcan needs the PCAN-Basic library, which this test host does not have;
    # whatever python-can raises must come back as one BusSpecError line.
    try:
        bus = open_bus("pcan:PCAN_USBBUS1,bitrate=1000000")
    except BusSpecError as exc:
        assert "\n" not in str(exc) and str(exc).startswith("pcan:PCAN_USBBUS1")
    else:  # a machine with a PCAN adapter
        bus.shutdown()


def test_open_virtual_bus_round_trip() -> None:
    a = open_bus("virtual:test_dbc_busspec_rt")
    b = open_bus(BusSpec("virtual", "test_dbc_busspec_rt"))
    try:
        assert isinstance(a, can.BusABC)
        a.send(can.Message(arbitration_id=0x123, data=b"\x01", is_extended_id=False))
        got = b.recv(timeout=1.0)
        assert got is not None and got.arbitration_id == 0x123
    finally:
        a.shutdown()
        b.shutdown()


def test_overrides_win() -> None:
    bus = open_bus("virtual:test_dbc_busspec_ov,receive_own_messages=false",
                   receive_own_messages=True)
    try:
        bus.send(can.Message(arbitration_id=1, data=b"", is_extended_id=False))
        assert bus.recv(timeout=1.0) is not None
    finally:
        bus.shutdown()


def _bus_that_warns(opens: bool):
    def fake_bus(**kwargs):
        # what python-can's pcan module does on import when a library is missing
        logging.getLogger("can.pcan").warning("uptime library not available")
        if not opens:
            raise can.CanError("pcanbasic library not found")
        return "a bus"
    return fake_bus


def test_driver_warnings_are_not_printed_before_the_one_line_error(monkeypatch, caplog) -> None:
    monkeypatch.setattr(can, "Bus", _bus_that_warns(opens=False))
    caplog.set_level(logging.DEBUG)
    with pytest.raises(BusSpecError, match="pcanbasic library not found"):
        open_bus("pcan:PCAN_USBBUS1,bitrate=1000000")
    assert not [r for r in caplog.records if r.name.startswith("can")]
    assert logging.getLogger("can").propagate


def test_driver_warnings_are_passed_on_when_the_bus_opens(monkeypatch, caplog) -> None:
    monkeypatch.setattr(can, "Bus", _bus_that_warns(opens=True))
    caplog.set_level(logging.DEBUG)
    assert open_bus("pcan:PCAN_USBBUS1") == "a bus"
    assert [r.getMessage() for r in caplog.records if r.name == "can.pcan"] == [
        "uptime library not available"]
