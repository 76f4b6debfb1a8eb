"""The wire contract: drive.dbc, frame packing/unpacking with E2E protection, bus specs.

Beside it, the test contract both nodes check runs against: :mod:`dbc.verdicts`
(``[[expect]]`` requirements, their verdicts, JUnit XML).

>>> from dbc import load_contract, FrameStatus
>>> wc = load_contract()
>>> tx = wc.transmitter("EncoderFeedback")
>>> msg = tx.pack({"Position": 12, "Speed": 151.8, "Edges": 3}, timestamp=0.0)
>>> rx = wc.receiver(max_delta_counter=1)
>>> res = rx.check(msg)
>>> res.status is FrameStatus.OK, round(res.values["Speed"], 2)
(True, 151.8)
"""

from dbc.errors import (
    BusSpecError,
    DbcError,
    DecodeError,
    EncodeError,
    UnknownMessageError,
    VcanError,
)

# The codec pulls in cantools and python-can; command modules (dbc.report,
# dbc.vcan) and light users (errors, bus specs) must not pay for that at
# import, so the contract names are resolved on first use (PEP 562).
_CONTRACT_NAMES = frozenset({
    "CheckResult", "FrameStatus", "MessageSpec", "Receiver", "SignalSpec", "Transmitter",
    "WireContract", "default_dbc_path", "load_contract",
})


def __getattr__(name: str):
    if name in _CONTRACT_NAMES:
        from dbc import contract

        return getattr(contract, name)
    raise AttributeError(f"module 'dbc' has no attribute {name!r}")


__all__ = [
    "BusSpecError",
    "CheckResult",
    "DbcError",
    "DecodeError",
    "EncodeError",
    "FrameStatus",
    "MessageSpec",
    "Receiver",
    "SignalSpec",
    "Transmitter",
    "UnknownMessageError",
    "VcanError",
    "WireContract",
    "default_dbc_path",
    "load_contract",
]
