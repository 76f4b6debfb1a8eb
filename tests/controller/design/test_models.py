"""Generalized plants against hand-built transfer functions."""

import numpy as np
import pytest

from controller.design.models import (
    PAPER_K2_EQ23,
    PerformanceWeights,
    SpeedPlantUncertainty,
    generalized_plant,
    nominal_plant,
    perturbed_plant,
    tf_from_coeffs,
)


def test_nominal_plant_is_k_over_s_plus_a():
    unc = SpeedPlantUncertainty()
    G = nominal_plant(unc)
    assert complex(G(2j)) == pytest.approx(100.0 / (2j + 0.027))


def test_default_ranges_cover_paper_test2_changes():
    unc = SpeedPlantUncertainty()
    k_new = 1 / (1.2 * unc.J)
    a_new = 1.3 * unc.fv / (1.2 * unc.J)
    assert abs(k_new / unc.k0 - 1) <= unc.e_k
    assert abs(a_new / unc.a0 - 1) <= unc.e_a


def test_closed_loop_entries_match_sensitivities():
    """N = F_l(P, K) against S, T, KS, GS computed directly."""
    unc = SpeedPlantUncertainty()
    W = PerformanceWeights()
    K = tf_from_coeffs(*PAPER_K2_EQ23)
    gp = generalized_plant(unc, W)
    N = gp.closed_loop(K)
    names_in = list(gp.input_names[:-1])
    names_out = list(gp.output_names[:-1])
    for w in (0.3, 7.0, 90.0, 2000.0):
        s = 1j * w
        G = 100.0 / (s + 0.027)
        Kj = complex(K(s))
        S = 1 / (1 + Kj * G)
        T = Kj * G * S
        We = complex(W.tf("We")(s))
        Wu = complex(W.tf("Wu")(s))
        Wp = complex(unc.Wp()(s))
        H = np.asarray(N(s))
        r, d, wp = names_in.index("r"), names_in.index("d"), names_in.index("w_p")
        ze, zu, zp = names_out.index("z_e"), names_out.index("z_u"), names_out.index("z_p")
        assert H[ze, r] == pytest.approx(We * S, rel=1e-6)
        assert H[zu, r] == pytest.approx(Wu * Kj * S, rel=1e-6)
        assert H[ze, d] == pytest.approx(We * G * S * W.Wd, rel=1e-6)  # load: -G S TL, error r - w
        assert H[zp, wp] == pytest.approx(-Wp * T, rel=1e-6)


def test_lft_with_real_delta_gives_perturbed_plant():
    """Closing w_k = δk z_k, w_a = δa z_a on the open plant reproduces G(k, a)."""
    unc = SpeedPlantUncertainty()
    gp = generalized_plant(unc)
    P = gp.P
    # take inputs [w_k, w_a, u] -> outputs [z_k, z_a, e]; e = r - omega with r = 0
    idx_in = [0, 1, len(gp.input_names) - 1]
    idx_out = [0, 1, len(gp.output_names) - 1]
    sub = P[idx_out, idx_in]
    for dk, da in ((0.7, -0.4), (-1.0, 1.0)):
        # upper LFT by hand at a frequency
        for w in (0.1, 5.0, 300.0):
            H = np.asarray(sub(1j * w))
            M11, M12, M21, M22 = H[:2, :2], H[:2, 2:], H[2:, :2], H[2:, 2:]
            D = np.diag([dk, da])
            Fu = M22 + M21 @ D @ np.linalg.solve(np.eye(2) - M11 @ D, M12)
            Gp = complex(perturbed_plant(unc, dk, da)(1j * w))
            assert Fu[0, 0] == pytest.approx(-Gp, rel=1e-9)
