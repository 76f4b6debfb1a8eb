"""``drive-ecu analyze``: margins and mu analysis of a preset's speed controllers.

For each controller (K1 with the generalized plant of Fig. 3, K2 with that of
Fig. 5) it reports the gain, phase and disk margins of L = K G and the
mu upper and lower bounds (robust stability, nominal performance, robust
performance) on a frequency grid with their peaks, the gap and the
worst-case perturbation at the RP peak, and writes PNG plots: S, T, KS
against the inverse weights (paper Fig. 6-7) and the mu bounds.

Usage::

    drive-ecu analyze --preset designed --weights design [--json] [--plots DIR]
    drive-ecu analyze --paper          # eq. 22 and eq. 23 directly
    drive-ecu analyze --preset designed --worst-case --scenario-out worst-k1.toml

``--worst-case`` adds, per controller, what MATLAB's ``robstab`` and
``wcgain`` report (:mod:`controller.design.worst_case`): the robust
stability margin 1/μ_RS with the smallest destabilising perturbation, and
the worst-case gain of the weighted performance channel over the set with
the perturbation that attains it, both in physical values (J, fv, the
torque gain 1/J, the actuator's unmodelled dynamics as a transfer
function). ``--scenario-out`` writes a bench scenario whose plant is that
worst case.

With a preset, K1 is analysed with the plant of Fig. 3 and K2 with that of
Fig. 5 (sensor-fault input); ``--paper`` analyses both equations with the
plant of Fig. 3.  The mu sweeps cover the log grid and ω = 0.  In the JSON
output an infinite margin is ``null``.
"""

from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

__all__ = ["ControllerAnalysis", "analyze_controller", "add_arguments", "main", "default_grid"]


def default_grid(n: int = 200):
    """Analysis grid: 1e-3 .. 1e5 rad/s, log-spaced, ``n`` points (the design grid's range)."""
    return np.geomspace(1e-3, 1e5, n)


@dataclass(frozen=True)
class ControllerAnalysis:
    """Margins and mu results of one controller.

    Attributes
    ----------
    name : str
    margins : LoopMargins
    rs, np_, rp : MuSweep
        Robust stability, nominal performance, robust performance sweeps.
    closed_loop_stable : bool
        Nominal closed loop of the generalized plant stable.
    """

    name: str
    margins: object
    rs: object
    np_: object
    rp: object
    closed_loop_stable: bool
    worst_case: dict
    stability_margin: object = None
    worst_gain: object = None

    def as_dict(self) -> dict:
        out = {
            "name": self.name,
            "closed_loop_stable": self.closed_loop_stable,
            "margins": self.margins.as_dict(),
            "mu": {"RS": self.rs.as_dict(), "NP": self.np_.as_dict(), "RP": self.rp.as_dict()},
            "worst_case_at_rp_peak": self.worst_case,
        }
        if self.stability_margin is not None:
            out["robust_stability_margin"] = self.stability_margin.as_dict()
        if self.worst_gain is not None:
            out["worst_case_gain"] = self.worst_gain.as_dict()
        return out


