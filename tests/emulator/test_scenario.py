"""Scenario files: the shipped ones carry the paper's numbers, bad ones are refused."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from emulator.load import Ramp, SpeedProportional, Step, Table
from emulator.scenario import (
    ScenarioError,
    list_scenarios,
    load_scenario,
    parse_scenario,
)

DATA = Path(__file__).resolve().parents[1] / "data" / "scenarios"
RPM = 2.0 * math.pi / 60.0

#: the paper's nominal mechanics (docs/design.md)
J0, FV0 = 0.01, 0.00027


@pytest.fixture(scope="module")
def contract():
    from dbc import load_contract

    return load_contract()


def test_paper_test2_has_the_papers_values(contract):
    s = load_scenario("paper-test2", contract=contract)
    assert s.name == "paper-test2"
    assert s.duration == 18.0
    assert s.control_period == 1e-3
    assert s.setpoints.speed_ref == pytest.approx(1450.0 * RPM)
    assert s.setpoints.flux_ref == 1.0
    assert s.setpoints.controller_mode == "FTC"
    assert s.setpoints.fdi_enable is True
    # rated load 5000 W / 1450 rpm, one step at 1 s
    assert s.load == (Step(time=1.0, final=pytest.approx(5000.0 / (1450.0 * RPM), abs=0.01),
                           initial=0.0),)
    (change,) = s.parameter_changes
    assert change.t == 6.0
    assert change.j == pytest.approx(1.2 * J0)
    assert change.f_v == pytest.approx(1.3 * FV0)
    (fault,) = s.faults
    assert (fault.kind, fault.message, fault.signal) == ("noise", "EncoderFeedback", "Speed")
    assert fault.params["sigma"] == 10.0
    assert fault.start == 10.0 and fault.stop == math.inf
    assert s.motor.j == J0 and s.motor.f_v == FV0


def test_paper_scenarios_use_the_power_stages_paper_voltage(contract):
    power_stage = pytest.importorskip("emulator.power_stage")
    for name in ("paper-test2", "paper-test1", "paper-test1-k1", "paper-test1-k2", "short-noise"):
        s = load_scenario(name, contract=contract)
        assert s.power_stage.v_dc == power_stage.V_DC_PAPER_SCENARIOS, name


@pytest.mark.parametrize(
    ("name", "mode"),
    [("paper-test1", "FORCE_K1"), ("paper-test1-k1", "FORCE_K1"), ("paper-test1-k2", "FORCE_K2")],
)
def test_paper_test1_runs_one_controller_without_fdi(contract, name, mode):
    s = load_scenario(name, contract=contract)
    assert s.setpoints.controller_mode == mode
    assert s.setpoints.fdi_enable is False
    assert s.setpoints.speed_ref == pytest.approx(1450.0 * RPM)
    assert [e.kind for e in s.events() if e.kind != "speed_ref"] == [
        "load", "parameter_change", "fault_start", "end"
    ]
    assert [e.t for e in s.events() if e.kind != "speed_ref"] == [1.0, 5.0, 10.0, s.duration]


def test_short_noise_leaves_room_for_the_switch(contract):
    s = load_scenario("short-noise", contract=contract)
    assert s.duration == 3.5
    assert s.load[0].time == 0.5
    assert s.faults[0].start == 1.0
    # the ECU's default hold time is 2 s: the switch at ~3.0 s lies inside the run
    assert s.faults[0].start + 2.0 < s.duration


def test_every_shipped_scenario_loads(contract):
    names = list_scenarios()
    assert {"paper-test1", "paper-test2", "short-noise"} <= set(names)
    for name in names:
        assert load_scenario(name, contract=contract).name == name


def test_lookup_by_path_equals_lookup_by_name(contract):
    by_name = load_scenario("paper-test2", contract=contract)
    by_path = load_scenario(by_name.source, contract=contract)
    assert by_path == by_name


def test_unknown_name_lists_the_shipped_ones(contract):
    with pytest.raises(ScenarioError, match=r"no scenario named 'paper-test3' \(shipped: .*paper-test2"):
        load_scenario("paper-test3", contract=contract)


def test_missing_file_is_named_without_its_folder(contract, tmp_path):
    with pytest.raises(ScenarioError) as err:
        load_scenario(tmp_path / "nope.toml", contract=contract)
    assert str(err.value) == "nope.toml: no such scenario file"


BAD_FILES = [
    ("bad-syntax.toml", "TOML syntax", "line 3"),
    ("unknown-key.toml", "durration", "unknown key"),
    ("unknown-motor-key.toml", "motor.Rs", "unknown key (allowed: f_v, i_rated, j, l_m, l_r, l_s, p,"),
    ("wrong-type.toml", "setpoints.controller_mode", "must be a string"),
    ("missing-seed.toml", "seed", "missing"),
    ("time-outside.toml", "load[0].t", "outside the run [-0.3, 2] s"),
    ("time-before-premag.toml", "load[0].t", "outside the run"),
    ("fault-bad-signal.toml", "faults[0].signal",
     "'Sped' is not a signal of EncoderFeedback (Position, Speed, Edges)"),
    ("fault-bad-message.toml", "faults[0].message", "'EncoderFeedbak' is not a message of the DBC"),
    ("fault-not-emulator.toml", "faults[0].message", "sent by ECU, not by the EMULATOR"),
    ("negative-sigma.toml", "faults[0].sigma", "must be >= 0"),
    ("bad-controller-mode.toml", "setpoints.controller_mode", "'FORCE_K3' is not one of"),
    ("bad-fault-kind.toml", "faults[0].kind", "'jitter' is not a fault kind"),
    ("stop-before-start.toml", "faults[0].stop", "is not after start"),
    ("unknown-fault-key.toml", "faults[0].mean", "unknown key"),
]


@pytest.mark.parametrize(("file", "key", "text"), BAD_FILES, ids=[b[0] for b in BAD_FILES])
def test_bad_file_is_refused_naming_file_and_key(contract, file, key, text):
    with pytest.raises(ScenarioError) as err:
        load_scenario(DATA / file, contract=contract)
    message = str(err.value)
    assert message.startswith(f"{file}: {key}: "), message
    assert text in message
    assert "\n" not in message
    # the folder is the user's business: no machine path in the message
    assert str(DATA) not in message


def test_the_paper_test2_example_message(contract):
    data = _minimal()
    data["faults"] = [{"kind": "noise", "message": "EncoderFeedback", "signal": "Sped",
                       "start": 1.0, "sigma": 10.0}]
    with pytest.raises(ScenarioError) as err:
        parse_scenario(data, Path("paper-test2.toml"), contract=contract)
    assert str(err.value) == (
        "paper-test2.toml: faults[0].signal: 'Sped' is not a signal of EncoderFeedback "
        "(Position, Speed, Edges)"
    )


def _minimal(**top):
    data = {"duration": 2.0, "seed": 0, "setpoints": {"speed_ref": 100.0, "flux_ref": 1.0}}
    data.update(top)
    return data


@pytest.mark.parametrize(
    ("patch", "key"),
    [
        ({"duration": True}, "duration"),
        ({"duration": -1.0}, "duration"),
        ({"duration": math.inf}, "duration"),
        ({"seed": 1.5}, "seed"),
        ({"premagnetisation": -0.1}, "premagnetisation"),
        ({"control_period": 1.05e-3}, "control_period"),
        ({"setpoints": {"speed_ref": 100.0, "speed_ref_rpm": 955.0, "flux_ref": 1.0}},
         "setpoints.speed_ref_rpm"),
        ({"setpoints": {"speed_ref_rpm": 5000.0, "flux_ref": 1.0}}, "setpoints.speed_ref_rpm"),
        ({"setpoints": {"speed_ref": 100.0, "flux_ref": -1.0}}, "setpoints.flux_ref"),
        ({"motor": {"j": "heavy"}}, "motor.j"),
        ({"motor": {"p": 2.5}}, "motor.p"),
        ({"motor": {"r_s": -1.0, "j": 0.02}}, "motor.r_s"),
        ({"current_sensor": {"noise_std": -0.1}}, "current_sensor.noise_std"),
        ({"current_sensor": {"offset": [0.1, 0.2]}}, "current_sensor.offset"),
        ({"encoder": {"method": "X"}}, "encoder.method"),
        ({"power_stage": {"vdc": 700.0}}, "power_stage.vdc"),
        ({"load": [{"kind": "impulse", "t": 1.0}]}, "load[0].kind"),
        ({"load": [{"kind": "table", "t": [1.0, 0.5], "torque": [0.0, 1.0]}]}, "load[0].t[1]"),
        ({"parameter_changes": [{"t": 1.0, "j": 0.02, "j_factor": 2.0}]},
         "parameter_changes[0].j_factor"),
        ({"parameter_changes": [{"t": 1.0, "j_factor": -1.0}]}, "parameter_changes[0].j_factor"),
        ({"parameter_changes": [{"t": 3.0, "j": 0.02}]}, "parameter_changes[0].t"),
        ({"faults": [{"kind": "dropout", "message": "SimSync", "start": 1.0}]}, "faults[0].message"),
        ({"faults": [{"kind": "dropout", "message": "EncoderFeedback", "signal": "Speed",
                      "start": 1.0}]}, "faults[0].signal"),
        ({"faults": [{"kind": "bias", "message": "EncoderFeedback", "signal": "CRC",
                      "start": 1.0, "offset": 1.0}]}, "faults[0].signal"),
        ({"faults": [{"kind": "bias", "message": "EncoderFeedback", "signal": "Speed",
                      "start": 1.0}]}, "faults[0].offset"),
        ({"faults": [{"kind": "bit_flip", "message": "PhaseCurrents", "start": 1.0,
                      "bits": [64]}]}, "faults[0].bits"),
        ({"faults": [{"kind": "wrong_length", "message": "PhaseCurrents", "start": 1.0,
                      "dlc": 8}]}, "faults[0].dlc"),
        ({"faults": [{"kind": "foreign_id", "message": "PhaseCurrents", "start": 1.0,
                      "arbitration_id": 0x101}]}, "faults[0].arbitration_id"),
        ({"faults": [{"kind": "dropout", "message": "PhaseCurrents", "start": 1.0,
                      "intermittent": {"period": 0.1, "duty": 1.5}}]},
         "faults[0].intermittent.duty"),
        ({"faults": [{"kind": "dropout", "message": "PhaseCurrents", "start": 1.0, "name": "a"},
                     {"kind": "dropout", "message": "EncoderFeedback", "start": 1.0, "name": "a"}]},
         "faults[1].name"),
    ],
)
def test_bad_values_are_refused_naming_the_key(contract, patch, key):
    with pytest.raises(ScenarioError) as err:
        parse_scenario(_minimal(**patch), Path("x.toml"), contract=contract)
    assert str(err.value).startswith(f"x.toml: {key}: "), str(err.value)


def test_good_file_reads_every_section(contract):
    s = load_scenario(DATA / "good-everything.toml", contract=contract)
    assert s.name == "everything"
    assert s.control_period == 0.002 and s.premagnetisation == 0.2 and s.seed == 7
    assert s.period_count == round(4.2 / 0.002)
    assert s.time_of(0) == -0.2
    assert s.setpoints.controller_mode == "FORCE_K2" and s.setpoints.fdi_enable is False
    assert [type(p) for p in s.load] == [Step, Ramp, SpeedProportional, Table]
    # the speed-proportional part is on from the start of the pre-magnetisation
    assert s.load[2].t_start == -0.2


def test_speed_reference_steps_and_ramps(contract):
    sp = load_scenario(DATA / "good-everything.toml", contract=contract).setpoints
    assert sp.speed_ref_at(-0.1) == 0.0  # pre-magnetisation: standstill
    assert sp.speed_ref_at(0.5) == 100.0
    assert sp.speed_ref_at(1.25) == pytest.approx((100.0 + 600.0 * RPM) / 2.0)
    assert sp.speed_ref_at(2.0) == pytest.approx(600.0 * RPM)
    assert sp.speed_ref_at(3.0) == 20.0


def test_load_parts_add_up(contract):
    s = load_scenario(DATA / "good-everything.toml", contract=contract)
    omega = 50.0
    assert s.load_torque(0.4, omega) == pytest.approx(0.01 * omega)
    assert s.load_torque(1.5, omega) == pytest.approx(10.0 + 2.0 + 0.5)
    assert s.load_torque(2.5, omega) == pytest.approx(10.0 + 4.0 + 0.5 + 1.0)
    assert s.load_torque(3.9, omega) == pytest.approx(10.0 + 4.0 + 0.5 + 2.0)


def test_parameter_changes_resolve_against_the_nominal_motor(contract):
    s = load_scenario(DATA / "good-everything.toml", contract=contract)
    assert s.mechanics_at(1.0) == (0.02, 0.001)
    assert s.mechanics_at(2.0) == (0.03, 0.001)  # j absolute, f_v unchanged
    assert s.mechanics_at(3.0) == pytest.approx((0.03, 0.002))  # factor of the nominal f_v


def test_events_are_in_time_order_with_start_and_stop(contract):
    s = load_scenario(DATA / "good-everything.toml", contract=contract)
    events = s.events()
    times = [e.t for e in events]
    assert times == sorted(times)
    kinds = [(e.t, e.kind) for e in events]
    assert (2.0, "fault_start") in kinds and (2.1, "fault_stop") in kinds
    assert (3.0, "fault_start") in kinds and (3.5, "fault_stop") in kinds
    assert kinds[-1] == (4.0, "end")
    assert any("late-drift" in e.text for e in events)


def test_paper_test2_events(contract):
    events = load_scenario("paper-test2", contract=contract).events()
    assert [(e.t, e.kind) for e in events] == [
        (0.0, "speed_ref"), (1.0, "load"), (6.0, "parameter_change"),
        (10.0, "fault_start"), (18.0, "end"),
    ]
    assert "sigma=10" in events[3].text


def test_scenario_is_frozen(contract):
    s = load_scenario("short-noise", contract=contract)
    with pytest.raises(AttributeError):
        s.duration = 1.0
    with pytest.raises(TypeError):
        s.faults[0].params["sigma"] = 0.0


def test_physics_tables_map_by_field_name(contract):
    data = _minimal(
        motor={"r_s": 2.0, "p": 3},
        power_stage={"v_dc": 700, "f_inner": 20e3},
        encoder={"lines": 1024, "method": "MT"},
        current_sensor={"offset": [0.1, 0.2, 0.3]},
    )
    s = parse_scenario(data, Path("x.toml"), contract=contract)
    assert (s.motor.r_s, s.motor.p, s.motor.r_r) == (2.0, 3, 1.68)  # the rest at its default
    assert s.power_stage.v_dc == 700.0 and isinstance(s.power_stage.v_dc, float)
    assert (s.encoder.lines, s.encoder.method) == (1024, "MT")
    assert s.current_sensor.offset == (0.1, 0.2, 0.3)


def test_mechanics_changes_for_the_plant(contract):
    s = load_scenario("paper-test2", contract=contract)
    (change,) = s.mechanics_changes()
    assert (change.time, change.j, change.f_v) == (6.0, pytest.approx(0.012), pytest.approx(0.000351))


def test_plant_starts_at_the_premagnetisation(contract):
    s = load_scenario("short-noise", contract=contract)
    plant = s.plant()
    assert plant.t == pytest.approx(-s.premagnetisation)
    assert plant.sample().encoder_speed == 0.0


def test_named_random_streams_are_seeded_and_distinct(contract):
    s = load_scenario("short-noise", contract=contract)
    a = s.rng("current_sensor").standard_normal(4)
    assert list(a) == list(s.rng("current_sensor").standard_normal(4))
    assert list(a) != list(s.rng("other").standard_normal(4))
