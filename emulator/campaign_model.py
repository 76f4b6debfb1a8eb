"""The campaign file (TOML) as a typed model: its keys, axes and distributions.

:mod:`emulator.campaign_file` validates a parsed campaign into
:class:`CampaignFile` (through :func:`dbc.toml_model.validate_file`) and then
builds the runs from it. What the model cannot know, because it lies in other
files, stays with the loader: that the scenario and presets exist, that an
axis path reaches into the base scenario or preset, and that every run's
scenario and preset pass their own loaders.
"""

from __future__ import annotations

import re
from typing import Annotated, Any, Literal, Union

from pydantic import AfterValidator, Field, ValidationInfo, WithJsonSchema, field_validator

from dbc.toml_model import TomlModel

__all__ = ["CampaignFile", "Uniform", "LogUniform", "Normal", "Distribution", "AxisPath",
           "SCHEMA_TITLE", "SCHEMA_DESCRIPTION", "AXIS_PATH_PATTERN"]

SCHEMA_TITLE = "Campaign"
SCHEMA_DESCRIPTION = ("A drive-emulator campaign: one base scenario, the ECU presets compared "
                      "side by side and the grid and sampled axes that change them by key path.")

#: an axis path: keys joined by '.', each with optional [i] indices
#: (``load[0].torque``; ``preset.fdi.threshold`` addresses the preset).
#: The same grammar as :func:`emulator.campaign_file.parse_path`, written for
#: JSON Schema too (hence [0-9], not the Unicode ``\d``).
AXIS_PATH_PATTERN = r"^[A-Za-z_][A-Za-z0-9_]*(\[[0-9]+\])*(\.[A-Za-z_][A-Za-z0-9_]*(\[[0-9]+\])*)*$"
_AXIS_PATH = re.compile(AXIS_PATH_PATTERN)


def _check_path(path: str) -> str:
    if not _AXIS_PATH.fullmatch(path):
        raise ValueError(f"{path!r} is not a key path (keys joined by '.', indices as [i])")
    return path


#: an axis's key path; checked here for its form, by the loader for its target
AxisPath = Annotated[str, AfterValidator(_check_path),
                     WithJsonSchema({"type": "string", "pattern": AXIS_PATH_PATTERN})]

_UNIT = "in the unit of the key the axis addresses"


def _above_low(high: float, info: ValidationInfo) -> float:
    low = info.data.get("low")
    # low missing or malformed is reported on its own key
    if low is not None and not high > low:
        raise ValueError(f"must be above low ({low:g}), not {high:g}")
    return high


class Uniform(TomlModel):
    """A sampled axis uniform on [low, high)."""

    dist: Literal["uniform"] = Field(description="uniform on [low, high)")
    low: float = Field(description=f"the smallest value, {_UNIT}")
    high: float = Field(description=f"the largest value (above low), {_UNIT}")

    _high = field_validator("high")(_above_low)


class LogUniform(TomlModel):
    """A sampled axis whose logarithm is uniform on [ln low, ln high)."""

    dist: Literal["log-uniform"] = Field(description="log-uniform on [low, high), 0 < low < high")
    low: float = Field(gt=0, description=f"the smallest value (> 0), {_UNIT}")
    high: float = Field(description=f"the largest value (above low), {_UNIT}")

    _high = field_validator("high")(_above_low)


class Normal(TomlModel):
    """A sampled axis normal with mean and standard deviation sd."""

    dist: Literal["normal"] = Field(description="normal (Gaussian)")
    mean: float = Field(description=f"the mean, {_UNIT}")
    sd: float = Field(gt=0, description=f"the standard deviation (> 0), {_UNIT}")


#: a ``[sample]`` axis, tagged by ``dist``
Distribution = Annotated[Union[Uniform, LogUniform, Normal], Field(discriminator="dist")]

#: a ``[grid]`` axis: its values, each a value of the key or "none" (removes it)
GridValues = Annotated[list[Any], Field(min_length=1)]


class CampaignFile(TomlModel):
    """A campaign file: runs are presets x grid combinations x samples (docs/campaigns.md)."""

    description: str = Field("", description="what the campaign asks (free text)")
    scenario: str = Field(description="the base scenario: a shipped name, or a .toml file "
                                      "relative to the campaign file")
    presets: list[str] = Field(["default"], min_length=1,
                               description="the ECU presets compared side by side: shipped names "
                                           "or .toml files relative to the campaign file")
    samples: int = Field(1, ge=1, description="points of the [sample] axes (each grid point runs "
                                              "with the same points)")
    sampler: Literal["sobol", "lhs"] = Field("sobol", description="the sampler of the [sample] axes "
                                                                 "(scipy.stats.qmc): scrambled "
                                                                 "Sobol or Latin hypercube")
    seed: int = Field(0, ge=0, description="the sampler's seed (not the scenario's)")
    # additionalProperties: a key that is not a path is refused by the schema too
    grid: dict[AxisPath, GridValues] = Field(
        {}, json_schema_extra={"additionalProperties": False}, description="every combination of these values: key path (into the scenario, or "
                        "'preset.' + key path into the preset) = [values]; \"none\" removes what "
                        "the path names, a table at faults[i] replaces that fault's keys")
    sample: dict[AxisPath, Distribution] = Field(
        {}, json_schema_extra={"additionalProperties": False}, description="sampled axes: key path = {dist = \"uniform\" | \"log-uniform\" | "
                        "\"normal\", ...}")

    @field_validator("sample")
    @classmethod
    def _not_also_grid(cls, sample: dict[str, Any], info: ValidationInfo) -> dict[str, Any]:
        both = sorted(set(sample) & set(info.data.get("grid") or {}))
        if both:
            raise ValueError(f"{both[0]!r} is already a grid axis")
        return sample
