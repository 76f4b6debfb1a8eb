"""Requirements on a run's results (``[[expect]]`` tables), their verdicts, JUnit XML.

This is the shared *test* contract, next to the wire contract: a requirement
file is written once and checked against a bench run (``drive-emulator
bench``, KPIs of ``report.json`` and the trace) or a replay (``drive-ecu
replay --expect``, KPIs of ``replay.json``). The two nodes share only
``dbc/``, so the grammar, the evaluation and the output formats live here,
once; each side brings its own :class:`KpiCatalogue` (the names it can
measure, with unit, meaning and how to measure them): ``emulator.verdicts``
for the bench, ``controller.replay_expect`` for the replay. Pure: numbers
and strings in, verdicts out; no files, no clock, no cantools.

A requirement is one TOML table::

    [[expect]]
    check = "detection_latency <= 0.050"   # the requirement, grammar below
    comment = "the paper: detection within 50 ms"   # optional, shown with the verdict

Grammar of ``check`` (spaces are free; names are case-sensitive)::

    check      = comparison | never
    comparison = left OP right [TOL]
    left       = kpi [ "-" kpi ]               a KPI, or the difference of two
    right      = literal | kpi                 a value, or another KPI
    kpi        = NAME [ "(" t0 "," t1 ")" ]     windowed KPIs need the window
    never      = "never" COLUMN OP literal [ "during" "(" t0 "," t1 ")" ]
    OP         = "<=" | "<" | ">=" | ">" | "==" | "!="
    TOL        = ("±" | "+-") NUMBER           only with == and !=: |a - b| <= TOL
    literal    = NUMBER | "-" NUMBER | STRING ("..." or '...') | true | false

Examples::

    detection_latency <= 0.050
    false_alarms == 0
    speed_error_mean_rpm(5, 6) <= 1
    speed_std_rpm(12, 18) < speed_std_rpm(10, 12)
    switch_time - alarm_time == 2.0 ± 0.002
    never state == "SAFE_STATE"
    never alarm == 1 during (0, 10)

Windows are ``[t0, t1)`` in seconds of scenario time. A ``never`` check
holds when no row of the trace column in the window (the whole trace without
one) meets the condition; rows the run did not fill (NaN) are not looked at.
A string literal against a column names a value of its value table
(``"SAFE_STATE"`` is the EcuState code 3 of drive.dbc).

Outcomes: a requirement *passes* when the measured values satisfy it; it
*fails* when they do not, and also when a KPI it needs is missing from the
run (no alarm at all gives no ``detection_latency``: that is a failure with
the reason "KPI missing: ...", never a pass).

Refusals: an unknown KPI or column name, an unknown operator, a window on a
KPI that takes none (or none on one that needs it), a tolerance with an
ordering operator, a string against a numeric KPI: each raises
:class:`RequirementError` with one line naming the file and the table
(``paper-test2.toml: expect[2].check: unknown KPI 'detection_latncy'
(closest: detection_latency)``), before anything runs.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import operator
import re
import xml.etree.ElementTree as ET
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from dbc.errors import DbcError

__all__ = [
    "OPERATORS",
    "ColumnSpec",
    "KpiCatalogue",
    "KpiRef",
    "KpiSpec",
    "Requirement",
    "RequirementError",
    "Verdict",
    "catalogue_markdown",
    "evaluate",
    "junit_xml",
    "parse_check",
    "parse_expect",
    "verdicts_table",
    "verdicts_to_json",
]

#: comparison operators of the grammar
OPERATORS: Mapping[str, Callable[[Any, Any], bool]] = {
    "<=": operator.le, "<": operator.lt, ">=": operator.ge, ">": operator.gt,
    "==": operator.eq, "!=": operator.ne,
}

#: operators that order their operands (no strings, no tolerance)
_ORDERING = frozenset({"<=", "<", ">=", ">"})


class RequirementError(DbcError, ValueError):
    """A requirement that cannot be checked; ``str()`` is one line naming file and table."""


# ------------------------------------------------------------------ data classes


@dataclass(frozen=True)
class KpiRef:
    """A KPI as a requirement names it.

    Attributes
    ----------
    name : str
        Catalogue name (``"speed_std_rpm"``).
    window : tuple of float or None
        ``(t0, t1)``, s of scenario time, for a windowed KPI; None otherwise.
    """

    name: str
    window: tuple[float, float] | None = None

    def __str__(self) -> str:
        return self.name if self.window is None else f"{self.name}({_g(self.window[0])}, {_g(self.window[1])})"


@dataclass(frozen=True)
class Requirement:
    """One ``[[expect]]`` table, parsed.

    Attributes
    ----------
    kpi : str
        The KPI on the left (for ``never``: the trace column).
    op : str
        One of :data:`OPERATORS`.
    value : float, str, bool or KpiRef
        The right side: a literal, or another KPI to compare with.
    tolerance : float
        With ``==`` / ``!=``: the comparison is ``|left - right| <= tolerance``
        (resp. ``>``); 0 otherwise. Unit of the KPI.
    window : tuple of float or None
        Window ``(t0, t1)`` (s) of the left KPI, or of the ``never`` check.
    never : bool
        A ``never COLUMN OP value`` check over a trace column.
    expr : str
        The ``check`` text as written.
    comment : str
        The table's ``comment``.
    minus : KpiRef or None
        The left side is ``kpi - minus`` (``switch_time - alarm_time``).
    """

    kpi: str
    op: str
    value: float | str | bool | KpiRef
    tolerance: float = 0.0
    window: tuple[float, float] | None = None
    never: bool = False
    expr: str = ""
    comment: str = ""
    minus: KpiRef | None = None

    @property
    def left(self) -> KpiRef:
        """The left KPI with its window."""
        return KpiRef(self.kpi, self.window)


@dataclass(frozen=True)
class Verdict:
    """The outcome of one requirement on one run.

    Attributes
    ----------
    requirement : Requirement
    measured : float, str or None
        The left side as measured (for ``never``: the number of rows that met
        the condition); None when a KPI it needs is missing.
    passed : bool
    reason : str
        Why it failed (``"KPI missing: no alarm after the fault onset"``,
        ``"measured 0.3 > 0.05"``), or what was compared when it passed.
    reference : float, str or None
        What the left side was compared with: the literal, or the right
        KPI as measured.
    unit : str
        Unit of the measured value.
    """

    requirement: Requirement
    measured: float | str | None
    passed: bool
    reason: str
    reference: float | str | None = None
    unit: str = ""


@dataclass(frozen=True)
class KpiSpec:
    """A KPI a catalogue can measure.

    Attributes
    ----------
    name : str
        Name used in requirements.
    unit : str
        Unit of the value (``"s"``, ``"rpm"``, ``"count"``, ``"fraction"``, ``""``).
    meaning : str
        One line: what it is and where it comes from.
    measure : callable
        ``measure(report) -> value | None`` for a plain KPI;
        ``measure(cols, t0, t1) -> value | None`` for a windowed one. None
        means missing.
    windowed : bool
        Needs a window ``(t0, t1)``.
    kind : str
        ``"number"`` or ``"text"``.
    missing : str
        What a missing value means, for the verdict's reason.
    """

    name: str
    unit: str
    meaning: str
    measure: Callable[..., Any]
    windowed: bool = False
    kind: str = "number"
    missing: str = "not in the results"


@dataclass(frozen=True)
class ColumnSpec:
    """A trace column ``never`` checks can look at.

    Attributes
    ----------
    name : str
    unit : str
    meaning : str
    names : Mapping[str, float]
        Value table: name -> value (``{"SAFE_STATE": 3, ...}``); empty if none.
    """

    name: str
    unit: str
    meaning: str
    names: Mapping[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class KpiCatalogue:
    """What one kind of run can measure.

    Attributes
    ----------
    subject : str
        What the KPIs are of (``"bench run"``, ``"replay"``), for messages.
    kpis : tuple of KpiSpec
    columns : tuple of ColumnSpec
        Trace columns for ``never`` checks; empty when the run has no trace.
    """

    subject: str
    kpis: tuple[KpiSpec, ...]
    columns: tuple[ColumnSpec, ...] = ()

    def kpi(self, name: str) -> KpiSpec | None:
        return next((k for k in self.kpis if k.name == name), None)

    def column(self, name: str) -> ColumnSpec | None:
        return next((c for c in self.columns if c.name == name), None)


# ------------------------------------------------------------------ parsing

_TOKEN = re.compile(r"""
    (?P<space>\s+)
  | (?P<tol>±|\+-)
  | (?P<number>(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)
  | (?P<string>"[^"]*"|'[^']*')
  | (?P<name>[A-Za-z_][A-Za-z0-9_.]*)
  | (?P<op>[<>=!]+)
  | (?P<punct>[(),\-])
""", re.VERBOSE)


@dataclass(frozen=True)
class _Tok:
    kind: str
    text: str
    pos: int


def _tokens(text: str) -> list[_Tok]:
    out, pos = [], 0
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if m is None:
            raise _Refusal(f"cannot read {text[pos:]!r} at column {pos + 1}")
        if m.lastgroup != "space":
            out.append(_Tok(m.lastgroup, m.group(), pos))
        pos = m.end()
    return out


class _Refusal(Exception):
    """A problem in one check; the caller adds file and table."""


class _Reader:
    """Recursive descent over the tokens of one check (the grammar of the module docstring)."""

    def __init__(self, text: str, catalogue: KpiCatalogue, span: tuple[float, float] | None):
        self.text = text
        self.toks = _tokens(text)
        self.i = 0
        self.cat = catalogue
        self.span = span

    def peek(self, k: int = 0) -> _Tok | None:
        j = self.i + k
        return self.toks[j] if j < len(self.toks) else None

    def take(self) -> _Tok:
        tok = self.peek()
        if tok is None:
            raise _Refusal("ends too early")
        self.i += 1
        return tok

    def expect(self, text: str, what: str) -> None:
        tok = self.peek()
        if tok is None or tok.text != text:
            got = "the end" if tok is None else repr(tok.text)
            raise _Refusal(f"expected {what}, found {got}")
        self.i += 1

    def requirement(self) -> Requirement:
        first = self.peek()
        if first is None:
            raise _Refusal("empty check")
        if first.kind == "name" and first.text == "never":
            self.i += 1
            req = self.never()
        else:
            req = self.comparison()
        rest = self.peek()
        if rest is not None:
            raise _Refusal(f"unexpected {rest.text!r} at column {rest.pos + 1}")
        return req

    # -- pieces

    def number(self) -> float:
        sign = 1.0
        if self.peek() is not None and self.peek().text == "-":
            self.i += 1
            sign = -1.0
        tok = self.take()
        if tok.kind != "number":
            raise _Refusal(f"expected a number, found {tok.text!r}")
        value = float(tok.text)
        if not math.isfinite(value):
            raise _Refusal(f"{tok.text} is not a finite number")
        return sign * value

    def window(self) -> tuple[float, float]:
        self.expect("(", "'(' of a window (t0, t1)")
        t0 = self.number()
        self.expect(",", "',' between t0 and t1")
        t1 = self.number()
        self.expect(")", "')' closing the window")
        if not t1 > t0:
            raise _Refusal(f"window ({_g(t0)}, {_g(t1)}): t1 must be after t0")
        if self.span is not None and (t0 < self.span[0] - 1e-9 or t1 > self.span[1] + 1e-9):
            raise _Refusal(f"window ({_g(t0)}, {_g(t1)}) s is outside the run "
                           f"[{_g(self.span[0])}, {_g(self.span[1])}] s")
        return (t0, t1)

    def operator(self) -> str:
        tok = self.peek()
        if tok is None:
            raise _Refusal(f"no operator (operators: {', '.join(OPERATORS)})")
        if tok.kind != "op" or tok.text not in OPERATORS:
            raise _Refusal(f"unknown operator {tok.text!r} (operators: {', '.join(OPERATORS)})")
        self.i += 1
        return tok.text

    def unknown_kpi(self, name: str) -> _Refusal:
        names = [k.name for k in self.cat.kpis]
        close = difflib.get_close_matches(name, names, n=1)
        hint = f"closest: {close[0]}" if close else f"KPIs of a {self.cat.subject}: {', '.join(names)}"
        return _Refusal(f"unknown KPI {name!r} ({hint})")

    def kpi(self) -> tuple[KpiRef, KpiSpec]:
        tok = self.take()
        if tok.kind != "name":
            raise _Refusal(f"expected a KPI name, found {tok.text!r}")
        spec = self.cat.kpi(tok.text)
        if spec is None:
            raise self.unknown_kpi(tok.text)
        has_window = self.peek() is not None and self.peek().text == "("
        if spec.windowed and not has_window:
            raise _Refusal(f"{spec.name} needs a window: {spec.name}(t0, t1), s")
        if has_window and not spec.windowed:
            raise _Refusal(f"{spec.name} takes no window")
        return KpiRef(spec.name, self.window() if has_window else None), spec

    def literal(self) -> float | str | bool:
        tok = self.peek()
        if tok is None:
            raise _Refusal("no value after the operator")
        if tok.kind == "string":
            self.i += 1
            return tok.text[1:-1]
        if tok.kind == "name" and tok.text in ("true", "false"):
            self.i += 1
            return tok.text == "true"
        return self.number()

    def tolerance(self, op: str) -> float:
        tok = self.peek()
        if tok is None or tok.kind != "tol":
            return 0.0
        self.i += 1
        if op in _ORDERING:
            raise _Refusal(f"a tolerance ({tok.text}) goes with == or !=, not {op}")
        tol = self.number()
        if tol < 0.0:
            raise _Refusal(f"tolerance must be >= 0, not {_g(tol)}")
        return tol

    def comparison(self) -> Requirement:
        left, lspec = self.kpi()
        minus = None
        if self.peek() is not None and self.peek().text == "-":
            self.i += 1
            minus, mspec = self.kpi()
            if lspec.kind != "number" or mspec.kind != "number":
                raise _Refusal(f"{left.name} - {minus.name}: only numeric KPIs subtract")
        op = self.operator()
        tok = self.peek()
        if tok is not None and tok.kind == "name" and tok.text not in ("true", "false"):
            right, rspec = self.kpi()
            if rspec.kind != lspec.kind:
                raise _Refusal(f"{right.name} is {rspec.kind}, {left.name} is {lspec.kind}")
            value: float | str | bool | KpiRef = right
        else:
            value = self.literal()
            self.check_literal(lspec.name, lspec.kind, op, value)
        tol = self.tolerance(op)
        if tol and lspec.kind != "number":
            raise _Refusal(f"{left.name} is text: a tolerance needs numbers")
        return Requirement(kpi=left.name, op=op, value=value, tolerance=tol, window=left.window,
                           expr=self.text, minus=minus)

    def check_literal(self, name: str, kind: str, op: str, value: Any) -> None:
        if kind == "number" and isinstance(value, str):
            raise _Refusal(f"{name} is a number, not comparable with the string {value!r}")
        if kind == "text" and not isinstance(value, str):
            raise _Refusal(f"{name} is text: compare it with a string (\"...\")")
        if kind == "text" and op in _ORDERING:
            raise _Refusal(f"{name} is text: only == and != apply")

    def never(self) -> Requirement:
        tok = self.take()
        if tok.kind != "name":
            raise _Refusal(f"expected a trace column after 'never', found {tok.text!r}")
        col = self.cat.column(tok.text)
        if col is None:
            names = [c.name for c in self.cat.columns]
            if not names:
                raise _Refusal(f"a {self.cat.subject} has no trace columns for 'never' checks")
            close = difflib.get_close_matches(tok.text, names, n=1)
            hint = f"closest: {close[0]}" if close else f"columns: {', '.join(names)}"
            raise _Refusal(f"unknown trace column {tok.text!r} ({hint})")
        op = self.operator()
        value = self.literal()
        if isinstance(value, str) and value not in col.names:
            known = ", ".join(col.names) if col.names else "none: compare with a number"
            raise _Refusal(f"{value!r} is not a value of {col.name} (names: {known})")
        tol = self.tolerance(op)
        window = None
        tok = self.peek()
        if tok is not None and tok.text == "during":
            self.i += 1
            window = self.window()
        return Requirement(kpi=col.name, op=op, value=value, tolerance=tol, window=window,
                           never=True, expr=self.text)


def parse_check(text: str, catalogue: KpiCatalogue,
                span: tuple[float, float] | None = None) -> Requirement:
    """Parse one ``check`` string.

    Parameters
    ----------
    text : str
        The requirement (grammar in the module docstring).
    catalogue : KpiCatalogue
        The KPIs and columns the run offers.
    span : tuple of float, optional
        ``(t_start, t_end)`` of the run, s: windows outside it are refused.

    Raises
    ------
    RequirementError
        With the problem, without file and table (see :func:`parse_expect`).
    """
    try:
        return _Reader(text, catalogue, span).requirement()
    except _Refusal as exc:
        raise RequirementError(str(exc)) from None


def parse_expect(tables: Any, file: str, catalogue: KpiCatalogue,
                 span: tuple[float, float] | None = None) -> tuple[Requirement, ...]:
    """The ``[[expect]]`` tables of a file as requirements.

    Parameters
    ----------
    tables : list of dict
        What ``tomllib`` read under ``expect``.
    file : str
        File name for the messages.
    catalogue, span
        As for :func:`parse_check`.

    Raises
    ------
    RequirementError
        One line: ``FILE: expect[i].KEY: problem``.
    """
    if not isinstance(tables, list) or not all(isinstance(t, dict) for t in tables):
        raise RequirementError(f"{file}: expect: must be an array of tables ([[expect]])")
    out = []
    for i, tbl in enumerate(tables):
        where = f"{file}: expect[{i}]"
        for key in tbl:
            if key not in ("check", "comment"):
                raise RequirementError(f"{where}.{key}: unknown key (allowed: check, comment)")
        check = tbl.get("check")
        if not isinstance(check, str):
            what = "missing" if check is None else f"must be a string, not {type(check).__name__}"
            raise RequirementError(f"{where}.check: {what}")
        comment = tbl.get("comment", "")
        if not isinstance(comment, str):
            raise RequirementError(f"{where}.comment: must be a string")
        try:
            req = parse_check(check, catalogue, span)
        except RequirementError as exc:
            raise RequirementError(f"{where}.check: {exc}") from None
        out.append(dataclasses.replace(req, comment=comment))
    return tuple(out)


# ------------------------------------------------------------------ evaluation


class _Missing(Exception):
    pass


def _measure(ref: KpiRef, cat: KpiCatalogue, report: Mapping[str, Any],
             cols: Mapping[str, Any]) -> float | str:
    spec = cat.kpi(ref.name)
    if spec is None:  # a requirement parsed against another catalogue
        raise _Missing(f"{ref.name} is not a KPI of a {cat.subject}")
    try:
        value = spec.measure(cols, *ref.window) if spec.windowed else spec.measure(report)
    except (KeyError, TypeError, IndexError):
        value = None  # the results lack the part this KPI reads
    if isinstance(value, bool):
        value = float(value)
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        raise _Missing(f"KPI missing: {ref}: {spec.missing}")
    return value if isinstance(value, str) else float(value)


def _compare(a: Any, op: str, b: Any, tol: float) -> bool:
    if isinstance(b, bool):
        b = float(b)
    if tol > 0.0 and not isinstance(a, str):
        close = abs(a - b) <= tol
        return close if op == "==" else not close
    return bool(OPERATORS[op](a, b))


def _never(req: Requirement, cat: KpiCatalogue, cols: Mapping[str, Any]) -> Verdict:
    import numpy as np

    spec = cat.column(req.kpi)
    unit = "periods"
    if spec is None or req.kpi not in cols or "t" not in cols:
        return Verdict(req, None, False, f"KPI missing: the trace has no column {req.kpi!r}",
                       unit=unit)
    t = np.asarray(cols["t"], dtype=float)
    x = np.asarray(cols[req.kpi], dtype=float)
    rows = np.isfinite(x)
    if req.window is not None:
        rows &= (t >= req.window[0]) & (t < req.window[1])
    if not rows.any():
        return Verdict(req, None, False, f"KPI missing: no {req.kpi} rows "
                       f"{_span_text(req.window)} in the trace", unit=unit)
    value = spec.names[req.value] if isinstance(req.value, str) else float(req.value)
    if req.tolerance > 0.0:
        close = np.abs(x - value) <= req.tolerance
        hit = close if req.op == "==" else ~close
    else:
        hit = OPERATORS[req.op](x, value)
    hit &= rows
    n = int(np.count_nonzero(hit))
    if n:
        first = float(t[np.argmax(hit)])
        return Verdict(req, float(n), False, f"{req.kpi} {req.op} {req.value!s} at t = {first:.6g} s "
                       f"({n} periods {_span_text(req.window)})", reference=_plain(req.value),
                       unit=unit)
    return Verdict(req, 0.0, True, f"in none of {int(rows.sum())} periods {_span_text(req.window)}",
                   reference=_plain(req.value), unit=unit)


def evaluate(requirements: Sequence[Requirement], catalogue: KpiCatalogue,
             report: Mapping[str, Any], cols: Mapping[str, Any]) -> list[Verdict]:
    """Check each requirement against one run's results.

    Parameters
    ----------
    requirements : sequence of Requirement
    catalogue : KpiCatalogue
        How each KPI is measured.
    report : Mapping
        The run's results (``report.json`` or ``replay.json`` as a dict).
    cols : Mapping[str, numpy.ndarray]
        Trace columns (``t`` in s and the others), for windowed KPIs and
        ``never`` checks; may be empty.

    Returns
    -------
    list of Verdict
        One per requirement, in order. A missing KPI fails.
    """
    out = []
    for req in requirements:
        if req.never:
            out.append(_never(req, catalogue, cols))
            continue
        spec = catalogue.kpi(req.kpi)
        unit = spec.unit if spec is not None else ""
        try:
            a = _measure(req.left, catalogue, report, cols)
            if req.minus is not None:
                a = a - _measure(req.minus, catalogue, report, cols)
            b = (_measure(req.value, catalogue, report, cols) if isinstance(req.value, KpiRef)
                 else req.value)
        except _Missing as exc:
            out.append(Verdict(req, None, False, str(exc), unit=unit))
            continue
        ok = _compare(a, req.op, b, req.tolerance)
        text = _relation(a, req.op, b, req.tolerance, ok)
        if isinstance(req.value, KpiRef):
            text += f" (right: {req.value})"
        out.append(Verdict(req, a, ok, text, reference=_plain(b), unit=unit))
    return out


#: what a failed comparison says about the two sides
_NEGATION = {"<=": ">", "<": ">=", ">=": "<", ">": "<=", "==": "!=", "!=": "=="}


def _relation(a: Any, op: str, b: Any, tol: float, ok: bool) -> str:
    """The measured relation in words: ``0.3 > 0.05``, ``2.0004 within ± 0.002 of 2``."""
    if tol > 0.0 and not isinstance(a, str):
        within = abs(a - b) <= tol
        if within:
            return f"{_g(a)} within ± {_g(tol)} of {_g(b)}"
        return f"{_g(a)} is {_g(abs(a - b))} from {_g(b)}, beyond ± {_g(tol)}"
    return f"{_g(a)} {op if ok else _NEGATION[op]} {_g(b)}"


def _plain(x: Any) -> float | str | None:
    if isinstance(x, KpiRef):
        return str(x)
    if isinstance(x, bool):
        return float(x)
    return x


def _span_text(window: tuple[float, float] | None) -> str:
    return "in the whole trace" if window is None else f"in [{_g(window[0])}, {_g(window[1])}) s"


def _g(x: Any) -> str:
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, float):
        return f"{x:.6g}"
    if isinstance(x, str):
        return repr(x)
    return str(x)


# ------------------------------------------------------------------ outputs


def verdicts_table(verdicts: Sequence[Verdict]) -> str:
    """Plain-text table for the console: one line per requirement, then a summary line."""
    if not verdicts:
        return "requirements: none"
    rows = []
    for i, v in enumerate(verdicts):
        unit = f" {v.unit}" if v.unit and v.unit != "count" else ""
        measured = "-" if v.measured is None else f"{_g(v.measured)}{unit}"
        rows.append((str(i), "PASS" if v.passed else "FAIL", v.requirement.expr, measured, v.reason))
    head = ("#", "verdict", "requirement", "measured", "why")
    widths = [max(len(r[j]) for r in [head, *rows]) for j in range(4)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(head[:4], widths)) + "  " + head[4]]
    lines += ["  ".join(c.ljust(w) for c, w in zip(r[:4], widths)) + "  " + r[4] for r in rows]
    failed = sum(not v.passed for v in verdicts)
    lines.append(f"requirements: {len(verdicts) - failed} passed, {failed} failed "
                 f"of {len(verdicts)}")
    return "\n".join(lines)


def _requirement_json(r: Requirement) -> dict[str, Any]:
    return {
        "check": r.expr, "comment": r.comment, "kpi": r.kpi, "op": r.op,
        "value": _plain(r.value), "tolerance": r.tolerance,
        "window": list(r.window) if r.window else None, "never": r.never,
        "minus": str(r.minus) if r.minus else None,
    }


def verdicts_to_json(verdicts: Sequence[Verdict]) -> dict[str, Any]:
    """``verdicts.json``: ``passed`` (all), counts, and one entry per requirement."""
    failed = sum(not v.passed for v in verdicts)
    return {
        "passed": failed == 0,
        "total": len(verdicts),
        "failed": failed,
        "verdicts": [
            {"requirement": _requirement_json(v.requirement), "passed": v.passed,
             "measured": v.measured, "unit": v.unit, "reference": v.reference,
             "reason": v.reason}
            for v in verdicts
        ],
    }


def junit_xml(verdicts: Sequence[Verdict], suite_name: str) -> str:
    """JUnit XML: one ``testsuite`` named *suite_name*, one ``testcase`` per requirement.

    A failed requirement carries a ``failure`` element whose ``message`` is
    the verdict's reason; the comment goes to ``system-out``.
    """
    failed = sum(not v.passed for v in verdicts)
    root = ET.Element("testsuites", tests=str(len(verdicts)), failures=str(failed))
    suite = ET.SubElement(root, "testsuite", name=suite_name, tests=str(len(verdicts)),
                          failures=str(failed), errors="0", skipped="0")
    for i, v in enumerate(verdicts):
        case = ET.SubElement(suite, "testcase", classname=suite_name,
                             name=f"[{i}] {v.requirement.expr}")
        if not v.passed:
            failure = ET.SubElement(case, "failure", message=v.reason, type="RequirementFailed")
            failure.text = (f"{v.requirement.expr}\nmeasured: "
                            f"{'-' if v.measured is None else _g(v.measured)} {v.unit}\n{v.reason}")
        out = v.reason + (f"\n{v.requirement.comment}" if v.requirement.comment else "")
        ET.SubElement(case, "system-out").text = out
    ET.indent(root)
    return ET.tostring(root, encoding="unicode", xml_declaration=True) + "\n"


def catalogue_markdown(catalogue: KpiCatalogue) -> str:
    """The catalogue's KPIs (and its ``never`` columns, if any) as markdown tables."""
    lines = ["| KPI | unit | meaning |", "|---|---|---|"]
    for k in catalogue.kpis:
        name = f"{k.name}(t0, t1)" if k.windowed else k.name
        lines.append(f"| `{name}` | {k.unit or '-'} | {k.meaning} |")
    if catalogue.columns:
        lines += ["", "| column (`never`) | unit | meaning | value names |", "|---|---|---|---|"]
        for c in catalogue.columns:
            names = ", ".join(f"{n} = {v:g}" for n, v in c.names.items()) or "-"
            lines.append(f"| `{c.name}` | {c.unit or '-'} | {c.meaning} | {names} |")
    return "\n".join(lines)
