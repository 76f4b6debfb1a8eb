"""Fixtures shared by the test folders."""

from __future__ import annotations

import importlib.metadata
from pathlib import Path

import pytest

LOCK = Path(__file__).resolve().parents[1] / "requirements.lock"


def _locked() -> dict[str, str]:
    pins = {}
    for line in LOCK.read_text().splitlines():
        if "==" in line and not line.startswith("#"):
            name, version = line.strip().split("==", 1)
            pins[name.lower().replace("_", "-")] = version
    return pins


def _installed_from_lock(pins: dict[str, str]) -> bool:
    """Whether this environment holds every locked package but asammdf at its locked version.

    That is how ``make`` (and so CI) sets it up; a user's own environment
    (``pip install .`` without the extra) is not, and may skip.
    """
    for name, version in pins.items():
        if name == "asammdf":
            continue
        try:
            if importlib.metadata.version(name) != version:
                return False
        except importlib.metadata.PackageNotFoundError:
            return False
    return True


@pytest.fixture
def asammdf():
    """asammdf for the MF4 tests: skipped without it, unless the lock promised it.

    ``requirements.lock`` carries asammdf so that CI runs the MF4 round
    trip: an environment installed from that lock without a working asammdf
    fails the test instead of skipping it.
    """
    from dbc.logformats import asammdf_missing

    # undoes the entry points' deferral, should a test have run one (cli.main)
    # in this process before can was imported
    asammdf_missing()
    try:
        import asammdf as module
    except ImportError as exc:
        pins = _locked()
        if "asammdf" in pins and _installed_from_lock(pins):
            pytest.fail(f"requirements.lock pins asammdf=={pins['asammdf']} and this environment "
                        f"was installed from it, but asammdf cannot be imported: {exc}")
        pytest.skip("asammdf is not installed (the mf4 extra: pip install '.[mf4]')")
    return module
