"""dbc.verdicts is shared by both nodes: light to import, and independent of any catalogue."""

from __future__ import annotations

import subprocess
import sys

import pytest

from dbc.verdicts import KpiCatalogue, KpiSpec, RequirementError, evaluate, parse_expect


def test_imports_without_cantools_or_numpy():
    code = ("import sys, dbc.verdicts; "
            "print('cantools' in sys.modules, 'can' in sys.modules, 'numpy' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False", "False"]


CATALOGUE = KpiCatalogue("toy run", (
    KpiSpec("a", "s", "a number", lambda r: r.get("a")),
    KpiSpec("b", "s", "another", lambda r: r.get("b"), missing="b was not measured"),
))


def test_a_catalogue_of_its_own():
    reqs = parse_expect([{"check": "a - b >= 1"}, {"check": "a < b"}, {"check": "b == 2 +- 0.5"}],
                        "toy.toml", CATALOGUE)
    v = evaluate(reqs, CATALOGUE, {"a": 4.0, "b": 2.5}, {})
    assert [x.passed for x in v] == [True, False, True]
    assert v[0].measured == 1.5
    v = evaluate(reqs, CATALOGUE, {"a": 4.0}, {})
    assert [x.passed for x in v] == [False, False, False]
    assert v[2].reason == "KPI missing: b: b was not measured"


def test_never_needs_columns_the_catalogue_has():
    with pytest.raises(RequirementError,
                       match=r"toy\.toml: expect\[0\]\.check: a toy run has no trace columns"):
        parse_expect([{"check": "never a == 1"}], "toy.toml", CATALOGUE)
