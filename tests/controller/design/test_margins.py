"""Margins of eq. 22/23 against control.margin and the disk-margin formula."""

import math

import control
import numpy as np
import pytest

from controller.design.margins import loop_margins
from controller.design.models import PAPER_K1_EQ22, PAPER_K2_EQ23, nominal_plant, tf_from_coeffs


@pytest.mark.parametrize("coeffs", [PAPER_K1_EQ22, PAPER_K2_EQ23])
def test_margins_agree_with_control_margin(coeffs):
    K = tf_from_coeffs(*coeffs)
    G = nominal_plant()
    m = loop_margins(K, G)
    gm, pm, wpc, wgc = control.margin(K * G)
    assert m.phase_margin_deg == pytest.approx(pm, rel=1e-6)
    assert m.omega_gain_crossover == pytest.approx(wgc, rel=1e-6)
    if np.isfinite(gm):
        assert m.gain_margin_db == pytest.approx(20 * math.log10(gm), rel=1e-6)
    else:
        assert math.isinf(m.gain_margin_db)


def test_designdoc_numbers_for_eq23():
    m = loop_margins(tf_from_coeffs(*PAPER_K2_EQ23), nominal_plant())
    assert m.gain_margin_db == pytest.approx(30.8, abs=0.1)
    assert m.phase_margin_deg == pytest.approx(70.7, abs=0.1)


def test_disk_margin_bounds_classical_margins_and_matches_s_minus_t():
    K = tf_from_coeffs(*PAPER_K1_EQ22)
    G = nominal_plant()
    m = loop_margins(K, G)
    w = np.geomspace(1e-3, 1e5, 20000)
    L = np.asarray((K * G)(1j * w)).reshape(-1)
    alpha = 2 / np.max(np.abs((1 - L) / (1 + L)))
    assert m.disk_alpha == pytest.approx(alpha, rel=1e-3)
    # the disk margin is never larger than the classical phase margin
    assert m.disk_phase_deg <= m.phase_margin_deg + 1e-6
