"""μ against the campaign: the weighted performance gain each run measured, beside what RP μ promises.

The speed controller K1 is designed (controller/design/models.py, Fig. 3) for
the generalized plant whose performance channel takes the normalised
exogenous inputs ``w = [r, d]`` (speed reference, rad/s; load torque
``T_L = Wd d``) to ``z = [We (r - ω), Wu u]`` (weighted true speed error and
weighted torque reference). A robust-performance μ peak β (upper bound over
the frequency grid) promises, by the main loop theorem, that for every
perturbation of size up to 1/β (δk, δa of the J/fv set, Δp of the neglected
delay) the closed loop is stable and that channel's H∞ norm is below β. With
β < 1 that covers the whole set (|δ| <= 1) with the bound β.

For a causal LTI system started from rest, the gain on any finite window,
``||z||_{2,[0,T]} / ||w||_{2,[0,T]}``, is at most its H∞ norm (the output on
[0, T] depends only on the input on [0, T], whose energy is ``||w||``). So
each run gives a lower bound of the H∞ norm of its own closed loop, and a run
whose J/fv lies in the set must measure at most β **if the linear design
model holds**. Where it measures more, the bench is outside the model:
torque and current limits, the voltage limit, the flux build-up, the encoder
quantisation (an input the design has no channel for), the sampling.

Two windows of the K1 loop per run (:func:`k1_windows`):

* ``rest``: from t = 0 (speed 0, reference 0 during pre-magnetisation) to the
  first of the fault's onset, the first switch to K2, the end; it holds the
  start-up, whose reference step drives the torque into its limit;
* ``load``: the increments after the first load change (signals minus their
  value in the period before it) to the same end: the response of a loop at
  its operating point to the load step, the regime where the linear model is
  meant to hold. It is a lower bound only to the extent that the loop is at
  an equilibrium when the load changes; ``e0`` (the speed error then) says how
  far it is from one.

The weights are discretised with Tustin's method at the control period, as
the ECU discretises K (``method = "tustin"``); the signal norms are
``sqrt(Ts sum x_k²)``. Tustin warps frequency near Nyquist (it maps the
continuous ω = ∞ to π/Ts), which makes Wu's discrete gain near Nyquist larger
than the continuous Wu's: the weighted-error gain (``z_e`` alone, also a lower
bound of the same norm, since it is part of the output) is recorded
separately, and it does not depend on that choice above the loop's bandwidth.

Only K1 is measured: after the switch K2's loop starts neither from rest nor
from an equilibrium (the switch itself is a transient), so no finite window
there is a lower bound of K2's norm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

__all__ = ["WindowGain", "windowed_gain", "tustin", "weighted_gain", "k1_windows",
           "mu_columns", "design_weights", "delta_of", "MU_WINDOWS"]

#: the windows measured per run (see the module docstring)
MU_WINDOWS = ("rest", "load")


def windowed_gain(w: np.ndarray, z: np.ndarray, Ts: float) -> float | None:
    """``||z||_2 / ||w||_2`` over one window of sampled signals.

    Parameters
    ----------
    w, z : ndarray, shape (n,) or (n, m)
        Input and output samples, one row per period (channels as columns).
    Ts : float
        Sample period (s).

    Returns
    -------
    float or None
        The ratio (units of z per unit of w); None when ``w`` has no energy.
    """
    w = np.asarray(w, dtype=float).reshape(len(w), -1)
    z = np.asarray(z, dtype=float).reshape(len(z), -1)
    ew = Ts * float(np.sum(w * w))
    if not ew > 0.0 or not math.isfinite(ew):
        return None
    return math.sqrt(Ts * float(np.sum(z * z)) / ew)


def tustin(num: Sequence[float], den: Sequence[float], Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Tustin (bilinear) discretisation of a continuous transfer function; (b, a) for lfilter."""
    from scipy.signal import bilinear

    b, a = bilinear(np.asarray(num, float), np.asarray(den, float), fs=1.0 / Ts)
    return np.atleast_1d(b), np.atleast_1d(a)


