"""Wall time of the full design and of one mu analysis on a 200-point grid.

Run: ``python benchmarks/bench_design.py [--repeat N]``.  Prints (best of N):

* the full design of ``drive-ecu design`` (D-K, DG-K, Hankel reduction of K1 and
  K2, the μ residual generator), target under 60 s;
* one mu analysis of eq. 23 on a 200-point grid: upper bound only, and upper
  plus lower bound, for the RP structure (δk, δa real, Δp complex, full
  performance block).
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
    args = ap.parse_args()
    warnings.filterwarnings("ignore")
    import numpy as np

    from controller.design.fdi import design_residual
    from controller.design.models import PAPER_K2_EQ23, generalized_plant, tf_from_coeffs
    from controller.design.mu import frequency_response, mu_sweep
    from controller.design.synthesis import K1_SPEC, K2_SPEC, design_speed_controller

    def full_design():
        k1 = design_speed_controller(K1_SPEC)
        design_speed_controller(K2_SPEC)
        design_residual(k1.K)

    gp = generalized_plant()
    N = gp.closed_loop(tf_from_coeffs(*PAPER_K2_EQ23))
    w = np.geomspace(1e-3, 1e5, 200)
    i, o = gp.channels("RP")
    st = gp.structure("RP")

    def mu_upper_only():
        H = frequency_response(N, w)[:, o][:, :, i]
        mu_sweep(H, st, w, lower=False)

    def mu_both():
        H = frequency_response(N, w)[:, o][:, :, i]
        mu_sweep(H, st, w, lower=True)

    t_design = _best(full_design, args.repeat)
    t_up = _best(mu_upper_only, args.repeat)
    t_both = _best(mu_both, args.repeat)
    print(f"full design (K1, K2 D-K, DG-K, Hankel; FDI filter): {t_design:8.2f} s   (target < 60 s)")
    print(f"mu RP, 200 points, upper bound only:           {t_up:8.2f} s")
    print(f"mu RP, 200 points, upper and lower bounds:     {t_both:8.2f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
