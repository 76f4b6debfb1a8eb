"""emulator.control: the operator's BenchFault/BenchControl, against the scenario loader.

The second method is the scenario path: the same fault written as a TOML
``[[faults]]`` table and loaded by ``emulator.scenario`` must give the
parameters the plant decodes from the frame (to the field's resolution).
"""

from __future__ import annotations

import math

import pytest

from dbc import load_contract
from emulator.control import (DEFAULT_RAW, ControlError, FaultTarget, OperatorTool, PlantControl,
                              decode_fault, encode_fault, value_scale)
from emulator.fault_injection import FAULT_KINDS, FaultInjector
from emulator.scenario import load_scenario

WC = load_contract()

#: kind -> (target, params as a user gives them)
CASES = {
    "noise": ("EncoderFeedback.Speed", {"sigma": 10.0}),
    "bias": ("PhaseCurrents.Ia", {"offset": -1.234}),
    "gain": ("EncoderFeedback.Speed", {"factor": 0.9}),
    "stuck": ("EncoderFeedback.Position", {}),
    "drift": ("PhaseCurrents.Ic", {"rate": 2.5}),
    "dropout": ("EncoderFeedback", {"rate": 0.25}),
    "delay": ("PhaseCurrents", {"periods": 3}),
    "counter_frozen": ("EncoderFeedback", {"value": 7}),
    "counter_skip": ("EncoderFeedback", {"step": 3}),
    "bit_flip": ("PhaseCurrents", {"count": 2}),
    "wrong_length": ("EncoderFeedback", {"dlc": 6, "fill": 170}),
    "foreign_id": ("EncoderFeedback", {"arbitration_id": 0x123}),
}


def test_every_kind_has_a_case():
    assert set(CASES) == set(FAULT_KINDS)


def _toml_value(v) -> str:
    return repr(v) if not isinstance(v, str) else f'"{v}"'


@pytest.mark.parametrize("kind", sorted(CASES))
def test_a_request_carries_what_the_scenario_loader_reads(kind, tmp_path):
    target, params = CASES[kind]
    message, _, signal = target.partition(".")
    tool = OperatorTool(WC)
    frame = tool.inject(kind, target, params, slot=3, duration=1.25)
    values = WC.receiver().check(frame).values
    decoded, why = decode_fault(WC, kind, FaultTarget(int(values["Target"])), int(values["Value"]))
    assert why == ""
    assert values["Slot"] == 3 and values["Duration"] == pytest.approx(1.25)
    text = "\n".join([
        "duration = 1.0", "control_period = 1e-3", "premagnetisation = 0.3", "seed = 1",
        "[setpoints]", "speed_ref = 100.0", "flux_ref = 1.0",
        "[[faults]]", f'kind = "{kind}"', f'message = "{message}"', "start = 0.5",
        *([f'signal = "{signal}"'] if signal else []),
        *(f"{k} = {_toml_value(v)}" for k, v in params.items())])
    path = tmp_path / "s.toml"
    path.write_text(text)
    loaded = dict(load_scenario(path, WC).faults[0].params)
    sig = next((s for s in WC.message(message).signals if s.name == signal), None)
    for name, want in loaded.items():
        got = decoded[name]
        if isinstance(want, float):
            # the field's resolution: half a raw step
            assert got == pytest.approx(want, abs=value_scale(kind, sig) / 2), name
        else:
            assert got == want, name


def test_stuck_without_value_travels_as_the_default():
    raw = encode_fault(WC, "stuck", FaultTarget.ENCODER_SPEED, {})
    assert raw == DEFAULT_RAW
    params, why = decode_fault(WC, "stuck", FaultTarget.ENCODER_SPEED, raw)
    assert why == "" and params == {"value": None}
    # a kind with a required parameter has no default: refused on receipt
    _, why = decode_fault(WC, "bias", FaultTarget.ENCODER_SPEED, DEFAULT_RAW)
    assert "no default" in why


def test_refusals_on_receipt_name_the_reason():
    cases = [("noise", FaultTarget.ENCODER_FEEDBACK, 5, "does not suit"),
             ("dropout", FaultTarget.ENCODER_SPEED, 5, "does not suit"),
             ("noise", FaultTarget.ENCODER_SPEED, -5, "must be >= 0"),       # sigma < 0
             ("dropout", FaultTarget.ENCODER_FEEDBACK, 2_000_000, "(0, 1]"),  # rate 2
             ("wrong_length", FaultTarget.ENCODER_FEEDBACK, 8, "DBC length"),
             ("foreign_id", FaultTarget.ENCODER_FEEDBACK, 0x7F0, "SimSync"),
             ("counter_frozen", FaultTarget.PHASE_CURRENTS, 16, "0..15")]
    for kind, target, raw, words in cases:
        _, why = decode_fault(WC, kind, target, raw)
        assert words in why, (kind, why)


def test_the_value_field_resolves_what_the_wire_resolves():
    speed = next(s for s in WC.message("EncoderFeedback").signals if s.name == "Speed")
    assert value_scale("bias", speed) == speed.scale == 0.01
    assert value_scale("gain") == 1e-4 and value_scale("delay") == 1.0
    with pytest.raises(ControlError, match="does not fit"):
        encode_fault(WC, "drift", FaultTarget.ENCODER_POSITION, {"rate": 9e6})


def test_plant_control_applies_at_the_next_period_and_clears():
    sc = load_scenario("short-noise", WC)
    inj = FaultInjector.from_scenario(sc, WC)
    ctl = PlantControl(sc, WC, inj)
    tool = OperatorTool(WC)
    ctl.take(tool.inject("gain", "EncoderFeedback.Speed", {"factor": 0.5}, slot=0), 100)
    assert inj.faults == sc.faults  # taken, not applied yet
    t = sc.time_of(101)
    ctl.apply(101, t)
    assert [f.name for f in inj.faults[len(sc.faults):]] == ["slot0"]
    assert inj.faults[-1].start == t and math.isinf(inj.faults[-1].stop)
    assert ctl.active_slots(t) == 1
    ctl.take(tool.clear(), 200)  # all
    ctl.apply(201, sc.time_of(201))
    assert inj.faults == sc.faults and ctl.active_slots(sc.time_of(201)) == 0
    assert [e.kind for e in ctl.events] == ["fault_start", "fault_stop"]


def test_a_fault_that_ran_out_keeps_its_end_when_its_slot_is_cleared_later():
    """Slot 0: 0.1 s of gain (it ends by itself), later a fault until cleared, then a clear.

    The first fault's planned end happened; clearing the second must not take
    it out of the events (it was kept for the slot and removed with the clear).
    """
    sc = load_scenario("short-noise", WC)
    inj = FaultInjector.from_scenario(sc, WC)
    ctl = PlantControl(sc, WC, inj)
    tool = OperatorTool(WC)
    ctl.take(tool.inject("gain", "EncoderFeedback.Speed", {"factor": 0.5}, slot=0, duration=0.1), 100)
    t1 = sc.time_of(101)
    ctl.apply(101, t1)
    ctl.take(tool.inject("bias", "EncoderFeedback.Speed", {"offset": 1.0}, slot=0), 300)
    t2 = sc.time_of(301)
    ctl.apply(301, t2)
    ctl.take(tool.clear(slot=0), 400)
    t3 = sc.time_of(401)
    ctl.apply(401, t3)
    stops = sorted(e.t for e in ctl.events if e.kind == "fault_stop")
    assert stops == pytest.approx([t1 + 0.1, t3])
    assert [e.kind for e in sorted(ctl.events, key=lambda e: e.t)] == [
        "fault_start", "fault_stop", "fault_start", "fault_stop"]
