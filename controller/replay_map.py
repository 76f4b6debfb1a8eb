"""Bring your own DBC: another drive's frames translated into the ECU's input frames.

A mapping file (TOML) names, for each input the ECU logic needs, the message
and signal of the foreign DBC that carries it and the linear conversion of
the foreign physical value (as the foreign DBC decodes it) to SI::

    si = dbc_value * scale + offset

Roles (``?`` = optional)::

    [feedback.speed]      mechanical speed (rad/s)            -> EncoderFeedback.Speed
    [feedback.position]?  mechanical angle (rad)              -> EncoderFeedback.Position
                          (required by presets whose frame angle is the encoder
                          position, [foc] angle_source, such as default)
    [feedback.ia]         phase currents (A)                  -> PhaseCurrents.Ia/Ib/Ic
    [feedback.ib]
    [feedback.ic]?        absent: ic = -(ia + ib)
    [setpoints.speed_ref]? mechanical speed reference (rad/s) -> BenchSetpoint.SpeedRef
    [setpoints.flux_ref]?  rotor-flux reference (Wb)          -> BenchSetpoint.FluxRef
    [setpoints.enable]?    drive enable (>= 0.5 is on)        -> BenchSetpoint.Enable

The file is checked by its model, :class:`controller.replay_map_model.MappingFile`.
Each role is a table ``{ message = "...", signal = "...", scale? = 1.0,
offset? = 0.0 }``; a set-point may instead be a constant ``{ value = ... }``.
A set-point that is not given at all keeps the preset's default; so do the
BenchSetpoint fields no foreign drive has (ControllerMode, FdiEnable; the
reset bit stays 0). Top-level
keys: ``dbc?`` (the foreign DBC, relative to the mapping file; ``--dbc``
overrides it), ``control_period?`` (s), ``description?``.

Example (tests/data/replay/other_drive.toml)::

    dbc = "other_drive.dbc"
    [feedback.speed]
    message = "InverterFeedback"
    signal = "MotorSpeed"
    scale = 0.10471975511965977   # rpm -> rad/s

The foreign drive has no E2E protection of ours, so the translated frames are
packed by the project's own transmitters (valid CRC, continuous alive
counter): the ECU's E2E checks see a healthy producer and the replay tests
the control logic on the foreign values. A foreign frame that carries speed
yields one EncoderFeedback; one that carries ``ia`` yields one PhaseCurrents
(so a combined message yields both, speed first); one that carries a
set-point yields a BenchSetpoint with the latest value of every set-point
(sent before the feedback of the same frame). Position, ``ib`` or ``ic`` in
other messages only update their latest value, so that each period still
has one frame of each feedback message. Values a message does not carry are
the latest ones seen.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can

__all__ = ["MappingError", "RoleMap", "Mapping", "load_mapping", "Translator",
           "FEEDBACK_ROLES", "SETPOINT_ROLES"]

#: feedback roles and whether they are required
FEEDBACK_ROLES = {"speed": True, "position": False, "ia": True, "ib": True, "ic": False}
#: set-point roles (all optional)
SETPOINT_ROLES = ("speed_ref", "flux_ref", "enable")
#: encoder resolution of the project's EncoderFeedback_Position (drive.dbc
#: comment: 2048 lines x4 = 8192 counts/rev, wrapping at 2^16)
COUNTS_PER_REV = 8192
_POSITION_WRAP = 1 << 16


class MappingError(ValueError):
    """A mapping that cannot be used; the message names the file and the key."""


@dataclass(frozen=True)
class RoleMap:
    """Where one ECU input comes from.

    Attributes
    ----------
    role : str
        ``"speed"``, ``"ia"``, ``"speed_ref"``, ...
    message, signal : str
        Foreign message and signal names (empty for a constant).
    scale, offset : float
        ``si = dbc_value * scale + offset``.
    value : float or None
        Constant SI value instead of a signal (set-points only).
    """

    role: str
    message: str = ""
    signal: str = ""
    scale: float = 1.0
    offset: float = 0.0
    value: float | None = None


@dataclass(frozen=True)
class Mapping:
    """A parsed mapping file.

    Attributes
    ----------
    path : Path
    dbc : Path or None
        Foreign DBC named in the file (resolved against its folder).
    control_period : float or None
    roles : dict of str to RoleMap
    """

    path: Path
    dbc: Path | None
    control_period: float | None
    roles: dict[str, RoleMap] = field(default_factory=dict)


def load_mapping(path: str | Path) -> Mapping:
    """Parse and validate a mapping file (names are checked against a DBC by :class:`Translator`).

    The file's keys and types are :class:`controller.replay_map_model.MappingFile`.

    Raises
    ------
    MappingError
        Unreadable file, TOML error, unknown or missing key, bad number.
    """
    path = Path(path)
    from controller.replay_map_model import ConstantRole, MappingFile
    from controller.toml_file import read_toml
    from dbc.toml_model import validate_file

    try:
        doc = read_toml(path)
    except ValueError as exc:
        raise MappingError(f"mapping {exc}") from None
    f = validate_file(MappingFile, doc, path, error=MappingError)
    roles: dict[str, RoleMap] = {}
    # in the file's order, as the old loader kept them
    for section, model in (("feedback", f.feedback), ("setpoints", f.setpoints)):
        for name in doc.get(section, {}):
            spec = getattr(model, name)
            if isinstance(spec, ConstantRole):
                roles[name] = RoleMap(name, value=spec.value)
            else:
                roles[name] = RoleMap(name, spec.message, spec.signal, spec.scale, spec.offset)
    return Mapping(path, (path.parent / f.dbc) if f.dbc else None, f.control_period, roles)


class Translator:
    """Turns foreign frames into EncoderFeedback, PhaseCurrents and BenchSetpoint frames.

    Parameters
    ----------
    mapping : Mapping
    foreign_db : cantools.database.can.Database
        The foreign DBC, loaded by the caller.
    contract : dbc.WireContract
        The project's contract; its transmitters pack the translated frames.
    defaults : dict of str to float
        Set-points used until the foreign traffic gives them (``speed_ref``,
        ``flux_ref``, ``enable``, ``controller_mode``, ``fdi_enable``).

    Raises
    ------
    MappingError
        A message or signal the mapping names is not in the foreign DBC.

    Attributes
    ----------
    translated, unmapped, undecodable : int
        Foreign frames translated, ignored (no mapped signal), not decodable.
    """

    @property
    def clamped(self) -> int:
        """Translated values outside the project DBC's range, clamped to it when packed."""
        return self._tx_enc.clamped + self._tx_cur.clamped + self._tx_set.clamped

    def __init__(self, mapping: Mapping, foreign_db: Any, contract: Any,
                 defaults: dict[str, float]) -> None:
        names = sorted(m.name for m in foreign_db.messages)
        # foreign id key -> (cantools message, [(role, signal name, scale, offset)])
        self._by_id: dict[int, tuple[Any, list[tuple[str, str, float, float]]]] = {}
        for role in mapping.roles.values():
            if role.value is not None:
                continue
            where = f"{mapping.path.name}: {role.role}"
            try:
                message = foreign_db.get_message_by_name(role.message)
            except KeyError:
                raise MappingError(f"{where}: message {role.message!r} is not in the DBC "
                                   f"(messages: {', '.join(names)})") from None
            signals = [s.name for s in message.signals]
            if role.signal not in signals:
                raise MappingError(f"{where}: message {role.message} has no signal "
                                   f"{role.signal!r} (signals: {', '.join(signals)})")
            key = message.frame_id | (0x8000_0000 if message.is_extended_frame else 0)
            self._by_id.setdefault(key, (message, []))[1].append(
                (role.role, role.signal, role.scale, role.offset))
        self._tx_enc = contract.transmitter("EncoderFeedback")
        self._tx_cur = contract.transmitter("PhaseCurrents")
        self._tx_set = contract.transmitter("BenchSetpoint")
        self._has_ic = "ic" in mapping.roles
        self.values: dict[str, float] = {"speed": 0.0, "position": 0.0, "ia": 0.0, "ib": 0.0,
                                         "ic": 0.0}
        self.values.update({k: float(v) for k, v in defaults.items()})
        constants = {r.role: r.value for r in mapping.roles.values() if r.value is not None}
        self.values.update(constants)
        # Constant set-points are sent once, before the first translated frame.
        self._send_constants = bool(constants)
        self.translated = self.unmapped = self.undecodable = 0

    def translate(self, msg: can.Message) -> list[can.Message]:
        """The project frames for one foreign frame (empty if nothing is mapped or it is junk)."""
        entry = self._by_id.get(msg.arbitration_id | (0x8000_0000 if msg.is_extended_id else 0))
        if entry is None or msg.is_error_frame or msg.is_remote_frame:
            self.unmapped += 1
            return []
        message, rows = entry
        try:
            decoded = message.decode(bytes(msg.data), decode_choices=False)
        except Exception:  # cantools raises several types for a short or junk payload
            self.undecodable += 1
            return []
        v = self.values
        roles = set()
        for role, signal, scale, offset in rows:
            raw = decoded.get(signal)
            if raw is None:
                continue
            v[role] = float(raw) * scale + offset
            roles.add(role)
        ts = msg.timestamp
        out = []
        if self._send_constants or roles & set(SETPOINT_ROLES):
            self._send_constants = False
            out.append(self._setpoint(ts))
        # Only the frame carrying speed (resp. ia) yields the project frame:
        # a position or second current in another message must not produce
        # a second feedback frame per period (that would close the period
        # early, controller/replay.py stepping rule b); its latest value is used.
        if "speed" in roles:
            turns = v["position"] / (2.0 * math.pi)
            counts = round(turns * COUNTS_PER_REV) % _POSITION_WRAP
            out.append(self._tx_enc.pack({"Speed": v["speed"], "Position": counts, "Edges": 0},
                                         timestamp=ts))
        if "ia" in roles:
            ic = v["ic"] if self._has_ic else -(v["ia"] + v["ib"])
            out.append(self._tx_cur.pack({"Ia": v["ia"], "Ib": v["ib"], "Ic": ic}, timestamp=ts))
        self.translated += 1
        return out

    def _setpoint(self, ts: float) -> can.Message:
        v = self.values
        return self._tx_set.pack({
            "SpeedRef": v["speed_ref"], "FluxRef": v["flux_ref"],
            "Enable": 1.0 if v["enable"] >= 0.5 else 0.0, "ResetSafeState": 0.0,
            "ControllerMode": v.get("controller_mode", 0.0),
            "FdiEnable": 1.0 if v.get("fdi_enable", 1.0) >= 0.5 else 0.0}, timestamp=ts)
