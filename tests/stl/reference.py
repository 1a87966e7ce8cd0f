"""A literal, per-sample evaluator of the definitions in docs/stl.md (slow; for tests only)."""

import math
from functools import lru_cache

from app.stl import (
    Always,
    And,
    BoolConst,
    Eventually,
    Iff,
    Implies,
    InRegion,
    LinearPredicate,
    Next,
    Not,
    Or,
    Until,
    Xor,
)


def _window(interval, i, n, period):
    if interval is None:
        return range(i, n)
    return [j for j in range(i, n) if interval.lo - 1e-9 <= (j - i) * period <= interval.hi + 1e-9]


def value(node, signal, i):
    n = len(signal)
    if isinstance(node, BoolConst):
        return math.inf if node.value else -math.inf
    if isinstance(node, LinearPredicate):
        total = sum(coef * float(signal.variable(name)[i]) for name, coef in node.terms)
        return total - node.constant if node.op in (">", ">=") else node.constant - total
    if isinstance(node, InRegion):
        return value(node.body, signal, i)
    if isinstance(node, Not):
        return -value(node.child, signal, i)
    if isinstance(node, And):
        return min(value(child, signal, i) for child in node.operands)
    if isinstance(node, Or):
        return max(value(child, signal, i) for child in node.operands)
    if isinstance(node, Implies):
        return max(-value(node.left, signal, i), value(node.right, signal, i))
    if isinstance(node, (Iff, Xor)):
        a, b = value(node.left, signal, i), value(node.right, signal, i)
        distance = 0.0 if a == b else abs(a - b)
        return -distance if isinstance(node, Iff) else distance
    if isinstance(node, Next):
        lag = signal.base_stride
        return math.inf if i + lag >= n else value(node.child, signal, i + lag)
    if isinstance(node, Always):
        return min((value(node.child, signal, j) for j in _window(node.interval, i, n, signal.period)), default=math.inf)
    if isinstance(node, Eventually):
        return max((value(node.child, signal, j) for j in _window(node.interval, i, n, signal.period)), default=-math.inf)
    if isinstance(node, Until):
        best = -math.inf
        for j in _window(node.interval, i, n, signal.period):
            before = min((value(node.left, signal, k) for k in range(i, j)), default=math.inf)
            best = max(best, min(value(node.right, signal, j), before))
        return best
    raise TypeError(type(node).__name__)


def _offsets(interval, period, reach):
    """Sample offsets k with k * period in the window; an open window runs to offset `reach` (or is
    its first offset alone when that lies beyond)."""
    lo, hi = (0.0, math.inf) if interval is None else (interval.lo, interval.hi)
    first = math.ceil(lo / period - 1e-9)
    last = max(first, reach) if math.isinf(hi) else math.floor(hi / period + 1e-9)
    return [k for k in range(first, last + 1) if lo - 1e-9 <= k * period <= hi + 1e-9]


def held_value(formula, signal, reach: int):
    """rho at the first sample of the robot that stays at the trace's final sample forever.

    Literally: a predicate at sample i >= n reads sample n - 1; windows are never cut; an open
    window looks `reach` samples ahead of the last sample (past every window the formula opens, the
    held robot changes nothing), so pass a `reach` longer than every nesting of windows.
    """
    n = len(signal)
    period = signal.period
    stop = n - 1 + reach

    @lru_cache(maxsize=None)
    def at(node, i):
        if isinstance(node, BoolConst):
            return math.inf if node.value else -math.inf
        if isinstance(node, LinearPredicate):
            j = min(i, n - 1)
            total = sum(coef * float(signal.variable(name)[j]) for name, coef in node.terms)
            return total - node.constant if node.op in (">", ">=") else node.constant - total
        if isinstance(node, InRegion):
            return at(node.body, i)
        if isinstance(node, Not):
            return -at(node.child, i)
        if isinstance(node, And):
            return min(at(child, i) for child in node.operands)
        if isinstance(node, Or):
            return max(at(child, i) for child in node.operands)
        if isinstance(node, Implies):
            return max(-at(node.left, i), at(node.right, i))
        if isinstance(node, (Iff, Xor)):
            a, b = at(node.left, i), at(node.right, i)
            distance = 0.0 if a == b else abs(a - b)
            return -distance if isinstance(node, Iff) else distance
        if isinstance(node, Next):
            return at(node.child, i + signal.base_stride)
        window = [i + k for k in _offsets(node.interval, period, max(0, stop - i))]
        if isinstance(node, Always):
            return min((at(node.child, j) for j in window), default=math.inf)
        if isinstance(node, Eventually):
            return max((at(node.child, j) for j in window), default=-math.inf)
        if isinstance(node, Until):
            best, before, k = -math.inf, math.inf, i
            for j in window:
                while k < j:
                    before = min(before, at(node.left, k))
                    k += 1
                best = max(best, min(at(node.right, j), before))
            return best
        raise TypeError(type(node).__name__)

    return at(formula, 0)
