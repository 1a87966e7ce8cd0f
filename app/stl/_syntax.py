"""STL abstract syntax: small immutable node classes.

A formula is a tree of `Formula` nodes. Robustness is positive only when the signal satisfies the
formula; rho = 0 counts as satisfied. Time bounds are seconds (`Interval`), never samples.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields, replace

import numpy as np

__all__ = [
    "Always",
    "And",
    "BoolConst",
    "DistancePredicate",
    "Eventually",
    "Formula",
    "Iff",
    "Implies",
    "InRegion",
    "Interval",
    "LinearPredicate",
    "Next",
    "Not",
    "Or",
    "Until",
    "Xor",
    "map_children",
]


@dataclass(frozen=True)
class Interval:
    """A time window [lo, hi] in seconds relative to now; `hi` may be `math.inf` (open end)."""

    lo: float
    hi: float

    def __post_init__(self) -> None:
        if not (0.0 <= self.lo <= self.hi) or math.isnan(self.hi):
            raise ValueError(f"interval [{self.lo}, {self.hi}] needs 0 <= lo <= hi")

    @property
    def bounded(self) -> bool:
        return math.isfinite(self.hi)


class Formula:
    """Base class of every STL node."""

    @property
    def children(self) -> tuple[Formula, ...]:
        return ()

    def __str__(self) -> str:
        return to_text(self)


@dataclass(frozen=True, eq=True)
class BoolConst(Formula):
    """`true` (+inf everywhere) or `false` (-inf everywhere)."""

    value: bool


@dataclass(frozen=True, eq=True)
class LinearPredicate(Formula):
    """`sum(coef * signal) op constant`, op in `< <= > >=`.

    Robustness: `sum - constant` for `>`/`>=`, `constant - sum` for `<`/`<=` (so `>` and `>=` give the
    same value, as in rtamt).
    """

    terms: tuple[tuple[str, float], ...]
    op: str
    constant: float

    def __post_init__(self) -> None:
        if self.op not in ("<", "<=", ">", ">="):
            raise ValueError(f"comparison must be one of < <= > >=, not {self.op!r}")

    @property
    def variables(self) -> tuple[str, ...]:
        return tuple(name for name, _ in self.terms)


@dataclass(frozen=True, eq=True)
class DistancePredicate(Formula):
    """A named predicate whose robustness is `fn(signals)`: a signed distance, positive inside.

    `fn` receives a dict of the signal's value arrays (`x`, `y`, ...) and returns one value per sample.
    """

    name: str
    fn: Callable[[Mapping[str, np.ndarray]], np.ndarray] = field(compare=True)


@dataclass(frozen=True, eq=True)
class InRegion(Formula):
    """`in(Name)`: a scenario region. Robustness is the body's; the name is kept for explanations."""

    name: str
    body: Formula

    @property
    def children(self) -> tuple[Formula, ...]:
        return (self.body,)


@dataclass(frozen=True, eq=True)
class Not(Formula):
    child: Formula

    @property
    def children(self) -> tuple[Formula, ...]:
        return (self.child,)


@dataclass(frozen=True, eq=True)
class And(Formula):
    """n-ary conjunction (min); `a and b and c` is one node with three operands."""

    operands: tuple[Formula, ...]

    @property
    def children(self) -> tuple[Formula, ...]:
        return self.operands


@dataclass(frozen=True, eq=True)
class Or(Formula):
    """n-ary disjunction (max)."""

    operands: tuple[Formula, ...]

    @property
    def children(self) -> tuple[Formula, ...]:
        return self.operands


@dataclass(frozen=True, eq=True)
class Implies(Formula):
    """max(-left, right)."""

    left: Formula
    right: Formula

    @property
    def children(self) -> tuple[Formula, ...]:
        return (self.left, self.right)


@dataclass(frozen=True, eq=True)
class Iff(Formula):
    """-|left - right| (rtamt's quantitative iff)."""

    left: Formula
    right: Formula

    @property
    def children(self) -> tuple[Formula, ...]:
        return (self.left, self.right)


@dataclass(frozen=True, eq=True)
class Xor(Formula):
    """|left - right| (rtamt's quantitative xor)."""

    left: Formula
    right: Formula

    @property
    def children(self) -> tuple[Formula, ...]:
        return (self.left, self.right)


@dataclass(frozen=True, eq=True)
class Always(Formula):
    """min of the child over the window (`interval=None`: the rest of the trace)."""

    child: Formula
    interval: Interval | None = None

    @property
    def children(self) -> tuple[Formula, ...]:
        return (self.child,)


@dataclass(frozen=True, eq=True)
class Eventually(Formula):
    """max of the child over the window (`interval=None`: the rest of the trace)."""

    child: Formula
    interval: Interval | None = None

    @property
    def children(self) -> tuple[Formula, ...]:
        return (self.child,)