@dataclass(frozen=True)
class WindowGain:
    """The weighted gain measured on one window.

    Attributes
    ----------
    gain : float or None
        ``||[We e, Wu u]|| / ||[r, T_L/Wd]||``.
    gain_e : float or None
        ``||We e|| / ||[r, T_L/Wd]||`` (the weighted error alone).
    t0, t1 : float
        The window (s, scenario time).
    e0 : float
        Speed error at the window's start (rad/s): 0 from rest; at the load
        step, how far the loop is from its equilibrium.
    """

    gain: float | None
    gain_e: float | None
    t0: float
    t1: float
    e0: float


def weighted_gain(r: np.ndarray, omega: np.ndarray, u: np.ndarray, load: np.ndarray, weights: Any,
                  Ts: float, incremental: bool = False) -> tuple[float | None, float | None]:
    """Weighted performance gain of one window of K1's loop.

    Parameters
    ----------
    r, omega : ndarray
        Speed reference and true speed (rad/s), one sample per period.
    u : ndarray
        Torque reference (N·m), the controller's output.
    load : ndarray
        Load torque (N·m).
    weights : controller.design.models.PerformanceWeights
        ``We``, ``Wu`` as (num, den); ``Wd`` a constant (N·m per unit d).
    Ts : float
        Control period (s).
    incremental : bool
        Subtract each signal's first sample (the operating point) first.

    Returns
    -------
    (gain, gain_e)
        See :class:`WindowGain`.
    """
    from scipy.signal import lfilter

    sig = [np.asarray(x, dtype=float) for x in (r, omega, u, load)]
    if incremental:
        sig = [x - x[0] for x in sig]
    r, omega, u, load = sig
    wd = weights.Wd
    if isinstance(wd, tuple) or not float(wd) > 0.0:
        raise ValueError(f"Wd must be a positive constant for the normalised load input, got {wd!r}")
    ze = lfilter(*tustin(*weights.We, Ts), r - omega)
    zu = lfilter(*tustin(*weights.Wu, Ts), u)
    w = np.column_stack([r, load / float(wd)])
    return (windowed_gain(w, np.column_stack([ze, zu]), Ts), windowed_gain(w, ze, Ts))


def k1_windows(t: np.ndarray, load: np.ndarray, active: np.ndarray,
               onset: float | None) -> dict[str, tuple[int, int]]:
    """Index ranges [i0, i1) of the windows of K1's loop (see the module docstring).

    The end is the first of: the fault's onset, the first period with K2
    active, the end of the trace. ``load`` starts in the period before the
    first load change; it is absent when the load does not change before
    the end.
    """
    t = np.asarray(t, float)
    start = int(np.searchsorted(t, 0.0, side="left"))
    end = len(t)
    if onset is not None:
        end = min(end, int(np.searchsorted(t, onset, side="left")))
    k2 = np.flatnonzero(np.asarray(active, float)[start:end] > 1.5)
    if len(k2):
        end = start + int(k2[0])
    out: dict[str, tuple[int, int]] = {}
    if end - start >= 2:
        out["rest"] = (start, end)
    lo = np.asarray(load, float)
    changed = np.flatnonzero(np.abs(lo[start:end] - lo[start]) > 1e-9 * max(1.0, abs(lo[start])))
    if len(changed) and changed[0] >= 1:
        i0 = start + int(changed[0]) - 1
        if end - i0 >= 2:
            out["load"] = (i0, end)
    return out


def design_weights(preset: Any) -> Any:
    """The performance weights K1 was designed with (the preset's ``[design] weights``)."""
    if getattr(preset, "design_weights", "paper") == "design":
        from controller.design.synthesis import K1_SPEC

        return K1_SPEC.weights
    from controller.design.models import PerformanceWeights

    return PerformanceWeights()


def delta_of(J: float, fv: float, J0: float, fv0: float) -> tuple[float, float]:
    """The normalised (δk, δa) of a plant J, fv in the design's set around J0, fv0.

    ``k = 1/J = k0 (1 + e_k δk)``, ``a = fv/J = a0 (1 + e_a δa)`` with the
    ranges of :class:`controller.design.models.SpeedPlantUncertainty`.
    """
    from controller.design.models import SpeedPlantUncertainty

    unc = SpeedPlantUncertainty(J=J0, fv=fv0)
    return ((1.0 / J - unc.k0) / (unc.k0 * unc.e_k), (fv / J - unc.a0) / (unc.a0 * unc.e_a))


