"""The one-line messages of dbc/toml_model.py, on a small model with every shape the file models use."""

from __future__ import annotations

import tomllib
from typing import Annotated, Literal, Union

import pytest
from pydantic import AfterValidator, Discriminator, Field, Tag, field_validator, model_validator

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


# -- key_path_type: a key path (a campaign axis) walked through a model --------------

class Aliased(TomlModel):
    time_constant: float = Field(1.0, alias="tau", ge=0.0)


class Ss(TomlModel):
    A: list[list[float]]


class Tf(TomlModel):
    num: list[float]


def _form(v):
    # callable discriminator, as the preset's LTI tables: which keys the table has
    return "tf" if isinstance(v, dict) and "num" in v else "ss"


class Axes(TomlModel):
    run: Run
    filter: Aliased | None = None
    lti: Annotated[Union[Annotated[Tf, Tag("tf")], Annotated[Ss, Tag("ss")]], Discriminator(_form)]
    gains: dict[str, float] = {}
    pair: tuple[float, str] = (0.0, "")


DOC = {"run": {"duration": 1.0, "faults": [{"kind": "freeze", "start": 0.1},
                                           {"kind": "offset", "start": 0.2, "offset": 1.0}]},
       "lti": {"num": [1.0]}}


def walk(path, document=DOC):
    from dbc.toml_model import key_path_type

    return key_path_type(Axes, path, document, "axes.toml")


def refused(path, document=DOC):
    with pytest.raises(ProblemAt) as info:
        walk(path, document)
    return info.value.loc, str(info.value)


def test_key_path_reaches_the_leaf_annotation_with_its_bounds():
    from pydantic import TypeAdapter, ValidationError

    assert walk(["run", "duration"]) is not None
    # the leaf keeps its metadata: its bound refuses at the axis what the file would
    leaf = TypeAdapter(walk(["filter", "tau"]))
    assert leaf.validate_python(2.0) == 2.0
    with pytest.raises(ValidationError):
        leaf.validate_python(-1.0)
    assert walk(["gains", "anything"]) is float              # a table of free keys
    assert walk(["pair", 1]) is str                          # fixed-length array: its item's type
    assert walk(["run", "faults", 1, "offset"]) is not None  # offset of the base's offset fault


def test_misspelt_key_at_each_depth_names_its_table_and_the_closest_key():
    assert refused(["rnu", "duration"]) == (("rnu",), "unknown key 'rnu' of axes.toml (did you mean 'run'?)")
    assert refused(["run", "duratoin"]) == (("run", "duratoin"),
                                            "unknown key 'duratoin' of [run] (did you mean 'duration'?)")
    # an alias is the file's key; the field's Python name is not
    assert refused(["filter", "time_constant"])[1] == "unknown key 'time_constant' of [filter] (allowed: tau)"
    assert refused(["filter", "tua"])[1] == "unknown key 'tua' of [filter] (did you mean 'tau'?)"


def test_tagged_table_member_is_the_one_the_document_names_there():
    # faults[0] is a freeze in the document: it has no offset, faults[1] has
    assert refused(["run", "faults", 0, "offset"]) == (
        ("run", "faults", 0, "offset"),
        "unknown key 'offset' of run.faults[0] (kind = 'freeze') (allowed: kind, start)")
    assert refused(["run", "faults", 1, "ofset"])[1] == \
        "unknown key 'ofset' of run.faults[1] (kind = 'offset') (did you mean 'offset'?)"
    # the document's kind decides: the same path in a document with an offset there passes
    swapped = {**DOC, "run": {"faults": [{"kind": "offset"}]}}
    assert walk(["run", "faults", 0, "offset"], swapped) is not None
    # no table there (or no document): a key of any member is accepted, a key of none refused
    assert walk(["run", "faults", 5, "offset"]) is not None
    assert refused(["run", "faults", 5, "ofset"], None)[1] == \
        "unknown key 'ofset' of run.faults[5] (did you mean 'offset'?)"
    # a callable discriminator picks by what the table holds
    assert walk(["lti", "num"]) is not None
    assert refused(["lti", "A"])[1] == "unknown key 'A' of [lti] (allowed: num)"
    assert walk(["lti", "A"], {"lti": {"A": [[0.0]]}}) is not None


def test_a_step_into_a_value_that_is_no_table_or_array_is_refused():
    assert refused(["run", "duration", "x"]) == (("run", "duration", "x"), "'x': run.duration is not a table")
    assert refused(["run", 0]) == (("run", 0), "[0]: run is not an array")
    assert refused(["pair", 2])[1] == "[2]: pair has 2 items"
