"""Bus load: frame lengths against hand-computed values, the 60 % budget, the report."""

from __future__ import annotations

import argparse
import io

import pytest

from dbc import load_contract
from dbc.busload import LOAD_BUDGET, bus_load, frame_bits
from dbc.report import add_arguments, format_report, main


@pytest.fixture(scope="module")
def wc():
    return load_contract()


# Hand-computed: stuffed region L = 34 + 8n (11-bit) or 54 + 8n (29-bit),
# stuff bits floor((L-1)/4), plus 13 tail bits.
#   n=8, 11-bit: L=98, 24 stuff, 98+24+13 = 135
#   n=4, 11-bit: L=66, 16 stuff, 66+16+13 = 95
#   n=0, 11-bit: L=34,  8 stuff, 34+8+13  = 55
#   n=1, 11-bit: L=42, 10 stuff, 42+10+13 = 65
#   n=8, 29-bit: L=118, 29 stuff, 118+29+13 = 160
#   n=0, 29-bit: L=54, 13 stuff, 54+13+13 = 80
@pytest.mark.parametrize("n, extended, bits", [
    (8, False, 135), (4, False, 95), (0, False, 55), (1, False, 65), (8, True, 160), (0, True, 80),
])
def test_frame_bits_hand_computed(n, extended, bits) -> None:
    assert frame_bits(n, extended) == bits


def test_frame_bits_equal_canbusload_worst_case_for_all_lengths() -> None:
    # can-utils canframelen.c, CFL_WORSTCASE: (eff ? 80 : 55) + 10 * len
    for n in range(9):
        assert frame_bits(n) == 55 + 10 * n
        assert frame_bits(n, True) == 80 + 10 * n
    with pytest.raises(ValueError):
        frame_bits(9)


def test_drive_set_load_hand_computed(wc) -> None:
    # 4 frames of 135 bits per 1 ms, 3 per 10 ms (EcuStatus, EcuFdi, BenchSetpoint),
    # 1 per 100 ms: 540000 + 40500 + 1350 = 581850 bit/s.
    load = bus_load(wc, 1e6)
    assert load.drive_load == pytest.approx(0.58185)
    assert load.artifact_load == pytest.approx(95 / 1e-3 / 1e6)  # SimSync: 95 bits each 1 ms
    assert load.total_load == pytest.approx(0.67685)
    by_name = {m.name: m for m in load.messages}
    assert by_name["SimSync"].artifact and by_name["SimSync"].bits == 95
    assert by_name["EcuDiagnostics"].load == pytest.approx(1350 / 1e6)
    assert bus_load(wc, 500e3).drive_load == pytest.approx(2 * 0.58185)


def test_drive_set_under_budget_at_1mbit_1ms(wc) -> None:
    load = bus_load(wc, 1e6, control_period=1e-3)
    assert LOAD_BUDGET == 0.60
    assert load.within_budget and load.drive_load < 0.60
    # the same set with SimSync counted would not be: it must stay separate
    assert load.total_load > 0.60


def test_control_period_scales_cycle_times(wc) -> None:
    assert bus_load(wc, 1e6, control_period=2e-3).drive_load == pytest.approx(0.58185 / 2)
    assert not bus_load(wc, 1e6, control_period=0.5e-3).within_budget
    with pytest.raises(ValueError):
        bus_load(wc, 0.0)


def _args(argv):
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    return parser.parse_args(argv)


def test_report_lists_every_message_and_both_bitrates(wc) -> None:
    text = format_report(wc)
    for name in wc.message_names:
        assert name in text
    assert "500 kbit/s" in text and "1 Mbit/s" in text
    assert "58.18%" in text and "116.37%" in text  # drive totals
    drive_part, artifact_part = text.split("Simulation artifacts")
    assert "SimSync" not in drive_part and "SimSync" in artifact_part


def test_report_main(capsys) -> None:
    out = io.StringIO()
    assert main(_args([]), out=out) == 0
    assert "within the 60 % budget" in out.getvalue()
    assert main(_args(["--check", "--control-period-ms", "0.5"]), out=io.StringIO()) == 1
    assert main(_args(["--dbc", "no/such.dbc"])) == 2
    assert "cannot load" in capsys.readouterr().err