def mu_columns(cols: dict[str, np.ndarray], preset: Any, onset: float | None,
               Ts: float) -> dict[str, Any]:
    """The ``mu.*`` columns of one run from its trace columns.

    Parameters
    ----------
    cols : dict
        Trace columns ``t``, ``speed_ref``, ``speed_true``, ``torque_ref``,
        ``load_torque``, ``active_controller``, ``j``, ``f_v``; optionally
        ``i_limit_active``, ``v_limit_active`` (1 where the limit acted).
    preset : controller.preset.Preset
        The run's preset (its motor's J, fv are the set's centre; its
        ``[design] weights`` the weights).
    onset : float or None
        The first fault's start (s).
    Ts : float
        Control period (s).

    Returns
    -------
    dict
        ``mu.J``, ``mu.fv`` (the run's plant), ``mu.delta_k``, ``mu.delta_a``,
        and per window W of :data:`MU_WINDOWS`: ``mu.W.gain``,
        ``mu.W.gain_e``, ``mu.W.t0``, ``mu.W.t1``, ``mu.W.e0``, and
        ``mu.W.limited_s``: how long in the window the loop was outside the
        linear model (torque reference at the preset's limit, or the power
        stage's current or voltage limit active; s). None when the window
        does not exist.
    """
    t = np.asarray(cols["t"], float)
    # the truth is the state at the period's end; the ECU's error in period k
    # uses the speed at its start, i.e. the previous row's truth
    wtrue = np.asarray(cols["speed_true"], float)
    omega = np.concatenate([wtrue[:1], wtrue[:-1]])
    r = np.nan_to_num(np.asarray(cols["speed_ref"], float))
    u = np.nan_to_num(np.asarray(cols["torque_ref"], float))
    load = np.asarray(cols["load_torque"], float)
    weights = design_weights(preset)
    windows = k1_windows(t, load, np.nan_to_num(np.asarray(cols["active_controller"], float)), onset)
    i0 = windows.get("rest", (0, len(t)))[0]
    J = float(np.median(np.asarray(cols["j"], float)[i0:]))
    fv = float(np.median(np.asarray(cols["f_v"], float)[i0:]))
    dk, da = delta_of(J, fv, preset.motor.J, preset.motor.fv)
    out: dict[str, Any] = {"mu.J": J, "mu.fv": fv, "mu.delta_k": dk, "mu.delta_a": da}
    limited = np.abs(u) >= float(preset.limits.torque_max) * (1.0 - 1e-9)
    for flag in ("i_limit_active", "v_limit_active"):
        if flag in cols:
            limited |= np.nan_to_num(np.asarray(cols[flag], float)) > 0.5
    for name in MU_WINDOWS:
        for f in ("gain", "gain_e", "t0", "t1", "e0", "limited_s"):
            out[f"mu.{name}.{f}"] = None
        if name not in windows:
            continue
        a, b = windows[name]
        g, ge = weighted_gain(r[a:b], omega[a:b], u[a:b], load[a:b], weights, Ts,
                              incremental=(name == "load"))
        out.update({f"mu.{name}.gain": g, f"mu.{name}.gain_e": ge, f"mu.{name}.t0": float(t[a]),
                    f"mu.{name}.t1": float(t[b - 1] + Ts), f"mu.{name}.e0": float(r[a] - omega[a]),
                    f"mu.{name}.limited_s": float(np.count_nonzero(limited[a:b])) * Ts})
    return out


# ------------------------------------------------ what the design promises (client side)


