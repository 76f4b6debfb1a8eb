"""Classical loop margins: gain, phase and disk margin of L = K G.

The gain and phase margins are those of :func:`control.stability_margins`
(the tests compare with :func:`control.margin`); the disk margin is the
symmetric (skew 0) one, :math:`\\alpha = 1/\\|S - T\\|_\\infty \\cdot 2`,
i.e. :math:`\\alpha_{max} = 2 / \\max_\\omega |S(j\\omega) - T(j\\omega)|`
(Seiler, Packard and Gahinet, 2020), with the gain range
:math:`[(1-\\alpha/2)/(1+\\alpha/2), (1+\\alpha/2)/(1-\\alpha/2)]` and the
phase :math:`2 \\arctan(\\alpha/2)`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["LoopMargins", "loop_margins"]


@dataclass(frozen=True)
class LoopMargins:
    """Margins of a SISO loop.

    Attributes
    ----------
    gain_margin_db : float
        Gain margin (dB); ``inf`` when the phase never crosses -180°.
    phase_margin_deg : float
        Phase margin (degrees).
    omega_gain_crossover : float
        Frequency where |L| = 1 (rad/s).
    omega_phase_crossover : float
        Frequency where the phase is -180° (rad/s); ``nan`` if none.
    disk_alpha : float
        Symmetric disk margin α.
    disk_gain_db : float
        Gain variation (dB, either direction) tolerated by the disk margin.
    disk_phase_deg : float
        Phase variation (degrees) tolerated by the disk margin.
    omega_disk : float
        Frequency of the disk-margin minimum (rad/s).
    """

    gain_margin_db: float
    phase_margin_deg: float
    omega_gain_crossover: float
    omega_phase_crossover: float
    disk_alpha: float
    disk_gain_db: float
    disk_phase_deg: float
    omega_disk: float

    def as_dict(self) -> dict:
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in self.__dict__.items()}


def loop_margins(K, G, omega=None) -> LoopMargins:
    """Gain, phase and disk margins of the loop L = K G (negative feedback).

    Parameters
    ----------
    K, G : control.LTI
        Controller and plant (SISO, continuous time).
    omega : array_like, optional
        Grid for the disk margin (default 1e-3 .. 1e5 rad/s, 4000 points).

    Returns
    -------
    LoopMargins
    """
    import control

    L = control.series(K, G)
    gm, pm, sm, wpc, wgc, wsm = control.stability_margins(L, returnall=False)
    gm_db = 20 * math.log10(gm) if gm is not None and np.isfinite(gm) and gm > 0 else math.inf
    omega = np.geomspace(1e-3, 1e5, 4000) if omega is None else np.asarray(omega, dtype=float)
    Lj = np.asarray(L(1j * omega)).reshape(-1)
    S = 1.0 / (1.0 + Lj)
    T = Lj * S
    k = int(np.argmax(np.abs(S - T)))
    alpha = 2.0 / float(np.abs(S - T)[k])
    if alpha < 2.0:
        gmax = (1 + alpha / 2) / (1 - alpha / 2)
        disk_gain_db = 20 * math.log10(gmax)
    else:
        disk_gain_db = math.inf
    disk_phase = math.degrees(2 * math.atan(alpha / 2))
    return LoopMargins(gain_margin_db=float(gm_db), phase_margin_deg=float(pm),
                       omega_gain_crossover=float(wgc),
                       omega_phase_crossover=float(wpc) if np.isfinite(wpc) else math.nan,
                       disk_alpha=alpha, disk_gain_db=disk_gain_db, disk_phase_deg=disk_phase,
                       omega_disk=float(omega[k]))
