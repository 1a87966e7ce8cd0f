"""Quantitative (Donzé–Maler min/max) semantics in discrete time, matching rtamt's offline monitor.

A formula is compiled once into a flat program (shared subformulas computed once) and run on a
signal as whole-array numpy operations. Window bounds in seconds become sample offsets with the
signal's period: [a, b] covers the samples whose time from now lies in [a, b]. `next` steps by the
signal's base period. On a held signal every operator reads past the last sample as if it repeated
(docs/stl.md, "Holding the final state").
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ._errors import StlSignalError
from ._signal import Signal
from ._syntax import BoolConst, DistancePredicate, Formula, InRegion, Interval, LinearPredicate
from ._windows import shift, sliding, suffix, until_bounded, until_unbounded

__all__ = ["compile_program", "program_of", "robustness", "robustness_signal", "window_samples"]

Step = tuple[Any, ...]  # (kind, operands...): a program instruction
Array = NDArray[np.float64]

_INF = math.inf
_SNAP = 1e-9  # a bound within this (relative) of a sample counts as on it


def window_samples(interval: Interval, period: float) -> tuple[int, int | None] | None:
    """Sample offsets [lo, hi] (hi None: to the end) of a window in seconds; None when it holds no sample."""
    lo_exact = interval.lo / period
    lo = math.ceil(lo_exact - _SNAP * max(1.0, lo_exact))
    if not interval.bounded:
        return lo, None
    hi_exact = interval.hi / period
    hi = math.floor(hi_exact + _SNAP * max(1.0, hi_exact))
    return (lo, hi) if hi >= lo else None


class Program:
    """A formula as a list of steps; step k writes slot k. `slot_of` maps id(node) to its slot."""

    __slots__ = ("steps", "slot_of")

    def __init__(self) -> None:
        self.steps: list[Step] = []
        self.slot_of: dict[int, int] = {}

    def run(self, signal: Signal) -> list[Array]:
        n = len(signal)
        period = signal.period
        slots: list[Array] = []
        for step in self.steps:
            slots.append(_STEP[step[0]](step, slots, signal, n, period))
        return slots


def program_of(formula: Formula) -> Program:
    """The formula's compiled evaluation plan, built once per formula object and kept on it."""
    program: Program | None = formula.__dict__.get("_program")
    if program is None:
        program = compile_program(formula)
        object.__setattr__(formula, "_program", program)  # frozen nodes: a cache, not a field
    return program


def compile_program(formula: Formula) -> Program:
    program = Program()
    seen: dict[Step, int] = {}

    def emit(key: Step, step: Step) -> int:
        slot = seen.get(key)
        if slot is None:
            slot = seen[key] = len(program.steps)
            program.steps.append(step)
        return slot

    def visit(node: Formula) -> int:
        slot = program.slot_of.get(id(node))
        if slot is not None:
            return slot
        if isinstance(node, InRegion):
            slot = visit(node.body)
        elif isinstance(node, LinearPredicate):
            linear: Step = ("linear", node.terms, node.op in (">", ">="), node.constant)
            slot = emit(linear, linear)
        elif isinstance(node, DistancePredicate):
            slot = emit(("distance", node.name, id(node.fn)), ("distance", node.fn, node.name))
        elif isinstance(node, BoolConst):
            const: Step = ("const", _INF if node.value else -_INF)
            slot = emit(const, const)
        else:
            children = tuple(visit(child) for child in node.children)
            kind = type(node).__name__.lower()
            interval = getattr(node, "interval", None)
            bounds = None if interval is None else (interval.lo, interval.hi)
            operator: Step = (kind, children, bounds)
            slot = emit(operator, operator)
        program.slot_of[id(node)] = slot
        return slot

    visit(formula)
    return program


def _linear(step: Step, slots: list[Array], signal: Signal, n: int, period: float) -> Array:
    _, terms, greater, constant = step
    total = None
    for name, coef in terms:
        values = signal.variable(name)
        term = values if coef == 1.0 else (-values if coef == -1.0 else coef * values)
        total = term if total is None else total + term
    if total is None:
        total = np.zeros(n)
    return total - constant if greater else constant - total