@dataclass(frozen=True)
class Promise:
    """What K1's μ analysis promises for the performance channel.

    Attributes
    ----------
    rp, np_, rs : float
        Peaks of the μ upper bounds (RP, NP, RS) over the frequency grid and
        ω = 0, with δk, δa real (``drive-ecu analyze``'s K1 figures).
    omega_rp : float
        Frequency of the RP peak (rad/s).
    bound : float
        The bound on the performance channel's H∞ norm: ``rp``.
    radius : float
        The perturbation size it holds for: every |δk|, |δa| (and ||Δp||)
        up to ``1 / rp``.
    weights : str
        ``"paper"`` or ``"design"``.
    """

    rp: float
    np_: float
    rs: float
    omega_rp: float
    bound: float
    radius: float
    weights: str


def _k1_lti(preset: Any):
    import control

    s = preset.K1.sys
    if s.nstates == 0:
        return control.ss([], [], [], np.asarray(s.D, float))
    return control.ss(np.asarray(s.A, float), np.asarray(s.B, float), np.asarray(s.C, float),
                      np.asarray(s.D, float))


def promise(preset: Any, points: int = 120) -> Promise:
    """K1's RS/NP/RP μ peaks as ``drive-ecu analyze`` computes them (upper bounds only).

    Parameters
    ----------
    preset : controller.preset.Preset
    points : int
        Log grid 1e-3 .. 1e5 rad/s (the design's re-analysis uses 120).
    """
    from controller.design.analyze import analyze_controller, default_grid
    from controller.design.models import SpeedPlantUncertainty

    unc = SpeedPlantUncertainty(J=preset.motor.J, fv=preset.motor.fv)
    a = analyze_controller(_k1_lti(preset), "K1", unc=unc, weights=design_weights(preset),
                           with_fault=False, omega=default_grid(points), lower=False)
    rp = float(a.rp.peak_upper)
    return Promise(rp=rp, np_=float(a.np_.peak_upper), rs=float(a.rs.peak_upper),
                   omega_rp=float(a.rp.omega_peak), bound=rp, radius=1.0 / rp if rp > 0 else math.inf,
                   weights=getattr(preset, "design_weights", "paper"))


def linear_norm(preset: Any, J: float, fv: float, points: int = 400) -> float:
    """H∞ norm of K1's performance channel for the plant J, fv (Δp = 0), continuous time.

    What the linear model predicts for that run's plant: the measured gain
    of a run is a lower bound of it when the model holds, and it is at most
    the RP bound when J, fv lie in the set. Peak of σ̄ on a log grid
    1e-3 .. 1e5 rad/s refined around its maximum.
    """
    from controller.design.models import SpeedPlantUncertainty, generalized_plant
    from controller.design.mu import frequency_response

    gp = generalized_plant(SpeedPlantUncertainty(J=J, fv=fv), design_weights(preset))
    N = gp.closed_loop(_k1_lti(preset))
    i, o = gp.channels("NP")

    def peak(omega):
        H = frequency_response(N, omega)[:, o][:, :, i]
        s = np.linalg.svd(H, compute_uv=False)[:, 0]
        k = int(np.argmax(s))
        return float(s[k]), k

    omega = np.concatenate([[0.0], np.geomspace(1e-3, 1e5, points)])
    best, k = peak(omega)
    lo, hi = omega[max(k - 1, 0)], omega[min(k + 1, len(omega) - 1)]
    fine, _ = peak(np.linspace(lo, hi, 200))
    return max(best, fine)


# ------------------------------------------------------------ the campaign's summary


def presets_of(campaign: Any) -> dict[str, Any]:
    """Each preset of a campaign, parsed from the TOML its first run carries."""
    import tomllib

    from controller.preset import parse_preset

    out: dict[str, Any] = {}
    for spec in campaign.runs:
        if spec.preset not in out:
            out[spec.preset] = parse_preset(tomllib.loads(spec.preset_toml),
                                            source=f"{spec.preset}.toml")
    return out


