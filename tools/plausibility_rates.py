"""Measure the ECU's plausibility checks: false trips on the scenarios, detection of corrupt frames.

Prints, for docs/safety.md:

1. per scenario (in-process lockstep bench path, default preset): the
   plausibility counts by class, before and after the first fault start,
   and the largest |i_a + i_b + i_c| seen, so the enforcing bounds can be
   checked against the healthy margins;
2. collision payloads: random 8-byte payloads that pass the E2E check (CRC
   and counter forced valid, as a CRC collision would be) fed to an ECU
   running at speed, the fraction each check rejects and the fraction that
   still reaches the control law, for EncoderFeedback and PhaseCurrents;
3. the E2E acceptance rate of plain random payloads (no forcing), measured;
4. of random payloads forced E2E-valid (a collision), the fraction that also
   passes the feedback's freshness check (dbc/freshness.py), in lockstep
   (window 0) and with the realtime window of the default preset.

Usage: ``python tools/plausibility_rates.py [--scenario NAME ...] [--trials N]``.
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np

from controller.core import EcuCore
from controller.preset import load_preset
from dbc import load_contract
from dbc.e2e import protect_p01
from emulator.bench import InProcessEcu, LockstepVirtualBus
from emulator.node import PlantNode, run_lockstep
from emulator.scenario import load_scenario


def scenario_counts(name: str, preset: str) -> dict:
    contract = load_contract()
    scenario = load_scenario(name, contract)
    channel = f"plaus-{name}"
    emu = LockstepVirtualBus(channel=channel, preserve_timestamps=True)
    ecu_bus = LockstepVirtualBus(channel=channel, preserve_timestamps=True)
    core = EcuCore(load_preset(preset), contract, scenario.control_period)
    ecu = InProcessEcu(core, ecu_bus, contract)
    node = PlantNode(scenario, contract)
    starts = [f.start for f in scenario.faults] if scenario.faults else []
    t_fault = min(starts) if starts else float("inf")
    before = {}
    sums = []

    def on_period(rec):
        nonlocal before
        ia, ib, ic = core.i_abc
        sums.append((rec.t, abs(ia + ib + ic)))
        if rec.t < t_fault:
            before = dataclasses.asdict(core.plausibility)

    try:
        run_lockstep(node, emu, ecu_service=ecu.service, on_period=on_period)
    finally:
        emu.shutdown()
        ecu_bus.shutdown()
    total = dataclasses.asdict(core.plausibility)
    after = {k: total[k] - before.get(k, 0) for k in total}
    return {"before_fault": before, "after_fault": after, "fault_start_s": t_fault,
            "max_current_sum_A": max(s for _, s in sums), "state": core.state.name}


def collision_rates(trials: int, seed: int = 1) -> dict:
    """Random E2E-valid payloads into a running ECU: what each check catches."""
    contract = load_contract()
    scenario = load_scenario("short-noise", contract)
    channel = "plaus-collide"
    emu = LockstepVirtualBus(channel=channel, preserve_timestamps=True)
    ecu_bus = LockstepVirtualBus(channel=channel, preserve_timestamps=True)
    core = EcuCore(load_preset("default"), contract, scenario.control_period)
    ecu = InProcessEcu(core, ecu_bus, contract)
    node = PlantNode(scenario, contract)
    # run to 0.4 s: rated speed, before the load step
    stop_k = int(round((0.4 - scenario.time_of(0)) / scenario.control_period))
    try:
        run_lockstep(node, emu, ecu_service=ecu.service, should_stop=lambda: node.k >= stop_k)
    finally:
        emu.shutdown()
        ecu_bus.shutdown()
    rng = np.random.default_rng(seed)
    out = {}
    for name in ("EncoderFeedback", "PhaseCurrents"):
        data_id = contract.data_id(name)
        caught = {"current_sum": 0, "position_jump": 0, "position_speed": 0, "speed_change": 0}
        taken = 0
        for _ in range(trials):
            # the check state of a copy of the running core, fed one corrupt frame
            snap = _snapshot(core)
            payload = bytearray(rng.integers(0, 256, 8, dtype=np.uint8).tobytes())
            # a collision: CRC and the next expected counter valid
            state = snap._rx._states[name]
            counter = (state.last_counter + 1) % 15
            frame = protect_p01(payload, data_id, counter=counter)
            p0 = dataclasses.asdict(snap.plausibility)
            res = snap._rx.check(_msg(contract.frame_id(name), frame))
            if not res.usable:
                continue  # out of the DBC range: caught by the range check, not counted here
            enc = (res.values["Speed"], res.values["Position"]) if name == "EncoderFeedback" else None
            cur = (res.values["Ia"], res.values["Ib"], res.values["Ic"]) if name == "PhaseCurrents" else None
            e, c = snap._take_feedback(enc, cur)
            p1 = dataclasses.asdict(snap.plausibility)
            for k in caught:
                caught[k] += p1[k] - p0[k]
            taken += int(e if name == "EncoderFeedback" else c)
        out[name] = {"trials": trials, "reaches_control": taken / trials,
                     **{k: v / trials for k, v in caught.items()}}
    return out


def _snapshot(core):
    import copy

    return copy.deepcopy(core)


def _msg(arb, data):
    import can

    return can.Message(arbitration_id=arb, is_extended_id=False, data=bytes(data))


def e2e_random_acceptance(trials: int, seed: int = 2) -> float:
    """Fraction of plain random payloads that pass CRC and the counter window (max delta 1)."""
    contract = load_contract()
    rng = np.random.default_rng(seed)
    tx = contract.transmitter("EncoderFeedback")
    passed = 0
    for _ in range(trials):
        rx = contract.receiver(1, names=("EncoderFeedback",))
        rx.check(tx.pack({}))  # a genuine frame sets the reference
        payload = rng.integers(0, 256, 8, dtype=np.uint8).tobytes()
        passed += rx.check(_msg(contract.frame_id("EncoderFeedback"), payload)).usable
    return passed / trials


def freshness_acceptance(trials: int, window: int, seed: int = 3) -> float:
    """Fraction of E2E-valid random EncoderFeedback payloads that also pass the freshness check.

    The receiver and the check hold the reference of a genuine frame of
    period k; the random payload, with its CRC and the next counter forced
    valid, arrives in period k + 1.
    """
    from dbc.freshness import FreshnessCheck

    contract = load_contract()
    rng = np.random.default_rng(seed)
    fid = contract.frame_id("EncoderFeedback")
    data_id = contract.data_id("EncoderFeedback")
    passed = 0
    for _ in range(trials):
        k = int(rng.integers(0, 10_000))
        check = FreshnessCheck(window, None if window == 0 else 5)
        check.check(k % 15, k % 16, k)  # the genuine frame of period k
        payload = bytearray(rng.integers(0, 256, 8, dtype=np.uint8).tobytes())
        frame = protect_p01(payload, data_id, counter=(k + 1) % 15)
        res = contract.receiver(1, names=("EncoderFeedback",)).check(_msg(fid, frame))
        v = res.values
        passed += check.check(int(v["Counter"]), int(v["Freshness"]), k + 1)
    return passed / trials


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", nargs="*", default=["short-noise", "paper-test2"])
    ap.add_argument("--preset", default="default")
    ap.add_argument("--trials", type=int, default=2000)
    args = ap.parse_args()
    for name in args.scenario:
        r = scenario_counts(name, args.preset)
        print(f"{name} ({args.preset}): max |ia+ib+ic| {r['max_current_sum_A']:.4f} A, "
              f"end state {r['state']}")
        print(f"  before the fault at {r['fault_start_s']:g} s: {r['before_fault']}")
        print(f"  from the fault on: {r['after_fault']}")
    rates = collision_rates(args.trials)
    for name, r in rates.items():
        print(f"collision payloads on {name} ({r['trials']} E2E-valid): "
              + ", ".join(f"{k} {v:.4f}" for k, v in r.items() if k != "trials"))
    n = 200_000
    print(f"plain random payloads passing E2E (CRC + counter, max delta 1): "
          f"{e2e_random_acceptance(n):.2e} of {n}")
    window = load_preset(args.preset).safety.freshness_window_periods
    for w in (0, window):
        print(f"E2E-valid random payloads also passing freshness, window {w}: "
              f"{freshness_acceptance(20_000, w):.4f} of 20000")


if __name__ == "__main__":
    main()
