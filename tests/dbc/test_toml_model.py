"""The one-line messages of dbc/toml_model.py, on a small model with every shape the file models use."""

from __future__ import annotations

import tomllib
from typing import Annotated, Literal, Union

import pytest
from pydantic import AfterValidator, Field, field_validator, model_validator

from dbc.toml_model import ProblemAt, TomlModel, json_schema, validate_file


class Freeze(TomlModel):
    kind: Literal["freeze"]
    start: float


class Offset(TomlModel):
    kind: Literal["offset"]
    start: float
    offset: float = Field(ge=-10.0, le=10.0)


class Window(TomlModel):
    start: float
    stop: float

    @model_validator(mode="after")
    def _order(self) -> "Window":
        if self.stop <= self.start:
            raise ProblemAt(("stop",), f"{self.stop:g} s is not after start ({self.start:g} s)")
        return self


class Run(TomlModel):
    duration: float = Field(gt=0)
    cycles: int = 1
    faults: list[Annotated[Union[Freeze, Offset], Field(discriminator="kind")]] = []
    windows: list[Window] = []

    @field_validator("cycles")
    @classmethod
    def _cycles(cls, v: int) -> int:
        if v % 2 == 0:
            raise ValueError(f"{v} cycles: must be odd")
        return v


def message(text: str) -> str:
    with pytest.raises(KeyError) as info:
        validate_file(Run, tomllib.loads(text), "run.toml", error=KeyError)
    return info.value.args[0]


def test_valid_file_reads_as_the_model():
    run = validate_file(Run, tomllib.loads(
        'duration = 6\n[[faults]]\nkind = "offset"\nstart = 1\noffset = -2.5\n'), "run.toml")
    assert run.duration == 6.0 and isinstance(run.faults[0], Offset) and run.faults[0].offset == -2.5


@pytest.mark.parametrize("text, expected", [
    ("cycles = 1", "run.toml: duration: missing"),
    ('duration = "6"', "run.toml: duration: must be a number, not a string"),
    ("duration = true", "run.toml: duration: must be a number, not true/false"),
    ("duration = 0", "run.toml: duration: 0 must be > 0"),
    ("duration = inf", "run.toml: duration: must be finite, not inf"),
    ("duration = 1\ncycles = 2", "run.toml: cycles: 2 cycles: must be odd"),
    ("duration = 1\ncycles = 1.0", "run.toml: cycles: must be an integer, not a float"),
    ('duration = 1\n[[faults]]\nkind = "offset"\nstart = 1\noffset = 11',
     "run.toml: faults[0].offset: 11 must be <= 10"),
    ('duration = 1\n[[faults]]\nkind = "freeze"\nstrat = 1',
     "run.toml: faults[0].strat: unknown key (did you mean 'start'?; allowed: kind, start) (and 1 more problem)"),
    ('duration = 1\n[[faults]]\nkind = "drift"\nstart = 1',
     "run.toml: faults[0]: unknown kind 'drift' (allowed: 'freeze', 'offset')"),
    ('duration = 1\n[[faults]]\nstart = 1', "run.toml: faults[0]: missing kind"),
    ("duration = 1\nfaults = 3", "run.toml: faults: must be an array, not an integer"),
])
def test_each_problem_names_file_key_path_and_expectation(text, expected):
    assert message(text) == expected


def test_misspelt_key_names_the_closest_known_key_of_its_own_table():
    text = message('duration = 1\n[[faults]]\nkind = "offset"\nstart = 1\noffset = 1\nofset = 2')
    assert text == "run.toml: faults[0].ofset: unknown key (did you mean 'offset'?; allowed: kind, offset, start)"
    text = message("duraton = 1")
    assert "duraton: unknown key (did you mean 'duration'?" in text


def test_unknown_key_without_a_close_match_lists_the_allowed_keys():
    text = message("duration = 1\nzzz = 1")
    assert text == "run.toml: zzz: unknown key (allowed: cycles, duration, faults, windows)"