def mu_summary(rows: Sequence[dict], presets: dict[str, Any],
               promise_of=promise, linear_of=linear_norm) -> dict[str, dict]:
    """Per preset: K1's μ promise and the worst measured weighted gains of the campaign.

    Parameters
    ----------
    rows : sequence of dict
        The campaign's rows (with ``mu.*`` columns).
    presets : dict
        Preset name -> :class:`controller.preset.Preset`.
    promise_of, linear_of : callable
        :func:`promise` and :func:`linear_norm` (replaceable in tests).

    Returns
    -------
    dict
        preset -> ``{"promise": {...}, "measured": bool, "outside_set": n,
        "groups": {"healthy"|"faulted": {window: {...}}}}``; a window's entry
        has ``runs``, ``worst_gain``, ``worst_gain_e``, ``over_bound`` (runs
        whose gain exceeds the bound), ``worst_linear`` (the largest H∞ norm
        the linear model gives for the group's plants), ``worst`` (the key,
        gain, J, fv of the worst run).
    """
    out: dict[str, dict] = {}
    for name, preset in presets.items():
        mine = [r for r in rows if r.get("preset") == name and r.get("status") != "error"
                and r.get("mu.delta_k") is not None]
        entry: dict[str, Any] = {"measured": bool(mine), "groups": {}}
        out[name] = entry
        if not mine:
            continue
        p = promise_of(preset)
        entry["promise"] = {"rp": p.rp, "np": p.np_, "rs": p.rs, "omega_rp": p.omega_rp,
                            "bound": p.bound, "radius": p.radius, "weights": p.weights}
        inside = [r for r in mine if max(abs(r["mu.delta_k"]), abs(r["mu.delta_a"])) <= p.radius]
        entry["outside_set"] = len(mine) - len(inside)
        lin: dict[tuple[float, float], float] = {}
        for group in ("healthy", "faulted"):
            runs = [r for r in inside if (r.get("fault.kind", "none") == "none") == (group == "healthy")]
            g: dict[str, Any] = {}
            for w in MU_WINDOWS:
                have = [r for r in runs if r.get(f"mu.{w}.gain") is not None]
                if not have:
                    continue
                for r in have:
                    k = (r["mu.J"], r["mu.fv"])
                    if k not in lin:
                        lin[k] = linear_of(preset, *k)
                top = max(have, key=lambda r: r[f"mu.{w}.gain"])
                g[w] = {"runs": len(have),
                        "worst_gain": top[f"mu.{w}.gain"],
                        "worst_gain_e": max(r[f"mu.{w}.gain_e"] for r in have),
                        "over_bound": sum(1 for r in have if r[f"mu.{w}.gain"] > p.bound),
                        "worst_linear": max(lin[(r["mu.J"], r["mu.fv"])] for r in have),
                        "worst": {"key": top["key"], "preset": name, "gain": top[f"mu.{w}.gain"],
                                  "J": top["mu.J"], "fv": top["mu.fv"],
                                  "fault": top.get("fault.kind"), "size": top.get("fault.size"),
                                  "t0": top[f"mu.{w}.t0"], "t1": top[f"mu.{w}.t1"],
                                  "limited_s": top.get(f"mu.{w}.limited_s"),
                                  "e0": top.get(f"mu.{w}.e0")}}
            entry["groups"][group] = g
    return out


