"""Quick time-domain check of a speed controller in a 1 kHz loop.

The mechanics :math:`J \\dot\\omega = T_e - f_v \\omega - T_L` (exact
zero-order-hold discretisation at the control period), the controller
discretised with Tustin, one period of computation delay and torque
saturation with clamping anti-windup (the controller state is not updated
when the output saturates).  This is a design-time screen, not the bench:
no current loop, no FOC.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["LoadStepCheck", "load_step_check"]


@dataclass(frozen=True)
class LoadStepCheck:
    """Result of :func:`load_step_check`.

    Attributes
    ----------
    dip_rpm : float
        Largest speed drop after the load step (rpm).
    mean_error_rpm : float
        Mean speed error over the last second before ``t_end`` (rpm).
    torque_peak : float
        Largest |torque| (N·m).
    noise_torque_std : float
        Torque std (N·m) with sensor noise σ = ``noise_std`` and no load change.
    noise_speed_std_rpm : float
        True-speed std (rpm) under that noise.
    """

    dip_rpm: float
    mean_error_rpm: float
    torque_peak: float
    noise_torque_std: float
    noise_speed_std_rpm: float


def _discrete(K, Ts):
    import control

    Kd = control.c2d(control.ss(K), Ts, method="tustin")
    return (np.asarray(Kd.A, float), np.asarray(Kd.B, float).reshape(-1),
            np.asarray(Kd.C, float).reshape(-1), float(np.asarray(Kd.D).reshape(-1)[0]))


def _run(K, J, fv, Ts, n, w_ref, load, noise, torque_max, delay=1):
    A, B, C, D = _discrete(K, Ts)
    x = np.zeros(A.shape[0])
    e_a = np.exp(-fv / J * Ts)
    gain = (1 - e_a) / fv if fv > 0 else Ts / J
    omega = w_ref
    # start in steady state at no load: integrator-free controllers need a
    # bias torque fv*w_ref; solve x = A x + B e, u = C x + D e for u = fv w
    queue = [fv * w_ref] * delay
    try:
        e0 = fv * w_ref / (C @ np.linalg.solve(np.eye(len(x)) - A, B) + D)
        x = np.linalg.solve(np.eye(len(x)) - A, B * e0)
        omega = w_ref - e0
    except np.linalg.LinAlgError:
        pass
    w = np.empty(n)
    u_out = np.empty(n)
    for k in range(n):
        y = omega + noise[k]
        e = w_ref - y
        u = C @ x + D * e
        us = min(max(u, -torque_max), torque_max)
        if us == u:
            x = A @ x + B * e
        queue.append(us)
        te = queue.pop(0)
        omega = e_a * omega + gain * (te - load[k])
        w[k] = omega
        u_out[k] = us
    return w, u_out


def load_step_check(K, J: float = 0.01, fv: float = 0.00027, Ts: float = 1e-3,
                    w_ref: float = 1450 * np.pi / 30, load: float = 32.9, t_load: float = 1.0,
                    t_end: float = 6.0, torque_max: float = 66.0, noise_std: float = 10.0,
                    seed: int = 1) -> LoadStepCheck:
    """Rated-load step and sensor-noise screen of a speed controller.

    Parameters
    ----------
    K : control.LTI
        Continuous speed controller (rad/s -> N·m).
    J, fv : float
        Mechanics.
    Ts : float
        Control period (s).
    w_ref : float
        Speed reference (rad/s).
    load : float
        Load step (N·m) at ``t_load``.
    t_end : float
        End of the load run; the mean error is over [t_end - 1, t_end].
    torque_max : float
        Saturation (N·m).
    noise_std : float
        Sensor-noise σ (rad/s) for the noise run (2 s, no load step).
    seed : int
        Seed of the noise generator.

    Returns
    -------
    LoadStepCheck
    """
    n = int(round(t_end / Ts))
    t = np.arange(n) * Ts
    lo = np.where(t >= t_load, load, 0.0)
    w, u = _run(K, J, fv, Ts, n, w_ref, lo, np.zeros(n), torque_max)
    after = t >= t_load
    dip = float(np.max(w_ref - w[after])) * 30 / np.pi
    last = t >= t_end - 1.0
    mean_err = float(np.mean(w_ref - w[last])) * 30 / np.pi
    rng = np.random.default_rng(seed)
    m = int(round(2.0 / Ts))
    wn, un = _run(K, J, fv, Ts, m, w_ref, np.full(m, load), rng.normal(0, noise_std, m), torque_max)
    half = m // 2
    return LoadStepCheck(dip_rpm=dip, mean_error_rpm=mean_err, torque_peak=float(np.max(np.abs(u))),
                         noise_torque_std=float(np.std(un[half:])),
                         noise_speed_std_rpm=float(np.std(wn[half:])) * 30 / np.pi)
