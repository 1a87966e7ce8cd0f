"""Text -> AST for the rtamt dialect used by the T3 authors' data.

Precedence, loosest first (measured on rtamt 0.3/2.x): `xor` < `iff` < `implies` < `or` < `and`
< `until` < unary (`not`, `always`, `eventually`, `next`); every binary operator is left-associative.
An equality `e == c` (or `e = c`) becomes `e <= c and e >= c`, whose robustness min(c - e, e - c)
is rtamt's -|e - c|.
"""

from __future__ import annotations

import difflib
import math
import re
from collections.abc import Iterable, Mapping

from ._errors import StlSyntaxError
from ._syntax import (
    Always,
    And,
    BoolConst,
    Eventually,
    Formula,
    Iff,
    Implies,
    InRegion,
    Interval,
    LinearPredicate,
    Next,
    Not,
    Or,
    Until,
    Xor,
)

__all__ = ["parse"]

KEYWORDS = frozenset(
    {"and", "or", "not", "implies", "iff", "xor", "always", "eventually", "until", "next", "true", "false", "in"}
)
_UNARY_TEMPORAL = ("always", "eventually")
_FORMULA_STARTS = frozenset({"in", "not", "always", "eventually", "next", "true", "false"})
_MAX_DEPTH = 64
_INFINITY_WORDS = ("inf", "infinity")
_BINARY = {"xor": Xor, "iff": Iff, "implies": Implies}

_TOKEN = re.compile(
    r"""
    (?P<ws>\s+)
  | (?P<number>(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)
  | (?P<name>[A-Za-z_][A-Za-z0-9_]*)
  | (?P<op><=|>=|==|!=|[<>=()\[\],:+\-*/])
    """,
    re.VERBOSE,
)


class _Token:
    __slots__ = ("kind", "text", "column")

    def __init__(self, kind: str, text: str, column: int) -> None:
        self.kind = kind
        self.text = text
        self.column = column  # 1-based

    def is_(self, text: str) -> bool:
        return self.text == text and self.kind != "number"


def _tokenize(text: str) -> list[_Token]:
    tokens: list[_Token] = []
    pos = 0
    while pos < len(text):
        match = _TOKEN.match(text, pos)
        if match is None:
            raise StlSyntaxError(f"unexpected character {text[pos]!r}", text, pos + 1)
        kind = match.lastgroup
        assert kind is not None  # every alternative of _TOKEN is a named group
        if kind != "ws":
            tokens.append(_Token(kind, match.group(), pos + 1))
        pos = match.end()
    tokens.append(_Token("end", "", len(text) + 1))
    return tokens


class _Affine:
    """An affine expression sum(coef * var) + const, built while parsing comparisons."""

    __slots__ = ("coefs", "const")

    def __init__(self, coefs: dict[str, float] | None = None, const: float = 0.0) -> None:
        self.coefs = coefs or {}
        self.const = const

    def scaled(self, factor: float) -> _Affine:
        return _Affine({k: v * factor for k, v in self.coefs.items()}, self.const * factor)

    def plus(self, other: _Affine, sign: float) -> _Affine:
        coefs = dict(self.coefs)
        for name, value in other.coefs.items():
            coefs[name] = coefs.get(name, 0.0) + sign * value
        return _Affine(coefs, self.const + sign * other.const)


def _starts_operand(token: _Token) -> bool:
    """Whether `token` can follow an operator's name: "(", a time bound's "[", or a formula keyword."""
    return token.is_("(") or token.is_("[") or (token.kind == "name" and token.text in _FORMULA_STARTS)


def _close(word: str, vocabulary: Iterable[str]) -> str:
    matches = difflib.get_close_matches(word, sorted(vocabulary), n=1, cutoff=0.6)
    return f" Did you mean {matches[0]!r}?" if matches else ""


