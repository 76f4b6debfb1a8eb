"""Typed models of the bench's TOML files (scenario, preset, replay map, campaign).

Each file kind is a pydantic model built on :class:`TomlModel`; pydantic does
the checking and publishes the JSON Schema that TOML editors (Taplo, Even
Better TOML) use to complete and check a file. What this module adds is the
bench's one-line error style, which pydantic's own report does not have::

    paper-test2.toml: faults[1].start: 7.5 s is outside the run [-0.5, 6] s
    paper-test2.toml: faults[0].kindd: unknown key (did you mean 'kind'?; allowed: kind, ...)

that is the file, the key path as written in TOML, and what was expected.
The two nodes share only ``dbc/``, so the model base and the message
formatting live here and each node's loader raises its own error type.
"""

from __future__ import annotations

import datetime
import difflib
import json
import re
import types
import typing
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Discriminator, Tag, ValidationError

__all__ = ["TomlModel", "ProblemAt", "validate_file", "problems", "json_schema", "toml_type_name",
           "key_path_type", "toml_key"]


class TomlModel(BaseModel):
    """Base of every file model: unknown keys refused, no type coercion, immutable.

    ``strict`` keeps TOML's types: a string ``"3"`` is not a number and
    ``true`` is not 1 (an integer is still accepted where a float is
    expected, as TOML users write ``duration = 6``).
    """

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True,
                              allow_inf_nan=False, validate_default=False)


class ProblemAt(ValueError):
    """A validator's problem at a key below the value it validates.

    A rule across keys (``stop`` after ``start``) is checked where both are
    known, on the table that holds them; raising ``ProblemAt(("stop",), text)``
    there names ``faults[0].stop`` in the message, not the whole table.

    Parameters
    ----------
    loc : key path below the validated value, as pydantic writes locations
        (``("t", 1)`` for ``t[1]``), or one key (``"Lm"``).
    text : what was expected.
    """

    def __init__(self, loc: str | typing.Iterable[str | int], text: str) -> None:
        super().__init__(text)
        self.loc = (loc,) if isinstance(loc, str) else tuple(loc)


M = typing.TypeVar("M", bound=BaseModel)


def validate_file(model: type[M], data: Any, source: Path | str,
                  error: type[Exception] = ValueError, context: dict[str, Any] | None = None) -> M:
    """*data* (a parsed TOML document) as *model*, or *error* with one line.

    Parameters
    ----------
    model : the file's model class.
    data : the document, as :func:`tomllib.loads` returns it.
    source : the file (its name starts the message).
    error : the exception type the calling loader raises (a ValueError subclass).
    context : passed to the model's validators (``info.context``), for bounds
        that come from the wire contract or from other keys of the file.

    Raises
    ------
    error
        ``"<file>: <key path>: <what was expected>"`` for the first problem,
        with the count of further problems when there are more.
    """
    name = Path(source).name
    try:
        return model.model_validate(data, context=context)
    except ValidationError as exc:
        lines = problems(exc, model)
        more = f" (and {len(lines) - 1} more problem{'s' if len(lines) > 2 else ''})" if len(lines) > 1 else ""
        raise error(f"{name}: {lines[0]}{more}") from None


def problems(exc: ValidationError, model: type[BaseModel]) -> list[str]:
    """Every problem of *exc* as ``"<key path>: <text>"`` (no key path for the whole file)."""
    out = []
    errors = exc.errors(include_url=False)
    # a misspelt key shows as an unknown key and a missing one: the unknown one
    # says more (which key was meant), so it comes first
    errors.sort(key=lambda err: err["type"] != "extra_forbidden")
    for err in errors:
        below = getattr((err.get("ctx") or {}).get("error"), "loc", ())
        path, container = _toml_path(model, tuple(err["loc"]) + tuple(below))
        text = _text(err, container)
        out.append(f"{path}: {text}" if path else text)
    # one problem per key: a union reports each member it tried under one key
    return list(dict.fromkeys(out))


def json_schema(model: type[BaseModel], title: str, description: str) -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of *model*, as ``docs/schema/`` publishes it."""
    schema = model.model_json_schema(mode="validation")
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": title,
            "description": description, **{k: v for k, v in schema.items() if k != "title"}}


def toml_type_name(value: Any) -> str:
    """A TOML user's name for the type of *value*: table, array, string, ..."""
    if isinstance(value, bool):
        return "true/false"
    if isinstance(value, int):
        return "an integer"
    if isinstance(value, float):
        return "a float"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, list):
        return "an array"
    if isinstance(value, (datetime.date, datetime.time)):
        return "a date/time"
    return type(value).__name__


