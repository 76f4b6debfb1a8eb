"""Bus load of the message set, with worst-case bit stuffing.

Frame length (classic CAN data frame, n data bytes, worst-case stuffing)
-------------------------------------------------------------------------
Stuff bits can only occur from SOF to the end of the CRC sequence; in the
worst case there is one after the first 5 bits and then one every 4 bits,
i.e. ``L + floor((L - 1) / 4)`` bits for a stuffed stream of L bits.

- 11-bit identifier: L = SOF 1 + ID 11 + RTR 1 + IDE 1 + r0 1 + DLC 4 +
  8n + CRC 15 = 34 + 8n, then 13 unstuffed bits (CRC delimiter 1, ACK slot
  1, ACK delimiter 1, EOF 7, intermission 3)::

      bits = 8n + 47 + floor((34 + 8n - 1) / 4)        (= 10n + 55)

- 29-bit identifier: L = 54 + 8n (SRR, IDE, 18 more ID bits, r1)::

      bits = 8n + 67 + floor((54 + 8n - 1) / 4)        (= 10n + 80)

Sources: the Linux kernel, ``include/linux/can/length.h``
(``can_bit_stuffing_len()`` and ``can_frame_bits()`` with bit stuffing), and
can-utils ``canframelen.c`` (``can_frame_length()`` in mode
``CFL_WORSTCASE``, used by ``canbusload``: ``(eff ? 80 : 55) + 10 * len``);
both give the same numbers, e.g. 135 bits for 8 bytes and 95 bits for 4 bytes (11-bit id).

Message rates
-------------
``GenMsgCycleTime`` in drive.dbc is written for the default control period
of 1 ms.  Every node of this project sends in whole multiples of its control
period (every period, every 10th, every 100th), so at another control period
Ts each cycle time scales by ``Ts / 1 ms``.

Budget
------
The drive's message set must stay under 60 % of the bitrate.  Simulation
artifacts (``SimSync``, a lockstep-only message) are listed separately and
not counted in that budget.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the contract imports cantools; load arithmetic does not need it
    from dbc.contract import WireContract

__all__ = [
    "frame_bits",
    "MessageLoad",
    "BusLoad",
    "bus_load",
    "SIM_ARTIFACTS",
    "LOAD_BUDGET",
    "NOMINAL_CONTROL_PERIOD",
]

#: Messages that exist only for the simulation, not in the drive's message set.
SIM_ARTIFACTS: tuple[str, ...] = ("SimSync",)
#: Largest fraction of the bitrate the drive's message set may use.
LOAD_BUDGET = 0.60
#: Control period (s) for which drive.dbc's GenMsgCycleTime values are written.
NOMINAL_CONTROL_PERIOD = 1e-3

# Bits outside the stuffed region: CRC delimiter, ACK slot, ACK delimiter, EOF 7, IFS 3.
_UNSTUFFED_TAIL = 13


def frame_bits(data_bytes: int, extended_id: bool = False) -> int:
    """Worst-case length in bits of a classic CAN data frame, intermission included.

    Parameters
    ----------
    data_bytes : int
        Payload length n, 0..8 bytes.
    extended_id : bool
        29-bit identifier if True, else 11-bit.

    Returns
    -------
    int
        ``8n + 47 + floor((34 + 8n - 1)/4)`` (11-bit) or
        ``8n + 67 + floor((54 + 8n - 1)/4)`` (29-bit) bits.

    >>> frame_bits(8), frame_bits(4), frame_bits(0), frame_bits(8, extended_id=True)
    (135, 95, 55, 160)
    """
    if not 0 <= data_bytes <= 8:
        raise ValueError(f"classic CAN carries 0..8 data bytes, got {data_bytes}")
    stuffed = (54 if extended_id else 34) + 8 * data_bytes
    return stuffed + (stuffed - 1) // 4 + _UNSTUFFED_TAIL


@dataclass(frozen=True, slots=True)
class MessageLoad:
    """Load of one message.

    Attributes
    ----------
    name : str
    frame_id : int
    length : int
        Data bytes.
    bits : int
        Worst-case frame length (bits).
    cycle_time : float or None
        Send period (s) at the chosen control period; None if not cyclic.
    bits_per_second : float
        ``bits / cycle_time`` (bit/s), 0 if not cyclic.
    load : float
        Fraction of the bitrate (0.5 = 50 %).
    artifact : bool
        True for simulation artifacts (not in the drive's budget).
    """

    name: str
    frame_id: int
    length: int
    bits: int
    cycle_time: float | None
    bits_per_second: float
    load: float
    artifact: bool


@dataclass(frozen=True, slots=True)
class BusLoad:
    """Load of a message set at one bitrate.

    Attributes
    ----------
    bitrate : float
        Nominal bitrate (bit/s).
    control_period : float
        Control period (s) the cycle times were scaled to.
    messages : tuple of MessageLoad
        In DBC order.
    drive_load : float
        Fraction of the bitrate used by the drive's message set.
    artifact_load : float
        Fraction used by simulation artifacts.
    budget : float
        The drive's budget (fraction).
    """

    bitrate: float
    control_period: float
    messages: tuple[MessageLoad, ...]
    drive_load: float
    artifact_load: float
    budget: float = LOAD_BUDGET

    @property
    def total_load(self) -> float:
        """Fraction used by everything, artifacts included."""
        return self.drive_load + self.artifact_load

    @property
    def within_budget(self) -> bool:
        """True if the drive's message set is under the budget."""
        return self.drive_load < self.budget


def bus_load(
    contract: WireContract,
    bitrate: float,
    control_period: float = NOMINAL_CONTROL_PERIOD,
    artifacts: tuple[str, ...] = SIM_ARTIFACTS,
) -> BusLoad:
    """Worst-case bus load of every message of *contract*.

    Parameters
    ----------
    contract : WireContract
    bitrate : float
        Nominal bitrate (bit/s), e.g. 500e3 or 1e6.
    control_period : float
        Control period Ts (s); GenMsgCycleTime scales by ``Ts / 1 ms``.
    artifacts : tuple of str
        Messages listed separately and left out of the drive's budget.
    """
    if bitrate <= 0 or control_period <= 0:
        raise ValueError("bitrate and control_period must be positive")
    scale = control_period / NOMINAL_CONTROL_PERIOD
    rows = []
    drive = artifact = 0.0
    for spec in contract.messages:
        bits = frame_bits(spec.length, spec.is_extended_id)
        cycle = None if spec.cycle_time is None else spec.cycle_time * scale
        bps = 0.0 if cycle is None else bits / cycle
        is_artifact = spec.name in artifacts
        rows.append(MessageLoad(spec.name, spec.frame_id, spec.length, bits, cycle, bps,
                                bps / bitrate, is_artifact))
        if is_artifact:
            artifact += bps
        else:
            drive += bps
    return BusLoad(bitrate, control_period, tuple(rows), drive / bitrate, artifact / bitrate)
