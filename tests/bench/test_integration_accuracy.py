"""The plant's fixed-step integration is accurate enough for the paper's Test 2.

The check runs along the real paper-test2 trajectory: the closed loop (plant
node, in-process ECU, virtual bus, lockstep, default preset) for the full 18 s.
Before every period the plant is forked; the fork integrates the same period
with the same command and load at half the motor step. The difference of the
two speeds at the period end is the integrator's local error on that period.
In the closed loop a local speed error acts like a torque disturbance
J*eps/Ts that the speed controller works against; its accumulated effect on
the speed trace is that disturbance sequence passed through the closed loop
P/(1 + K P z^-1) (P the ZOH mechanics, K the preset's K1 or K2 by Tustin, one
period of delay). That propagated error must stay under 0.1 rpm, for either
controller over the whole run.

Measured (paper-test2, default preset): local error up to 0.003 rpm a period,
systematic under load (about 0.002 N·m of equivalent torque, 6e-5 of rated);
its plain sum over 18 s is 29 rpm, which is what an open loop would
accumulate; propagated through the closed loop it is 0.03 rpm with K1 and
0.05 rpm with K2.

Why not simply compare two closed-loop runs: the loop contains quantisers
(the encoder's 0.77 rad/s M-method step, the 0.01 rad/s wire resolution), so a
1e-6 rad/s difference can flip one count and send the two loops on different,
equally valid trajectories; with eq. 23 (no integrator) such a perturbation
decays with a time constant of tens of seconds. Two closed-loop runs at 1x and
1/2x step differ by up to 0.2 rpm even with the encoder made ideal, which
measures that discontinuity, not the integrator. Nor can the commands be
replayed open loop: at rated load the slip is 27.7 rad/s > 1/Tr, the unstable
branch of a current-fed machine, and an open-loop replay runs away.
"""

from __future__ import annotations

import copy

import control as ct
import numpy as np
import pytest

from controller.core import EcuCore
from controller.preset import load_preset
from dbc import load_contract
from emulator.bench import InProcessEcu, LockstepVirtualBus
from emulator.node import PlantNode, run_lockstep
from emulator.scenario import load_scenario

RPM = 60.0 / (2.0 * np.pi)


class ForkingPlant:
    """A DrivePlant that integrates every period a second time, on a fork with a finer step."""

    def __init__(self, plant, substeps: int) -> None:
        self.plant = plant
        self.substeps = substeps
        self.local_error: list[float] = []
        self.speed: list[float] = []

    def __getattr__(self, name):
        return getattr(self.plant, name)

    def advance(self, command):
        fork = copy.deepcopy(self.plant)
        fork.substeps = self.substeps
        fine = fork.advance(command)
        coarse = self.plant.advance(command)
        self.local_error.append(fine.speed - coarse.speed)
        self.speed.append(coarse.speed)
        return coarse


@pytest.fixture(scope="module")
def forked_run() -> ForkingPlant:
    contract = load_contract()
    scenario = load_scenario("paper-test2", contract)
    plant = ForkingPlant(scenario.plant(), substeps=2)
    node = PlantNode(scenario, contract, plant=plant)
    emu, ecu_bus = (LockstepVirtualBus(channel="accuracy", preserve_timestamps=True)
                    for _ in range(2))
    ecu = InProcessEcu(EcuCore(load_preset("default"), contract, scenario.control_period),
                       ecu_bus, contract)
    try:
        run_lockstep(node, emu, ecu_service=ecu.service)
    finally:
        emu.shutdown()
        ecu_bus.shutdown()
    return plant


def test_the_run_exercises_the_plant(forked_run):
    speed = np.array(forked_run.speed)
    assert len(speed) == 18300
    assert speed.max() * RPM > 1400  # rated speed reached
    assert speed[1300:1400].min() * RPM < 1300  # the load step's dip is in the trajectory


def propagated_error(local_error: np.ndarray, controller, j: float, f_v: float,
                     Ts: float) -> np.ndarray:
    """Speed deviation (rad/s) the local errors cause in the linear closed speed loop."""
    P = ct.sample_system(ct.tf([1.0], [j, f_v]), Ts, "zoh")
    sys = controller.sys
    K = ct.sample_system(ct.ss(np.asarray(sys.A), np.asarray(sys.B), np.asarray(sys.C),
                               np.asarray(sys.D)), Ts, "tustin")
    loop = ct.feedback(P, K * ct.tf([1.0], [1.0, 0.0], Ts))
    assert np.all(np.abs(ct.poles(loop)) < 1.0)
    response = ct.forced_response(loop, T=np.arange(len(local_error)) * Ts,
                                  U=j * local_error / Ts)
    return np.asarray(response.outputs)


@pytest.mark.parametrize("which", ["K1", "K2"])
def test_halving_the_step_changes_the_speed_trace_by_less_than_a_tenth_rpm(forked_run, which):
    local = np.array(forked_run.local_error)
    assert np.abs(local).max() > 0.0  # the fork really integrates differently
    preset = load_preset("default")
    deviation = propagated_error(local, getattr(preset, which), preset.motor.J, preset.motor.fv,
                                 1e-3)
    worst = np.abs(deviation).max() * RPM
    assert worst < 0.1, f"propagated speed error {worst:.4f} rpm with {which}"
