"""drive.dbc as a user's tool (CANdb++, cantools, SavvyCAN) shows it.

Every signal says what it is: a unit (``-`` for a dimensionless value) or a
value table for a flag or an enumeration, and a comment. Every value table
the ECU's code also has as an enumeration holds the same names for the same
numbers, so that a tool decoding the bus and the code cannot disagree.
"""

from __future__ import annotations

import enum
import inspect

import cantools
import pytest

from controller import ftc, safety
from dbc import default_dbc_path
from emulator import control, scenario, verdicts
from emulator.fault_injection import FAULT_KINDS

DB = cantools.database.load_file(str(default_dbc_path()))
SIGNALS = [(m, s) for m in DB.messages for s in m.signals]
#: the code's enumerations of what goes on the wire: every IntEnum of the ECU's
#: state machine and switching law, found by looking, not listed by hand
CODE_ENUMS = {name: cls for module in (ftc, safety)
              for name, cls in inspect.getmembers(module, inspect.isclass)
              if issubclass(cls, enum.IntEnum) and cls.__module__ == module.__name__}
#: the operator's requests are the plant node's to decode: emulator.control's enumerations
OPERATOR_ENUMS = {name: cls for name, cls in inspect.getmembers(control, inspect.isclass)
                  if issubclass(cls, enum.IntEnum) and cls.__module__ == control.__name__}


def _table(choices) -> dict[int, str]:
    return {int(k): str(v) for k, v in choices.items()}


def _named_table(signal) -> str | None:
    """Name of the VAL_TABLE_ whose entries equal the signal's VAL_, if one does."""
    mine = _table(signal.choices)
    names = [n for n, t in DB.dbc.value_tables.items() if _table(t) == mine]
    assert len(names) <= 1, f"{signal.name}: value tables {names} are the same"
    return names[0] if names else None


def undocumented(db) -> tuple[list[str], list[str]]:
    """Signals without unit or value table, and signals without comment."""
    signals = [s for m in db.messages for s in m.signals]
    bare = sorted(s.name for s in signals if not (s.unit or "").strip() and not s.choices)
    silent = sorted(s.name for s in signals if not (s.comment or "").strip())
    return bare, silent


def test_every_signal_has_a_unit_or_a_value_table_and_a_comment():
    bare, silent = undocumented(DB)
    assert bare == [], "no unit (write - for a dimensionless value) and no value table"
    assert silent == [], "no CM_ comment"


def test_every_message_has_a_comment():
    assert [m.name for m in DB.messages if not (m.comment or "").strip()] == []


def test_dbc_text_is_ascii():
    # cantools and CANdb++ read a DBC as cp1252: a UTF-8 middle dot (N·m)
    # would come out as two characters there, so units are written N.m
    raw = default_dbc_path().read_bytes()
    bad = sorted({b for b in raw if b > 0x7F})
    assert bad == [], f"non-ASCII bytes {[hex(b) for b in bad]} in drive.dbc"


def test_torque_unit_is_written_one_way():
    units = {s.unit for _, s in SIGNALS if s.unit and "m" in s.unit and "N" in s.unit}
    assert units == {"N.m"}


@pytest.mark.parametrize("message, signal", [(m, s) for m, s in SIGNALS if s.choices],
                         ids=[s.name for _, s in SIGNALS if s.choices])
def test_value_tables_match_the_code_enumerations(message, signal):
    name = _named_table(signal)
    assert name is not None, f"{signal.name}: its VAL_ is no VAL_TABLE_ of the DBC"
    table = _table(signal.choices)
    if name in CODE_ENUMS:
        assert table == {e.value: e.name for e in CODE_ENUMS[name]}, name
    elif message.senders == ["OPERATOR"] and name in OPERATOR_ENUMS:
        assert table == {e.value: e.name for e in OPERATOR_ENUMS[name]}, name
    else:
        # only flags may go without a code enumeration: a wider table is a
        # state or a reason that the ECU's code must name the same way
        assert set(table) == {0, 1} and signal.length == 1, \
            f"{signal.name}: table {name} has no enumeration in controller.ftc/safety"
    # the DBC [min|max] admits exactly the named values' span
    assert (signal.minimum, signal.maximum) == (min(table), max(table)), signal.name


def test_every_code_enumeration_is_a_dbc_value_table():
    assert set(CODE_ENUMS) <= set(DB.dbc.value_tables), set(CODE_ENUMS) - set(DB.dbc.value_tables)
    assert len(CODE_ENUMS) >= 5  # the search finds them (EcuState, FaultCode, ...)
    for name, cls in CODE_ENUMS.items():
        assert _table(DB.dbc.value_tables[name]) == {e.value: e.name for e in cls}, name


def test_emulator_side_copies_match_the_value_tables():
    # emulator/ does not import controller/: it writes the names out again
    tables = {n: _table(t) for n, t in DB.dbc.value_tables.items()}
    assert tuple(tables["ControllerMode"].values()) == scenario.CONTROLLER_MODES
    for name, copy in (("EcuState", verdicts.ECU_STATES), ("FaultCode", verdicts.FAULT_CODES),
                       ("ActiveController", verdicts.ACTIVE_CONTROLLERS),
                       ("SwitchReason", verdicts.SWITCH_REASONS)):
        assert {v: k for k, v in copy.items()} == tables[name], name


def test_operator_tables_are_the_plant_side_enumerations():
    assert set(OPERATOR_ENUMS) == {"FaultAction", "FaultKind", "FaultTarget", "EnableRequest"}
    for name, cls in OPERATOR_ENUMS.items():
        assert _table(DB.dbc.value_tables[name]) == {e.value: e.name for e in cls}, name
    # the kind table is the fault registry, in its order
    assert [e.name.lower() for e in control.FaultKind] == list(FAULT_KINDS)
    # every faultable signal and message is a target, named as the DBC names them
    for target, (message, signal) in control.TARGETS.items():
        msg = DB.get_message_by_name(message)
        assert not signal or f"{message}_{signal}" in [s.name for s in msg.signals], target
    slot = DB.get_message_by_name("BenchFault").get_signal_by_name("BenchFault_Slot")
    assert (slot.minimum, slot.maximum) == (0, control.RUNTIME_FAULT_SLOTS - 1)


def test_a_missing_unit_or_comment_is_caught(tmp_path):
    # the checks above can fail: strip one unit, one value table and one comment
    text = default_dbc_path().read_text(encoding="ascii")
    text = text.replace('[-32.768|32.767] "A" ECU', '[-32.768|32.767] "" ECU', 1)
    text = text.replace('VAL_ 512 EcuStatus_Alarm 0 "NO_ALARM" 1 "ALARM" ;\n', "")
    text = text.replace('CM_ SG_ 514 EcuDiagnostics_WrongCrc "Frames dropped for a CRC mismatch.";\n', "")
    path = tmp_path / "stripped.dbc"
    path.write_text(text, encoding="ascii")
    bare, silent = undocumented(cantools.database.load_file(str(path)))
    assert bare == ["EcuStatus_Alarm", "PhaseCurrents_Ia"]
    assert silent == ["EcuDiagnostics_WrongCrc"]
