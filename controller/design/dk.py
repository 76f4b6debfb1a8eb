"""D-K iteration (mu-synthesis) on a :class:`~controller.design.models.GeneralizedPlant`.

K step
    :func:`control.hinfsyn` on the D-scaled plant
    :math:`P_D = \\mathrm{diag}(D, I) \\, P \\, \\mathrm{diag}(D^{-1}, I)`.
D step
    The AB13MD D scales of the closed loop on a frequency grid (complex
    structure), each fitted in log magnitude by a stable, minimum-phase
    rational function :math:`D_i(s) = c \\prod (s + z_j)/(s + p_j)`
    (:func:`fit_magnitude`), so that :math:`D_i^{-1}` is stable too.
DG-K
    Treating δk, δa as real is :mod:`controller.design.dgk`, which starts
    from the result of this iteration; each iterate here also reports the
    mixed (real δk, δa) bound, to show how conservative the complex one is.
Stopping rule
    Stop when the peak of the mu upper bound did not drop by more than
    ``rel_tol`` in an iteration, or after ``max_iter``; the best iterate is
    returned.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["DKStep", "DKResult", "dk_iteration", "fit_magnitude", "scaled_plant"]


@dataclass(frozen=True)
class DKStep:
    """One D-K iteration: H∞ level, mu peaks, controller order."""

    iteration: int
    gamma: float
    mu_peak: float
    mu_peak_mixed: float
    omega_peak: float
    controller_order: int


@dataclass(frozen=True)
class DKResult:
    """Result of :func:`dk_iteration`.

    Attributes
    ----------
    K : control.StateSpace
        Best controller (lowest mu peak).
    log : tuple of DKStep
    best : DKStep
    D : tuple
        Fitted D scalings (one SISO system per uncertainty block) used for K.
    """

    K: object
    log: tuple
    best: DKStep
    D: tuple = field(default=())


def fit_magnitude(omega, mag, order: int = 2):
    """Stable minimum-phase fit of a magnitude curve (log-magnitude least squares).

    Parameters
    ----------
    omega : array_like
        Frequencies (rad/s), increasing.
    mag : array_like
        Positive magnitudes.
    order : int
        Number of zero/pole pairs (0: a constant).

    Returns
    -------
    control.TransferFunction
        ``c * prod(s + z_j) / prod(s + p_j)`` with z_j, p_j > 0.
    """
    import control
    from scipy.optimize import least_squares

    omega = np.asarray(omega, float)
    target = np.log(np.maximum(np.asarray(mag, float), 1e-12))
    c0 = float(np.median(target))
    if order == 0:
        return control.tf([float(np.exp(np.mean(target)))], [1.0])
    lw = np.log(omega)
    wz = np.exp(np.linspace(lw[0], lw[-1], order + 2)[1:-1])

    def model(x):
        c = x[0]
        z = np.exp(x[1:1 + order])
        p = np.exp(x[1 + order:])
        s = 1j * omega
        val = np.full(len(omega), c, dtype=float)
        for zi, pi in zip(z, p):
            val += np.log(np.abs(s + zi)) - np.log(np.abs(s + pi))
        return val

    x0 = np.r_[c0, np.log(wz), np.log(wz) + 1e-3]
    # poles and zeros kept inside the fitted band (no stiff scalings)
    lo = np.r_[-np.inf, np.full(2 * order, lw[0])]
    hi = np.r_[np.inf, np.full(2 * order, lw[-1])]
    res = least_squares(lambda x: model(x) - target, np.clip(x0, lo + 1e-9, hi - 1e-9),
                        bounds=(lo, hi), method="trf", max_nfev=400)
    c = np.exp(res.x[0])
    z = np.exp(res.x[1:1 + order])
    p = np.exp(res.x[1 + order:])
    return control.tf(c * np.poly(-z).real, np.poly(-p).real)


def scaled_plant(gp, D):
    """P_D = diag(D, I) P diag(D^{-1}, I) for SISO scalings D_i of the uncertainty blocks."""
    import control

    P = control.ss(gp.P)
    nin, nout = P.ninputs, P.noutputs
    nd = gp.n_delta
    left = control.append(*[control.ss(d) for d in D], control.ss([], [], [], np.eye(nout - nd)))
    right = control.append(*[control.ss(1 / d) for d in D], control.ss([], [], [], np.eye(nin - nd)))
    PD = left * P * right
    return control.minreal(PD, verbose=False) if PD.nstates > 40 else PD


def dk_iteration(gp, omega=None, max_iter: int = 6, d_order: int = 2, rel_tol: float = 0.005,
                 progress=None, d_clip=(1e-2, 1e2)) -> DKResult:
    """Mu-synthesis by D-K iteration.

    Parameters
    ----------
    gp : GeneralizedPlant
    omega : array_like, optional
        Grid for the D step (default 60 points 1e-3 .. 1e4 rad/s).
    max_iter : int
    d_order : int
        Order of each fitted D scaling.
    rel_tol : float
        Stop when the mu peak improved by less than this fraction.
    progress : callable, optional
        Called with each :class:`DKStep` (e.g. ``print``).
    d_clip : tuple of float
        Range the D scales are clipped to before fitting.

    Returns
    -------
    DKResult
    """
    import control

    from .mu import frequency_response, mu_sweep

    omega = np.geomspace(1e-3, 1e4, 60) if omega is None else np.asarray(omega, float)
    st_c = gp.structure("RP", complex_only=True)
    st_m = gp.structure("RP")
    i, o = gp.channels("RP")
    D = tuple(control.tf([1.0], [1.0]) for _ in range(gp.n_delta))
    log, best, bestK, bestD = [], None, None, D
    prev = np.inf
    for it in range(1, max_iter + 1):
        PD = scaled_plant(gp, D)
        K, _, gamma, _ = control.hinfsyn(PD, gp.nmeas, gp.ncon)
        N = gp.closed_loop(K)
        H = frequency_response(N, omega)[:, o][:, :, i]
        sw_c = mu_sweep(H, st_c, omega, lower=False)
        sw_m = mu_sweep(H, st_m, omega, lower=False)
        step = DKStep(iteration=it, gamma=float(gamma), mu_peak=sw_c.peak_upper,
                      mu_peak_mixed=sw_m.peak_upper, omega_peak=sw_c.omega_peak,
                      controller_order=int(K.nstates))
        log.append(step)
        if progress is not None:
            progress(step)
        score = step.mu_peak
        if best is None or score < best.mu_peak:
            best, bestK, bestD = step, K, D
        if prev - score < rel_tol * prev:
            break
        prev = min(prev, score)
        # scales clipped to [1e-2, 1e2]: a channel with no coupling (δa here:
        # a0 e_a = 0.008) has an undetermined scale that would run away
        dd = np.clip(sw_c.d, d_clip[0], d_clip[1])
        D = tuple(fit_magnitude(omega, dd[:, b], d_order) for b in range(gp.n_delta))
    return DKResult(K=bestK, log=tuple(log), best=best, D=bestD)