def _distance(step: Step, slots: list[Array], signal: Signal, n: int, period: float) -> Array:
    _, fn, name = step
    values = np.asarray(fn(signal.values), dtype=float)
    if values.shape != (n,):
        raise StlSignalError(f"region {name!r} returned shape {values.shape} for a trace of {n} samples")
    return values


def _const(step: Step, slots: list[Array], signal: Signal, n: int, period: float) -> Array:
    return np.full(n, step[1])


def _not(step: Step, slots: list[Array], signal: Signal, n: int, period: float) -> Array:
    return -slots[step[1][0]]


def _and(step: Step, slots: list[Array], signal: Signal, n: int, period: float) -> Array:
    children = step[1]
    out = np.minimum(slots[children[0]], slots[children[1]])
    for child in children[2:]:
        np.minimum(out, slots[child], out=out)
    return out


def _or(step: Step, slots: list[Array], signal: Signal, n: int, period: float) -> Array:
    children = step[1]
    out = np.maximum(slots[children[0]], slots[children[1]])
    for child in children[2:]:
        np.maximum(out, slots[child], out=out)
    return out


def _implies(step: Step, slots: list[Array], signal: Signal, n: int, period: float) -> Array:
    left, right = step[1]
    return np.maximum(-slots[left], slots[right])


def _distance_between(step: Step, slots: list[Array]) -> Array:
    # |a - b|, with 0 where a == b: rtamt gives nan for two equal infinities (inf - inf)
    left, right = (slots[child] for child in step[1])
    with np.errstate(invalid="ignore"):
        distance = np.abs(left - right)
    distance[left == right] = 0.0
    return distance


def _iff(step: Step, slots: list[Array], signal: Signal, n: int, period: float) -> Array:
    return -_distance_between(step, slots)


def _xor(step: Step, slots: list[Array], signal: Signal, n: int, period: float) -> Array:
    return _distance_between(step, slots)


def _next(step: Step, slots: list[Array], signal: Signal, n: int, period: float) -> Array:
    values = slots[step[1][0]]
    return shift(values, signal.base_stride, values[-1] if signal.held else _INF)


def _window(step: Step, period: float) -> tuple[int, int | None] | None:
    bounds = step[2]
    return window_samples(Interval(*bounds), period) if bounds is not None else (0, None)


def _always(step: Step, slots: list[Array], signal: Signal, n: int, period: float) -> Array:
    values = slots[step[1][0]]
    if step[2] is None:
        return suffix(values, np.minimum)
    window = _window(step, period)
    return np.full(n, _INF) if window is None else sliding(values, *window, np.minimum, signal.held)


def _eventually(step: Step, slots: list[Array], signal: Signal, n: int, period: float) -> Array:
    values = slots[step[1][0]]
    if step[2] is None:
        return suffix(values, np.maximum)
    window = _window(step, period)
    return np.full(n, -_INF) if window is None else sliding(values, *window, np.maximum, signal.held)


def _until(step: Step, slots: list[Array], signal: Signal, n: int, period: float) -> Array:
    left, right = (slots[child] for child in step[1])
    if step[2] is None:
        return until_unbounded(left, right)
    window = _window(step, period)
    return np.full(n, -_INF) if window is None else until_bounded(left, right, *window, signal.held)


_STEP: dict[str, Callable[[Step, list[Array], Signal, int, float], Array]] = {
    "linear": _linear,
    "distance": _distance,
    "const": _const,
    "not": _not,
    "and": _and,
    "or": _or,
    "implies": _implies,
    "iff": _iff,
    "xor": _xor,
    "next": _next,
    "always": _always,
    "eventually": _eventually,
    "until": _until,
}


def robustness_signal(formula: Formula, signal: Signal) -> Array:
    """The robustness of `formula` at every sample of `signal` (a new float array of len(signal))."""
    program = program_of(formula)
    slots = program.run(signal)
    return slots[program.slot_of[id(formula)]].copy()


def robustness(formula: Formula, signal: Signal) -> float:
    """rho at the first sample: >= 0 means satisfied (0 included), < 0 violated; may be +-inf."""
    program = program_of(formula)
    slots = program.run(signal)
    return float(slots[program.slot_of[id(formula)]][0])