def analyze_controller(K, name: str = "K", unc=None, weights=None, with_fault: bool = False,
                       omega=None, lower: bool = True, progress=None,
                       worst_case: bool = False, tighten_upper: bool = True,
                       counts: Callable[[str, int, int], None] | None = None) -> ControllerAnalysis:
    """Margins and mu bounds of one speed controller.

    Parameters
    ----------
    K : control.LTI
        Speed controller, speed error (rad/s) to torque (N·m).
    name : str
    unc : SpeedPlantUncertainty, optional
    weights : PerformanceWeights, optional
    with_fault : bool
        Use the K2 plant (additive sensor fault input).
    omega : array_like, optional
        Grid (default :func:`default_grid`).
    lower : bool
        Compute lower bounds too.
    progress : callable, optional
        Called with one line of text before each μ sweep and after it (with
        its wall time), so that a long analysis is not silent.
    counts : callable, optional
        ``counts(label, done, total)`` as each loop goes: the grid
        frequencies of each μ sweep whose bounds are final (label
        ``"K1 μ RS"``, total ``len(omega)``), then with ``worst_case`` the
        frequencies of the worst-case gain's upper bound (``"K1 worst-case
        gain"``). The command draws it (:class:`dbc.progress.Stages`).
    tighten_upper : bool
        Where AB13MD's upper bound leaves a gap above 2 % to the lower bound,
        solve the optimal D-G bound (:mod:`controller.design.mu_dg`; AB13MD
        stops short of it on the RS sweeps). Needs ``lower``.
    worst_case : bool
        Also the robust stability margin and the worst-case gain
        (:mod:`controller.design.worst_case`; needs ``lower``).

    Returns
    -------
    ControllerAnalysis
    """
    from .margins import loop_margins
    from .models import PerformanceWeights, SpeedPlantUncertainty, generalized_plant, nominal_plant
    from .mu import frequency_response, mu_sweep, response_function

    unc = SpeedPlantUncertainty() if unc is None else unc
    weights = PerformanceWeights() if weights is None else weights
    omega = default_grid() if omega is None else np.asarray(omega, dtype=float)
    gp = generalized_plant(unc, weights, with_fault=with_fault)
    N = gp.closed_loop(K)
    stable = bool(np.all(np.real(N.poles()) < 0))
    H = frequency_response(N, omega)
    H0 = frequency_response(N, [0.0])
    sweeps = {}
    say = progress if progress is not None else (lambda line: None)
    for kind in ("RS", "NP", "RP"):
        i, o = gp.channels(kind)
        t0 = time.perf_counter()
        say(f"{name}: μ {kind}, {len(omega)} frequencies{' with lower bounds' if lower else ''} ...")
        label = f"{name} μ {kind}"
        sw = mu_sweep(H[:, o][:, :, i], gp.structure(kind), omega, lower=lower,
                      response=response_function(N, rows=o, cols=i),
                      tighten_upper=lower and tighten_upper,
                      progress=None if counts is None else
                      (lambda done, total, label=label: counts(label, done, total)))
        # ω = 0 as well: there the real-parameter entries are exactly real and
        # the lower bound finds the k -> 0 vertex that the log grid only approaches
        sw0 = mu_sweep(H0[:, o][:, :, i], gp.structure(kind), [0.0], lower=lower)
        if sw0.peak_upper > sw.peak_upper:
            sw = replace(sw, peak_upper=sw0.peak_upper, omega_peak=0.0)
        if lower and sw0.peak_lower > sw.peak_lower:
            sw = replace(sw, peak_lower=sw0.peak_lower, omega_peak_lower=0.0)
        sweeps[kind] = sw
        say(f"{name}: μ {kind} done in {time.perf_counter() - t0:.1f} s (peak {sw.peak_upper:.4f} "
            f"at {sw.omega_peak:.3g} rad/s" + (f"; D-G bound at {sw.n_upper_tightened} frequencies"
                                               if sw.n_upper_tightened else "") + ")")
    rp = sweeps["RP"]
    dp = np.diag(rp.delta_peak[:3, :3]) if rp.delta_peak.size else np.zeros(3)
    kp = int(np.argmax(rp.upper))
    local = float(rp.lower[kp]) if lower else 0.0
    omega_wc = float(rp.omega[kp])
    scale = local if local > 0 else float("nan")
    worst = {
        "omega": omega_wc,
        # normalised: the perturbation times the lower bound (unit size in the structure)
        "delta_k": float(np.real(dp[0]) * scale) if np.isfinite(scale) else None,
        "delta_a": float(np.real(dp[1]) * scale) if np.isfinite(scale) else None,
        "Delta_p": [float(np.real(dp[2]) * scale), float(np.imag(dp[2]) * scale)] if np.isfinite(scale) else None,
        "lower_bound_there": local,
        "size": (1.0 / local) if local > 0 else None,
    }
    margin = gain = None
    if worst_case:
        from .worst_case import stability_margin, worst_case_gain

        t0 = time.perf_counter()
        say(f"{name}: worst case (robust stability margin, worst-case gain) ...")
        margin = stability_margin(K, unc, weights, with_fault=with_fault, sweep=sweeps["RS"])
        gain = worst_case_gain(K, unc, weights, with_fault=with_fault, omega=omega,
                               progress=None if counts is None else
                               (lambda done, total: counts(f"{name} worst-case gain", done, total)))
        say(f"{name}: worst case done in {time.perf_counter() - t0:.1f} s")
    return ControllerAnalysis(name=name, margins=loop_margins(K, nominal_plant(unc)),
                              rs=sweeps["RS"], np_=sweeps["NP"], rp=rp,
                              closed_loop_stable=stable, worst_case=worst,
                              stability_margin=margin, worst_gain=gain)