def markdown(summary: dict[str, dict], reproduce=None) -> list[str]:
    """The μ section of campaign.md (lines); *reproduce* maps a worst-run dict to its command."""
    lines = ["## μ against the campaign (K1)", "",
             "RP μ < β promises, for every plant of the design's J/fv set (and delay "
             "uncertainty) up to size 1/β, an H∞ norm below β from the normalised exogenous "
             "inputs [r, T_L/Wd] to [We (r - ω), Wu u]. A run's gain on a window of its K1 "
             "loop, ||z|| / ||w||, is a lower bound of its loop's norm if the loop is linear, "
             "so runs in the set must measure at most β where the linear model holds. "
             "`rest`: from t = 0 (start-up from standstill, torque limit) to the fault, the "
             "switch or the end; `load`: the increments after the load step. `linear`: the "
             "largest H∞ norm the linear model gives for the group's plants (Δp = 0). "
             "emulator/campaign_mu.py says how the weights are discretised and why the "
             "weighted-error gain `z_e` is given apart.", "",
             "`limited`: how long the worst run's window had the torque reference at its "
             "limit or the power stage's current or voltage limit active (outside the "
             "linear model). A gain above `linear` and below the bound is inside the "
             "design's model: the loop's delay and sampling are part of the Δp the bound "
             "covers and `linear` leaves out. On `load`, a loop not at its equilibrium when "
             "the load changes (a speed error then) carries the rest of its start-up "
             "transient into the increments, and the window is then no lower bound.", "",
             "| preset | weights | RP μ (bound) | runs | window | worst gain | z_e only | "
             "linear | over bound | limited (s) | worst run |",
             "|---|---|---:|---|---|---:|---:|---:|---:|---:|---|"]
    for name, e in summary.items():
        if not e.get("measured"):
            lines.append(f"| {name} | | | – | | | | | | | not measured: these rows have no mu "
                         "columns (written before they existed, or no trace) |")
            continue
        p = e["promise"]
        for group, g in e["groups"].items():
            for w, d in g.items():
                cmd = reproduce(d["worst"]) if reproduce else d["worst"]["key"]
                lines.append(f"| {name} | {p['weights']} | {p['rp']:.3f} | {d['runs']} {group} | "
                             f"{w} | {d['worst_gain']:.3f} | {d['worst_gain_e']:.3f} | "
                             f"{d['worst_linear']:.3f} | {d['over_bound']} | "
                             f"{_num(d['worst'].get('limited_s'))} | `{cmd}` |")
        if e.get("outside_set"):
            lines.append(f"| {name} | | | {e['outside_set']} outside the set | | | | | | | |")
    lines.append("")
    for name, e in summary.items():
        if not e.get("measured"):
            continue
        bound = e["promise"]["bound"]
        said = []
        for group, g in e["groups"].items():
            for w, d in g.items():
                ratio = d["worst_gain"] / bound
                lim = d["worst"].get("limited_s")
                why = ("" if lim is None else ", at no limit" if lim == 0 else
                       f", {lim:.3g} s at a torque, current or voltage limit")
                e0 = d["worst"].get("e0")
                if w == "load" and e0 is not None:
                    # the increments are the zero-state response only from an equilibrium
                    why += f", speed error {e0:.2g} rad/s when the load changed"
                if d["over_bound"]:
                    said.append(f"{d['over_bound']} of {d['runs']} {group} runs above the bound "
                                f"on `{w}` (the worst {ratio:.1%} of it{why})")
                else:
                    said.append(f"{group} `{w}` at most {ratio:.1%} of the bound (the worst run{why})"
                                if why else f"{group} `{w}` at most {ratio:.1%} of the bound")
        lines.append(f"- **{name}** (RP μ {bound:.3f}): " + "; ".join(said) + ".")
    return lines + [""]


def _num(x: Any) -> str:
    return "–" if x is None else f"{x:.3g}"


def plot(path: Any, rows: Sequence[dict], summary: dict[str, dict]) -> bool:
    """PNG: each run's measured gain (both windows) against its J, the RP bound marked."""
    names = [n for n, e in summary.items() if e.get("measured")]
    if not names:
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(1, len(names), figsize=(4.2 * len(names), 3.4), squeeze=False,
                            constrained_layout=True)
    for ax, name in zip(axs[0], names):
        mine = [r for r in rows if r.get("preset") == name and r.get("mu.J") is not None]
        for w, marker in (("rest", "o"), ("load", "s")):
            for healthy, fill in ((True, "full"), (False, "none")):
                pts = [(r["mu.J"], r[f"mu.{w}.gain"]) for r in mine
                       if r.get(f"mu.{w}.gain") is not None
                       and (r.get("fault.kind", "none") == "none") == healthy]
                if pts:
                    x, y = zip(*pts)
                    ax.plot(x, y, marker, fillstyle=fill, ls="",
                            label=f"{w}, {'healthy' if healthy else 'faulted'}")
        ax.axhline(summary[name]["promise"]["bound"], color="k", lw=1, label="RP μ bound")
        ax.set_yscale("log")
        ax.set_xlabel("J (kg·m²)")
        ax.set_ylabel("measured ||z|| / ||w||")
        ax.set_title(f"{name} (K1)", fontsize=9)
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=6)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return True
