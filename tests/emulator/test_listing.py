"""``drive-emulator list``: every shipped file and every fault kind, one line each.

The expected sets come from where the rest of the code finds things (the
scenario and preset folders, the fault injector's registry, the DBC), not
from lists written here, so a new file or kind that the listing misses fails.
"""

from __future__ import annotations

import tomllib

import cantools
import pytest

from controller.preset import PRESET_DIR, resolve_preset_path
from dbc import default_dbc_path, load_contract
from emulator import cli
from emulator.fault_injection import FAULT_KINDS, SIGNAL_FAULTS, SIGNAL_UNIT
from emulator.scenario import REQUIRED, SCENARIO_DIR, fault_param_range, load_scenario


def listed(capsys, category: str) -> list[str]:
    assert cli.main(["list", category]) == 0
    out, err = capsys.readouterr()
    assert err == ""
    return out.splitlines()


def by_name(lines: list[str]) -> dict[str, str]:
    rows = {line.split()[0]: line for line in lines}
    assert len(rows) == len(lines), "a name is listed twice"
    return rows


def test_every_shipped_scenario_with_its_description(capsys):
    rows = by_name(listed(capsys, "scenarios"))
    files = {p.stem: p for p in SCENARIO_DIR.glob("*.toml")}
    assert set(rows) == set(files) and files
    for name, path in files.items():
        description = tomllib.loads(path.read_text(encoding="utf-8"))["description"]
        assert rows[name].split(None, 1)[1] == " ".join(description.split()), name
        load_scenario(name)  # the listed name is what --scenario takes


def test_every_shipped_preset_with_its_description(capsys):
    rows = by_name(listed(capsys, "presets"))
    files = {p.stem: p for p in PRESET_DIR.glob("*.toml")}
    assert set(rows) == set(files) and files
    for name, path in files.items():
        assert resolve_preset_path(name) == path  # what --preset takes
        data = tomllib.loads(path.read_text(encoding="utf-8"))
        first_comment = next((ln.lstrip("#").strip() for ln in path.read_text().splitlines()
                              if ln.startswith("#")), "")
        expected = data.get("description") or first_comment
        assert rows[name].split(None, 1)[1] == " ".join(expected.split()), name


def test_preset_without_description_shows_its_first_comment(tmp_path):
    from emulator.listing import _toml_description

    p = tmp_path / "x.toml"
    p.write_text("# Hand-tuned K1 for the test rig.\n# second line\nname = 'x'\n")
    assert _toml_description(p) == "Hand-tuned K1 for the test rig."


def test_every_fault_kind_with_its_parameters_and_units(capsys):
    rows = by_name(listed(capsys, "faults"))
    assert set(rows) == set(FAULT_KINDS)
    for kind, spec in FAULT_KINDS.items():
        line = rows[kind]
        assert ("signal" if kind in SIGNAL_FAULTS else "frame") == line.split()[1]
        for p, (_, default, _) in spec.params.items():
            shown = f"{p} [{spec.units[p]}] ("
            assert shown in line, (kind, p)
            if default is REQUIRED:
                assert f"{shown}required)" in line, (kind, p)


def test_signal_fault_units_are_the_loaders():
    # SIGNAL_UNIT stands for the faulted signal's DBC unit: the loader's bound
    # of that number (scenario.fault_param_range) carries the same unit
    speed = next(s for s in load_contract().message("EncoderFeedback").signals if s.name == "Speed")
    for kind in SIGNAL_FAULTS:
        for p, unit in FAULT_KINDS[kind].units.items():
            bound = fault_param_range(kind, p, speed)
            assert bound is not None, (kind, p)
            assert (bound.unit or "-") == unit.replace(SIGNAL_UNIT, speed.unit), (kind, p)


def test_every_dbc_message_with_id_sender_cycle_and_comment(capsys):
    rows = {line.split()[1]: line for line in listed(capsys, "messages")}
    db = cantools.database.load_file(str(default_dbc_path()))
    assert set(rows) == {m.name for m in db.messages}
    for m in db.messages:
        if m.cycle_time is None:
            # the operator's requests are event-driven (GenMsgSendType Event)
            f = rows[m.name].split(None, 4)
            assert f[3] == "event" and m.dbc.attributes["GenMsgSendType"].value == 1, m.name
            assert f[4] == " ".join(m.comment.split()), m.name
            continue
        f = rows[m.name].split(None, 5)
        assert f[0] == f"0x{m.frame_id:03X}" and f[2] == ",".join(m.senders), m.name
        assert f"{f[3]} {f[4]}" == f"{m.cycle_time} ms", m.name
        assert f[5] == " ".join(m.comment.split()), m.name


def test_unknown_category_exits_2_with_one_line(capsys):
    assert cli.main(["list", "scenario"]) == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert len(err.splitlines()) == 1
    assert "unknown category 'scenario'" in err and "scenarios" in err


@pytest.mark.parametrize("bad", [{"sigma": "x"}, {}])
def test_fault_kind_schema_refuses_units_that_do_not_match_its_params(bad):
    from emulator.fault_injection import FaultKind

    with pytest.raises(ValueError, match="units"):
        FaultKind("signal", {"sigma": (float, REQUIRED, None), "extra": (float, 0.0, None)},
                  bad, "noise")
