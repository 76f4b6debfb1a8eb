"""docs/connect-an-ecu.md against the code: every command, frame and number it shows.

The page's ``console`` blocks are the session: lines starting with ``$ `` are
commands, the others what the previous command printed. Nothing here needs
SocketCAN: the can-utils commands are checked for what they would put on the
bus (tests/bench/test_vcan_connect_ecu.py runs them on vcan0).
"""

from __future__ import annotations

import math
import re
import shlex
import subprocess
import sys
from pathlib import Path

import can
import cantools
import pytest

from dbc import load_contract
from dbc.e2e import check_p01_crc

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs" / "connect-an-ecu.md"
TEXT = DOC.read_text(encoding="utf-8")
DB = cantools.database.load_file(str(ROOT / "dbc" / "drive.dbc"))
C = load_contract()
#: the programs the page may run; anything else is a command this test does not know
PROGRAMS = {".", "drive-emulator", "drive-ecu", "cansend", "candump", "python", "echo"}
_CANDUMP = re.compile(r"^\s*(\w+)\s+([0-9A-F]{3})\s+\[(\d)\]\s+((?:[0-9A-F]{2}\s*)*)$")


def session() -> list[tuple[list[str], list[str]]]:
    """(command words, the output lines after it) in page order; output before any command of
    a block belongs to the last command of the blocks before."""
    out: list[tuple[list[str], list[str]]] = []
    for block in re.findall(r"```console\n(.*?)```", TEXT, re.S):
        lines = block.splitlines()
        i = 0
        while i < len(lines):
            line = lines[i]
            if line.startswith("$ "):
                cmd = line[2:]
                while cmd.endswith("\\"):
                    i += 1
                    cmd = cmd[:-1] + lines[i]
                out.append((shlex.split(cmd), []))
            else:
                assert out, f"output before any command: {line!r}"
                out[-1][1].append(line)
            i += 1
    return out


def commands(program: str) -> list[list[str]]:
    return [w for w, _ in session() if w[0] == program]


def parse_frame(text: str) -> can.Message:
    ident, _, data = text.partition("#")
    return can.Message(arbitration_id=int(ident, 16), data=bytes.fromhex(data),
                       is_extended_id=False)


def frame_text(msg: can.Message) -> str:
    return f"{msg.arbitration_id:03X}#{bytes(msg.data).hex().upper()}"


def candump_frames() -> list[str]:
    """Every frame the page shows candump printing, as ``ID#DATA``."""
    frames = []
    for _, output in session():
        for line in output:
            m = _CANDUMP.match(line)
            if m:
                data = m.group(4).split()
                assert int(m.group(3)) == len(data), line
                assert m.group(1) == "vcan0", line
                frames.append(f"{m.group(2)}#{''.join(data)}")
    return frames


def value_table() -> dict[str, tuple[str, dict[str, tuple[float, str]]]]:
    """The page's table "frame | message | values": frame -> (message, signal -> (value, unit))."""
    rows = {}
    for frame, message, values in re.findall(r"^\| `([0-9A-F]{3}#[0-9A-F]+)` \| (\w+) \| (.*) \|$",
                                             TEXT, re.M):
        parsed = {}
        for item in values.split(", "):
            name, _, rest = item.partition(" = ")
            number, _, unit = rest.partition(" ")
            parsed[name] = (float(number), unit)
        rows[frame] = (message, parsed)
    return rows


def test_the_page_has_the_session():
    words = [w[0] for w, _ in session()]
    assert set(words) <= PROGRAMS, set(words) - PROGRAMS
    assert words.count("cansend") == 5 and "candump" in words
    assert len(value_table()) == 12


@pytest.mark.parametrize("program", ["drive-emulator", "drive-ecu"])
def test_every_cli_command_parses(program):
    if program == "drive-emulator":
        from emulator.cli import COMMANDS, build_parser
    else:
        from controller.cli import COMMANDS, build_parser
    found = commands(program)
    if program == "drive-emulator":
        assert len(found) >= 4
    for words in found:
        argv = words[1:]
        args = build_parser(program, COMMANDS, argv).parse_args(argv)  # SystemExit fails it
        if argv[0] == "run" and "--check-ecu" in argv:
            assert args.check_ecu and args.scenario == "short-noise"


def test_the_run_command_is_what_the_text_says():
    from emulator.cli import COMMANDS, build_parser

    run = [w for w in commands("drive-emulator") if w[1] == "run" and "vcan0" in w[3]]
    assert len(run) == 1
    args = build_parser("drive-emulator", COMMANDS, run[0][1:]).parse_args(run[0][1:])
    # "two periods long", "a deadline of 60 s and a period timeout of 120 s", lockstep
    assert round(args.check_seconds / 1e-3) == 2
    assert (args.check_deadline, args.timeout, args.mode) == (60.0, 120.0, "lockstep")


def test_every_cansend_frame_is_a_valid_frame_with_a_good_crc_and_counter():
    """Decoded with cantools (not the project's codec) and the CRC with dbc/e2e.py; the
    counters step by one per message, and a period's DriveCommand and DriveFrame share one."""
    last: dict[str, int] = {}
    pairs: list[int] = []
    for words in commands("cansend"):
        assert words[1] == "vcan0" and len(words) == 3
        msg = parse_frame(words[2])
        message = DB.get_message_by_frame_id(msg.arbitration_id)
        assert len(msg.data) == message.length
        values = message.decode(bytes(msg.data), decode_choices=False)
        for sig in message.signals:  # inside the DBC ranges
            assert sig.minimum <= values[sig.name] <= sig.maximum, (sig.name, values)
        data_id = message.dbc.attributes["E2E_DataID"].value
        assert check_p01_crc(bytes(msg.data), data_id), words[2]
        counter = int(values[f"{message.name}_Counter"])
        if message.name in last:
            assert counter == (last[message.name] + 1) % 15, (message.name, counter)
        else:
            assert counter == 0
        last[message.name] = counter
        if message.name in ("DriveCommand", "DriveFrame"):
            pairs.append(counter)
        # the contract's own receiver agrees: valid, not only decodable
        assert C.receiver().check(msg).usable
    assert pairs == [0, 0, 1, 1]


