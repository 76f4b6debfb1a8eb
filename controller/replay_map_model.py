"""The replay mapping file (another drive's DBC onto the ECU's inputs) as a typed model.

:class:`MappingFile` describes the file (``controller/replay_map.py`` has the
roles and their meaning); :func:`controller.replay_map.load_mapping`
validates into it and builds the runtime :class:`controller.replay_map.Mapping`.
Whether the messages and signals it names are in the foreign DBC is checked
later, against that DBC, by :class:`controller.replay_map.Translator`.
"""

from __future__ import annotations

from typing import Annotated, Any, Union

from pydantic import Discriminator, Field, Tag, field_validator

from dbc.toml_model import ProblemAt, TomlModel

__all__ = ["MappingFile", "SCHEMA_TITLE", "SCHEMA_DESCRIPTION"]

SCHEMA_TITLE = "drive-emulator replay mapping"
SCHEMA_DESCRIPTION = ("Where each input of the ECU comes from in another drive's DBC, with the "
                      "linear conversion si = dbc_value * scale + offset to SI.")

Name = Annotated[str, Field(min_length=1)]


class SignalRole(TomlModel):
    """One ECU input read from a foreign signal: ``si = dbc_value * scale + offset``."""

    message: Name = Field(description="message name in the foreign DBC")
    signal: Name = Field(description="signal name in that message")
    scale: float = Field(1.0, description="SI units per foreign physical unit; not 0")
    offset: float = Field(0.0, description="SI offset added after scaling")

    @field_validator("scale")
    @classmethod
    def _scale(cls, v: float) -> float:
        if v == 0.0:
            raise ValueError("must not be 0 (the input would be a constant; give value instead "
                             "for a set-point)")
        return v


class ConstantRole(TomlModel):
    """A set-point held at a constant SI value instead of a foreign signal."""

    value: float = Field(description="the set-point, SI (rad/s, Wb, or enable >= 0.5 on)")


def _signal_or_constant(v: Any) -> str:
    return "ConstantRole" if isinstance(v, dict) and "value" in v else "SignalRole"


SetpointRole = Annotated[Union[Annotated[SignalRole, Tag("SignalRole")],
                               Annotated[ConstantRole, Tag("ConstantRole")]],
                         Discriminator(_signal_or_constant)]


class Feedback(TomlModel):
    """[feedback]: the measurements the ECU steps on."""

    speed: SignalRole = Field(description="mechanical speed, rad/s -> EncoderFeedback.Speed")
    position: SignalRole | None = Field(None, description="mechanical angle, rad -> "
                                        "EncoderFeedback.Position; required by presets whose "
                                        "frame angle is the encoder position")
    ia: SignalRole = Field(description="phase current a, A -> PhaseCurrents.Ia")
    ib: SignalRole = Field(description="phase current b, A -> PhaseCurrents.Ib")
    ic: SignalRole | None = Field(None, description="phase current c, A; absent: -(ia + ib)")

    @field_validator("speed", "position", "ia", "ib", "ic", mode="before")
    @classmethod
    def _no_constant(cls, v: Any) -> Any:
        if isinstance(v, dict) and "value" in v:
            raise ProblemAt("value", "a constant value is allowed for set-points only "
                             "(a feedback comes from the foreign drive)")
        return v


class Setpoints(TomlModel):
    """[setpoints]: optional; a set-point not given keeps the preset's default."""

    speed_ref: SetpointRole | None = Field(None, description="mechanical speed reference, "
                                           "rad/s -> BenchSetpoint.SpeedRef")
    flux_ref: SetpointRole | None = Field(None, description="rotor-flux reference, Wb -> "
                                          "BenchSetpoint.FluxRef")
    enable: SetpointRole | None = Field(None, description="drive enable, >= 0.5 is on -> "
                                        "BenchSetpoint.Enable")


class MappingFile(TomlModel):
    """A replay mapping file."""

    dbc: str | None = Field(None, description="the foreign DBC, relative to the mapping file "
                            "(--dbc overrides it)")
    control_period: float | None = Field(None, gt=0, description="ECU control period, s")
    description: str = ""
    feedback: Feedback
    setpoints: Setpoints = Setpoints()
