"""DrivePlant: accuracy of the fixed-step integration, measurements, limits, parameter changes."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from emulator.current_sensor import CurrentSensorParams
from emulator.encoder import EncoderParams
from emulator.load import Constant, Step
from emulator.motor import MotorParams, MotorState, abc_to_alphabeta, derivatives
from emulator.plant import DrivePlant, MechanicsChange, field_oriented_command
from emulator.power_stage import V_DC_PAPER_SCENARIOS, CurrentCommand, PowerStageParams

MP = MotorParams()
RPM = 30.0 / math.pi


def make_plant(method: str = "exact", substeps: int = 1, v_dc: float = V_DC_PAPER_SCENARIOS, **kw) -> DrivePlant:
    return DrivePlant(
        MP,
        PowerStageParams(v_dc=v_dc),
        EncoderParams(),
        CurrentSensorParams(lsb=0.0),
        kw.pop("load", Step(time=1.0)),
        np.random.default_rng(0),
        t0=kw.pop("t0", -0.3),
        method=method,
        substeps=substeps,
        **kw,
    )


class SpeedPi:
    """A plain PI speed loop on the true speed (a stand-in for the ECU in these tests)."""

    def __init__(self) -> None:
        self.integral = 0.0

    def command(self, plant: DrivePlant, w_ref: float = MP.speed_rated) -> CurrentCommand:
        if plant.t < 0.0:  # pre-magnetisation
            return field_oriented_command(plant, 1.0 / MP.l_m, 0.0)
        e = w_ref - plant.motor.omega_m
        self.integral += e * plant.control_period
        torque = 2.0 * e + 20.0 * self.integral
        isq = max(-20.0, min(20.0, torque / MP.torque_constant))
        return field_oriented_command(plant, 1.0 / MP.l_m, isq)


def paper_like_run(plant: DrivePlant, t_end: float) -> np.ndarray:
    """Pre-magnetise, run up to 1450 rpm, rated load at 1 s; speed at every period end."""
    ctl = SpeedPi()
    out = []
    while plant.t < t_end - 1e-9:
        plant.sample()
        out.append(plant.advance(ctl.command(plant)).speed)
    return np.array(out)


@pytest.fixture(scope="module")
def exact_run() -> np.ndarray:
    return paper_like_run(make_plant(), 3.0)


def test_halving_the_step_changes_speed_by_less_than_0_1_rpm(exact_run):
    half = paper_like_run(make_plant(substeps=2), 3.0)
    assert np.max(np.abs(exact_run - half)) * RPM < 0.1
    assert exact_run[-1] * RPM == pytest.approx(1450.0, abs=0.5)  # the transient was real
    assert np.min(exact_run[1300:1600]) * RPM < 1440.0  # the load step dipped the speed


def test_exact_map_agrees_with_rk4(exact_run):
    rk4 = paper_like_run(make_plant(method="rk4"), 3.0)
    assert np.max(np.abs(exact_run - rk4)) * RPM < 0.1


class IvpMotor:
    """Duck-typed stand-in for emulator.motor.Motor: each step is a tight solve_ivp of derivatives()."""

    method = "ivp"

    def __init__(self, params: MotorParams, state: MotorState) -> None:
        self.params = params
        self.i_s, self.psi_r, self.omega_m, self.theta_m = state.i_s, state.psi_r, state.omega_m, state.theta_m

    @property
    def torque(self) -> float:
        return self.params.torque_constant * (self.psi_r.real * self.i_s.imag - self.psi_r.imag * self.i_s.real)

    def step(self, v_s: complex, load_torque: float, h: float) -> None:
        x0 = [self.i_s.real, self.i_s.imag, self.psi_r.real, self.psi_r.imag, self.omega_m, self.theta_m]
        sol = solve_ivp(
            derivatives, (0.0, h), x0, method="DOP853", rtol=1e-10, atol=1e-10,
            args=(v_s.real, v_s.imag, load_torque, self.params),
        )
        x = sol.y[:, -1]
        self.i_s, self.psi_r = complex(x[0], x[1]), complex(x[2], x[3])
        self.omega_m, self.theta_m = float(x[4]), float(x[5])


def test_speed_trace_matches_solve_ivp_across_the_load_step():
    plant = make_plant()
    ctl = SpeedPi()
    while plant.t < 0.95 - 1e-9:
        plant.advance(ctl.command(plant))
    ref = copy.deepcopy(plant)
    ref_ctl = copy.deepcopy(ctl)
    ref.motor = IvpMotor(MP, plant.motor.state)
    w, w_ref = [], []
    while plant.t < 1.1 - 1e-9:  # 150 periods, 1500 solve_ivp calls
        w.append(plant.advance(ctl.command(plant)).speed)
        w_ref.append(ref.advance(ref_ctl.command(ref)).speed)
    w, w_ref = np.array(w), np.array(w_ref)
    assert np.ptp(w) * RPM > 10.0  # the load step is inside the window
    assert np.max(np.abs(w - w_ref)) * RPM < 0.1


def test_measurements_follow_the_truth():
    plant = make_plant(load=Constant(0.0), t0=0.0)
    ctl = SpeedPi()
    for _ in range(200):
        plant.sample()
        truth = plant.advance(ctl.command(plant, 100.0))
    meas = plant.sample()
    assert meas.t == pytest.approx(truth.t)
    assert abc_to_alphabeta(meas.ia, meas.ib, meas.ic) == pytest.approx(complex(truth.i_alpha, truth.i_beta), abs=1e-9)
    k = 4 * 2048 / (2.0 * math.pi)
    assert meas.position_count == math.floor(truth.theta_mech * k) % 65536
    assert meas.encoder_speed == pytest.approx(truth.speed, abs=EncoderParams().m_resolution(1e-3) * 1.01)
    assert plant.sample() is meas  # one encoder sample per period


def test_truth_frame_currents_and_limits_at_the_name_plate_dc_link():
    # docs/findings.md finding 4: with the name-plate DC link the rated point cannot be reached.
    plant = make_plant(v_dc=PowerStageParams().v_dc)
    ctl = SpeedPi()
    truth = None
    while plant.t < 1.5 - 1e-9:
        truth = plant.advance(ctl.command(plant))
    assert truth.v_limit_count > 100
    assert truth.v_limit_active > 0.5
    assert math.hypot(truth.v_alpha, truth.v_beta) <= PowerStageParams().v_max * (1 + 1e-12)
    assert truth.speed * RPM < 1400.0  # it cannot hold 1450 rpm under rated load


def test_no_limit_activity_in_the_paper_scenario_steady_state():
    plant = make_plant()
    ctl = SpeedPi()
    while plant.t < 2.0 - 1e-9:
        truth = plant.advance(ctl.command(plant))
    counts = truth.v_limit_count
    for _ in range(500):
        truth = plant.advance(ctl.command(plant))
    assert truth.v_limit_count == counts
    assert truth.isd == pytest.approx(1.0 / MP.l_m, abs=0.01)
    assert truth.flux == pytest.approx(1.0, abs=0.01)
    assert truth.torque == pytest.approx(truth.load_torque + MP.f_v * truth.speed, abs=0.05)


def test_mechanics_change_takes_effect_at_its_time():
    # Constant torque, no load: the acceleration is (T - f_v w)/J before and after the change.
    change = MechanicsChange(time=0.05, j=0.02, f_v=0.001)
    plant = make_plant(load=Constant(0.0), t0=-0.3, mechanics_changes=[change])
    while plant.t < 0.0 - 1e-9:
        plant.advance(field_oriented_command(plant, 1.0 / MP.l_m, 0.0))
    acc = []
    for _ in range(100):
        before = plant.motor.omega_m
        tr = plant.advance(field_oriented_command(plant, 1.0 / MP.l_m, 3.0))
        acc.append(((tr.speed - before) / 1e-3, tr.torque, tr.speed, tr.t))
    for a, torque, w, t in acc[20:45]:
        assert a == pytest.approx((torque - MP.f_v * w) / MP.j, rel=0.02)
    for a, torque, w, t in acc[55:]:
        assert a == pytest.approx((torque - 0.001 * w) / 0.02, rel=0.02)
    assert plant.motor.params.j == 0.02


def test_control_period_must_be_a_multiple_of_the_inner_step():
    with pytest.raises(ValueError):
        DrivePlant(MP, PowerStageParams(), EncoderParams(), CurrentSensorParams(), Constant(0.0),
                   np.random.default_rng(0), control_period=1.05e-4)
    plant = make_plant()
    with pytest.raises(ValueError):
        plant.advance(CurrentCommand(), dt_control=2e-3)


def test_load_step_lands_on_its_period_despite_grid_round_off():
    # -0.3 + k*1e-3 falls below round times for many k; the step at 1 s must start at the period t = 1 s.
    plant = make_plant(load=Step(time=1.0, final=5.0), t0=-0.3)
    loads = {}
    while plant.t < 1.01 - 1e-9:
        t_start = plant.t
        loads[round(t_start, 6)] = plant.advance(CurrentCommand()).load_torque
    assert loads[0.999] == 0.0
    assert loads[1.0] == 5.0


def test_disabled_inverter_reports_open_circuit_truth():
    plant = make_plant(load=Constant(0.0), t0=-0.3)
    while plant.t < 0.0 - 1e-9:
        plant.advance(field_oriented_command(plant, 1.0 / MP.l_m, 0.0))
    flux0 = abs(plant.motor.psi_r)
    tr = plant.advance(CurrentCommand(6.0, 0.0, 0.0, 0.0, enable=False))
    assert not tr.enabled and tr.i_alpha == 0.0 and tr.isd == 0.0
    assert tr.flux == pytest.approx(flux0 * math.exp(-1e-3 / MP.tau_r), rel=1e-6)
    # Terminal voltage is the rotor EMF (l_m/l_r) dpsi_r/dt, at standstill -(l_m/l_r)(r_r/l_r) psi_r.
    assert math.hypot(tr.v_alpha, tr.v_beta) == pytest.approx(MP.l_m / MP.tau_r / MP.l_r * tr.flux, rel=1e-6)
