"""``--keep-bags 'collisions > 0 and model.a < 1'``: a small, safe predicate over a row's columns.

Grammar (never ``eval``): ``expr := conj ('or' conj)*``, ``conj := unary ('and' unary)*``,
``unary := 'not' unary | '(' expr ')' | NAME OP VALUE``; OP is one of ``< <= > >= == !=``, NAME a
column of the table (dotted axis keys included; ``collisions`` is ``collision_count``), VALUE a
number, a quoted string, ``true``, ``false`` or ``null``. A comparison with a missing value (null)
is false, except ``== null`` / ``!= null``.
"""

from __future__ import annotations

import math
import operator
import re
from collections.abc import Callable
from typing import Any

from platoon_ros.errors import InputError
from platoon_ros.untrusted import show

MAX_CHARS = 1000
MAX_DEPTH = 32
ALIASES = {"collisions": "collision_count"}
_OPS = {"<": operator.lt, "<=": operator.le, ">": operator.gt, ">=": operator.ge, "==": operator.eq, "!=": operator.ne}
_TOKEN = re.compile(
    r"\s*(?:(?P<op><=|>=|==|!=|<|>)|(?P<paren>[()])|(?P<num>[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)"
    r"|(?P<str>'[^']*'|\"[^\"]*\")|(?P<name>[A-Za-z_][A-Za-z0-9_.]*))"
)
_LITERALS = {"true": True, "false": False, "null": None}

Predicate = Callable[[dict], bool]


class PredicateError(InputError):
    """A ``--keep-bags`` predicate that cannot be parsed or names an unknown column."""


def parse(text: str, columns: set[str] | list[str] | tuple[str, ...]) -> Predicate:
    """A function of a row (column -> value) that says whether to keep its bag."""
    if len(text) > MAX_CHARS:
        raise PredicateError(f"--keep-bags: predicate of {len(text)} characters: at most {MAX_CHARS}")
    tokens = _tokens(text)
    parser = _Parser(tokens, set(columns), text)
    pred = parser.expr(0)
    if parser.pos != len(tokens):
        parser.fail(f"unexpected {show(tokens[parser.pos][1])}")
    return pred


def _tokens(text: str) -> list[tuple[str, str]]:
    out, pos = [], 0
    while pos < len(text):
        if text[pos:].strip() == "":
            break
        m = _TOKEN.match(text, pos)
        if not m or m.end() == pos:
            raise PredicateError(f"--keep-bags {show(text)}: cannot read {show(text[pos:].strip()[:20])}")
        kind = m.lastgroup or ""
        out.append((kind, m.group(kind)))
        pos = m.end()
    return out


class _Parser:
    def __init__(self, tokens: list[tuple[str, str]], columns: set[str], text: str):
        self.tokens, self.columns, self.text, self.pos = tokens, columns, text, 0

    def fail(self, why: str):
        raise PredicateError(f"--keep-bags {show(self.text)}: {why}")

    def peek(self) -> tuple[str, str]:
        return self.tokens[self.pos] if self.pos < len(self.tokens) else ("end", "")

    def take(self) -> tuple[str, str]:
        tok = self.peek()
        if tok[0] == "end":
            self.fail("ends too early")
        self.pos += 1
        return tok

    def expr(self, depth: int) -> Predicate:
        if depth > MAX_DEPTH:
            self.fail(f"nested deeper than {MAX_DEPTH}")
        parts = [self.conj(depth)]
        while self.peek() == ("name", "or"):
            self.pos += 1
            parts.append(self.conj(depth))
        return parts[0] if len(parts) == 1 else (lambda row: any(p(row) for p in parts))

    def conj(self, depth: int) -> Predicate:
        parts = [self.unary(depth)]
        while self.peek() == ("name", "and"):
            self.pos += 1
            parts.append(self.unary(depth))
        return parts[0] if len(parts) == 1 else (lambda row: all(p(row) for p in parts))

    def unary(self, depth: int) -> Predicate:
        kind, value = self.take()
        if (kind, value) == ("name", "not"):
            inner = self.unary(depth + 1)
            return lambda row: not inner(row)
        if (kind, value) == ("paren", "("):
            inner = self.expr(depth + 1)
            if self.take() != ("paren", ")"):
                self.fail("a ( is not closed")
            return inner
        if kind != "name" or value in ("and", "or"):
            self.fail(f"expected a column name, got {show(value)}")
        column = ALIASES.get(value, value)
        if column not in self.columns:
            self.fail(f"unknown column {show(value)} (known: {', '.join(sorted(self.columns))})")
        kind, op = self.take()
        if kind != "op":
            self.fail(f"expected one of {' '.join(_OPS)} after {value}, got {show(op)}")
        kind, lit = self.take()
        if kind == "num":
            ref: Any = float(lit)
        elif kind == "str":
            ref = lit[1:-1]
        elif kind == "name" and lit in _LITERALS:
            ref = _LITERALS[lit]
        else:
            self.fail(f"expected a number, a quoted string, true, false or null, got {show(lit)}")
        return _compare(column, _OPS[op], op, ref)


def _compare(column: str, fn, op: str, ref: Any) -> Predicate:
    def check(row: dict) -> bool:
        v = row.get(column)
        if ref is None or v is None:
            return (v is None) == (ref is None) if op == "==" else (v is None) != (ref is None) if op == "!=" else False
        if isinstance(v, float) and math.isnan(v):
            return op == "!="
        try:
            return bool(fn(v, ref))
        except TypeError:  # a string column against a number: never true
            return op == "!="

    return check