# -- key paths -----------------------------------------------------------------

def _toml_path(model: type[BaseModel], loc: tuple[Any, ...]) -> tuple[str, Any]:
    """*loc* as a TOML key path (``faults[1].start``), and the type holding its last key.

    pydantic's location also names the member a union tried (a tag value or a
    class name); those steps are not keys of the file and are left out. The
    holding type is what an unknown key is compared against.
    """
    parts: list[str] = []
    tp: Any = model
    holder: Any = None
    for step in loc:
        if step == "[key]":
            # the problem is the table's key itself (already the path's last step)
            continue
        tp = _unwrap(tp)
        member = _union_member(tp, step)
        if member is not None:
            tp = member
            continue
        holder = tp
        if isinstance(step, int):
            parts.append(f"[{step}]")
            tp = _item_type(tp)
        else:
            key = _toml_key(str(step))
            parts.append(f".{key}" if parts else key)
            tp = _field_type(tp, step)
    return "".join(parts), holder


_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")


def _toml_key(key: str) -> str:
    """*key* as TOML writes it in a dotted key: bare, or quoted when it is not a bare key.

    A table keyed by paths (a campaign's ``"motor.j"``) would otherwise read
    as nested keys (``sample.motor.j`` instead of ``sample."motor.j"``).
    """
    return key if _BARE_KEY.fullmatch(key) else json.dumps(key, ensure_ascii=False)


def _unwrap(tp: Any) -> Any:
    while typing.get_origin(tp) is typing.Annotated:
        tp = typing.get_args(tp)[0]
    return tp


def _union_args(tp: Any) -> tuple[Any, ...]:
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        # flattened: an optional tagged union (``Annotated[A | B, ...] | None``) nests one
        out: list[Any] = []
        for arg in typing.get_args(tp):
            arg = _unwrap(arg)
            out.extend(_union_args(arg) or (arg,))
        return tuple(out)
    return ()


def _union_member(tp: Any, step: Any) -> Any:
    """The member of union *tp* that *step* names (a tag value or a type name), or None."""
    args = _union_args(tp)
    if not args or not isinstance(step, str):
        return None
    for arg in args:
        name = getattr(arg, "__name__", None) or str(arg)
        if step == name:
            return arg
        if isinstance(arg, type) and issubclass(arg, BaseModel):
            for field in arg.model_fields.values():
                ann = _unwrap(field.annotation)
                if typing.get_origin(ann) is Literal and step in typing.get_args(ann):
                    return arg
    if step in ("function-after", "function-before", "function-wrap", "function-plain"):
        return tp
    return None


def _item_type(tp: Any) -> Any:
    args = typing.get_args(tp)
    origin = typing.get_origin(tp)
    if origin in (list, tuple, typing.Sequence) and args:
        return args[0]
    return Any


def _field_type(tp: Any, key: str) -> Any:
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        for name, field in tp.model_fields.items():
            if key in (name, field.alias):
                return field.annotation
        return Any
    if typing.get_origin(tp) in (dict, typing.Mapping) and typing.get_args(tp):
        return typing.get_args(tp)[1]
    return Any


def _known_keys(holder: Any) -> list[str]:
    if isinstance(holder, _AnyOf):
        return list(dict.fromkeys(k for table in holder.tables for k in _known_keys(table)))
    holder = _unwrap(holder)
    if isinstance(holder, type) and issubclass(holder, BaseModel):
        return [field.alias or name for name, field in holder.model_fields.items()]
    return []


# -- walking a key path through a model ------------------------------------------