class _Parser:
    def __init__(self, text: str, regions: Mapping[str, Formula] | None) -> None:
        self.text = text
        self.tokens = _tokenize(text)
        self.pos = 0
        self.regions = regions
        self.depth = 0

    # -- helpers -------------------------------------------------------------------------------
    @property
    def tok(self) -> _Token:
        return self.tokens[self.pos]

    def error(self, message: str, token: _Token | None = None) -> StlSyntaxError:
        token = token or self.tok
        return StlSyntaxError(message, self.text, token.column)

    def describe(self, token: _Token) -> str:
        return "end of formula" if token.kind == "end" else repr(token.text)

    def expect(self, text: str) -> _Token:
        token = self.tok
        if not token.is_(text):
            raise self.error(f"expected {text!r} but found {self.describe(token)}")
        self.pos += 1
        return token

    def enter(self, opening: _Token) -> None:
        """Count one more open level; `opening` (the operator or parenthesis) is named when it is too many."""
        self.depth += 1
        if self.depth > _MAX_DEPTH:
            raise self.error(f"formula nested more than {_MAX_DEPTH} levels deep", opening)

    # -- formulas, loosest first ---------------------------------------------------------------
    def formula(self) -> Formula:
        return self.binary_level(0)

    _LEVELS = ("xor", "iff", "implies", "or", "and", "until")

    def binary_level(self, level: int) -> Formula:
        if level == len(self._LEVELS):
            return self.unary()
        keyword = self._LEVELS[level]
        result = self.binary_level(level + 1)
        operands = [result]
        while self.tok.is_(keyword):
            self.pos += 1
            interval = self.interval() if keyword == "until" else None
            right = self.binary_level(level + 1)
            if keyword in ("and", "or"):
                operands.append(right)
            elif keyword == "until":
                result = Until(result, right, interval)
            else:
                result = _BINARY[keyword](result, right)
        if len(operands) > 1:
            return And(tuple(operands)) if keyword == "and" else Or(tuple(operands))
        return result

    def unary(self) -> Formula:
        token = self.tok
        if token.is_("not"):
            self.pos += 1
            self.enter(token)
            child = self.unary()
            self.depth -= 1
            return Not(child)
        if token.is_("next"):
            self.pos += 1
            self.enter(token)
            child = self.unary()
            self.depth -= 1
            return Next(child)
        if token.kind == "name" and token.text in _UNARY_TEMPORAL:
            self.pos += 1
            interval = self.interval()
            self.enter(token)
            child = self.unary()
            self.depth -= 1
            return Always(child, interval) if token.text == "always" else Eventually(child, interval)
        return self.primary()

    def interval(self) -> Interval | None:
        if not self.tok.is_("["):
            return None
        opening = self.tok
        self.pos += 1
        lo = self.bound(allow_inf=False)
        if not (self.tok.is_(",") or self.tok.is_(":")):
            raise self.error(f"expected ',' or ':' in a time bound but found {self.describe(self.tok)}")
        self.pos += 1
        hi = math.inf if self.tok.is_("]") else self.bound(allow_inf=True)
        self.expect("]")
        if hi < lo:
            raise self.error(f"time bound [{lo:g}, {hi:g}] has its upper end below its lower end", opening)
        return Interval(lo, hi)

    def bound(self, allow_inf: bool) -> float:
        token = self.tok
        if token.kind == "number":
            self.pos += 1
            value = float(token.text)
            if not math.isfinite(value):
                raise self.error(f"time bound {token.text} is too large", token)
            return value
        if token.kind == "name" and token.text in _INFINITY_WORDS and allow_inf:
            self.pos += 1
            return math.inf
        if token.is_("-"):
            raise self.error("time bounds must not be negative", token)
        raise self.error(f"expected a number of seconds in a time bound but found {self.describe(token)}", token)

    def primary(self) -> Formula:
        token = self.tok
        if token.is_("true") or token.is_("false"):
            self.pos += 1
            return BoolConst(token.text == "true")
        if token.is_("in") and self.tokens[self.pos + 1].is_("("):
            return self.region()
        if token.is_("("):
            start, depth = self.pos, self.depth
            try:
                return self.comparison()
            except StlSyntaxError:
                # a failed comparison attempt leaves the levels it entered counted: rewind both
                self.pos, self.depth = start, depth
            self.pos += 1
            self.enter(token)
            inner = self.formula()
            self.depth -= 1
            self.expect(")")
            return inner
        # a name before "(", "[" or a formula (`eventualy[0,5] in(A)`) is meant as an operator, not a signal
        if token.kind == "name" and token.text not in KEYWORDS and _starts_operand(self.tokens[self.pos + 1]):
            suggestion = _close(token.text, KEYWORDS - {"true", "false", "and", "or", "implies", "iff", "xor", "until"})
            raise self.error(f"unknown operator {token.text!r}.{suggestion}".rstrip("."), token)
        if token.kind in ("number", "name") or token.is_("-"):
            if token.kind == "name" and token.text in KEYWORDS:
                raise self.error(f"expected a formula but found keyword {token.text!r}")
            return self.comparison()
        raise self.error(f"expected a formula but found {self.describe(token)}")

    def region(self) -> Formula:
        self.pos += 2  # 'in' '('
        token = self.tok
        if token.kind != "name":
            raise self.error(f"expected a region name inside in(...) but found {self.describe(token)}")
        self.pos += 1
        self.expect(")")
        name = token.text
        if self.regions is None:
            raise self.error(f"region {name!r} used, but no region table was given to the parser", token)
        if name not in self.regions:
            known = ", ".join(sorted(self.regions)) or "none"
            hint = _close(name, self.regions)
            raise self.error(f"unknown region {name!r}.{hint} Known regions: {known}", token)
        return InRegion(name, self.regions[name])

    # -- comparisons between affine expressions ------------------------------------------------
    def comparison(self) -> Formula:
        left = self.expression()
        token = self.tok
        if token.text == "!=":
            raise self.error(
                "'!=' is not supported: its robustness |a - b| is never negative, so it would hold on every "
                "trace; compare with < <= > >= or ==",
                token,
            )
        if token.text not in ("<", "<=", ">", ">=", "==", "=") or token.kind != "op":
            raise self.error(f"expected a comparison (< <= > >= ==) but found {self.describe(token)}")
        self.pos += 1
        right = self.expression()
        diff = left.plus(right, -1.0)
        terms = [(name, coef) for name, coef in diff.coefs.items() if coef != 0.0]
        flip = bool(terms) and all(coef < 0 for _, coef in terms)
        if flip:
            diff = diff.scaled(-1.0)
            terms = [(name, -coef) for name, coef in terms]
        constant = -diff.const + 0.0
        if not all(math.isfinite(c) for _, c in terms) or not math.isfinite(constant):
            raise self.error("a number in this comparison is too large", token)
        if token.text in ("==", "="):
            return And((LinearPredicate(tuple(terms), "<=", constant), LinearPredicate(tuple(terms), ">=", constant)))
        op = {"<": ">", "<=": ">=", ">": "<", ">=": "<="}[token.text] if flip else token.text
        return LinearPredicate(tuple(terms), op, constant)

    def expression(self) -> _Affine:
        value = self.term()
        while self.tok.is_("+") or self.tok.is_("-"):
            sign = 1.0 if self.tok.text == "+" else -1.0
            self.pos += 1
            value = value.plus(self.term(), sign)
        return value

    def term(self) -> _Affine:
        value = self.factor()
        while self.tok.is_("*") or self.tok.is_("/"):
            operator = self.tok
            self.pos += 1
            right = self.factor()
            if operator.text == "*":
                if value.coefs and right.coefs:
                    raise self.error("product of two signals: only affine expressions are supported", operator)
                value = right.scaled(value.const) if not value.coefs else value.scaled(right.const)
            else:
                if right.coefs:
                    raise self.error("division by a signal: only affine expressions are supported", operator)
                if right.const == 0.0:
                    raise self.error("division by zero", operator)
                value = value.scaled(1.0 / right.const)
        return value

    def factor(self) -> _Affine:
        token = self.tok
        if token.is_("-"):
            self.pos += 1
            self.enter(token)
            value = self.factor().scaled(-1.0)
            self.depth -= 1
            return value
        if token.kind == "number":
            self.pos += 1
            number = float(token.text)
            if not math.isfinite(number):
                raise self.error(f"number {token.text} is too large", token)
            return _Affine(const=number)
        if token.kind == "name":
            if token.text in KEYWORDS or token.text in _INFINITY_WORDS:
                raise self.error(f"expected a signal or a number but found keyword {token.text!r}")
            if self.tokens[self.pos + 1].is_("("):
                raise self.error(f"unknown function {token.text!r}: only affine expressions are supported")
            self.pos += 1
            return _Affine({token.text: 1.0})
        if token.is_("("):
            self.pos += 1
            self.enter(token)
            value = self.expression()
            self.depth -= 1
            self.expect(")")
            return value
        raise self.error(f"expected a signal or a number but found {self.describe(token)}")


def parse(text: str, regions: Mapping[str, Formula] | None = None) -> Formula:
    """Parse an STL formula; `regions` maps the names usable in `in(Name)` to their formulas.

    Raises `StlSyntaxError` (with `.column` and a caret under the problem) for any bad input.
    """
    if not isinstance(text, str):
        raise TypeError(f"parse() needs the formula as a str, not {type(text).__name__}")
    parser = _Parser(text, regions)
    if parser.tok.kind == "end":
        raise parser.error("the formula is empty")
    result = parser.formula()
    if parser.tok.kind != "end":
        token = parser.tok
        hint = " (unbalanced parentheses?)" if token.is_(")") else ""
        raise parser.error(f"unexpected {parser.describe(token)} after a complete formula{hint}")
    return result
