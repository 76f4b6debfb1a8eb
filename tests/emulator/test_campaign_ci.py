"""The confidence interval on a campaign's detection probabilities (Clopper-Pearson)."""

from __future__ import annotations

import math

import pytest

from emulator.campaign_report import proportion_ci, smallest_detectable


def _tail(k: int, n: int, p: float) -> float:
    """P(X >= k) for X ~ Binomial(n, p), summed term by term."""
    return sum(math.comb(n, i) * p ** i * (1 - p) ** (n - i) for i in range(k, n + 1))


def _solve(f, lo=0.0, hi=1.0):
    for _ in range(200):  # bisection on a monotone function, to far below the test's tolerance
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if f(mid) < 0 else (lo, mid)
    return 0.5 * (lo + hi)


def test_all_or_none_detected_have_the_closed_form_bounds():
    # k = n: lower = (α/2)^(1/n); k = 0: upper = 1 - (α/2)^(1/n)
    lo, hi = proportion_ci(5, 5)
    assert lo == pytest.approx(0.025 ** (1 / 5), rel=1e-9) and hi == 1.0
    lo, hi = proportion_ci(0, 5)
    assert lo == 0.0 and hi == pytest.approx(1 - 0.025 ** (1 / 5), rel=1e-9)
    assert proportion_ci(0, 0) is None


@pytest.mark.parametrize("k,n", [(1, 5), (3, 5), (4, 5), (17, 40)])
def test_bounds_invert_the_binomial_tails(k, n):
    lo, hi = proportion_ci(k, n)
    # the lower bound is the p where P(X >= k) = α/2, the upper where P(X <= k) = α/2
    assert lo == pytest.approx(_solve(lambda p: _tail(k, n, p) - 0.025), abs=1e-9)
    assert hi == pytest.approx(_solve(lambda p: 0.025 - (1 - _tail(k + 1, n, p))), abs=1e-9)


def test_smallest_detectable_reports_the_interval_per_size():
    rows = [{"preset": "p", "status": "completed", "fault.kind": "bias", "fault.size": 5.0,
             "kpi.detection.detection_delay_s": d, "fdi.level_max_fault": 1.0,
             "fdi.level_max_healthy": 0.1} for d in (0.01, None, 0.02)]
    rows.append({"preset": "p", "status": "completed", "fault.kind": "none", "fault.size": None,
                 "fdi.level_max_healthy": 0.2, "kpi.detection.false_alarms": 0})
    size = smallest_detectable(rows, "p")["bias"]["sizes"][0]
    assert size["detected_n"] == 2 and size["runs"] == 3
    assert size["detected_ci"] == pytest.approx(proportion_ci(2, 3))
