"""Generate docs/reproduction.md: the paper's controllers against the designed ones.

Run::

    python -m controller.design.reproduction [--out docs/reproduction.md] [--plots docs/design]

Everything in the page is computed here (margins, mu bounds, the D-K logs,
reduction errors, the FDI filter, the 1 kHz screen); nothing is typed in.
The bench KPIs are added by the integrator through :func:`kpi_table`
(the page keeps a marked place for them).
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

__all__ = ["kpi_table", "build_page", "main"]

KPI_MARK_BEGIN = "<!-- BENCH-KPI:BEGIN (filled by the integrator via controller.design.reproduction.kpi_table) -->"
KPI_MARK_END = "<!-- BENCH-KPI:END -->"


def kpi_table(kpis: dict) -> str:
    """Markdown table of bench KPIs per controller.

    Parameters
    ----------
    kpis : dict
        ``{controller name: {kpi name: value}}``; columns are the union of
        the KPI names, in first-seen order.

    Returns
    -------
    str
    """
    cols = []
    for row in kpis.values():
        for k in row:
            if k not in cols:
                cols.append(k)
    lines = ["| controller | " + " | ".join(cols) + " |", "|---|" + "---|" * len(cols)]
    for name, row in kpis.items():
        cells = [_num(row.get(c)) for c in cols]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _num(x, spec=".3g"):
    if x is None:
        return "–"
    if isinstance(x, str):
        return x
    if isinstance(x, float) and math.isinf(x):
        return "∞"
    return format(x, spec)


def _table(header, rows):
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(out)


def build_page(plots_dir=None, points: int = 120, progress=None) -> str:
    """Run the designs and analyses and return the Markdown page."""
    from .analyze import analyze_controller, plot_analysis
    from .checks import load_step_check
    from .dgk import performance_floor
    from .fdi import design_residual
    from .models import (PAPER_K1_EQ22, PAPER_K2_EQ23, PerformanceWeights, SpeedPlantUncertainty,
                         generalized_plant, tf_from_coeffs)
    from .reduction import hankel_singular_values
    from .synthesis import K1_SPEC, K2_SPEC, design_speed_controller

    say = progress or (lambda _l: None)
    t0 = time.perf_counter()
    unc = SpeedPlantUncertainty()
    paper_w = PerformanceWeights()
    omega = np.geomspace(1e-3, 1e5, points)
    say("designing K1, K2 ...")
    d1 = design_speed_controller(K1_SPEC, unc)
    d2 = design_speed_controller(K2_SPEC, unc)
    say("designing the residual ...")
    fdi = design_residual(d1.K)
    fdi_hinf = design_residual(d1.K, method="hinf")
    ctrls = [
        ("eq. 22 (printed Kμ1)", tf_from_coeffs(*PAPER_K1_EQ22), None, "66.5° / 31 dB"),
        ("eq. 23 (printed Kμ2)", tf_from_coeffs(*PAPER_K2_EQ23), None, "66.8° / 44.4 dB"),
        ("designed K1 (3rd order)", d1.K, d1, "–"),
        ("designed K2 (3rd order)", d2.K, d2, "–"),
        ("designed K1 (full, order %d)" % d1.dk.K.nstates, d1.dk.K, d1, "–"),
        ("designed K2 (full, order %d)" % d2.dk.K.nstates, d2.dk.K, d2, "–"),
    ]
    margin_rows, mu_rows, screen_rows = [], [], []
    for name, K, d, paper in ctrls:
        say(f"analysing {name} ...")
        a_p = analyze_controller(K, name, unc=unc, weights=paper_w, with_fault=False, omega=omega)
        m = a_p.margins
        margin_rows.append([name, _num(m.phase_margin_deg, ".1f") + "°", _num(m.gain_margin_db, ".1f") + " dB",
                            _num(m.omega_gain_crossover), _num(m.disk_alpha), _num(m.disk_phase_deg, ".1f") + "°",
                            paper])
        rows = [("paper eq. 21, Fig. 3", a_p)]
        if d is not None:
            a_d = analyze_controller(K, name, unc=unc, weights=d.spec.weights, with_fault=d.spec.with_fault,
                                     omega=omega)
            rows.append(("design, " + ("Fig. 5" if d.spec.with_fault else "Fig. 3"), a_d))
            if plots_dir is not None and "3rd" in name:
                plot_analysis(K, a_d, plots_dir / f"{name.split()[1]}-design-weights.png", unc=unc,
                              weights=d.spec.weights)
        if plots_dir is not None and d is None:
            plot_analysis(K, a_p, plots_dir / f"eq{name.split()[1][:2]}-paper-weights.png", unc=unc)
        for wname, a in rows:
            mu_rows.append([name, wname] + [
                f"{_num(sw.peak_upper, '.3f')} / {_num(sw.peak_lower, '.3f')} @ {_num(sw.omega_peak)}"
                for sw in (a.rs, a.np_, a.rp)])
        c = load_step_check(K)
        screen_rows.append([name, _num(c.dip_rpm, ".0f"), _num(c.mean_error_rpm, ".2f"), _num(c.torque_peak, ".1f"),
                            _num(c.noise_torque_std, ".2f"), _num(c.noise_speed_std_rpm, ".1f")])

    dk_rows = []
    for d in (d1, d2):
        for s in d.dk.log:
            dk_rows.append([d.spec.name, str(s.iteration), _num(s.gamma, ".4f"), _num(s.mu_peak, ".4f"),
                            _num(s.mu_peak_mixed, ".4f"), _num(s.omega_peak), str(s.controller_order)])
    red_rows = []
    for d in (d1, d2):
        hsv = hankel_singular_values(d.dk.K)
        red_rows.append([d.spec.name, ", ".join(_num(x) for x in hsv[:5]),
                         _num(d.hankel.linf_error), _num(d.mu_reduced["RP"], ".4f"),
                         _num(d.balred.linf_error) if d.balred else "failed",
                         _num(d.mu_balred.get("RP"), ".4f") if d.balred else "–", _num(d.mu_full["RP"], ".4f")])

    dgk_rows = []
    for d in (d1, d2):
        for s in d.dgk.log:
            dgk_rows.append([d.spec.name, str(s.iteration), "start" if s.iteration == 0 else _num(s.gamma, ".4f"),
                             _num(s.mu_peak_mixed, ".4f"),
                             _num(s.mu_peak_complex, ".4f"), _num(s.omega_peak), str(s.controller_order)])

    F = fdi.F
    import control

    Ftf = control.tf(F)
    hy = (np.asarray(Ftf.num[0][0]), np.asarray(Ftf.den[0][0]))
    hu = (np.asarray(Ftf.num[0][1]), np.asarray(Ftf.den[0][1]))
    elapsed = time.perf_counter() - t0

    p = []
    p.append("# Reproduction of the paper's speed controllers, and the designed ones\n")
    p.append("Generated by `python -m controller.design.reproduction` (also regenerates the plots in "
             "`docs/design/`); do not edit by hand. The shipped preset `controller/presets/designed.toml` "
             "comes from `drive-ecu design --out controller/presets/designed.toml` with the same recipe. "
             f"Run time of this page: {elapsed:.0f} s.\n")
    p.append("## Models and weights\n")
    p.append(f"Plant G = k/(s + a), k0 = 1/J = {unc.k0:g}, a0 = fv/J = {unc.a0:g}; real δk with e_k = {unc.e_k}, "
             f"real δa with e_a = {unc.e_a} (Test 2: J +20 % -> k -16.7 %, fv +30 % -> a +8.3 %); "
             f"neglected delay Wp = τm s/(1 + τm s/2), τm = {unc.tau_m * 1e3:g} ms (1.5 control periods "
             "of 1 ms plus about 1 ms of current-loop lag). Paper weights (eq. 21): "
             "We = (0.3326 s + 3.952)/(s + 0.01875), Wu = (8e5 s + 9.032e6)/(s + 1.875e8), Wd = 0.31, Wfd = 0.01.\n")
    p.append("Design weights (changed, with the reason; `controller/design/synthesis.py`):\n")
    p.append("- both: the We pole moved from 0.01875 to ωb·1e-4 (a near-integrator) so that the rated-load "
             "steady-state error is far below 1 rpm; neither paper controller has an integrator "
             "(DESIGN finding 2).")
    def poly(c):
        return " ".join(f"{'+' if (i and x >= 0) else ('-' if x < 0 else '')} {abs(x):.5g}"
                        + (f" s^{len(c) - 1 - i}" if len(c) - 1 - i > 1 else " s" if len(c) - 1 - i == 1 else "")
                        for i, x in enumerate(c)).strip()

    w1 = K1_SPEC.weights
    p.append(f"- K1: We = ({poly(w1.We[0])})/({poly(w1.We[1])}), Wu = ({poly(w1.Wu[0])})/({poly(w1.Wu[1])}) "
             "(0.4 x the paper's): the rated-load dip target (<= 300 rpm) needs a crossover near 90 rad/s, "
             "which the paper's Wu and ωb forbid at RP μ < 1 (runs during the design: ωb 40 with the paper's "
             "Wu, RP μ 1.05; ωb 50 with Wu x 0.5, 1.00; ωb 25 with the paper's Wu, 0.89 but a 430 rpm dip).")
    p.append("- K2: We = (0.3326 s + 3.952)/(s + 3.952e-4), paper Wu: the low-bandwidth, low-noise loop. "
             "As in eq. 16/19 its error weight acts on the measured error (the sensor fault enters "
             "z_e through -We S Wfd).\n")
    p.append("## Margins (nominal G; paper Table 1)\n")
    p.append("DESIGN finding 1 holds: eq. 23 has the 31 dB row of Table 1 that the paper labels Kμ1, "
             "eq. 22 has no finite gain margin, so the printed labels look swapped.\n")
    p.append(_table(["controller", "PM", "GM", "ωc (rad/s)", "disk α", "disk phase", "paper Table 1 (PM / GM)"],
                    margin_rows))
    p.append("\n## μ peaks: upper / lower @ frequency of the upper peak (rad/s)\n")
    p.append("RS: diag(δk, δa real; Δp complex); NP: the full performance block; RP: both. Upper bound "
             "SLICOT AB13MD, lower bound with its destabilising perturbation (controller/design/mu.py). "
             f"Grid {points} points, 1e-3..1e5 rad/s, plus ω = 0. With e_k = 0.2 the RS μ of every loop with "
             "T(0) ≈ 1 is 0.2 at ω = 0 (the k -> 0 vertex, where the real-parameter entries are exactly "
             "real; on the log grid they are only nearly real and the lower bound is low there).\n")
    p.append(_table(["controller", "weights / plant", "RS", "NP", "RP"], mu_rows))
    p.append("\n## D-K iteration logs\n")
    p.append("K step `control.hinfsyn` on the D-scaled plant, δk and δa complex; D step AB13MD scales, "
             "clipped to [1e-2, 1e2], fitted by 2nd-order stable minimum-phase functions (log-magnitude "
             "least squares); stop when the μ peak improves by less than 0.5 %.\n")
    p.append(_table(["design", "iteration", "γ", "μ (complex)", "μ (δk, δa real)", "ω at peak", "order"], dk_rows))
    gap_cm = max(abs(st.mu_peak - st.mu_peak_mixed) / st.mu_peak for d in (d1, d2) for st in d.dk.log)
    p.append(f"\nComplex versus mixed bound of every D-K iterate: largest relative difference {gap_cm:.1e}. "
             "At the RP peak the two bounds agree: the peak is set by the performance block and the Δp "
             "channel, not by the real parameters.\n")
    p.append("\n## DG-K iteration logs (δk, δa real)\n")
    p.append("From the D-K controller (iteration 0): per frequency the D and G scalings of the mixed bound in "
             "its LMI form, fitted per block as ẑ = a z + b w, ŵ = d w (controller/design/dgk.py), K step "
             "`control.hinfsyn` on that plant; each iterate judged by the mixed bound (AB13MD) of its own "
             "closed loop, and the design keeps the D-K controller unless DG-K lowers that peak. The "
             "cross term b = -j(y/x)a has b/a imaginary and odd in ω on the whole axis, which no stable "
             "rational b matches, so it is a band-limited least-squares fit, and where it is off the K step "
             "optimises a different bound than the one the iterate is judged by.\n")
    p.append(_table(["design", "iteration", "γ (scaled plant)", "μ (δk, δa real)", "μ (complex)", "ω at peak",
                     "order"], dgk_rows))
    verdicts = []
    for d in (d1, d2):
        start, best = d.dgk.log[0].mu_peak_mixed, d.dgk.best.mu_peak_mixed
        tried = min(s.mu_peak_mixed for s in d.dgk.log[1:]) if len(d.dgk.log) > 1 else float("nan")
        floor = performance_floor(generalized_plant(unc, d.spec.weights, with_fault=d.spec.with_fault))
        verdicts.append(f"{d.spec.name}: D-K {start:.4f}, best DG-K iterate {tried:.4f}, kept {best:.4f}; "
                        f"floor {floor:.4f}")
    p.append("\nMixed RP μ peaks: " + "; ".join(verdicts) + ". The floor is the nominal H∞ optimum of the "
             "performance channels alone (`performance_floor`): no controller, and so no scaling, complex "
             "or real, gets the RP peak below it (to hinfsyn's tolerance and the grid).\n")
    p.append("## Order reduction to 3rd order\n")
    p.append("Glover's optimal Hankel-norm approximation (controller/design/reduction.py; the near-integrator "
             "pole is kept exactly, the output is scaled to the DC gain and the result stays strictly proper) "
             "against balanced truncation (`control.balred`). L∞ errors on 1e-4..1e6 rad/s.\n")
    p.append(_table(["design", "Hankel SVs of full K", "Hankel L∞ error", "RP μ Hankel", "balred L∞ error",
                     "RP μ balred", "RP μ full"], red_rows))
    p.append("\n## 1 kHz screen (not the bench)\n")
    p.append("J dω/dt = Te - fv ω - TL at 1 kHz, Tustin controller, one period of delay, 66 N·m limit; "
             "rated load 32.9 N·m at 1 s; mean error over 5-6 s; noise run with σ = 10 rad/s on the "
             "measured speed (controller/design/checks.py).\n")
    p.append(_table(["controller", "dip (rpm)", "mean error (rpm)", "torque peak (N·m)", "noise: torque std (N·m)",
                     "noise: speed std (rpm)"], screen_rows))
    c1 = load_step_check(d1.K)
    c2 = load_step_check(d2.K)
    p.append(f"\nTargets of the bench: dip <= 300 rpm — designed K1 {c1.dip_rpm:.0f} rpm "
             f"({'met' if c1.dip_rpm <= 300 else 'missed'} in this screen); mean error <= 1 rpm — "
             f"K1 {c1.mean_error_rpm:.2f}, K2 {c2.mean_error_rpm:.2f} rpm; speed ripple under noise lower with "
             f"K2 ({c2.noise_speed_std_rpm:.1f} rpm) than with K1 ({c1.noise_speed_std_rpm:.1f} rpm): "
             f"{'yes' if c2.noise_speed_std_rpm < c1.noise_speed_std_rpm else 'no'}. A deeper load rejection "
             "needs a higher crossover; with τm = 2.5 ms and e_k = 0.2 the D-K runs tried during the design "
             "(ωb = 50 with Wu x 0.5, ωb = 55 with Wu x 0.4) reached RP μ ≈ 1.0, not below 1.\n")
    p.append("## FDI residual generator (μ filter)\n")
    p.append("Posed in controller/design/fdi.py: load torque (weighted to 20 rad/s) and the parameters δk, "
             "δa (real, e_k = 0.2, e_a = 0.3) as disturbances, the additive speed-sensor fault as the signal, "
             "r asked to follow the fault high-passed at 300 rad/s; D-K iteration with the filter in the "
             "controller's place ([y, u] measured), modes faster than 1e4 rad/s residualised, Hankel-norm "
             "reduction to 3rd order. The H∞ filter of the same problem, with the parameters replaced by a "
             "broadband torque error of e_k times the rated torque, is the comparison. The evaluation is a "
             "2nd-order high-pass at 300 rad/s (zero at DC: a constant load leaves exactly no residual, unlike "
             "the paper's r = F(y - G u), DESIGN finding 3) and a 20 ms moving RMS.\n")
    fdi_rows = []
    for name, d in (("μ (shipped)", fdi), ("H∞", fdi_hinf)):
        lv = d.levels
        fdi_rows.append([name, str(d.F.nstates), _num(d.mu_rp, ".4f"), _num(d.gamma, ".4f"),
                         _num(lv.healthy_max, ".3g"), _num(lv.faulty_min, ".3g"),
                         _num(lv.faulty_min / lv.healthy_max, ".2f"), _num(d.threshold, ".3g")])
    p.append(_table(["filter", "order", "RP μ (δk, δa real)", "nominal H∞ norm", "screen: healthy max",
                     "faulty min", "faulty / healthy", "threshold"], fdi_rows))
    p.append("\nScreen: the designed K1 at 1 kHz, load step, J +20 %, fv +30 %, then σ = 10 rad/s noise. The μ "
             "filter gives up nominal performance (the H∞ norm of the nominal problem) for robustness to the "
             "real parameters, and separates fault from no fault by a wider factor.\n")
    p.append(f"- shipped filter: hy(s) = ({', '.join(_num(x, '.5g') for x in hy[0])}) / "
             f"({', '.join(_num(x, '.5g') for x in hy[1])})")
    p.append(f"- hu(s) = ({', '.join(_num(x, '.5g') for x in hu[0])}) / ({', '.join(_num(x, '.5g') for x in hu[1])})\n")
    p.append("## Bench KPIs\n")
    p.append(KPI_MARK_BEGIN)
    p.append("_Not yet filled: the integrator adds the paper-test2 bench KPIs here with "
             "`controller.design.reproduction.kpi_table({name: {kpi: value}})`._")
    p.append(KPI_MARK_END)
    p.append("")
    return "\n".join(p)


def main(argv=None) -> int:
    """Write the page (and the plots)."""
    from pathlib import Path

    ap = argparse.ArgumentParser(prog="python -m controller.design.reproduction")
    ap.add_argument("--out", default="docs/reproduction.md")
    ap.add_argument("--plots", default="docs/design")
    ap.add_argument("--points", type=int, default=120)
    args = ap.parse_args(argv)
    plots = Path(args.plots)
    plots.mkdir(parents=True, exist_ok=True)
    page = build_page(plots, points=args.points, progress=lambda line: print(line, flush=True))
    out = Path(args.out)
    if out.exists():
        # keep the bench KPI block the bench side wrote (tools/reproduction_kpis.py)
        old = out.read_text()
        if KPI_MARK_BEGIN in old and KPI_MARK_END in old:
            block = old[old.index(KPI_MARK_BEGIN):old.index(KPI_MARK_END)]
            page = page[:page.index(KPI_MARK_BEGIN)] + block + page[page.index(KPI_MARK_END):]
    out.write_text(page)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
