"""Switching law timing: K2 exactly hold_time after the alarm, reasons, force, clear."""

from __future__ import annotations

import pytest

from controller.ftc import ActiveController, ControllerMode, SwitchingLaw, SwitchReason

TS = 1e-3


def _run(law, alarms, mode=ControllerMode.FTC):
    return [law.step(a, mode) for a in alarms]


@pytest.mark.parametrize("hold", [0.0, 0.05, 2.0])
def test_switch_exactly_hold_time_after_alarm(hold):
    law = SwitchingLaw(hold, None, TS)
    k_alarm = 37
    n = k_alarm + int(round(hold / TS)) + 20
    out = _run(law, [k >= k_alarm for k in range(n)])
    k_switch = next(k for k, d in enumerate(out) if d.active is ActiveController.K2)
    assert (k_switch - k_alarm) * TS == pytest.approx(hold, abs=0.5 * TS)
    assert out[k_switch].switched and out[k_switch].reason is SwitchReason.ALARM_HOLD_ELAPSED
    if hold > 0:
        assert out[k_alarm].reason is SwitchReason.RESIDUAL_ABOVE_THRESHOLD_HOLDING
        assert out[k_switch - 1].active is ActiveController.K1
    assert out[0].reason is SwitchReason.RESIDUAL_BELOW_THRESHOLD


def test_interrupted_alarm_restarts_the_hold():
    law = SwitchingLaw(0.01, None, TS)
    alarms = [True] * 9 + [False] + [True] * 10 + [True]
    out = _run(law, alarms)
    assert all(d.active is ActiveController.K1 for d in out[:20])
    assert out[20].active is ActiveController.K2   # 10 periods after the restart at k=10


def test_k2_latched_without_clear_time():
    law = SwitchingLaw(0.0, None, TS)
    out = _run(law, [True] + [False] * 5000)
    assert all(d.active is ActiveController.K2 for d in out)


def test_clear_time_returns_to_k1():
    law = SwitchingLaw(0.0, 0.1, TS)
    out = _run(law, [True] * 5 + [False] * 200)
    back = next(k for k, d in enumerate(out) if k > 0 and d.active is ActiveController.K1)
    assert back == 5 + 100 - 1
    assert out[back].reason is SwitchReason.CLEAR_TIME_ELAPSED


def test_forced_modes_bypass_the_law():
    law = SwitchingLaw(0.0, None, TS)
    d = law.step(True, ControllerMode.FORCE_K1)
    assert d.active is ActiveController.K1 and d.reason is SwitchReason.FORCED_BY_BENCH
    d = law.step(False, ControllerMode.FORCE_K2)
    assert d.active is ActiveController.K2 and d.reason is SwitchReason.FORCED_BY_BENCH
    assert law.step(False, ControllerMode.FTC).active is ActiveController.K1


@pytest.mark.parametrize("signal, enum_name", [
    ("EcuStatus_SwitchReason", "SwitchReason"),
    ("EcuStatus_State", "EcuState"),
    ("EcuStatus_FaultCode", "FaultCode"),
    ("EcuStatus_ActiveController", "ActiveController"),
    ("BenchSetpoint_ControllerMode", "ControllerMode"),
])
def test_enum_values_match_dbc_value_tables(signal, enum_name):
    import cantools

    from controller import ftc, safety
    from dbc import default_dbc_path

    db = cantools.database.load_file(str(default_dbc_path()))
    sig = next(s for m in db.messages for s in m.signals if s.name == signal)
    table = {int(k): str(v) for k, v in sig.choices.items()}
    enum_cls = getattr(ftc, enum_name, None) or getattr(safety, enum_name)
    assert table == {e.value: e.name for e in enum_cls}
