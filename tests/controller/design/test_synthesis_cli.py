"""drive-ecu design: refusals come before the synthesis, on stderr; --fdi alone works."""

import argparse

import numpy as np
import pytest

from controller.design import synthesis


def _main(argv):
    parser = argparse.ArgumentParser()
    synthesis.add_arguments(parser)
    return synthesis.main(parser.parse_args(argv))


def _no_synthesis(*a, **k):
    raise AssertionError("the synthesis must not start")


@pytest.mark.parametrize("where", ["file/x.toml", "missing/x.toml", "."])
def test_an_unwritable_out_is_refused_before_the_synthesis(tmp_path, capsys, monkeypatch, where):
    monkeypatch.setattr(synthesis, "design_speed_controller", _no_synthesis)
    (tmp_path / "file").write_text("x")
    assert _main(["--out", str(tmp_path / where)]) == 2
    cap = capsys.readouterr()
    assert cap.out == "" and len(cap.err.strip().splitlines()) == 1 and "--out" in cap.err


def test_fdi_alone_designs_for_the_base_presets_k1_and_keeps_its_controllers(tmp_path,
                                                                            monkeypatch):
    from controller import preset as presets
    from controller.design import fdi
    from controller.design.analyze import _lti_from_spec

    seen = {}

    def design_residual(K, progress=None, **kw):
        seen["K"] = K
        return None  # no designed residual: the base's [fdi] is kept

    monkeypatch.setattr(synthesis, "design_speed_controller", _no_synthesis)
    monkeypatch.setattr(fdi, "design_residual", design_residual)
    out = tmp_path / "fdi-only.toml"
    assert _main(["--fdi", "--out", str(out), "--base", "paper-swapped", "--quiet"]) == 0
    base = presets.load_preset("paper-swapped")
    written = presets.load_preset(out)
    w = np.geomspace(1e-2, 1e4, 50)
    for name in ("K1", "K2"):
        a, b = _lti_from_spec(getattr(base, name)), _lti_from_spec(getattr(written, name))
        np.testing.assert_allclose(b(1j * w), a(1j * w), rtol=1e-12)
    np.testing.assert_allclose(seen["K"](1j * w), _lti_from_spec(base.K1)(1j * w), rtol=1e-12)
