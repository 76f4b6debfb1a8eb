"""FDI residual generator posed and solved as an H∞ or a μ filtering problem.

The paper's residual r = F (y - G u) (eq. 25-28) drifts without bound under
load (docs/findings.md finding 3): G's pole at -0.027 rad/s integrates the load
torque.  Here the residual generator is the H∞-optimal filter of

.. math::

    J\\dot\\omega = u - T_L - T_\\delta - f_v\\omega, \\qquad
    \\dot T_L = -\\varepsilon T_L + c_L w_L, \\qquad
    y = \\omega + f,

with the load torque T_L (an integrated, i.e. step-like, disturbance),
a broadband torque disturbance :math:`T_\\delta = c_t w_t` that stands for
the parametric uncertainty (:math:`e_k k_0 u` acts as a torque error of
about ``e_k`` times the torque), the additive speed-sensor fault f as the
signal to detect and the torque reference u known to the filter.  The error
output is

.. math:: z = r - H_f(s) f, \\qquad H_f(s) = \\frac{s}{s + \\omega_h},

the fault seen through a high-pass: at low frequency a sensor offset and a
load are indistinguishable, so the residual is asked to reproduce the fault
only above ω_h and to reject T_L and T_δ everywhere.  :func:`control.hinfsyn`
with ``[y, u]`` as measurements and r as the "control" gives the filter
(A, B, C, D) from ``[speed_meas, torque_ref]`` to r, the residual section of
a preset.  The evaluation (moving RMS) and the threshold are then set from a
1 kHz simulation of the loop with the designed K1 (:func:`residual_levels`).

μ version (:func:`mu_residual_plant`, the shipped one): the broadband torque
error T_δ is replaced by the parametric uncertainty itself, δk and δa real
(the mechanics LFT of :mod:`controller.design.models`, k = k0 (1 + e_k δk),
a = a0 (1 + e_a δa)), and the filter comes from the D-K iteration
(:func:`controller.design.dk.dk_iteration`, the filter in the controller's
place), then Hankel-norm reduction to ``spec.order``. Its robust performance
is judged with δk, δa real (:func:`residual_rp_mu`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ResidualSpec", "ResidualDesign", "ResidualLevels", "design_residual", "residual_levels",
           "residual_plant", "mu_residual_plant", "residual_rp_mu", "residualize_fast"]


@dataclass(frozen=True)
class ResidualSpec:
    """Parameters of the H∞ residual problem.

    Attributes
    ----------
    J, fv : float
        Nominal mechanics.
    c_L : float
        Load weight (N·m), rated torque 32.9.
    eps : float
        Corner of the load model (rad/s): the load is weighted up to this
        frequency, so the filter must estimate it that fast (a corner near 0
        gives a 200 s tail after a load step).  The remaining DC leak
        (|hu(0)| c_L) is removed by the evaluation high-pass.
    c_t : float
        Torque-disturbance weight (N·m): e_k (0.2) times rated torque.  The
        k-uncertainty acts as a torque error e_k·J·dω/dt, i.e. only in the
        speed loop's band, hence the low-pass ``omega_t``.
    omega_t : float
        Corner of that torque disturbance (rad/s).
    c_u : float
        Torque-reference scale (N·m).
    omega_h : float
        High-pass corner of the fault model (rad/s).
    window : float
        Moving-RMS window of the evaluation (s).
    eval_hp : float
        Corner of the 2nd-order Butterworth high-pass of the evaluation
        (rad/s): exact rejection of constant loads (zero at s = 0).
    fast : float
        Modes faster than this (rad/s) are residualised (DC kept): the
        H∞ filter has a pole near -6e9 that Tustin at 1 kHz would map to
        z = -1 (ringing).
    order : int
        Order the μ filter is reduced to (Hankel norm).
    mu_iter : int
        D-K iterations of the μ filter.
    """

    J: float = 0.01
    fv: float = 0.00027
    c_L: float = 32.9
    eps: float = 20.0
    c_t: float = 6.6
    c_u: float = 32.9
    omega_h: float = 300.0
    omega_t: float = 50.0
    window: float = 0.02
    fast: float = 1e4
    eval_hp: float = 300.0
    order: int = 3
    mu_iter: int = 5


@dataclass(frozen=True)
class ResidualLevels:
    """Evaluated residual levels in the 1 kHz screen (RMS over the window).

    Attributes
    ----------
    healthy_max : float
        Largest level before the fault (load step, J +20 %, fv +30 %).
    faulty_min : float
        Smallest level with the sensor fault (noise σ = 10 rad/s).
    load_leak : float
        Steady level 4 s after the rated-load step (decoupling check).
    """

    healthy_max: float
    faulty_min: float
    load_leak: float


@dataclass(frozen=True)
class ResidualDesign:
    """Designed residual generator with its evaluation and threshold.

    Attributes
    ----------
    F : control.StateSpace
        Filter [speed_meas, torque_ref] -> r.
    gamma : float
        H∞ norm of the weighted error reached by the shipped (residualised)
        filter, on a grid.
    gamma_solver : float
        The level SB10AD reported for the full filter (H∞), or the best
        D-K iterate's complex μ peak (μ).
    method : {"hinf", "mu"}
    mu_rp : float
        Robust-performance μ peak with δk, δa real (:func:`residual_rp_mu`).
    threshold : float
    levels : ResidualLevels
    spec : ResidualSpec
    """

    F: object
    gamma: float
    threshold: float
    levels: ResidualLevels
    spec: ResidualSpec
    gamma_solver: float = float("nan")
    method: str = "hinf"
    mu_rp: float = float("nan")

    def toml_lines(self) -> list:
        """The ``[fdi]`` section of a preset."""

        def vec(v):
            return "[" + ", ".join(repr(float(x)) for x in v) + "]"

        def mat(M):
            M = np.atleast_2d(np.asarray(M, float))
            return "[" + ", ".join(vec(r) for r in M) + "]"

        F = self.F
        lv = self.levels
        enum, eden = evaluation_filter(self.spec)
        return [
            "[fdi]",
            (f'label = "mu residual (D-K, δk and δa real, RP mu {self.mu_rp:.3f}; load-decoupled, '
             f'fault high-pass {self.spec.omega_h:g} rad/s), RMS {self.spec.window * 1e3:g} ms"'
             if self.method == "mu" else
             f'label = "H-infinity residual (load-decoupled, fault high-pass {self.spec.omega_h:g} rad/s, '
             f'gamma {self.gamma:.3f}), RMS {self.spec.window * 1e3:g} ms"'),
            f"threshold = {self.threshold!r}   # screen: healthy max {lv.healthy_max:.3g}, "
            f"faulty min {lv.faulty_min:.3g}",
            'method = "tustin"',
            'torque_input = "reference"',
            "",
            "[fdi.residual]   # inputs [speed_meas rad/s, torque_ref N m] -> r (rad/s)",
            f"A = {mat(F.A)}",
            f"B = {mat(F.B)}",
            f"C = {mat(F.C)}",
            f"D = {mat(F.D)}",
            "",
            "[fdi.evaluation]",
            f"filter = {{ num = {vec(enum)}, den = {vec(eden)} }}",
            'norm = "rms"',
            f"window = {self.spec.window!r}",
            "",
        ]


def evaluation_filter(spec: ResidualSpec):
    """(num, den) of the evaluation high-pass s²/(s² + √2 ω_e s + ω_e²)."""
    we = spec.eval_hp
    return [1.0, 0.0, 0.0], [1.0, np.sqrt(2.0) * we, we * we]


def residualize_fast(sys, fast: float):
    """Singular perturbation of the modes with Re(p) < -fast (DC gain kept)."""
    import control

    from .reduction import stable_antistable

    A, B, C, D = (np.asarray(m, float) for m in (sys.A, sys.B, sys.C, sys.D))
    Af, Bf, Cf, As, Bs, Cs = stable_antistable(A, B, C, alpha=fast)
    if Af.shape[0] == 0:
        return sys
    Dn = D - Cf @ np.linalg.solve(Af, Bf)
    return control.ss(As, Bs, Cs, Dn)


def residual_plant(spec: ResidualSpec):
    """Generalized plant of the filtering problem, built by signal name.

    Inputs ``[w_L, w_t, f, d_u, r]``, outputs ``[z, y, u]``.
    """
    import control

    mech = control.ss([[-spec.fv / spec.J]], [[1 / spec.J, -1 / spec.J, -1 / spec.J]], [[1.0]],
                      [[0.0, 0.0, 0.0]], inputs=["u", "T_L", "T_d"], outputs=["omega"], name="mechanics")
    tdist = control.ss([[-spec.omega_t]], [[spec.c_t * spec.omega_t]], [[1.0]], [[0.0]],
                       inputs="w_t", outputs="T_d", name="torque_dist")
    inputs = ["w_L", "w_t", "f", "d_u", "r"]
    outputs = ["z", "y", "u"]
    load, *shared = _residual_blocks(spec)
    # block order as before the blocks were shared: it sets the state order, and
    # hinfsyn's result depends on the realisation in its last digits
    P = control.interconnect([mech, load, tdist, *shared], inplist=inputs,
                             outlist=outputs, inputs=inputs, outputs=outputs, name="P_fdi")
    return control.ss(P)


def _residual_blocks(spec: ResidualSpec) -> list:
    """The blocks both residual problems share: load model, torque reference, fault model, sums.

    Signals: ``w_L -> T_L``, ``d_u -> u``, ``f -> f_hp``, ``y = omega + f``,
    ``z = r - f_hp``; the mechanics (``omega``) differ between the problems.
    """
    import control

    load = control.ss([[-spec.eps]], [[spec.c_L * spec.eps]], [[1.0]], [[0.0]],
                      inputs="w_L", outputs="T_L", name="load_model")
    uscale = control.ss([], [], [], [[spec.c_u]], inputs="d_u", outputs="u", name="torque_ref")
    hp = control.ss(control.tf([1.0, 0.0], [1.0, spec.omega_h]), inputs="f", outputs="f_hp", name="Hf")
    ysum = control.summing_junction(inputs=["omega", "f"], output="y", name="sensor")
    zsum = control.summing_junction(inputs=["r", "-f_hp"], output="z", name="error")
    return [load, uscale, hp, ysum, zsum]


def mu_residual_plant(spec: ResidualSpec, unc=None):
    """Generalized plant of the μ filtering problem, δk and δa as real uncertainty channels.

    Inputs ``[w_k, w_a, w_L, f, d_u, r]``, outputs ``[z_k, z_a, z, y, u]``:
    the residual problem of :func:`residual_plant` with the torque error T_δ
    replaced by the parameters it stood for (``unc``, default
    :class:`~controller.design.models.SpeedPlantUncertainty`: e_k 0.2, e_a 0.3).

    Returns
    -------
    GeneralizedPlant
        Two real scalar blocks, a 3-input, 1-output performance block; the
        filter takes the place of the controller (2 measurements, 1 output).
    """
    import control

    from .models import GeneralizedPlant, SpeedPlantUncertainty, _mechanics_lft

    unc = SpeedPlantUncertainty(J=spec.J, fv=spec.fv) if unc is None else unc
    mech = _mechanics_lft(unc)  # [tq, w_k, w_a] -> [omega, z_k, z_a]
    net = control.summing_junction(inputs=["u", "-T_L"], output="tq", name="net_torque")
    inputs = ["w_k", "w_a", "w_L", "f", "d_u", "r"]
    outputs = ["z_k", "z_a", "z", "y", "u"]
    P = control.interconnect([mech, net, *_residual_blocks(spec)], inplist=inputs,
                             outlist=outputs, inputs=inputs, outputs=outputs, name="P_fdi_mu")
    return GeneralizedPlant(P=control.ss(P), n_delta=2, n_perf_in=3, n_perf_out=1, nmeas=2, ncon=1,
                            parametric=2, input_names=tuple(inputs), output_names=tuple(outputs))


def residual_rp_mu(F, spec: ResidualSpec = ResidualSpec(), unc=None, omega=None) -> float:
    """Robust-performance μ peak of a residual filter, δk and δa real (upper bound, AB13MD)."""
    from .mu import frequency_response, mu_sweep

    gp = mu_residual_plant(spec, unc)
    omega = np.geomspace(1e-3, 1e5, 80) if omega is None else omega
    i, o = gp.channels("RP")
    H = frequency_response(gp.closed_loop(F), omega)[:, o][:, :, i]
    return mu_sweep(H, gp.structure("RP"), omega, lower=False).peak_upper


def _moving_rms(x, n):
    c = np.cumsum(np.r_[0.0, x * x])
    out = np.empty_like(x)
    out[n:] = (c[n + 1:] - c[1:-n]) / n
    out[:n] = c[1:n + 1] / np.arange(1, n + 1)
    return np.sqrt(np.maximum(out, 0.0))


def residual_levels(F, K, spec: ResidualSpec = ResidualSpec(), Ts: float = 1e-3, seed: int = 3) -> ResidualLevels:
    """Residual levels in a 1 kHz loop (paper Test 2 events, shortened).

    Load step 32.9 N·m at 1 s, J +20 % and fv +30 % at 4 s, sensor noise
    σ = 10 rad/s from 7 s to 9 s; the speed controller K and the filter F are
    discretised with Tustin, one period of delay, torque limit 66 N·m.
    """
    import control

    n = int(9.0 / Ts)
    t = np.arange(n) * Ts
    Kd = control.c2d(control.ss(K), Ts, method="tustin")
    Fd = control.c2d(control.ss(F), Ts, method="tustin")
    Ak, Bk, Ck, Dk = (np.asarray(m, float) for m in (Kd.A, Kd.B, Kd.C, Kd.D))
    Af, Bf, Cf, Df = (np.asarray(m, float) for m in (Fd.A, Fd.B, Fd.C, Fd.D))
    xk = np.zeros(Ak.shape[0])
    xf = np.zeros(Af.shape[0])
    rng = np.random.default_rng(seed)
    noise = np.where((t >= 7.0), rng.normal(0, 10.0, n), 0.0)
    w_ref = 1450 * np.pi / 30
    omega = w_ref
    u_prev = spec.fv * w_ref
    r = np.empty(n)
    # start the filter and K near steady state: run 3 s unrecorded at no load
    for warm in (True, False):
        for k in range(n if not warm else 3000):
            tk = t[k] if not warm else 0.0
            J = spec.J * (1.2 if tk >= 4.0 else 1.0)
            fv = spec.fv * (1.3 if tk >= 4.0 else 1.0)
            TL = 32.9 if tk >= 1.0 else 0.0
            y = omega + (noise[k] if not warm else 0.0)
            e = w_ref - y
            u = float((Ck @ xk + Dk.reshape(-1) * e)[0]) if Ak.size else float(Dk[0, 0] * e)
            us = min(max(u, -66.0), 66.0)
            if us == u:
                xk = Ak @ xk + Bk[:, 0] * e
            inp = np.array([y, u_prev])
            rr = float((Cf @ xf + Df @ inp)[0])
            xf = Af @ xf + Bf @ inp
            if not warm:
                r[k] = rr
            a = np.exp(-fv / J * Ts)
            omega = a * omega + (1 - a) / fv * (u_prev - TL)
            u_prev = us
    from scipy.signal import bilinear, lfilter

    bz, az = bilinear(*evaluation_filter(spec), fs=1 / Ts)
    r = lfilter(bz, az, r)
    lvl = _moving_rms(r, max(1, int(round(spec.window / Ts))))
    healthy = lvl[(t >= 0.1) & (t < 7.0)]
    faulty = lvl[t >= 7.0 + 2 * spec.window]
    leak = lvl[(t >= 3.5) & (t < 4.0)]
    return ResidualLevels(healthy_max=float(np.max(healthy)), faulty_min=float(np.min(faulty)),
                          load_leak=float(np.max(leak)))


def design_residual(K, spec: ResidualSpec = ResidualSpec(), progress=None,
                    method: str = "mu") -> ResidualDesign:
    """Residual generator, its level screen with K and a threshold.

    Parameters
    ----------
    K : control.LTI
        Nominal speed controller used in the screen (K1).
    spec : ResidualSpec
    progress : callable, optional
    method : {"mu", "hinf"}
        ``"mu"``: D-K on :func:`mu_residual_plant` (δk, δa real), Hankel
        reduction to ``spec.order``; ``"hinf"``: ``hinfsyn`` on
        :func:`residual_plant` (the parametric uncertainty as a broadband
        torque error).

    Returns
    -------
    ResidualDesign
        The threshold is the geometric mean of the healthy maximum and the
        faulty minimum of the screen.
    """
    import control

    if method not in ("mu", "hinf"):
        raise ValueError(f"method must be 'mu' or 'hinf', got {method!r}")
    P = residual_plant(spec)
    if method == "hinf":
        Fh, _, gamma, _ = control.hinfsyn(P, 2, 1)
        F = residualize_fast(control.ss(Fh), spec.fast)
    else:
        from .dk import dk_iteration
        from .reduction import hankel_norm_approximation

        gp = mu_residual_plant(spec)
        dk = dk_iteration(gp, omega=np.geomspace(1e-3, 1e5, 60), max_iter=spec.mu_iter)
        gamma = dk.best.mu_peak
        full = residualize_fast(control.ss(dk.K), spec.fast)
        F = hankel_norm_approximation(full, spec.order, match_dc=True).sys
    # the nominal H∞ level reached (grid) on the H∞ problem, for either filter
    CL = P.lft(F, nu=1, ny=2)
    w = np.geomspace(1e-4, 1e5, 400)
    achieved = float(max(np.linalg.svd(np.atleast_2d(CL(1j * x)), compute_uv=False)[0] for x in w))
    mu_rp = residual_rp_mu(F, spec)
    levels = residual_levels(F, K, spec)
    thr = float(np.sqrt(levels.healthy_max * levels.faulty_min))
    if progress is not None:
        what = (f"mu filter order {F.nstates} (D-K complex peak {gamma:.4f})" if method == "mu"
                else f"H-inf filter order {F.nstates} (solver gamma {gamma:.4f})")
        progress(f"FDI: {what}; RP mu (δk, δa real) {mu_rp:.4f}; H-inf norm {achieved:.4f}; "
                 f"levels healthy max {levels.healthy_max:.3g}, faulty min {levels.faulty_min:.3g}, "
                 f"load leak {levels.load_leak:.3g}; threshold {thr:.3g}")
    return ResidualDesign(F=F, gamma=achieved, threshold=thr, levels=levels, spec=spec,
                          gamma_solver=float(gamma), method=method, mu_rp=float(mu_rp))
