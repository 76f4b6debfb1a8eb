"""Wall time of the full design and of one mu analysis on a 200-point grid.

Run: ``python benchmarks/bench_design.py [--repeat N]``.  Prints (best of N):

* the full design of ``drive-ecu design`` (D-K, DG-K, Hankel reduction of K1 and
  K2, the μ residual generator), target under 60 s;
* one mu analysis on a 200-point grid of eq. 23 and of the ``designed``
  preset's K1: upper bound only, and upper plus lower bound (mixed power
  iteration, batched local search over the real parameters, every bound
  verified), for the RP structure (δk, δa real, Δp complex, full performance
  block) and the RS structure (δk, δa real, Δp complex); the lower bound's
  own share is the difference, the upper bound (SLICOT AB13MD) measured in
  the same run is the reference.
* the same with the optimal D-G upper bound (``mu_sweep(tighten_upper=True)``)
  where AB13MD's leaves a gap above 2 %, and the time per re-solved frequency.

``--mu-only`` skips the full design.
"""

from __future__ import annotations

import argparse
import time
import warnings


def _best(fn, repeat):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--mu-only", action="store_true", help="skip the full design")
    args = ap.parse_args()
    warnings.filterwarnings("ignore")
    import numpy as np

    from controller.design.analyze import _lti_from_spec
    from controller.design.fdi import design_residual
    from controller.design.models import PAPER_K2_EQ23, generalized_plant, tf_from_coeffs
    from controller.design.mu import frequency_response, mu_sweep
    from controller.design.synthesis import K1_SPEC, K2_SPEC, design_speed_controller
    from controller.preset import load_preset

    def full_design():
        k1 = design_speed_controller(K1_SPEC)
        design_speed_controller(K2_SPEC)
        design_residual(k1.K)

    w = np.geomspace(1e-3, 1e5, 200)
    cases = [("eq. 23", generalized_plant(), tf_from_coeffs(*PAPER_K2_EQ23)),
             ("designed K1", generalized_plant(weights=K1_SPEC.weights), _lti_from_spec(load_preset("designed").K1))]

    if not args.mu_only:
        t_design = _best(full_design, args.repeat)
        print(f"full design (K1, K2 D-K, DG-K, Hankel; FDI filter): {t_design:8.2f} s   (target < 60 s)")
    for name, gp, K in cases:
        H = frequency_response(gp.closed_loop(K), w)
        for kind in ("RP", "RS"):
            i, o = gp.channels(kind)
            Hk, st = H[:, o][:, :, i], gp.structure(kind)
            t_up = _best(lambda: mu_sweep(Hk, st, w, lower=False), args.repeat)
            t_both = _best(lambda: mu_sweep(Hk, st, w, lower=True), args.repeat)
            print(f"mu {kind} {name:12s} 200 points: upper only (AB13MD) {t_up:6.2f} s, upper and lower "
                  f"{t_both:6.2f} s, lower bound {t_both - t_up:5.2f} s (aim <= 1 s; {t_both / t_up:4.2f} x upper only)")
            sw = mu_sweep(Hk, st, w, lower=True, tighten_upper=True)
            t_tight = _best(lambda: mu_sweep(Hk, st, w, lower=True, tighten_upper=True), args.repeat)
            n = max(sw.n_upper_tightened, 1)
            print(f"mu {kind} {name:12s} 200 points: both bounds + optimal D-G {t_tight:6.2f} s "
                  f"({sw.n_upper_tightened} frequencies above the 2 % gap re-solved, "
                  f"{(t_tight - t_both) / n * 1e3:.0f} ms each; {t_tight / t_both:4.2f} x upper and lower)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
