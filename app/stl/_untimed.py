"""Untimed variants of a formula.

- `untimed`: the T3 authors' variant (how their `TASK_STL` is made): every time bound dropped.
- `relax_untimed`: a sound relaxation for logical verification of a waypoint path (docs/stl.md):
  whenever some timing of the path satisfies the timed formula, the relaxation holds on the path.
"""

from __future__ import annotations

from dataclasses import replace

from ._syntax import (
    Always,
    And,
    BoolConst,
    DistancePredicate,
    Eventually,
    Formula,
    Iff,
    Implies,
    InRegion,
    LinearPredicate,
    Next,
    Not,
    Or,
    Until,
    Xor,
    map_children,
)

__all__ = ["relax_untimed", "to_nnf", "untimed"]

_TRUE = BoolConst(True)
_FALSE = BoolConst(False)


def untimed(formula: Formula) -> Formula:
    """The formula with every time bound removed (`always[0,3] p` becomes `always p`)."""
    if not isinstance(formula, Formula):
        raise TypeError(f"not an STL formula node: {type(formula).__name__}")
    if _is_atom(formula):
        return formula
    return _without_window(map_children(formula, untimed))


def _without_window(node: Formula) -> Formula:
    return replace(node, interval=None) if isinstance(node, (Always, Eventually, Until)) else node


def _is_atom(node: Formula) -> bool:
    return isinstance(node, (LinearPredicate, DistancePredicate, InRegion))


def to_nnf(formula: Formula, negated: bool = False) -> Formula:
    """Negation normal form: `not` only in front of predicates, regions, `until` and `next`.

    Robustness is unchanged for formulas without `iff`/`xor`: min/max duality makes
    -min(a, b) = max(-a, -b), and `implies` is max(-a, b). `iff` and `xor` are expanded into and/or by
    their Boolean meaning (their rtamt values -|a-b| and |a-b| are not min/max terms).
    """
    return _nnf(formula, negated, rtamt_signs=False)


def _nnf(node: Formula, negated: bool, rtamt_signs: bool) -> Formula:
    """`rtamt_signs`: keep what rho >= 0 means under rtamt's iff/xor values instead of their Boolean
    meaning: |a - b| >= 0 always holds, so a positive xor or a negated iff holds on every trace, and
    -|a - b| >= 0 forces a = b, which implies the Boolean iff."""

    def nnf(child: Formula, flip: bool = False) -> Formula:
        return _nnf(child, flip, rtamt_signs)

    if _is_atom(node):
        return Not(node) if negated else node
    if isinstance(node, BoolConst):
        return BoolConst(node.value != negated)
    if isinstance(node, Not):
        return nnf(node.child, not negated)
    if isinstance(node, (And, Or)):
        operands = tuple(nnf(child, negated) for child in node.operands)
        return (Or if isinstance(node, And) == negated else And)(operands)
    if isinstance(node, Implies):
        return nnf(Or((Not(node.left), node.right)), negated)
    if isinstance(node, (Iff, Xor)):
        boolean_iff = isinstance(node, Iff) != negated
        if rtamt_signs and not boolean_iff:
            return _TRUE
        both = And((node.left, node.right))
        neither = And((Not(node.left), Not(node.right)))
        one = And((node.left, Not(node.right)))
        other = And((Not(node.left), node.right))
        return nnf(Or((both, neither)) if boolean_iff else Or((one, other)))
    if isinstance(node, Always):
        child = nnf(node.child, negated)
        return Eventually(child, node.interval) if negated else Always(child, node.interval)
    if isinstance(node, Eventually):
        child = nnf(node.child, negated)
        return Always(child, node.interval) if negated else Eventually(child, node.interval)
    if isinstance(node, (Until, Next)):  # no dual in the dialect: the negation stays outside
        inner = map_children(node, nnf)
        return Not(inner) if negated else inner
    raise TypeError(f"not an STL formula node: {type(node).__name__}")


def relax_untimed(formula: Formula) -> Formula:
    """A bound-free formula implied by the timed one, for checking a path before it has times.

    On the negation normal form: a bounded `always[a, b] p` becomes `p` now when a = 0 (the window
    contains the current sample) and `true` when a > 0 (the window may lie past the end of the plan,
    where it holds vacuously); bounded `eventually` and `until` lose their bounds; unbounded operators
    stay. The argument is in docs/stl.md.
    """
    return _relax(_nnf(formula, False, rtamt_signs=True))


def _relax(node: Formula) -> Formula:
    if _is_atom(node) or isinstance(node, BoolConst):
        return node
    if isinstance(node, Not):
        child = node.child
        if _is_atom(child):
            return node
        if isinstance(child, Until):
            return _relax_negated_until(child)
        if isinstance(child, Next):
            # not (weak next p) = p fails at the next sample, which exists: p fails at some later sample.
            return Eventually(_relax(_nnf(child.child, True, rtamt_signs=True)))
        raise AssertionError(f"negation left in NNF above {type(child).__name__}")
    if isinstance(node, (And, Or)):
        return _simplify(type(node), tuple(_relax(child) for child in node.operands))
    if isinstance(node, Always):
        child = _relax(node.child)
        if node.interval is None or not node.interval.bounded and node.interval.lo == 0:
            return Always(child)
        return child if node.interval.lo == 0 else _TRUE
    if isinstance(node, (Eventually, Until)):
        return _without_window(map_children(node, _relax))
    if isinstance(node, Next):
        # Weak next holds vacuously at the last sample, and the path's samples are not the timed
        # trace's: nothing about the next sample carries over, so nothing is required.
        return _TRUE
    raise TypeError(f"not an STL formula node: {type(node).__name__}")


def _relax_negated_until(node: Until) -> Formula:
    # not (a until b) sits in a negative position: weakening a or b there would strengthen the whole.
    # An until without any timing inside is kept as it is (it needs no relaxation); a bounded window
    # may lie past the end (vacuous), and timing inside cannot be weakened soundly: nothing survives.
    untimed_window = node.interval is None or (not node.interval.bounded and node.interval.lo == 0)
    if untimed_window and not _has_timing(node.left) and not _has_timing(node.right):
        return Not(Until(node.left, node.right))
    return _TRUE


def _has_timing(node: Formula) -> bool:
    if isinstance(node, (Always, Eventually, Until)) and node.interval is not None:
        return True
    if isinstance(node, Next):
        return True
    return any(_has_timing(child) for child in node.children if not isinstance(node, InRegion))


def _simplify(kind: type[And] | type[Or], operands: tuple[Formula, ...]) -> Formula:
    absorbing, neutral = (_FALSE, _TRUE) if kind is And else (_TRUE, _FALSE)
    if absorbing in operands:
        return absorbing
    kept = tuple(child for child in operands if child != neutral)
    if not kept:
        return neutral
    return kept[0] if len(kept) == 1 else kind(kept)