def plot_analysis(K, analysis: ControllerAnalysis, path, unc=None, weights=None) -> None:
    """PNG: |S|, |T|, |KS| with 1/|We|, 1/|Wp|, 1/|Wu| and the mu bounds."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .models import PerformanceWeights, SpeedPlantUncertainty, nominal_plant

    unc = SpeedPlantUncertainty() if unc is None else unc
    weights = PerformanceWeights() if weights is None else weights
    w = analysis.rp.omega
    s = 1j * w
    G = np.asarray(nominal_plant(unc)(s)).reshape(-1)
    Kj = np.asarray(K(s)).reshape(-1)
    L = Kj * G
    S = 1 / (1 + L)
    T = L * S
    KS = Kj * S
    We = np.asarray(weights.tf("We")(s)).reshape(-1)
    Wu = np.asarray(weights.tf("Wu")(s)).reshape(-1)
    Wp = np.asarray(unc.Wp()(s)).reshape(-1)
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
    db = lambda x: 20 * np.log10(np.abs(x))  # noqa: E731
    ax[0].semilogx(w, db(S), label="|S|")
    ax[0].semilogx(w, db(1 / We), "--", label="1/|We|")
    ax[0].semilogx(w, db(T), label="|T|")
    ax[0].semilogx(w, db(1 / Wp), "--", label="1/|Wp|")
    ax[0].semilogx(w, db(KS), label="|KS|")
    ax[0].semilogx(w, db(1 / Wu), "--", label="1/|Wu|")
    ax[0].set_xlabel("rad/s")
    ax[0].set_ylabel("dB")
    ax[0].set_title(f"{analysis.name}: sensitivities and inverse weights")
    ax[0].grid(True, which="both", alpha=0.3)
    ax[0].legend(fontsize=8)
    for sw, lab in ((analysis.rs, "RS"), (analysis.np_, "NP"), (analysis.rp, "RP")):
        line, = ax[1].semilogx(w, sw.upper, label=f"{lab} upper")
        ax[1].semilogx(w, sw.lower, ":", color=line.get_color(), label=f"{lab} lower")
    ax[1].axhline(1.0, color="k", lw=0.8)
    ax[1].set_xlabel("rad/s")
    ax[1].set_title("mu bounds")
    ax[1].grid(True, which="both", alpha=0.3)
    ax[1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _lti_from_spec(spec):
    import control

    sys = spec.sys
    if sys.nstates == 0:
        return control.ss([], [], [], np.asarray(sys.D, dtype=float))
    return control.ss(np.asarray(sys.A, float), np.asarray(sys.B, float),
                      np.asarray(sys.C, float), np.asarray(sys.D, float))


def add_arguments(parser) -> None:
    """Register the options of ``drive-ecu analyze``."""
    parser.add_argument("--preset", default=None, help="preset name or TOML file")
    parser.add_argument("--paper", action="store_true",
                        help="analyse the paper's eq. 22 and eq. 23 directly (no preset)")
    parser.add_argument("--json", action="store_true", help="print JSON instead of text")
    parser.add_argument("--plots", default=None, metavar="DIR", help="write PNG plots into DIR")
    parser.add_argument("--points", type=int, default=200, help="frequency grid points (default 200)")
    parser.add_argument("--no-lower", action="store_true", help="skip the (slower) lower bounds")
    parser.add_argument("--no-tighten", action="store_true",
                        help="AB13MD's upper bound only (default: the optimal D-G bound where AB13MD "
                             "leaves a gap above 2 %% to the lower bound)")
    parser.add_argument("--weights", choices=("paper", "design"), default=None,
                        help="performance weights: the paper's eq. 21 or those of drive-ecu design "
                             "(controller/design/synthesis.py); default: the preset's [design] weights "
                             "(paper for --paper)")
    parser.add_argument("--worst-case", action="store_true",
                        help="robust stability margin and worst-case gain with their perturbations "
                             "in physical values (as robstab/wcgain)")
    parser.add_argument("--scenario-out", default=None, metavar="FILE.toml",
                        help="write a bench scenario whose plant is the worst case of "
                             "--scenario-controller (implies --worst-case; needs --preset)")
    parser.add_argument("--quiet", action="store_true",
                        help="no progress on stderr (bars on a terminal, lines otherwise)")
    parser.add_argument("--scenario-controller", choices=("K1", "K2"), default="K1",
                        help="whose worst case --scenario-out writes (default K1)")


#: what a non-finite value of a margin means (a null's reason in the JSON output)
_NON_FINITE_MEANING = {
    "gain_margin_db": "no phase crossover: the gain can grow without bound",
    "phase_margin_deg": "no gain crossover",
    "disk_gain_db": "disk margin covers every gain",
    "peak_lower": "no lower bound (not computed with --no-lower, or none found)",
    "gap": "no lower bound to compare the upper bound with",
}


def _strict_json_values(value, path: str, not_finite: dict[str, str]):
    """*value* with each NaN or infinity replaced by None, its path and reason put in *not_finite*."""
    if isinstance(value, float) or isinstance(value, np.floating):
        if math.isfinite(value):
            return float(value)
        key = path.rsplit(".", 1)[-1]
        not_finite[path] = f"{float(value)}" + (f": {_NON_FINITE_MEANING[key]}"
                                                if key in _NON_FINITE_MEANING else "")
        return None
    if isinstance(value, dict):
        return {k: _strict_json_values(v, f"{path}.{k}" if path else str(k), not_finite)
                for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_strict_json_values(v, f"{path}[{i}]", not_finite) for i, v in enumerate(value)]
    if isinstance(value, np.ndarray):
        return _strict_json_values(value.tolist(), path, not_finite)
    return value


def _say(stages, line: str) -> None:
    """One text line on stderr, after the current bar is closed (no bar drawn over it)."""
    stages.close()
    print(line, file=sys.stderr, flush=True)


def _fmt(x, spec=".3g"):
    return "inf" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, spec)


def main(args) -> int:
    """Run ``drive-ecu analyze``; returns the exit code."""
    from .models import PAPER_K1_EQ22, PAPER_K2_EQ23, SpeedPlantUncertainty, tf_from_coeffs

    if args.preset is None and not args.paper:
        args.paper = True
    scenario_out = None
    if args.scenario_out is not None:
        if args.paper:
            print("drive-ecu analyze: --scenario-out needs --preset (the scenario runs a preset's "
                  "controller on the bench)", file=sys.stderr)
            return 2
        scenario_out = _writable_toml(args.scenario_out)
        if isinstance(scenario_out, str):
            print(f"drive-ecu analyze: --scenario-out {scenario_out}", file=sys.stderr)
            return 2
        args.worst_case = True
    if args.worst_case and args.no_lower:
        print("drive-ecu analyze: --worst-case needs the lower bounds (drop --no-lower)", file=sys.stderr)
        return 2
    items = []
    unc = SpeedPlantUncertainty()
    if args.paper:
        items = [("eq22", tf_from_coeffs(*PAPER_K1_EQ22)), ("eq23", tf_from_coeffs(*PAPER_K2_EQ23))]
        roles = [False, False]
    else:
        from controller.preset import PresetError, load_preset

        try:
            preset = load_preset(args.preset)
        except PresetError as exc:
            print(f"drive-ecu analyze: {exc}", file=sys.stderr)
            return 2
        unc = SpeedPlantUncertainty(J=preset.motor.J, fv=preset.motor.fv)
        items = [("K1", _lti_from_spec(preset.K1)), ("K2", _lti_from_spec(preset.K2))]
        roles = [False, True]
    if args.weights is None:
        args.weights = "paper" if args.paper else preset.design_weights
    omega = default_grid(args.points)
    if args.weights == "design":
        from .synthesis import K1_SPEC, K2_SPEC

        wts = [K1_SPEC.weights, K2_SPEC.weights]
    else:
        from .models import PerformanceWeights

        wts = [PerformanceWeights(), PerformanceWeights()]
    from dbc.progress import Stages

    results = []
    # a bar per sweep on a terminal; elsewhere a plain line every few seconds;
    # none for a sweep done within a second (its text line says enough)
    quiet = getattr(args, "quiet", False)
    stages = Stages("drive-ecu analyze", "frequencies", enabled=not quiet, delay=1.0)
    for (name, K), with_fault, W in zip(items, roles, wts):
        with stages:
            res = analyze_controller(
                K, name=name, unc=unc, weights=W, with_fault=with_fault, omega=omega,
                lower=not args.no_lower, worst_case=args.worst_case,
                tighten_upper=not args.no_tighten, counts=stages,
                progress=None if quiet else
                (lambda line: _say(stages, f"drive-ecu analyze: {line}")))
        results.append(res)
        if args.plots:
            from pathlib import Path

            out = Path(args.plots)
            out.mkdir(parents=True, exist_ok=True)
            plot_analysis(K, res, out / f"analyze-{name}.png", unc=unc, weights=W)
    if scenario_out is not None:
        _write_scenario(scenario_out, args, results, items, unc, wts, preset)
    if args.json:
        doc = {"uncertainty": unc.__dict__, "weights": args.weights,
               "controllers": [r.as_dict() for r in results]}
        not_finite: dict[str, str] = {}
        doc = _strict_json_values(doc, "", not_finite)
        if not_finite:
            # strict JSON has no NaN or infinity: null there, and what it was and why here
            doc["null_values"] = not_finite
        print(json.dumps(doc, indent=2, allow_nan=False))
        return 0
    print(f"uncertainty: J={unc.J} fv={unc.fv} e_k={unc.e_k} e_a={unc.e_a} tau_m={unc.tau_m}; "
          f"weights: {args.weights}")
    for r in results:
        m = r.margins
        print(f"{r.name}: GM {_fmt(m.gain_margin_db)} dB  PM {m.phase_margin_deg:.1f} deg  "
              f"wc {m.omega_gain_crossover:.3g} rad/s  disk alpha {m.disk_alpha:.3f} "
              f"(+-{_fmt(m.disk_gain_db)} dB, +-{m.disk_phase_deg:.1f} deg)  "
              f"stable={r.closed_loop_stable}")
        for lab, sw in (("RS", r.rs), ("NP", r.np_), ("RP", r.rp)):
            print(f"   mu {lab}: upper {sw.peak_upper:.4f} at {sw.omega_peak:.3g} rad/s, "
                  f"lower {sw.peak_lower:.4f} at {sw.omega_peak_lower:.3g} rad/s, gap {sw.gap:.1%}")
        print(f"   worst case at RP peak: {r.worst_case}")
        if r.stability_margin is not None:
            sm, wg = r.stability_margin, r.worst_gain
            print(f"   robust stability margin: {sm.lower:.4g} .. {sm.upper:.4g} (1/mu RS) at "
                  f"{sm.omega:.4g} rad/s" + (f"; destabilised by {_physical(sm.destabilizing)}"
                                             if sm.destabilizing is not None else ""))
            print(f"   worst-case gain: {wg.lower:.4g} .. {wg.upper:.4g} at {wg.omega:.4g} rad/s "
                  f"(nominal {wg.nominal:.4g}); attained by {_physical(wg.perturbation)}")
    if scenario_out is not None:
        print(f"wrote {scenario_out}")
    return 0


def _physical(p) -> str:
    num, den = p.actuator_tf
    return (f"J = {p.J:.4g} kg·m², fv = {p.fv:.4g} N·m·s/rad (δk {p.delta_k:+.3f}, δa {p.delta_a:+.3f}), "
            f"actuator 1 + Wp Δp = ({' '.join(f'{c:+.4g}' for c in num)})/"
            f"({' '.join(f'{c:+.4g}' for c in den)}) (|Δp| {abs(p.delta_p):.3f})")


def _writable_toml(text: str):
    """The Path to write --scenario-out to, or the reason (one line) it cannot be written."""
    from pathlib import Path

    path = Path(text)
    if path.suffix != ".toml":
        return f"{text}: a scenario file ends in .toml"
    if path.is_dir():
        return f"{text}: is a folder"
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        return f"{text}: no folder {parent}"
    import os

    if not os.access(parent, os.W_OK):
        return f"{text}: folder {parent} is not writable"
    return path


def _write_scenario(path, args, results, items, unc, wts, preset) -> None:
    """--scenario-out: the worst case of args.scenario_controller as a bench scenario."""
    from .worst_case import TEST2_POINT, load_dip_prediction, physical_perturbation, scenario_toml

    names = [n for n, _ in items]
    k = names.index(args.scenario_controller)
    res, K = results[k], items[k][1]
    wg, sm = res.worst_gain, res.stability_margin
    pert = wg.perturbation
    dip = load_dip_prediction(K, pert, TEST2_POINT["load_torque"])
    nominal = physical_perturbation(unc, 0.0, 0.0, 0.0, 0.0)
    dip0 = load_dip_prediction(K, nominal, TEST2_POINT["load_torque"])
    rpm = 60.0 / (2.0 * math.pi)
    summary = {
        "weights": args.weights,
        "worst-case gain (lower .. upper)": f"{wg.lower:.6g} .. {wg.upper:.6g} at {wg.omega:.6g} rad/s; "
                                            f"nominal {wg.nominal:.6g}",
        "robust stability margin (1/mu RS)": f"{sm.lower:.6g} .. {sm.upper:.6g}",
        "linear prediction of the rated-load dip": f"{dip * rpm:.4g} rpm here, {dip0 * rpm:.4g} rpm "
                                                   "at the nominal plant (continuous K, no limits)",
    }
    text = scenario_toml(pert, args.scenario_controller, args.preset, summary,
                         control_period=1e-3)
    path.write_text(text, encoding="utf-8")
