"""Package-level contract: doctests, light imports of the command modules."""

from __future__ import annotations

import doctest
import importlib
import subprocess
import sys

import pytest

MODULES = ["dbc", "dbc.e2e", "dbc.contract", "dbc.busspec", "dbc.busload", "dbc.report", "dbc.vcan"]


@pytest.mark.parametrize("name", MODULES)
def test_doctests(name) -> None:
    result = doctest.testmod(importlib.import_module(name))
    assert result.failed == 0


def test_command_modules_import_without_cantools() -> None:
    code = ("import sys, dbc.report, dbc.vcan, dbc.busspec, dbc.errors; "
            "print('cantools' in sys.modules, 'can' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=60)
    assert out.stdout.split() == ["False", "False"]


@pytest.mark.parametrize("name", ["dbc.report", "dbc.vcan"])
def test_command_module_interface(name) -> None:
    module = importlib.import_module(name)
    assert callable(module.add_arguments) and callable(module.main)


def test_error_family() -> None:
    import dbc

    for cls, builtin in [(dbc.EncodeError, ValueError), (dbc.DecodeError, ValueError),
                         (dbc.BusSpecError, OSError), (dbc.UnknownMessageError, KeyError),
                         (dbc.VcanError, OSError)]:
        assert issubclass(cls, dbc.DbcError) and issubclass(cls, builtin)
    with pytest.raises(AttributeError):
        dbc.no_such_name  # noqa: B018
