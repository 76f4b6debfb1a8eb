"""``drive-ecu design``: mu-synthesis of K1, K2 and the FDI filter, written as a preset.

Recipe (the numbers behind each choice are in docs/reproduction.md):

1. D-K iteration (:func:`controller.design.dk.dk_iteration`) on the
   generalized plant of Fig. 3 (K1) and Fig. 5 (K2), δk, δa treated as
   complex in the K step, the result re-analysed with δk, δa real.
2. Glover's Hankel-norm approximation to 3rd order
   (:func:`controller.design.reduction.hankel_norm_approximation`), the
   near-integrator pole kept exactly; balanced truncation for comparison.
3. The FDI residual generator by D-K iteration with δk, δa as real
   uncertainty (:func:`controller.design.fdi.design_residual`), decoupled
   from the load torque, reduced to 3rd order.

Weight changes against eq. 21 (documented, each for a stated reason):

* ``We`` pole 0.01875 -> ωb·1e-4: a near-integrator, so that the
  steady-state error under rated load is well below 1 rpm.
* K1: ``We = (s/3 + 45)/(s + 0.0045)`` (ωb = 45 rad/s instead of 3.95) and
  ``Wu`` times 0.4: the rated-load dip target (<= 300 rpm) needs a crossover
  near 90 rad/s, which the paper's Wu (|KS| < 1 at 234 rad/s) and ωb forbid
  at mu < 1 (tried: ωb 40 with the paper's Wu, RP mu 1.05; ωb 50 with Wu x
  0.5, RP mu 1.00; ωb 25 with the paper's Wu, RP mu 0.89 but a 430 rpm dip).
* K2: ``We = (0.3326 s + 3.952)/(s + 3.952e-4)``, the paper's Wu: a
  low-bandwidth loop (crossover about 36 rad/s) that passes less sensor
  noise.

Usage::

    drive-ecu design --out controller/presets/designed.toml     # everything
    drive-ecu design --speed --out FILE.toml                    # K1, K2 only
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

__all__ = ["SpeedDesign", "SpeedDesignSpec", "K1_SPEC", "K2_SPEC", "design_speed_controller",
           "preset_toml", "add_arguments", "main"]


@dataclass(frozen=True)
class SpeedDesignSpec:
    """Weights and options of one speed-controller design.

    Attributes
    ----------
    name : str
    weights : PerformanceWeights
    with_fault : bool
        K2 plant (additive sensor fault).
    order : int
        Reduced order.
    keep_slow : float
        Poles slower than this (rad/s) kept exactly in the reduction.
    max_iter, dgk_iter : int
        Iterations of D-K and of the DG-K that follows it.
    """

    name: str
    weights: object
    with_fault: bool = False
    order: int = 3
    keep_slow: float = 0.1
    max_iter: int = 4
    dgk_iter: int = 2


def _specs():
    from .models import PerformanceWeights

    k1 = SpeedDesignSpec("K1", PerformanceWeights(We=((1 / 3.0, 45.0), (1.0, 45.0e-4)),
                                                  Wu=((3.2e5, 3.6128e6), (1.0, 1.875e8))))
    k2 = SpeedDesignSpec("K2", PerformanceWeights(We=((0.3326, 3.952), (1.0, 3.952e-4))), with_fault=True)
    return k1, k2


K1_SPEC, K2_SPEC = _specs()


@dataclass(frozen=True)
class SpeedDesign:
    """A designed speed controller.

    Attributes
    ----------
    spec : SpeedDesignSpec
    dk : DKResult
        D-K log and its full-order controller.
    dgk : DGKResult
        DG-K log from the D-K controller; ``dgk.K`` is the full-order
        controller reduced (the D-K one unless DG-K lowered the mixed peak).
    hankel, balred : ReductionResult
        3rd-order controllers by Hankel-norm approximation and balanced truncation.
    K : control.StateSpace
        The shipped (Hankel-reduced) controller.
    mu_full, mu_reduced, mu_balred : dict
        RS/NP/RP upper-bound peaks (δk, δa real) of the full and reduced controllers.
    seconds : float
        Wall time of the design.
    """

    spec: SpeedDesignSpec
    dk: object
    dgk: object
    hankel: object
    balred: object
    K: object
    mu_full: dict
    mu_reduced: dict
    mu_balred: dict
    seconds: float


def _mu_peaks(K, spec, unc, omega):
    from .analyze import analyze_controller

    a = analyze_controller(K, spec.name, unc=unc, weights=spec.weights, with_fault=spec.with_fault,
                           omega=omega, lower=False)
    return {"RS": a.rs.peak_upper, "NP": a.np_.peak_upper, "RP": a.rp.peak_upper,
            "stable": a.closed_loop_stable}


def design_speed_controller(spec: SpeedDesignSpec, unc=None, progress=None,
                            counts: Callable[[str, int, int], None] | None = None) -> SpeedDesign:
    """D-K iteration, Hankel-norm reduction and re-analysis of one controller.

    Parameters
    ----------
    spec : SpeedDesignSpec
    unc : SpeedPlantUncertainty, optional
    progress : callable, optional
        Receives text lines.
    counts : callable, optional
        ``counts(label, done, total)`` per step: the D-K iterations (total
        ``spec.max_iter``; it may stop early, then the total becomes the
        iterations done), the DG-K steps (its start and ``spec.dgk_iter``
        iterations), then the reduction's three μ re-analyses.

    Returns
    -------
    SpeedDesign
    """
    from .dgk import DGKStep, dgk_iteration
    from .dk import dk_iteration
    from .models import SpeedPlantUncertainty, generalized_plant
    from .reduction import balanced_truncation, hankel_norm_approximation

    t0 = time.perf_counter()
    unc = SpeedPlantUncertainty() if unc is None else unc
    gp = generalized_plant(unc, spec.weights, with_fault=spec.with_fault)
    say = progress or (lambda _line: None)
    count = counts or (lambda _label, _done, _total: None)
    dk_label, dgk_label = f"{spec.name} D-K", f"{spec.name} DG-K"
    count(dk_label, 0, spec.max_iter)

    def dk_line(s):
        say(f"{spec.name} D-K {s.iteration}: gamma {s.gamma:.4f}  "
            f"mu(complex) {s.mu_peak:.4f}  mu(mixed) {s.mu_peak_mixed:.4f}  "
            f"order {s.controller_order}")
        count(dk_label, s.iteration, spec.max_iter)

    dk = dk_iteration(gp, omega=np.geomspace(1e-3, 1e5, 60), max_iter=spec.max_iter,
                      progress=dk_line)
    count(dk_label, len(dk.log), len(dk.log))  # stopped early: that many were all
    n_dgk = spec.dgk_iter + 1  # its start (the D-K controller judged) and the iterations
    count(dgk_label, 0, n_dgk)

    def dgk_line(s):
        if not isinstance(s, DGKStep):  # a message (a failed K step)
            say(f"{spec.name} {s}")
            return
        head = "start" if s.iteration == 0 else f"gamma {s.gamma:.4f}"
        say(f"{spec.name} DG-K {s.iteration}: {head}  mu(mixed) {s.mu_peak_mixed:.4f}  "
            f"mu(complex) {s.mu_peak_complex:.4f}  order {s.controller_order}")
        count(dgk_label, s.iteration + 1, n_dgk)

    # DG-K from the D-K result, δk and δa real; kept only if its mixed peak is lower
    dg = dgk_iteration(gp, dk.K, omega=np.geomspace(1e-3, 1e5, 60), max_iter=spec.dgk_iter,
                       progress=dgk_line)
    count(dgk_label, len(dg.log), len(dg.log))
    K_full = dg.K
    hk = hankel_norm_approximation(K_full, spec.order, keep_slow=spec.keep_slow)
    try:
        br = balanced_truncation(K_full, spec.order)
    except Exception as exc:  # balred refuses some systems; the comparison is optional
        say(f"{spec.name} balred failed: {exc}")
        br = None
    omega = np.geomspace(1e-3, 1e5, 120)
    re_label = f"{spec.name} μ re-analysis"
    n_re = 3 if br is not None else 2
    count(re_label, 0, n_re)
    mu_full = _mu_peaks(K_full, spec, unc, omega)
    count(re_label, 1, n_re)
    mu_red = _mu_peaks(hk.sys, spec, unc, omega)
    count(re_label, 2, n_re)
    mu_br = _mu_peaks(br.sys, spec, unc, omega) if br is not None else {}
    count(re_label, n_re, n_re)
    say(f"{spec.name} reduced to {spec.order}: Hankel L-inf error {hk.linf_error:.3g}, "
        f"RP mu {mu_full['RP']:.4f} -> {mu_red['RP']:.4f}")
    return SpeedDesign(spec=spec, dk=dk, dgk=dg, hankel=hk, balred=br, K=hk.sys, mu_full=mu_full,
                       mu_reduced=mu_red, mu_balred=mu_br, seconds=time.perf_counter() - t0)


def _coeffs(K):
    import control

    tf = control.tf(K)
    num = np.asarray(tf.num[0][0], float)
    den = np.asarray(tf.den[0][0], float)
    num, den = num / den[0], den / den[0]
    num = np.trim_zeros(num, "f") if np.any(num) else np.zeros(1)
    return num, den


def _toml_string(text: str) -> str:
    """*text* as a TOML basic string (JSON's escapes are TOML's)."""
    import json

    return json.dumps(text, ensure_ascii=False)


def _fmt_list(v):
    return "[" + ", ".join(repr(float(x)) for x in v) + "]"


def _fmt_matrix(M):
    M = np.atleast_2d(np.asarray(M, float))
    return "[" + ", ".join(_fmt_list(r) for r in M) + "]"


def preset_toml(k1, k2, residual=None, base_preset: str = "default", header: str = "") -> str:
    """A complete preset: the base preset's sections with designed K1, K2 (and FDI).

    Parameters
    ----------
    k1, k2 : SpeedDesign or None
        None: the base preset's controller is copied.
    residual : ResidualDesign, optional
        Designed FDI section; absent: the base preset's [fdi] is kept.
    base_preset : str
        Preset whose motor, flux, limits, FTC, safety and defaults are copied.
    header : str
        Comment lines put first.

    Returns
    -------
    str
    """
    import tomllib

    from controller.preset import resolve_preset_path

    base_path = resolve_preset_path(base_preset)
    base = tomllib.loads(base_path.read_text())
    lines = [header.rstrip(), 'name = "designed"',
             'description = "K1, K2 by D-K iteration + Hankel-norm reduction (drive-ecu design)'
             + ((', mu residual generator (δk, δa real)' if residual.method == "mu"
                 else ', H-infinity residual generator') if residual is not None else '') + '"', ""]

    def table(name, data):
        lines.append(f"[{name}]")
        for key, val in data.items():
            if isinstance(val, dict):
                continue
            if isinstance(val, bool):
                lines.append(f"{key} = {'true' if val else 'false'}")
            elif isinstance(val, str):
                lines.append(f'{key} = "{val}"')
            elif isinstance(val, (list, tuple)):
                lines.append(f"{key} = {_fmt_list(val)}")
            else:
                lines.append(f"{key} = {val!r}")
        lines.append("")

    table("motor", base["motor"])
    sc = {k: v for k, v in base["speed_controller"].items() if not isinstance(v, dict)}
    # Both designed controllers have near-integrators: without tracking, the
    # idle one never builds up the load torque and the switch steps the
    # torque by about 22 N·m in paper-test2 (controller/speed_control.py).
    sc["tracking_bandwidth"] = TRACKING_BANDWIDTH
    table("speed_controller", sc)
    for name, d in (("K1", k1), ("K2", k2)):
        if d is None:  # `design --fdi` alone: the base preset's controller, as it is
            lines.append(f"[speed_controller.{name}]")
            for key, val in base["speed_controller"][name].items():
                if isinstance(val, str):
                    lines.append(f"{key} = {_toml_string(val)}")
                elif isinstance(val, list) and val and isinstance(val[0], list):
                    lines.append(f"{key} = {_fmt_matrix(val)}")
                elif isinstance(val, list):
                    lines.append(f"{key} = {_fmt_list(val)}")
                else:
                    lines.append(f"{key} = {val!r}")
            lines.append("")
            continue
        num, den = _coeffs(d.K)
        lines.append(f"[speed_controller.{name}]")
        method = "DG-K" if d.dgk.best.iteration > 0 else "D-K"
        lines.append(f'label = "designed {name}: {method} RP mu {d.mu_full["RP"]:.3f} (full order '
                     f'{d.dgk.best.controller_order}), {d.mu_reduced["RP"]:.3f} reduced to order {d.spec.order}"')
        lines.append(f"num = {_fmt_list(num)}")
        lines.append(f"den = {_fmt_list(den)}")
        lines.append("")
    for sec in ("flux_controller", "foc", "limits"):
        if sec in base:
            table(sec, base[sec])
    if residual is not None:
        lines += residual.toml_lines()
    else:
        fdi = base["fdi"]
        table("fdi", fdi)
        res = fdi["residual"]
        lines.append("[fdi.residual]")
        for key, val in res.items():
            lines.append(f"{key} = {_fmt_matrix(val) if key in 'ABCD' else val}")
        lines.append("")
        ev = fdi["evaluation"]
        lines.append("[fdi.evaluation]")
        for key, val in ev.items():
            if isinstance(val, dict):
                lines.append(f"{key} = {{ num = {_fmt_list(val['num'])}, den = {_fmt_list(val['den'])} }}")
            elif isinstance(val, str):
                lines.append(f'{key} = "{val}"')
            else:
                lines.append(f"{key} = {val!r}")
        lines.append("")
    for sec in ("ftc", "safety", "defaults"):
        if sec in base:
            table(sec, base[sec])
    # drive-ecu analyze judges the controllers with the weights they were designed with
    lines.append("[design]")
    lines.append('weights = "design"')
    lines.append("")
    return "\n".join(lines).lstrip("\n") + "\n"


#: bumpless-transfer tracking bandwidth written into designed presets, rad/s
#: (paper-test2: speed std over 12-18 s 39 rpm with it, 93 rpm without)
TRACKING_BANDWIDTH = 20.0


def add_arguments(parser) -> None:
    """Register the options of ``drive-ecu design``."""
    parser.add_argument("--speed", action="store_true", help="design K1 and K2")
    parser.add_argument("--fdi", action="store_true",
                        help="design the FDI residual generator (alone: for the --base "
                             "preset's K1, whose K1 and K2 the output keeps)")
    parser.add_argument("--out", required=True, help="preset TOML to write")
    parser.add_argument("--base", default="paper-swapped",
                        help="preset the other sections come from (default: paper-swapped)")
    parser.add_argument("--quiet", action="store_true", help="no progress output")


def main(args) -> int:
    """Run ``drive-ecu design``; returns the exit code."""
    from pathlib import Path

    do_speed = args.speed or not (args.speed or args.fdi)
    do_fdi = args.fdi or not (args.speed or args.fdi)
    from dbc.progress import Stages

    # the steps as bars on a terminal (plain lines on stderr otherwise); the
    # design's own log lines stay on stdout, printed under the bar
    stages = Stages("drive-ecu design", "steps", enabled=not args.quiet)
    say = (lambda _l: None) if args.quiet else stages.write
    t0 = time.perf_counter()
    # everything that can be refused is refused before minutes of synthesis
    out = Path(args.out)
    problem = _out_problem(out)
    if problem:
        print(f"drive-ecu design: --out {out}: {problem}", file=sys.stderr)
        return 2
    from controller.preset import PresetError, load_preset

    try:
        base = load_preset(args.base)
    except PresetError as exc:
        print(f"drive-ecu design: --base: {exc}", file=sys.stderr)
        return 2
    if do_speed:
        with stages:
            k1 = design_speed_controller(K1_SPEC, progress=say, counts=stages)
            k2 = design_speed_controller(K2_SPEC, progress=say, counts=stages)
        k1_lti = k1.K
    else:
        from .analyze import _lti_from_spec

        k1 = k2 = None
        k1_lti = _lti_from_spec(base.K1)
        say(f"FDI for the K1 of preset {base.name!r} ({base.K1.label or 'no label'})")
    residual = None
    if do_fdi:
        from .fdi import design_residual

        residual = design_residual(K=k1_lti, progress=say)
    header = ("# Generated by `drive-ecu design --out controller/presets/designed.toml`; do not edit.\n"
              "# Schema: controller/preset.py. Weights and their changes: controller/design/synthesis.py.")
    text = preset_toml(k1, k2, residual, base_preset=args.base, header=header)
    try:
        out.write_text(text)
    except OSError as exc:
        print(f"drive-ecu design: cannot write {out}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    say(f"wrote {args.out} in {time.perf_counter() - t0:.1f} s")
    return 0


def _out_problem(out: "Path") -> str | None:
    """Why the preset cannot be written to *out*, in a few words; None when it can."""
    import os

    if out.is_dir():
        return "is a folder"
    for parent in reversed(out.parents):
        if parent.exists() and not parent.is_dir():
            return f"{parent} is a file, not a folder"
    if not out.parent.is_dir():
        return f"no folder {out.parent}"
    if not os.access(out.parent, os.W_OK) or (out.exists() and not os.access(out, os.W_OK)):
        return "not writable"
    return None
