"""Shared pieces of the property-based (hypothesis) tests, and their session summary.

Every test here is bounded by ``max_examples`` (no deadline: the machine may
be busy), so that the fuzzing share of ``make test`` stays a few seconds.
"""

from __future__ import annotations

import pytest

#: frames pushed through EcuCore.step by the fuzz tests of this session
ECU_FRAMES = pytest.StashKey[list]()


@pytest.fixture(scope="session")
def ecu_frame_count(request) -> list:
    """A one-element list the ECU-core fuzz tests add their frame counts to."""
    return request.config.stash.setdefault(ECU_FRAMES, [0])


def pytest_terminal_summary(terminalreporter, exitstatus, config) -> None:
    count = config.stash.get(ECU_FRAMES, None)
    if count is not None:
        terminalreporter.write_line(
            f"fuzzing: {count[0]} frames of mutated streams went through EcuCore.step")