def test_the_bytes_shown_decode_to_the_values_the_text_says():
    table = value_table()
    shown = candump_frames()
    sent = [w[2] for w in commands("cansend")]
    # every frame candump shows and every frame sent is in the table, and nothing else is
    assert set(shown) | set(sent) == set(table)
    assert set(sent) <= set(shown) | {"090#F911B80B00000000", "091#D001000000001027"}
    for frame, (name, stated) in table.items():
        message = DB.get_message_by_frame_id(int(frame[:3], 16))
        assert message.name == name
        values = message.decode(bytes.fromhex(frame[4:]), decode_choices=False)
        assert set(stated) == {s.name.removeprefix(f"{name}_") for s in message.signals}
        for sig in message.signals:
            value, unit = stated[sig.name.removeprefix(f"{name}_")]
            # the value to half its resolution, in the DBC's unit ("" and "-" say no unit)
            assert abs(values[sig.name] - value) <= sig.scale / 2 + 1e-12, (frame, sig.name)
            if sig.unit not in ("", "-", None):
                assert unit == sig.unit, (frame, sig.name, unit)


def test_the_plants_frames_are_those_the_plant_makes_for_short_noise():
    """Periods 0 and 1 of short-noise with the page's period-0 command, from the plant itself."""
    from emulator.node import PlantNode
    from emulator.scenario import load_scenario

    scenario = load_scenario("short-noise", C)
    node = PlantNode(scenario, C)
    sent = {w[2][:3]: parse_frame(w[2]) for w in commands("cansend")[1:3]}
    made = []
    for _k in range(2):
        made += [frame_text(m) for m in node.outgoing() + [node.sync_frame()]]
        node._cmd = C.decode(sent["090"])
        node._frame = C.decode(sent["091"])
        node.advance()
    plant_ids = {"100", "101", "300", "7F0"}
    assert [f for f in candump_frames() if f[:3] in plant_ids] == made
    assert scenario.time_of(0) == pytest.approx(-0.3)  # "t = -0.3 s"
    # "on its way to sqrt(2/3) x 3 A = 2.449 A": the power-invariant d current in phase a
    assert math.sqrt(2 / 3) * C.decode(sent["090"])["IsdRef"] == pytest.approx(2.449, abs=5e-4)


def test_the_check_tables_are_what_the_checker_prints_for_this_session():
    """The page's session fed to the checker: start-up, then per period the trigger and the
    page's two frames 7 s later (the page's shown response), deadline 60 s and the contract's."""
    from emulator.ecu_check import EcuChecker

    frames = [parse_frame(w[2]) for w in commands("cansend")]
    blocks = [b for b in re.findall(r"```console\n(.*?)```", TEXT, re.S) if "ECU check:" in b]
    assert len(blocks) == 2
    for deadline, block in zip((60.0, None), blocks):
        ch = EcuChecker(C, deadline, t0=-0.3)
        ch.frame(frames[0], 0.0)
        for k in range(2):
            ch.trigger(k, -0.3 + k * 1e-3, 10.0 * k + 1.0)
            ch.frame(frames[1 + 2 * k], 10.0 * k + 5.0)
            ch.frame(frames[2 + 2 * k], 10.0 * k + 8.0)
        ch.finish()
        table = ch.table().splitlines()
        lines = block.splitlines()
        start = lines.index(table[0])
        assert lines[start:start + len(table)] == table
        assert (ch.violations == 0) == (deadline == 60.0)


def test_the_pack_one_liner_prints_what_the_page_says():
    words, output = next((w, o) for w, o in session() if w[0] == "python")
    assert words[1] == "-c"
    got = subprocess.run([sys.executable, "-c", words[2]], capture_output=True, text=True,
                         cwd=ROOT, check=True).stdout.strip()
    assert got == output[0] == commands("cansend")[1][2]


def test_the_bus_load_figures():
    from dbc.busload import bus_load

    at_1m = bus_load(C, 1e6)
    ecu = sum(m.load for m in at_1m.messages if m.name in C.sent_by("ECU"))
    assert f"{at_1m.drive_load * 100:.2f} %" == "58.18 %" and "58.18 %" in TEXT
    assert f"own frames {ecu * 100:.2f} %" in TEXT
    assert f"SimSync adds {at_1m.artifact_load * 100:.2f} %" in TEXT
    assert f"it would\nbe {bus_load(C, 5e5).drive_load * 100:.0f} %" in TEXT


def test_the_message_tables_match_the_contract():
    rows = re.findall(r"^\| `(\w+)` \| 0x([0-9A-F]+) \| (\d) \| (\d+|-)", TEXT, re.M)
    assert {r[0] for r in rows} == set(C.sent_by("ECU")) | {
        "EncoderFeedback", "PhaseCurrents", "BenchSetpoint", "SimSync"}
    for name, ident, dlc, data_id in rows:
        spec = C.message(name)
        assert (int(ident, 16), int(dlc)) == (spec.frame_id, spec.length)
        assert (None if data_id == "-" else int(data_id)) == spec.data_id
