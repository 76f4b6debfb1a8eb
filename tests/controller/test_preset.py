"""Preset loading and refusal: every bad preset is refused naming the file and the key."""

from __future__ import annotations

import numpy as np
import pytest

from controller.fdi import load_torque_observer
from controller.preset import PRESET_DIR, PresetError, load_preset

# the refusal cases edit the preset with the paper's transfer functions in it
DEFAULT_TEXT = (PRESET_DIR / "paper-swapped.toml").read_text(encoding="utf-8")


def _write(tmp_path, text, name="bad.toml"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def _refused(tmp_path, text, key):
    path = _write(tmp_path, text)
    with pytest.raises(PresetError) as info:
        load_preset(path)
    msg = str(info.value)
    assert "bad.toml" in msg, msg
    assert key in msg, msg
    return msg


@pytest.mark.parametrize("name", ["default", "designed", "paper", "paper-swapped"])
def test_shipped_presets_load_by_name_and_path(name):
    by_name = load_preset(name)
    by_path = load_preset(PRESET_DIR / f"{name}.toml")
    assert by_name.name == by_path.name == name
    assert by_name.K1.sys.nstates == 3 and by_name.K2.sys.nstates == 3
    assert by_name.fdi.threshold > 0


def test_k1_is_eq23_in_both_presets():
    # docs/controller-labels.md: the assignment is a documented choice.
    for name in ("paper-swapped", "paper"):
        p = load_preset(name)
        assert "eq. 23" in p.K1.label and "eq. 22" in p.K2.label
        assert np.isclose(p.K1.sys.dcgain()[0, 0], 5.761e5 / 5305.0)
        assert np.isclose(p.K2.sys.dcgain()[0, 0], 2.573 / 0.03654)


def test_default_residual_is_the_documented_observer():
    p = load_preset("paper-swapped")
    ref = load_torque_observer(p.motor.J, p.motor.fv, 200.0)
    for got, want in zip(p.fdi.residual.arrays(), ref.arrays()):
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(np.sort(p.fdi.residual.poles().real), [-200.0, -200.0], rtol=1e-4)


def test_paper_residual_is_F_and_minus_FG():
    p = load_preset("paper")
    A, B, C, D = p.fdi.residual.arrays()
    # Independent reference: evaluate hy = F, hu = -F G at a few frequencies.
    for w in (0.1, 1.0, 10.0):
        s = 1j * w
        H = (C @ np.linalg.solve(s * np.eye(A.shape[0]) - A, B) + D)[0]
        F = 476.0 / (108.2 * s**2 + 678.6 * s + 131.9)
        G = 100.0 / (s + 0.027)
        np.testing.assert_allclose(H, [F, -F * G], rtol=1e-5)


def test_unknown_name_lists_shipped_presets():
    with pytest.raises(PresetError, match="default"):
        load_preset("no-such-preset")


def test_missing_controller(tmp_path):
    # Cut the whole [speed_controller.K2] table out of the file.
    lines = DEFAULT_TEXT.split("[speed_controller.K2]")
    head, tail = lines[0], lines[1].split("[flux_controller]")[1]
    _refused(tmp_path, head + "[flux_controller]" + tail, "speed_controller.K2")


def test_non_proper_transfer_function(tmp_path):
    text = DEFAULT_TEXT.replace("num = [15.84, 116.0, 2.573]", "num = [1.0, 15.84, 116.0, 2.573, 1.0]")
    msg = _refused(tmp_path, text, "speed_controller.K2")
    assert "proper" in msg


def test_unstable_controller(tmp_path):
    text = DEFAULT_TEXT.replace("den = [1.0, 88.16, 3.604, 0.03654]", "den = [1.0, 88.16, 3.604, -0.03654]")
    msg = _refused(tmp_path, text, "speed_controller.K2")
    assert "stable" in msg


def test_integrator_needs_allow_integrator(tmp_path):
    text = DEFAULT_TEXT.replace("den = [1.0, 88.16, 3.604, 0.03654]", "den = [1.0, 88.16, 3.604, 0.0]")
    _refused(tmp_path, text, "speed_controller.K2")
    ok = text.replace('label = "paper eq. 22 (printed as Kmu1)"',
                      'label = "integrating"\nallow_integrator = true')
    assert load_preset(_write(tmp_path, ok, "ok.toml")).K2.label == "integrating"


@pytest.mark.parametrize("value", ["0.0", "-0.15"])
def test_threshold_not_positive(tmp_path, value):
    text = DEFAULT_TEXT.replace("threshold = 1.5 ", f"threshold = {value} ")
    _refused(tmp_path, text, "fdi.threshold")


def test_unknown_key(tmp_path):
    text = DEFAULT_TEXT.replace("hold_time = 2.0", "hold_time = 2.0\nhold_tiem = 3.0")
    _refused(tmp_path, text, "ftc.hold_tiem")


def test_unknown_top_level_table(tmp_path):
    _refused(tmp_path, DEFAULT_TEXT + "\n[extra]\nx = 1\n", "extra")


def test_wrong_type(tmp_path):
    text = DEFAULT_TEXT.replace("hold_time = 2.0", 'hold_time = "2 s"')
    msg = _refused(tmp_path, text, "ftc.hold_time")
    assert "number" in msg


def test_wrong_type_in_matrix(tmp_path):
    text = DEFAULT_TEXT.replace("C = [[-1.0, 0.0]]", 'C = [[-1.0, "x"]]')
    _refused(tmp_path, text, "fdi.residual.C")


def test_unstable_residual_generator(tmp_path):
    text = DEFAULT_TEXT.replace("A = [[-400.0, -100.0], [400.0, 0.0]]", "A = [[400.0, -100.0], [400.0, 0.0]]")
    _refused(tmp_path, text, "fdi.residual")


def test_toml_syntax_error(tmp_path):
    path = _write(tmp_path, "name = \n")
    with pytest.raises(PresetError, match="bad.toml"):
        load_preset(path)


def test_default_is_the_designed_preset():
    """default.toml copies designed.toml (regenerated by drive-ecu design); they must not drift."""
    default, designed = load_preset("default"), load_preset("designed")
    for name in ("K1", "K2"):
        for a, b in zip(getattr(default, name).sys.arrays(), getattr(designed, name).sys.arrays()):
            np.testing.assert_array_equal(a, b)
    for a, b in zip(default.fdi.residual.arrays(), designed.fdi.residual.arrays()):
        np.testing.assert_array_equal(a, b)
    assert default.fdi.threshold == designed.fdi.threshold
    assert default.ftc == designed.ftc and default.limits == designed.limits
    assert default.tracking_bandwidth == designed.tracking_bandwidth > 0
    # the one difference: the frame angle's rotor angle (docs/findings.md §5)
    assert designed.foc.angle_source == "integrated_speed"
    assert default.foc.angle_source == "encoder_position"
    assert (default.foc.encoder_counts_per_rev, default.foc.encoder_counter_bits) == (8192, 16)


@pytest.mark.parametrize("foc, match", [
    ('angle_source = "hall"', "foc.angle_source"),
    ('angle_source = "encoder_position"\nencoder_counter_bits = 40', "foc.encoder_counter_bits"),
    ('angle_source = "encoder_position"\nencoder_counts_per_rev = 0', "foc.encoder_counts_per_rev"),
    ('angle_source = "encoder_position"\norientation_speed = "observer_when_k2"',
     "foc.orientation_speed"),
])
def test_bad_foc_sections_are_refused(tmp_path, foc, match):
    text = (PRESET_DIR / "designed.toml").read_text(encoding="utf-8")
    path = tmp_path / "bad.toml"
    path.write_text(text.replace("[limits]", f"[foc]\n{foc}\n\n[limits]", 1), encoding="utf-8")
    with pytest.raises(PresetError, match=match):
        load_preset(path)


def test_design_weights_section(tmp_path):
    assert load_preset("designed").design_weights == "design"
    assert load_preset("default").design_weights == "design"
    assert load_preset("paper").design_weights == "paper"
    text = (PRESET_DIR / "designed.toml").read_text(encoding="utf-8")
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace('weights = "design"', 'weights = "hinf"'), encoding="utf-8")
    with pytest.raises(PresetError, match="design.weights"):
        load_preset(bad)


@pytest.mark.parametrize("value, fragment", [(120, "outside [0, 119]"), (-1, "outside [0, 119]"),
                                             (1.5, "must be an integer")])
def test_a_freshness_window_that_would_switch_the_check_off_is_refused(tmp_path, value, fragment):
    text = DEFAULT_TEXT.replace("[safety]", f"[safety]\nfreshness_window_periods = {value}", 1)
    msg = _refused(tmp_path, text, "safety.freshness_window_periods")
    assert fragment in msg, msg


def test_the_freshness_window_defaults_to_two_periods_and_can_be_set(tmp_path):
    assert load_preset("default").safety.freshness_window_periods == 2
    text = DEFAULT_TEXT.replace("[safety]", "[safety]\nfreshness_window_periods = 4", 1)
    assert load_preset(_write(tmp_path, text, "ok.toml")).safety.freshness_window_periods == 4
