"""Cost of the plant per simulated second, as a real-time factor.

Runs a paper-like transient (pre-magnetisation, run-up to 1450 rpm, rated load
at 1 s) with an ideal field-oriented command from the true flux and a PI speed
loop on the true speed, at the 10 kHz inner rate and 1 ms control period, and
prints, per integration method:

- CPU time per control period of ``DrivePlant.advance`` (motor + power stage),
  of ``DrivePlant.sample`` (encoder + current sensors), and of both;
- the real-time factor of the plant (simulated time / CPU time);
- the largest speed difference from a reference run (RK4 with the motor step
  halved), in rpm.

CPU time (``time.process_time``) is used because the machine may be shared;
the wall-clock factor is printed too. Run: ``python benchmarks/bench_plant.py``.
"""

from __future__ import annotations

import argparse
import math
import time


def run(method: str, substeps: int, t_end: float):
    import numpy as np

    from emulator.current_sensor import CurrentSensorParams
    from emulator.encoder import EncoderParams
    from emulator.load import Step
    from emulator.motor import MotorParams
    from emulator.plant import DrivePlant, field_oriented_command
    from emulator.power_stage import V_DC_PAPER_SCENARIOS, PowerStageParams

    mp = MotorParams()
    plant = DrivePlant(
        mp,
        PowerStageParams(v_dc=V_DC_PAPER_SCENARIOS),
        EncoderParams(),
        CurrentSensorParams(noise_std=0.01),
        Step(time=1.0),
        np.random.default_rng(1),
        t0=-0.3,
        method=method,
        substeps=substeps,
    )
    clock = time.process_time
    integral = 0.0
    t_adv = t_smp = 0.0
    speeds = []
    wall0 = time.perf_counter()
    n = 0
    while plant.t < t_end - 1e-9:
        c0 = clock()
        plant.sample()
        c1 = clock()
        if plant.t < 0.0:
            isq = 0.0
        else:
            e = mp.speed_rated - plant.motor.omega_m
            integral += e * 1e-3
            isq = max(-20.0, min(20.0, (2.0 * e + 20.0 * integral) / mp.torque_constant))
        cmd = field_oriented_command(plant, 1.0 / mp.l_m, isq)
        c2 = clock()
        speeds.append(plant.advance(cmd).speed)
        c3 = clock()
        t_smp += c1 - c0
        t_adv += c3 - c2
        n += 1
    wall = time.perf_counter() - wall0
    return np.array(speeds), t_adv / n, t_smp / n, wall / n, n


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=3.0, help="simulated seconds after pre-magnetisation")
    args = parser.parse_args()
    ref, *_ = run("rk4", 2, args.duration)
    rpm = 30.0 / math.pi
    print(f"plant cost per 1 ms control period (10 inner steps at 10 kHz), {len(ref)} periods")
    heads = ("method", "advance us", "sample us", "total us", "RTF cpu", "RTF wall", "max dv rpm")
    widths = (10, 11, 10, 9, 8, 9, 11)
    print(" ".join(f"{h:>{w}}" for h, w in zip(heads, widths)))
    for method, sub in (("exact", 1), ("rk4", 1), ("rk2", 1), ("exact", 2)):
        w, adv, smp, wall, n = run(method, sub, args.duration)
        total = adv + smp
        err = float(abs(w - ref).max()) * rpm
        label = method if sub == 1 else f"{method}/{sub}"
        print(
            f"{label:>10} {adv * 1e6:11.1f} {smp * 1e6:10.1f} {total * 1e6:9.1f} "
            f"{1e-3 / total:8.1f} {1e-3 / wall:9.1f} {err:11.4f}"
        )
    print("RTF = simulated time / time spent; 'RTF wall' includes the test's speed loop and command.")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