def test_a_rule_across_keys_names_the_key_below_its_table():
    text = message("duration = 1\n[[windows]]\nstart = 1\nstop = 2\n[[windows]]\nstart = 3\nstop = 2")
    assert text == "run.toml: windows[1].stop: 2 s is not after start (3 s)"
    # a validator's plain ValueError still names its own table
    assert message("duration = 1\ncycles = 2") == "run.toml: cycles: 2 cycles: must be odd"


def test_schema_carries_bounds_and_refuses_unknown_keys():
    schema = json_schema(Run, "run", "a test file")
    assert schema["$schema"].endswith("2020-12/schema") and schema["title"] == "run"
    assert schema["properties"]["duration"]["exclusiveMinimum"] == 0
    assert schema["additionalProperties"] is False
    offset = schema["$defs"]["Offset"]["properties"]["offset"]
    assert (offset["minimum"], offset["maximum"]) == (-10.0, 10.0)


def _bare(key: str) -> str:
    if not key.isidentifier():
        raise ValueError(f"{key!r} is not a name")
    return key


class Table(TomlModel):
    by_path: dict[str, Offset] = {}
    by_name: dict[Annotated[str, AfterValidator(_bare)], float] = {}


def table_message(text: str) -> str:
    with pytest.raises(KeyError) as info:
        validate_file(Table, tomllib.loads(text), "t.toml", error=KeyError)
    return info.value.args[0]


def test_a_table_key_that_is_not_bare_is_quoted_in_the_key_path():
    # without the quotes the path would read as the nested keys by_path.a, .b
    text = table_message('[by_path]\n"a.b" = {kind = "offset", start = 1, offset = 11}')
    assert text == 't.toml: by_path."a.b".offset: 11 must be <= 10'
    text = table_message('[by_path]\nplain-key = {kind = "offset", start = 1, offset = 11}')
    assert text == "t.toml: by_path.plain-key.offset: 11 must be <= 10"


def test_a_refused_table_key_is_named_once_with_the_validators_sentence():
    assert table_message('[by_name]\n"x y" = 1.0') == "t.toml: by_name.\"x y\": 'x y' is not a name"


class Tuned(TomlModel):
    # an optional tagged union nests the union in Optional: its key paths stay the file's
    fault: Annotated[Union[Freeze, Offset], Field(discriminator="kind")] | None = None


def test_optional_tagged_union_keeps_the_key_path_and_the_allowed_keys():
    with pytest.raises(KeyError) as info:
        validate_file(Tuned, tomllib.loads('[fault]\nkind = "freeze"\nstart = 1\nstrat = 2'),
                      "tuned.toml", error=KeyError)
    assert info.value.args[0] == ("tuned.toml: fault.strat: unknown key (did you mean 'start'?; "
                                  "allowed: kind, start)")


class Machine(TomlModel):
    Ls: float
    Lm: float

    @model_validator(mode="after")
    def _leakage(self) -> "Machine":
        if not self.Lm < self.Ls:
            raise ProblemAt("Lm", f"{self.Lm:g} H must be < Ls = {self.Ls:g} H")
        return self


class Drive(TomlModel):
    machine: Machine
    limit: float = 1.0

    @model_validator(mode="after")
    def _limit(self) -> "Drive":
        if self.limit > self.machine.Ls:
            raise ProblemAt(("machine", "Ls"), f"must be >= limit = {self.limit:g}")
        return self


def test_a_table_validator_names_the_key_at_fault_with_problem_at():
    def refusal(text):
        with pytest.raises(KeyError) as info:
            validate_file(Drive, tomllib.loads(text), "drive.toml", error=KeyError)
        return info.value.args[0]

    assert refusal("[machine]\nLs = 2\nLm = 3") == "drive.toml: machine.Lm: 3 H must be < Ls = 2 H"
    # from the top-level table, a path two keys deep
    assert refusal("limit = 5\n[machine]\nLs = 2\nLm = 1") == "drive.toml: machine.Ls: must be >= limit = 5"
    # a file that keeps both rules passes
    assert validate_file(Drive, tomllib.loads("[machine]\nLs = 2\nLm = 1"), "drive.toml").machine.Lm == 1