@dataclass(frozen=True, eq=True)
class Until(Formula):
    """`left until[a,b] right`: right at some j in the window, left at every sample from now to j (j excluded)."""

    left: Formula
    right: Formula
    interval: Interval | None = None

    @property
    def children(self) -> tuple[Formula, ...]:
        return (self.left, self.right)


@dataclass(frozen=True, eq=True)
class Next(Formula):
    """Weak next: the child's value one sample later; +inf at the last sample."""

    child: Formula

    @property
    def children(self) -> tuple[Formula, ...]:
        return (self.child,)


def map_children(node: Formula, fn: Callable[[Formula], Formula]) -> Formula:
    """The same node with every operand replaced by `fn(operand)` (windows, names, order kept).

    The one place that knows which fields of a node hold operands, for tree walkers that rebuild a
    formula; `node.children` lists them for walkers that only read. A leaf comes back as it is.
    """
    changes: dict[str, Formula | tuple[Formula, ...]] = {}
    for spec in fields(node):  # type: ignore[arg-type]  # every concrete node is a dataclass; the base is not
        value = getattr(node, spec.name)
        if isinstance(value, Formula):
            changes[spec.name] = fn(value)
        elif isinstance(value, tuple) and value and isinstance(value[0], Formula):
            changes[spec.name] = tuple(fn(operand) for operand in value)
    return replace(node, **changes) if changes else node  # type: ignore[type-var]


# --- AST -> text in the parser's dialect; `parse(to_text(f), regions)` gives back `f` ---


# Binding strength, loosest first, as in the parser.
_XOR, _IFF, _IMPLIES, _OR, _AND, _UNTIL, _UNARY, _ATOM = range(8)


def format_number(value: float) -> str:
    if math.isinf(value):
        return "inf" if value > 0 else "-inf"
    if value == int(value) and abs(value) < 1e15:
        return str(int(value))
    return repr(float(value))


def _interval(interval: Interval | None) -> str:
    if interval is None:
        return ""
    return f"[{format_number(interval.lo)}, {format_number(interval.hi)}]"


def _linear(node: LinearPredicate) -> str:
    parts: list[str] = []
    for name, coef in node.terms:
        sign = "-" if coef < 0 else "+"
        magnitude = abs(coef)
        body = name if magnitude == 1.0 else f"{format_number(magnitude)}*{name}"
        if not parts:
            parts.append(body if sign == "+" else f"-{body}")
        else:
            parts.append(f"{sign} {body}")
    left = " ".join(parts) if parts else "0"
    return f"{left} {node.op} {format_number(node.constant)}"


def _strength(node: Formula) -> int:
    if isinstance(node, Xor):
        return _XOR
    if isinstance(node, Iff):
        return _IFF
    if isinstance(node, Implies):
        return _IMPLIES
    if isinstance(node, Or):
        return _OR
    if isinstance(node, And):
        return _AND
    if isinstance(node, Until):
        return _UNTIL
    if isinstance(node, (Not, Always, Eventually, Next)):
        return _UNARY
    return _ATOM


def _wrap(node: Formula, minimum: int) -> str:
    text = to_text(node)
    return text if _strength(node) >= minimum else f"({text})"


def to_text(formula: Formula) -> str:
    """The formula as text; re-parsing it (with the same region table) yields an equal formula."""
    node = formula
    if isinstance(node, BoolConst):
        return "true" if node.value else "false"
    if isinstance(node, LinearPredicate):
        return _linear(node)
    if isinstance(node, InRegion):
        return f"in({node.name})"
    if isinstance(node, DistancePredicate):
        return f"in({node.name})"
    if isinstance(node, Not):
        return f"not {_wrap(node.child, _ATOM)}" if isinstance(node.child, InRegion) else f"not ({to_text(node.child)})"
    if isinstance(node, Next):
        return f"next ({to_text(node.child)})"
    if isinstance(node, Always):
        return f"always{_interval(node.interval)} ({to_text(node.child)})"
    if isinstance(node, Eventually):
        return f"eventually{_interval(node.interval)} ({to_text(node.child)})"
    if isinstance(node, (And, Or)):
        strength = _strength(node)
        keyword = " and " if isinstance(node, And) else " or "
        return keyword.join(_wrap(child, strength + 1) for child in node.operands)
    if isinstance(node, Until):
        return f"{_wrap(node.left, _UNTIL)} until{_interval(node.interval)} {_wrap(node.right, _UNTIL + 1)}"
    if isinstance(node, (Implies, Iff, Xor)):
        strength = _strength(node)
        keyword = {Implies: "implies", Iff: "iff", Xor: "xor"}[type(node)]
        return f"{_wrap(node.left, strength)} {keyword} {_wrap(node.right, strength + 1)}"
    raise TypeError(f"not an STL formula node: {type(node).__name__}")
