"""Holding the final state: the robot stays at its last sample after a plan ends.

A trace that ends early must not make a formula true or false by ending (an `always[10, 15]` over a
trace that stops at 2 s is vacuously true under the finite-trace rule). `hold` marks a trace as held
(robustness reads past its last sample as if it repeated forever) and extends it to a given time;
`hold_to_horizon` extends it as far as the formula looks, so that every window the formula opens
lies inside the trace. The definitions and the argument are in docs/stl.md ("Holding the final state").
"""

from __future__ import annotations

import math

import numpy as np

from ._errors import StlSignalError
from ._signal import MAX_SAMPLES, Signal
from ._syntax import Always, Eventually, Formula, LinearPredicate, Next, Until

__all__ = ["MAX_HOLD_SAMPLES", "held_end", "hold", "hold_to_horizon", "horizon"]

# A held trace longer than this is refused: a window such as [99990, 100000] at 0.05 s steps would
# need two million samples of a robot standing still. The same cap as every other trace.
MAX_HOLD_SAMPLES = MAX_SAMPLES
_TIME_NAMES = ("t", "time")
_GRID_TOLERANCE = 1e-9


def _window(node: Always | Eventually | Until) -> tuple[float, float]:
    """(lower, upper) bound of a temporal operator's window in seconds; upper is inf when open."""
    interval = node.interval
    return (0.0, math.inf) if interval is None else (interval.lo, interval.hi)


def horizon(formula: Formula, next_step: float = 0.0) -> float:
    """How many seconds past a time point the formula's truth can depend on, once the final state is held.

    The sum of nested upper bounds along the deepest path of the tree, where an open window
    (`always f`, `eventually[a,] f`, `f until g`) counts its lower bound only and `next` counts
    `next_step` (the trace's base period). The truth of the formula at time s on a trace held from
    its end T on depends only on the samples in [s, max(s, T) + horizon]. Comparisons with `t`/`time`
    are not counted (see `held_end`).
    """
    def walk(node: Formula) -> float:
        below = max((walk(child) for child in node.children), default=0.0)
        if isinstance(node, (Always, Eventually, Until)):
            lower, upper = _window(node)
            return (upper if math.isfinite(upper) else lower) + below
        if isinstance(node, Next):
            return next_step + below
        return below

    return walk(formula)


def held_end(formula: Formula, signal: Signal) -> float:
    """The time to hold `signal` to so that every window `formula` opens lies inside the trace.

    The least end E >= the last time stamp such that, evaluated at the first sample, each bounded
    window ends at or before E and each open window (over a tail that stands still from the last
    time stamp T on) starts at or before E: recursively, a window [a, b] at time s needs its operands
    at s + b, an open window [a, inf) needs them at max(T, s + a), `next` at s + base period. It is
    at most max(first time, T) + horizon(formula, base period). A formula that compares time itself
    (`t >= 10`, the time stamps go on while the robot stands still) also needs the trace to reach
    the moment that comparison changes sign.
    """
    last = float(signal.t[-1])
    time_names = tuple(name for name in _TIME_NAMES if name not in signal.values)

    def need(node: Formula, s: float) -> float:
        if isinstance(node, LinearPredicate):
            (name, coef), *others = node.terms or (("", 0.0),)
            if not others and name in time_names and coef != 0.0:
                return max(s, node.constant / coef)
            return s
        if isinstance(node, (Always, Eventually, Until)):
            lower, upper = _window(node)
            s = s + upper if math.isfinite(upper) else max(last, s + lower)
        elif isinstance(node, Next):
            s = s + signal.base_period
        return max((need(child, s) for child in node.children), default=s)

    return max(last, need(formula, float(signal.t[0])))


def hold(signal: Signal, until_t: float) -> Signal:
    """The trace held at its final sample: repeated every `signal.period` until t reaches `until_t`.

    The result is marked `held`, so robustness treats the final sample as lasting forever: its value
    is the same for any `until_t` (and for the trace itself marked held); `until_t` only decides how
    much of the standing still the trace shows. `until_t` at or before the end adds no sample.
    """
    if not math.isfinite(until_t):
        raise StlSignalError(f"cannot hold a trace to t = {until_t}: the end must be a finite time")
    last = float(signal.t[-1])
    extra = max(0, math.ceil((until_t - last) / signal.period - _GRID_TOLERANCE))
    if len(signal) + extra > MAX_HOLD_SAMPLES:
        raise StlSignalError(
            f"holding the trace from t = {last:g} s to t = {until_t:g} s at {signal.period:g} s steps needs "
            f"{len(signal) + extra:,} samples, more than {MAX_HOLD_SAMPLES:,}: the formula looks too far ahead"
        )
    t = np.concatenate([signal.t, last + signal.period * np.arange(1, extra + 1)])
    values = {name: np.concatenate([column, np.full(extra, column[-1])]) for name, column in signal.values.items()}
    return Signal(t, values, signal.period, index_time=signal.index_time, base_period=signal.base_period, held=True)


def hold_to_horizon(formula: Formula, signal: Signal) -> Signal:
    """`hold(signal, held_end(formula, signal))`: the trace a verdict on `formula` should judge."""
    return hold(signal, held_end(formula, signal))
