"""drive-ecu analyze: JSON output and plots."""

import argparse
import json

import numpy as np
import pytest

from controller.design import analyze


def _run(argv, capsys):
    parser = argparse.ArgumentParser()
    analyze.add_arguments(parser)
    rc = analyze.main(parser.parse_args(argv))
    return rc, capsys.readouterr().out


def test_paper_json_has_margins_and_both_bounds(capsys, tmp_path):
    rc, out = _run(["--paper", "--json", "--points", "24", "--plots", str(tmp_path)], capsys)
    assert rc == 0
    data = json.loads(out)
    names = [c["name"] for c in data["controllers"]]
    assert names == ["eq22", "eq23"]
    eq23 = data["controllers"][1]
    assert eq23["margins"]["gain_margin_db"] == pytest.approx(30.84, abs=0.05)
    for kind in ("RS", "NP", "RP"):
        mu = eq23["mu"][kind]
        assert 0 <= mu["peak_lower"] <= mu["peak_upper"] * (1 + 1e-6)
        # RS peaks at the k -> 0 vertex, ω = 0 (e_k |T(0)| = 0.2, see the test
        # below) once the D-G bound no longer overshoots it on the log grid
        assert mu["omega_peak"] > 0 or (kind == "RS" and mu["peak_upper"] == pytest.approx(0.2, rel=1e-3))
    assert (tmp_path / "analyze-eq22.png").stat().st_size > 1000


def test_preset_text_output(capsys):
    rc, out = _run(["--preset", "designed", "--weights", "design", "--points", "16", "--no-lower"], capsys)
    assert rc == 0
    assert "K1: GM" in out and "K2: GM" in out and "mu RP" in out


def test_worst_case_perturbation_is_unit_size_at_the_peak():
    from controller.design.models import PAPER_K2_EQ23, tf_from_coeffs

    a = analyze.analyze_controller(tf_from_coeffs(*PAPER_K2_EQ23), omega=np.geomspace(1e-2, 1e3, 30))
    wc = a.worst_case
    assert abs(wc["delta_k"]) <= 1 + 1e-9 and abs(wc["delta_a"]) <= 1 + 1e-9
    assert np.hypot(*wc["Delta_p"]) <= 1 + 1e-9


def test_rs_mu_is_e_k_at_dc_with_both_bounds():
    """At ω = 0 the k-channel entry is -e_k T(0), real: RS μ = e_k |T(0)| (to the weak δa coupling)."""
    from controller.design.models import PAPER_K2_EQ23, SpeedPlantUncertainty, nominal_plant, tf_from_coeffs

    K = tf_from_coeffs(*PAPER_K2_EQ23)
    unc = SpeedPlantUncertainty(e_k=0.15)
    a = analyze.analyze_controller(K, unc=unc, omega=np.geomspace(1e-2, 1e3, 20))
    L0 = complex(K(0.0)) * complex(nominal_plant(unc)(0.0))
    T0 = abs(L0 / (1 + L0))
    # the lower bound reaches the δk vertex; closing the weak δa loop as well may add
    # a little (verified), never past the upper bound
    assert a.rs.peak_lower >= 0.15 * T0 * (1 - 1e-4)
    assert a.rs.peak_lower <= a.rs.peak_upper * (1 + 1e-9)
    assert a.rs.peak_upper == pytest.approx(0.15 * T0, rel=1e-3)


def test_kpi_table_columns_union():
    from controller.design.reproduction import kpi_table

    text = kpi_table({"K1": {"dip (rpm)": 290.3}, "eq. 23": {"dip (rpm)": 866.9, "false alarms": 0}})
    lines = text.splitlines()
    assert lines[0] == "| controller | dip (rpm) | false alarms |"
    assert lines[2] == "| K1 | 290 | – |"
    assert lines[3] == "| eq. 23 | 867 | 0 |"


def _strict(text):
    def refuse(name):
        raise ValueError(f"not JSON: {name}")

    return json.loads(text, parse_constant=refuse)


def test_json_is_strict_with_nulls_and_their_reasons(capsys):
    rc, out = _run(["--paper", "--json", "--points", "16", "--no-lower"], capsys)
    assert rc == 0
    data = _strict(out)
    rs = data["controllers"][0]["mu"]["RS"]
    assert rs["peak_lower"] is None
    assert "--no-lower" in data["null_values"]["controllers[0].mu.RS.peak_lower"]


def test_a_bad_preset_is_one_line_on_stderr(capsys):
    parser = argparse.ArgumentParser()
    analyze.add_arguments(parser)
    assert analyze.main(parser.parse_args(["--preset", "no-such-preset"])) == 2
    cap = capsys.readouterr()
    assert cap.out == ""
    assert len(cap.err.strip().splitlines()) == 1 and "no-such-preset" in cap.err


def test_preset_design_weights_are_the_default(capsys):
    """designed.toml says [design] weights = "design": analyze uses them unless told otherwise."""
    rc, out = _run(["--preset", "designed", "--points", "8", "--no-lower"], capsys)
    assert rc == 0 and "weights: design" in out
    rc, out = _run(["--preset", "paper", "--points", "8", "--no-lower"], capsys)
    assert rc == 0 and "weights: paper" in out