def key_path_type(model: type[BaseModel], path: typing.Sequence[str | int], document: Any = None,
                  name: str = "the file") -> Any:
    """The annotation of the key *path* names in files of *model*, or ProblemAt at the bad key.

    A campaign's axis (``motor.j``, ``faults[0].sigma``) names a key of a
    scenario or preset file; this checks that the key exists in the model
    before any file is built from it. Table keys are model fields (by alias
    when they have one), ``[i]`` steps go into arrays, any key into a table
    of free keys (``dict[str, V]``); Optional and Annotated are seen through.
    At a tagged table (a discriminated union, ``faults[i]``) the member is the
    one *document*'s table at that place names (its ``kind``, or what a
    callable discriminator picks from it); without a table there, or when
    its tag is unknown, a key of any member is accepted.

    Parameters
    ----------
    model : the file's model class.
    path : the parsed key path (``["faults", 0, "sigma"]``).
    document : the parsed file the path walks through (None: no member choice).
    name : what the file is, for a top-level key ("the scenario").

    Returns
    -------
    The leaf's annotation, with its metadata (bounds, validators), for a
    :class:`pydantic.TypeAdapter`; ``Any`` below a key of no known type.

    Raises
    ------
    ProblemAt
        ``loc`` the path up to the bad step; the text names the key, the
        table it is not in and the closest known key::

            unknown key 'jj' of [motor] (did you mean 'j'?)
    """
    tp: Any = model
    node = document
    walked = ""
    for i, step in enumerate(path):
        tp, label = _pick_member(tp, node)
        if tp is Any:
            return Any
        here = tuple(path[:i + 1])
        if isinstance(step, int):
            item = _array_item(tp, step)
            if item is None:
                args = typing.get_args(tp) if typing.get_origin(tp) is tuple else ()
                what = f"has {len(args)} items" if args else "is not an array"
                raise ProblemAt(here, f"[{step}]: {walked or name} {what}")
            tp = item
        else:
            if isinstance(tp, _AnyOf) or (isinstance(tp, type) and issubclass(tp, BaseModel)):
                field = _model_field(tp, step)
                if field is None:
                    known = _known_keys(tp)
                    close = difflib.get_close_matches(step, known, n=1, cutoff=0.6)
                    hint = (f"did you mean {close[0]!r}?" if close
                            else f"allowed: {', '.join(sorted(known))}")
                    # a table reached by an index is named as the path writes it
                    where = (name if not walked else f"{walked}{label}" if walked.endswith("]")
                             else f"[{walked}]{label}")
                    raise ProblemAt(here, f"unknown key {step!r} of {where} ({hint})")
                tp = field
            elif typing.get_origin(tp) in (dict, typing.Mapping) and typing.get_args(tp):
                tp = typing.get_args(tp)[1]
            else:
                raise ProblemAt(here, f"{step!r}: {walked or name} is not a table")
        walked = f"{walked}[{step}]" if isinstance(step, int) else (f"{walked}.{step}" if walked else step)
        node = _doc_child(node, step)
    return tp


def toml_key(key: str) -> str:
    """*key* as TOML writes it in a dotted key (quoted unless bare): ``"motor.j"`` for a path."""
    return _toml_key(key)


def _strip(tp: Any) -> tuple[Any, list[Any]]:
    """*tp* without Annotated and None, and the metadata seen on the way."""
    meta: list[Any] = []
    while True:
        if typing.get_origin(tp) is typing.Annotated:
            meta.extend(tp.__metadata__)
            tp = typing.get_args(tp)[0]
            continue
        args = typing.get_args(tp)
        if typing.get_origin(tp) in (typing.Union, types.UnionType) and type(None) in args:
            rest = tuple(a for a in args if a is not type(None))
            tp = rest[0] if len(rest) == 1 else typing.Union[rest]  # type: ignore[valid-type]
            continue
        return tp, meta


def _pick_member(tp: Any, node: Any) -> tuple[Any, str]:
    """*tp* seen through; at a union, the member *node* selects (or all, as one Any-free union)."""
    tp, meta = _strip(tp)
    members = typing.get_args(tp) if typing.get_origin(tp) in (typing.Union, types.UnionType) else ()
    if not members:
        return tp, ""
    disc = next((m for m in meta if isinstance(m, Discriminator)
                 or isinstance(getattr(m, "discriminator", None), (str, Discriminator))), None)
    disc = disc if isinstance(disc, Discriminator) or disc is None else disc.discriminator
    tag = None
    if isinstance(node, dict) and isinstance(disc, str):
        tag = node.get(disc)
    elif node is not None and isinstance(disc, Discriminator) and callable(disc.discriminator):
        tag = disc.discriminator(node)
    if tag is not None:
        for member in members:
            inner, mmeta = _strip(member)
            tags = [m.tag for m in mmeta if isinstance(m, Tag)]
            if isinstance(disc, str) and isinstance(inner, type) and issubclass(inner, BaseModel):
                field = _model_field(inner, disc)
                tags += list(typing.get_args(_strip(field)[0])) if field is not None else []
            if tag in tags:
                return inner, f" ({disc} = {tag!r})" if isinstance(disc, str) else ""
    # no member chosen: the keys of every table member (a merged model is not needed,
    # only the key lookup: the first member that has the key decides its type)
    tables = [_strip(m)[0] for m in members]
    if all(isinstance(t, type) and issubclass(t, BaseModel) for t in tables):
        return _AnyOf(tuple(tables)), ""
    return tp, ""


