"""The wire contract: drive.dbc, frame packing/unpacking with E2E protection, bus specs.

>>> from dbc import load_contract, FrameStatus
>>> wc = load_contract()
>>> tx = wc.transmitter("EncoderFeedback")
>>> msg = tx.pack({"Position": 12, "Speed": 151.8, "Edges": 3}, timestamp=0.0)
>>> rx = wc.receiver(max_delta_counter=1)
>>> res = rx.check(msg)
>>> res.status is FrameStatus.OK, round(res.values["Speed"], 2)
(True, 151.8)
"""

from dbc.contract import (
    CheckResult,
    FrameStatus,
    MessageSpec,
    Receiver,
    SignalSpec,
    Transmitter,
    WireContract,
    default_dbc_path,
    load_contract,
)
from dbc.errors import (
    BusSpecError,
    DbcError,
    DecodeError,
    EncodeError,
    UnknownMessageError,
    VcanError,
)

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
