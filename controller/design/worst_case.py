"""Worst-case perturbations of a speed loop, as robstab and wcgain report them.

Two questions about a controller K and the uncertain speed plant of
:mod:`controller.design.models` (δk, δa real, Δp the neglected delay as a
complex scalar, all of size at most 1):

**Robust stability margin** (MATLAB ``robstab``)
    The largest size of perturbation the loop survives: ``1/μ_RS`` peak.
    ``lower = 1/upper(μ)`` is guaranteed; ``upper = 1/lower(μ)`` is attained
    by the destabilising perturbation returned with it, whose closed loop has
    a pole on the imaginary axis at the critical frequency.

**Worst-case gain** (MATLAB ``wcgain``)
    The largest H∞ norm of the performance channel (``[r, d(, f)]`` to
    ``[z_e, z_u]``) over every perturbation of size at most 1.

    * ``lower``: a search over (δk, δa, the phase of Δp) at every grid
      frequency, refined by Nelder-Mead over the three and the frequency;
      the perturbation found is closed around the loop as a real-rational
      system (Δp an all-pass, :func:`allpass_matching`) and its H∞ norm is
      computed (SLICOT AB13DD through python-control), so ``lower`` is the
      norm of an actual member of the set.  Δp sits on the unit circle: for
      fixed δk, δa the performance channel is analytic in Δp on the disk
      (the loop is robustly stable), and σ̄ of an analytic matrix function
      is subharmonic, so its maximum is on the boundary.
    * ``upper``: skewed μ.  With the performance rows of N scaled by 1/γ,
      the main loop theorem gives: μ_RP(scaled) < 1 at ω  ⇔  the loop is
      robustly stable there and the channel's gain is below γ for every
      perturbation of the set.  The smallest such γ per frequency is found
      by bisection on AB13MD's upper bound, so ``upper`` holds at every grid
      frequency (as MATLAB's bounds do, it says nothing between grid
      points; the peak is refined by a search on log ω).

Every perturbation is also given in physical terms (:class:`PhysicalPerturbation`):
``k = 1/J = k0 (1 + e_k δk)``, ``a = fv/J = a0 (1 + e_a δa)``, and the
actuator as the transfer function ``1 + Wp(s) Δp(s)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    "PhysicalPerturbation",
    "StabilityMargin",
    "WorstCaseGain",
    "allpass_matching",
    "physical_perturbation",
    "perturbed_performance_loop",
    "perturbed_physical_loop",
    "stability_margin",
    "worst_case_gain",
]


def allpass_matching(value: complex, omega: float) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """A stable real-rational Δ(s) with ``||Δ||∞ = |value|`` and ``Δ(jω) = value``.

    The first-order all-pass ``±|v| (b - s)/(b + s)`` (b ≥ 0) reaches every
    phase: ``(b - jω)/(b + jω)`` covers (-π, 0), its negative (0, π); a real
    value is a constant.  This is how the worst complex scalar found at one
    frequency becomes a transfer function (as in ``robstab``/``wcgain``).

    Parameters
    ----------
    value : complex
        Δ at s = jω.
    omega : float
        Frequency (rad/s), ≥ 0.

    Returns
    -------
    (num, den) : tuple of tuple of float
        Coefficients in descending powers of s.
    """
    mag = abs(value)
    phi = math.atan2(value.imag, value.real)
    if mag == 0.0:
        return (0.0,), (1.0,)
    if omega <= 0.0 or abs(value.imag) <= 1e-12 * mag:
        # at ω = 0 only a real value can be matched: take its real part's sign
        return (math.copysign(mag, value.real),), (1.0,)
    if phi < 0.0:
        # phase of (b - jω)/(b + jω) is -2 atan(ω/b)
        b = omega / math.tan(-phi / 2.0)
        return (-mag, mag * b), (1.0, b)
    # phase of -(b - jω)/(b + jω) = (s - b)/(s + b) is π - 2 atan(ω/b)
    b = omega / math.tan((math.pi - phi) / 2.0)
    return (mag, -mag * b), (1.0, b)


@dataclass(frozen=True)
class PhysicalPerturbation:
    """One member of the uncertainty set, normalised and in physical values.

    Attributes
    ----------
    omega : float
        Frequency (rad/s) where the perturbation was found.
    delta_k, delta_a : float
        Normalised real parameters.
    delta_p : complex
        Δp at jω (the neglected-delay block).
    J : float
        Inertia (kg·m²), ``1/k``.
    fv : float
        Viscous friction (N·m·s/rad), ``a J``.
    k : float
        Torque-to-acceleration gain 1/J (1/(kg·m²)).
    a : float
        Mechanical pole fv/J (1/s).
    delta_p_tf : tuple
        Δp(s) as (num, den): the all-pass of :func:`allpass_matching`.
    actuator_tf : tuple
        The torque actuator ``1 + Wp(s) Δp(s)`` as (num, den): the
        unmodelled dynamics between the torque reference and the torque.
    size : float
        max(|δk|, |δa|, |Δp|): the perturbation's size in the structure.
    """

    omega: float
    delta_k: float
    delta_a: float
    delta_p: complex
    J: float
    fv: float
    k: float
    a: float
    delta_p_tf: tuple
    actuator_tf: tuple
    size: float

    def as_dict(self) -> dict:
        """JSON-ready (Δp as [re, im])."""
        return {"omega": self.omega, "delta_k": self.delta_k, "delta_a": self.delta_a,
                "delta_p": [self.delta_p.real, self.delta_p.imag], "J": self.J, "fv": self.fv,
                "k": self.k, "a": self.a,
                "delta_p_tf": {"num": list(self.delta_p_tf[0]), "den": list(self.delta_p_tf[1])},
                "actuator_tf": {"num": list(self.actuator_tf[0]), "den": list(self.actuator_tf[1])},
                "size": self.size}


def physical_perturbation(unc, delta_k: float, delta_a: float, delta_p: complex,
                          omega: float) -> PhysicalPerturbation:
    """Map (δk, δa, Δp(jω)) of the structure to J, fv and the actuator's transfer function.

    Parameters
    ----------
    unc : SpeedPlantUncertainty
        Nominal values and ranges.
    delta_k, delta_a : float
    delta_p : complex
    omega : float
        rad/s.

    Raises
    ------
    ValueError
        When δk makes k ≤ 0 (no physical inertia): only outside the set,
        for destabilising perturbations larger than 1/e_k.
    """
    k = unc.k0 * (1.0 + unc.e_k * delta_k)
    if k <= 0.0:
        raise ValueError(f"delta_k = {delta_k:.4g} gives k = 1/J = {k:.4g} <= 0: no physical inertia")
    a = unc.a0 * (1.0 + unc.e_a * delta_a)
    J = 1.0 / k
    pnum, pden = allpass_matching(complex(delta_p), omega)
    # 1 + Wp Δp with Wp = tau s / (1 + tau s / 2)
    wnum, wden = np.array([unc.tau_m, 0.0]), np.array([unc.tau_m / 2.0, 1.0])
    num = np.polyadd(np.polymul(wden, pden), np.polymul(wnum, pnum))
    den = np.polymul(wden, pden)
    return PhysicalPerturbation(
        omega=float(omega), delta_k=float(delta_k), delta_a=float(delta_a),
        delta_p=complex(delta_p), J=J, fv=a * J, k=k, a=a,
        delta_p_tf=(tuple(map(float, pnum)), tuple(map(float, pden))),
        actuator_tf=(tuple(map(float, num)), tuple(map(float, den))),
        size=float(max(abs(delta_k), abs(delta_a), abs(delta_p))))


def _delta_system(pert: PhysicalPerturbation):
    """diag(δk, δa, Δp(s)) as a state-space system (z_k, z_a, z_p) -> (w_k, w_a, w_p)."""
    import control

    dp = control.ss(control.tf(list(pert.delta_p_tf[0]), list(pert.delta_p_tf[1])))
    stat = control.ss([], [], [], np.diag([pert.delta_k, pert.delta_a]))
    return control.append(stat, dp)


def perturbed_performance_loop(K, unc, weights, pert: PhysicalPerturbation, with_fault: bool = False):
    """The performance channel with the perturbation closed: F_u(N, Δ(s)).

    Inputs ``[r, d(, f)]``, outputs ``[z_e, z_u]`` (the weighted channel of
    the design).  Built as the lower LFT of N with its δ channels moved last.
    """
    import control

    from .models import generalized_plant

    gp = generalized_plant(unc, weights, with_fault=with_fault)
    N = control.ss(gp.closed_loop(K))
    nd = gp.n_delta
    ni, no = gp.n_perf_in, gp.n_perf_out
    cols = list(range(nd, nd + ni)) + list(range(nd))
    rows = list(range(nd, nd + no)) + list(range(nd))
    Np = control.ss(N.A, N.B[:, cols], N.C[rows, :], N.D[np.ix_(rows, cols)])
    return Np.lft(_delta_system(pert), nu=nd, ny=nd)


def perturbed_physical_loop(K, pert: PhysicalPerturbation):
    """The perturbed loop built from its physical parts, for checking the LFT.

    Plant ``k/(s + a)`` behind the actuator ``1 + Wp Δp``, unity feedback
    through K; inputs ``[r, T_L]`` (rad/s, N·m), outputs ``[ω, u]`` (rad/s,
    N·m torque reference).  Independent of the generalized plant: it uses
    only the physical values of :class:`PhysicalPerturbation`.
    """
    import control

    G = control.ss(control.tf([pert.k], [1.0, pert.a]), inputs="tq", outputs="omega", name="G")
    act = control.ss(control.tf(list(pert.actuator_tf[0]), list(pert.actuator_tf[1])),
                     inputs="u", outputs="te", name="act")
    Kss = control.ss(K)
    Kn = control.ss(Kss.A, Kss.B, Kss.C, Kss.D, inputs="e", outputs="u", name="K")
    err = control.summing_junction(inputs=["r", "-omega"], output="e", name="err")
    net = control.summing_junction(inputs=["te", "-tl"], output="tq", name="net")
    return control.interconnect([G, act, Kn, err, net], inplist=["r", "tl"], outlist=["omega", "u"],
                                inputs=["r", "tl"], outputs=["omega", "u"])


# ------------------------------------------------------------------ robstab


@dataclass(frozen=True)
class StabilityMargin:
    """Robust stability margin, as ``robstab`` reports it.

    Attributes
    ----------
    lower, upper : float
        Bounds of the margin: every perturbation smaller than ``lower``
        (times the set's size) leaves the loop stable; ``upper`` is the size
        of ``destabilizing``.  Above 1 the loop is robustly stable over the set.
    omega : float
        Critical frequency (rad/s): where ``destabilizing`` puts a closed-loop
        pole on the imaginary axis.
    destabilizing : PhysicalPerturbation or None
        The smallest destabilising perturbation found (None when μ_RS's lower
        bound is 0: nothing destabilises the loop in the structure).
    """

    lower: float
    upper: float
    omega: float
    destabilizing: PhysicalPerturbation | None

    def as_dict(self) -> dict:
        return {"lower": self.lower, "upper": self.upper, "omega_critical": self.omega,
                "destabilizing": None if self.destabilizing is None else self.destabilizing.as_dict()}


def stability_margin(K, unc, weights, with_fault: bool = False, omega=None, sweep=None) -> StabilityMargin:
    """Robust stability margin of K over the speed plant's uncertainty set.

    Parameters
    ----------
    K : control.LTI
    unc : SpeedPlantUncertainty
    weights : PerformanceWeights
        Only the closed loop's structure depends on them; RS does not.
    with_fault : bool
        K2's plant (adds the sensor-fault input, which RS does not use).
    omega : array_like, optional
        Grid (rad/s); default ``analyze.default_grid()``.
    sweep : MuSweep, optional
        A μ_RS sweep already computed with lower bounds (``analyze``'s).
    """
    from .analyze import default_grid
    from .models import generalized_plant
    from .mu import frequency_response, mu_sweep, mu_upper, response_function
    from .mu_lower_bound import mixed_lower_bound

    gp = generalized_plant(unc, weights, with_fault=with_fault)
    N = gp.closed_loop(K)
    i, o = gp.channels("RS")
    st = gp.structure("RS")
    resp = response_function(N, rows=o, cols=i)
    if sweep is None:
        omega = default_grid() if omega is None else np.asarray(omega, float)
        sweep = mu_sweep(frequency_response(N, omega)[:, o][:, :, i], st, omega, lower=True, response=resp)
    w = float(sweep.omega_peak_lower)
    M = resp(w)
    up, d, _ = mu_upper(M, st)
    lb = mixed_lower_bound(M, st, upper=up, d_upper=d)
    mu_hi = max(float(sweep.peak_upper), float(lb.bound))
    lower = 1.0 / mu_hi if mu_hi > 0 else math.inf
    if lb.bound <= 0:
        return StabilityMargin(lower=lower, upper=math.inf, omega=w, destabilizing=None)
    dg = np.diag(lb.delta)
    pert = physical_perturbation(unc, float(np.real(dg[0])), float(np.real(dg[1])), complex(dg[2]), w)
    return StabilityMargin(lower=lower, upper=1.0 / float(lb.bound), omega=w, destabilizing=pert)


# ------------------------------------------------------------------ wcgain


@dataclass(frozen=True)
class WorstCaseGain:
    """Worst-case H∞ gain of the performance channel over the set, as ``wcgain`` reports it.

    Attributes
    ----------
    lower : float
        H∞ norm of the perturbed loop of ``perturbation`` (a member of the set).
    upper : float
        Skewed-μ bound: no member of the set has a larger gain at any grid
        frequency.
    omega : float
        Frequency (rad/s) of the worst gain found.
    nominal : float
        H∞ norm with no perturbation.
    perturbation : PhysicalPerturbation
        The worst member found (size ≤ 1).
    """

    lower: float
    upper: float
    omega: float
    nominal: float
    perturbation: PhysicalPerturbation

    def as_dict(self) -> dict:
        return {"lower": self.lower, "upper": self.upper, "omega_critical": self.omega,
                "nominal": self.nominal, "perturbation": self.perturbation.as_dict()}


def _channel_gain(M, nd: int, dk, da, theta):
    """σ̄ of F_u(M, diag(δk, δa, e^{jθ})) for arrays of (δk, δa, θ) at one frequency.

    M is the (nd + no) x (nd + ni) closed loop at jω, δ channels first.
    """
    dk, da, theta = np.broadcast_arrays(np.asarray(dk, float), np.asarray(da, float),
                                        np.asarray(theta, float))
    shape = dk.shape
    n = dk.size
    D = np.zeros((n, nd, nd), complex)
    D[:, 0, 0] = dk.reshape(-1)
    D[:, 1, 1] = da.reshape(-1)
    D[:, 2, 2] = np.exp(1j * theta.reshape(-1))
    M11, M12, M21, M22 = M[:nd, :nd], M[:nd, nd:], M[nd:, :nd], M[nd:, nd:]
    # F_u = M22 + M21 Δ (I - M11 Δ)^-1 M12
    A = np.eye(nd)[None] - M11[None] @ D
    X = np.linalg.solve(A, np.broadcast_to(M12, (n,) + M12.shape))
    F = M22[None] + M21[None] @ (D @ X)
    return np.linalg.svd(F, compute_uv=False)[:, 0].reshape(shape)


def _skewed_level(M, st, nd: int, gamma: float) -> float:
    """AB13MD's μ_RP upper bound of M with its performance rows scaled by 1/gamma."""
    from .mu import mu_upper

    Ms = M.copy()
    Ms[nd:, :] /= gamma
    return float(mu_upper(Ms, st)[0])


def _skewed_gamma(M, st, nd: int, lo: float, rtol: float = 1e-4) -> float:
    """Smallest γ ≥ lo (to rtol) with μ_RP upper(M scaled by 1/γ) ≤ 1: the gain bound at one ω."""
    hi = max(lo, 1e-12)
    while _skewed_level(M, st, nd, hi) > 1.0:
        lo, hi = hi, hi * 2.0
        if hi > 1e12:
            return math.inf
    while hi - lo > rtol * hi:
        mid = 0.5 * (lo + hi)
        if _skewed_level(M, st, nd, mid) > 1.0:
            lo = mid
        else:
            hi = mid
    return hi


def worst_case_gain(K, unc, weights, with_fault: bool = False, omega=None,
                    progress=None) -> WorstCaseGain:
    """Worst-case gain of the weighted performance channel over the uncertainty set.

    Parameters
    ----------
    K : control.LTI
    unc : SpeedPlantUncertainty
    weights : PerformanceWeights
    with_fault : bool
        K2's plant (the sensor-fault input is part of the channel).
    omega : array_like, optional
        Grid (rad/s); default ``analyze.default_grid()``.
    progress : callable, optional
        ``progress(done, total)`` over the upper bound's frequencies (the
        grid and ω = 0; the skewed-μ bisections are the slow part).

    Returns
    -------
    WorstCaseGain
    """
    import control
    from scipy.optimize import minimize, minimize_scalar

    from .analyze import default_grid
    from .models import generalized_plant
    from .mu import frequency_response, response_function

    omega = default_grid() if omega is None else np.asarray(omega, float)
    omega = np.concatenate([[0.0], omega[omega > 0]])
    gp = generalized_plant(unc, weights, with_fault=with_fault)
    N = gp.closed_loop(K)
    i, o = gp.channels("RP")
    nd = gp.n_delta
    st = gp.structure("RP")
    resp = response_function(N, rows=o, cols=i)
    H = frequency_response(N, omega)[:, o][:, :, i]

    # lower bound: a grid over (δk, δa, θ) at every frequency, then local refinement
    side = np.linspace(-1.0, 1.0, 5)
    th = np.linspace(-np.pi, np.pi, 12, endpoint=False)
    gk, ga, gt = np.meshgrid(side, side, th, indexing="ij")
    best = []
    for k, w in enumerate(omega):
        g = _channel_gain(H[k], nd, gk, ga, gt)
        j = int(np.argmax(g))
        best.append((float(g.flat[j]), k, float(gk.flat[j]), float(ga.flat[j]), float(gt.flat[j])))
    best.sort(reverse=True)

    def neg_gain(x):
        w = 10.0 ** x[3]
        return -float(_channel_gain(resp(w), nd, math.sin(x[0]), math.sin(x[1]), x[2]))

    found = (best[0][0], float(omega[best[0][1]]), best[0][2], best[0][3], best[0][4])
    seen = set()
    for g0, k, dk, da, t in best:
        if len(seen) == 4:
            break
        if k in seen or omega[k] <= 0 or g0 < 0.8 * best[0][0]:
            continue
        seen.add(k)
        x0 = [math.asin(dk), math.asin(da), t, math.log10(omega[k])]
        res = minimize(neg_gain, x0, method="Nelder-Mead",
                       options={"xatol": 1e-7, "fatol": 1e-10, "maxiter": 2000})
        if -res.fun > found[0]:
            found = (float(-res.fun), float(10.0 ** res.x[3]), math.sin(res.x[0]), math.sin(res.x[1]),
                     float(res.x[2]))
    _, w_wc, dk, da, t = found
    pert = physical_perturbation(unc, dk, da, complex(np.exp(1j * t)), w_wc)
    loop = perturbed_performance_loop(K, unc, weights, pert, with_fault=with_fault)
    lower = float(control.norm(loop, p="inf"))
    nominal = float(control.norm(perturbed_performance_loop(
        K, unc, weights, physical_perturbation(unc, 0.0, 0.0, 0.0, 0.0), with_fault=with_fault), p="inf"))

    # upper bound: skewed μ at every grid frequency; only the frequencies that
    # could raise the running maximum are bisected
    grid_gain = {k: g0 for g0, k, *_ in best}
    order = sorted(range(len(omega)), key=lambda k: -grid_gain[k])
    upper, w_up = lower, float(w_wc)
    for j, k in enumerate(order):
        if _skewed_level(H[k], st, nd, upper) > 1.0:
            upper = _skewed_gamma(H[k], st, nd, upper)
            w_up = float(omega[k])
        if progress is not None:
            progress(j + 1, len(order))
    k_up = int(np.argmin(np.abs(omega - w_up)))
    if 0 < k_up < len(omega) - 1:
        lw = np.log10(omega[k_up - 1:k_up + 2])
        lw[0] = lw[0] if omega[k_up - 1] > 0 else lw[1] - 1.0
        res = minimize_scalar(lambda x: -_skewed_gamma(resp(10.0 ** x), st, nd, 0.5 * lower),
                              bounds=(lw[0], lw[2]), method="bounded", options={"xatol": 1e-4})
        upper = max(upper, float(-res.fun))
    return WorstCaseGain(lower=lower, upper=max(upper, lower), omega=float(w_wc), nominal=nominal,
                         perturbation=pert)


# ------------------------------------------------------------------ a bench scenario of it

#: The operating point of the paper's Test 2, where the worst case is run on
#: the bench: 1450 rpm, 1 Wb, the rated load 5 kW / 151.84 rad/s, and the DC
#: link the paper scenarios need at that point (the paper's 220 V cannot make
#: rated torque there; the shipped paper-test2 says why). The load steps on
#: at 2 s, not Test 2's 1 s: with J + 25 % the start-up has not settled by
#: 1 s (14 rpm of error left), and the load response is only the linear
#: model's from an equilibrium.
TEST2_POINT = {"speed_ref_rpm": 1450.0, "flux_ref": 1.0, "load_torque": 32.93, "load_t": 2.0,
               "v_dc": 1000.0}


def scenario_toml(pert: PhysicalPerturbation, controller: str, preset: str, summary: dict,
                  duration: float = 5.0, control_period: float = 1e-3) -> str:
    """A bench scenario (TOML text) whose plant is the worst case's J and fv.

    The bench's motor takes J and fv; the neglected-delay block Δp has no
    scenario key: on the bench it is the bench's own delay (the sample and
    hold, one period of computation, the current loops), which the design
    model bounds with Wp. The scenario says so, with the figures the analysis
    predicts, in its comments.

    Parameters
    ----------
    pert : PhysicalPerturbation
        The worst case (size ≤ 1) of :func:`worst_case_gain`.
    controller : {"K1", "K2"}
        Held active for the whole run (``FORCE_K1``/``FORCE_K2``).
    preset : str
        The preset analysed (for the description and the run command).
    summary : dict
        Figures to record in the comments (name -> value).
    duration, control_period : float
        s.
    """
    if controller not in ("K1", "K2"):
        raise ValueError(f"controller must be K1 or K2, not {controller!r}")
    p = TEST2_POINT
    lines = [
        f"# Worst case of {controller} (preset {preset}), written by drive-ecu analyze --worst-case:",
        "# the member of the design's uncertainty set (|delta_k|, |delta_a|, |Delta_p| <= 1) with",
        "# the largest H-infinity gain of the weighted performance channel, run at the operating",
        "# point of the paper's Test 2. Run it with",
        f"#   drive-emulator bench --scenario THIS_FILE --preset {preset}",
        "#",
        f"# delta_k = {pert.delta_k:.6g}, delta_a = {pert.delta_a:.6g}: J = {pert.J:.6g} kg m^2,",
        f"# fv = {pert.fv:.6g} N m s/rad (k = 1/J = {pert.k:.6g}, a = fv/J = {pert.a:.6g} 1/s).",
        f"# Delta_p = {pert.delta_p.real:.4g}{pert.delta_p.imag:+.4g}j at {pert.omega:.4g} rad/s: the",
        "# neglected delay has no scenario key; on the bench it is the bench's own (sample and",
        "# hold, one period of computation, the current loops).",
    ]
    for key, value in summary.items():
        lines.append(f"# {key}: {value}")
    lines += [
        "",
        f'description = "Worst case of {controller} (preset {preset}): J = {pert.J:.4g} kg·m², '
        f'fv = {pert.fv:.4g} N·m·s/rad, rated load at {p["load_t"]:g} s"',
        f"duration = {float(duration)!r}            # s",
        f"control_period = {float(control_period)!r}     # s",
        "premagnetisation = 0.3     # s",
        "seed = 1",
        "",
        "[motor]",
        f"j = {pert.J!r}      # kg·m²",
        f"f_v = {pert.fv!r}    # N·m·s/rad",
        "",
        "[power_stage]",
        f"v_dc = {p['v_dc']!r}",
        "",
        "[setpoints]",
        f"speed_ref_rpm = {p['speed_ref_rpm']!r}",
        f"flux_ref = {p['flux_ref']!r}",
        f'controller_mode = "FORCE_{controller}"',
        "fdi_enable = true",
        "",
        "[[load]]",
        'kind = "step"',
        f"t = {p['load_t']!r}",
        f"torque = {p['load_torque']!r}             # N·m",
        "",
        "[[expect]]",
        "check = 'never state == \"SAFE_STATE\"'",
        'comment = "robust stability over the set: the worst case runs to the end"',
        "",
    ]
    return "\n".join(lines)


def load_dip_prediction(K, pert: PhysicalPerturbation, torque: float, horizon: float = 3.0,
                        dt: float = 1e-4) -> float:
    """Speed dip (rad/s, positive) of the linear perturbed loop after a load step.

    The loop of :func:`perturbed_physical_loop` from rest, ``T_L`` stepped to
    ``torque`` (N·m) at t = 0, the reference held: the largest drop of ω over
    ``horizon`` seconds. What the design model predicts for the bench's
    ``load_dip_rpm`` (the bench adds the sampling, the current loops and the
    limits, which the model does not have).
    """
    import control

    loop = perturbed_physical_loop(K, pert)
    t = np.arange(0.0, horizon + dt / 2, dt)
    resp = control.forced_response(loop, T=t, U=np.vstack([np.zeros_like(t), np.full_like(t, torque)]))
    omega = np.asarray(resp.outputs)[0]
    return float(-omega.min())