class _AnyOf:
    """Some table models, any of which a key may belong to (a union whose member is unknown)."""

    def __init__(self, tables: tuple[type[BaseModel], ...]) -> None:
        self.tables = tables


def _model_field(tp: Any, key: str) -> Any:
    """The annotation (with its metadata) of *tp*'s field written *key* in a file, or None."""
    if isinstance(tp, _AnyOf):
        for table in tp.tables:
            found = _model_field(table, key)
            if found is not None:
                return found
        return None
    for fname, field in tp.model_fields.items():
        if key == (field.alias or fname):
            return typing.Annotated[(field.annotation, *field.metadata)] if field.metadata \
                else field.annotation
    return None


def _array_item(tp: Any, index: int) -> Any:
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin is tuple and args and args[-1] is not Ellipsis:
        return args[index] if index < len(args) else None
    if origin in (list, tuple, typing.Sequence) and args:
        return args[0]
    if tp is list:
        return Any
    return None


def _doc_child(node: Any, step: str | int) -> Any:
    if isinstance(step, int):
        return node[step] if isinstance(node, list) and step < len(node) else None
    return node.get(step) if isinstance(node, dict) else None


# -- texts ---------------------------------------------------------------------

_TYPE_WORDS = {
    "float_type": "a number", "float_parsing": "a number", "int_type": "an integer",
    "int_from_float": "an integer", "bool_type": "true or false", "string_type": "a string",
    "list_type": "an array", "tuple_type": "an array", "dict_type": "a table",
    "model_type": "a table", "model_attributes_type": "a table",
}


def _text(err: dict[str, Any], holder: Any) -> str:
    kind, ctx, value = err["type"], err.get("ctx") or {}, err.get("input")
    if kind == "missing":
        return "missing"
    if kind == "extra_forbidden":
        key = str(err["loc"][-1]) if err["loc"] else ""
        known = _known_keys(holder)
        close = difflib.get_close_matches(key, known, n=1, cutoff=0.6)
        hint = f"did you mean {close[0]!r}?; " if close else ""
        return f"unknown key ({hint}allowed: {', '.join(sorted(known))})" if known else "unknown key"
    if kind in _TYPE_WORDS:
        return f"must be {_TYPE_WORDS[kind]}, not {toml_type_name(value)}"
    if kind == "finite_number":
        return f"must be finite, not {value}"
    if kind == "literal_error":
        return f"{value!r} is not one of {ctx.get('expected', '')}"
    if kind == "union_tag_invalid":
        return (f"unknown {ctx.get('discriminator', 'kind').strip(chr(39))} {ctx.get('tag')!r} "
                f"(allowed: {ctx.get('expected_tags')})")
    if kind == "union_tag_not_found":
        return f"missing {ctx.get('discriminator', 'kind').strip(chr(39))}"
    bounds = {"greater_than_equal": ">=", "greater_than": ">", "less_than_equal": "<=", "less_than": "<"}
    if kind in bounds:
        limit = next(iter(ctx.values()))
        return f"{value:g} must be {bounds[kind]} {limit:g}" if isinstance(value, (int, float)) \
            else f"must be {bounds[kind]} {limit}"
    if kind == "too_short":
        return f"needs at least {ctx.get('min_length')} item(s), has {ctx.get('actual_length')}"
    if kind == "too_long":
        return f"allows at most {ctx.get('max_length')} item(s), has {ctx.get('actual_length')}"
    if kind in ("value_error", "assertion_error"):
        # a validator's own sentence, without pydantic's "Value error, " prefix
        error = ctx.get("error")
        return str(error) if error is not None else err["msg"]
    return err["msg"][:1].lower() + err["msg"][1:]
