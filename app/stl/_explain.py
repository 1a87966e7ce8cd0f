"""Failures in words and numbers, short enough to paste into an LLM prompt.

The top-level conjunction is split into clauses; each failing clause is followed down to the
moment and the predicate that decide its value (the argmin of an `always`, the best attempt of an
`eventually`, the failing consequent of an `implies`, ...), and reported as e.g.
"always not in(Kitchen) fails at t = 3.5 s: robot at (0.60, 1.20) is 0.40 m inside Kitchen".
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._robustness import program_of, window_samples
from ._signal import Signal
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
)
from ._syntax import format_number, to_text

__all__ = ["Clause", "Explanation", "explain"]

_CLAUSE_CHARS = 140


@dataclass(frozen=True)
class Clause:
    """One failing clause: its text, the deciding moment and place, and its robustness (margin < 0)."""

    text: str
    time: float
    x: float | None
    y: float | None
    margin: float
    reason: str

    @property
    def message(self) -> str:
        return f"{self.text} fails {self.reason}"


@dataclass(frozen=True)
class Explanation:
    """`text`: a few lines for a prompt; `clauses`: the failing clauses, worst first; `rho` overall."""

    rho: float
    text: str
    clauses: tuple[Clause, ...]

    @property
    def satisfied(self) -> bool:
        return self.rho >= 0


def _conjuncts(formula: Formula) -> list[Formula]:
    if isinstance(formula, And):
        return [part for child in formula.operands for part in _conjuncts(child)]
    return [formula]


def _shorten(text: str, limit: int = _CLAUSE_CHARS) -> str:
    return text if len(text) <= limit else text[: limit - 3].rstrip() + "..."


def _seconds(value: float) -> str:
    return f"{value:.2f}".rstrip("0").rstrip(".")


def _number(value: float) -> str:
    return format_number(value) if not np.isfinite(value) else f"{value:.2f}"


class _Walker:
    def __init__(self, formula: Formula, signal: Signal) -> None:
        self.signal = signal
        program = program_of(formula)
        self.slots = program.run(signal)
        self.slot_of = program.slot_of
        self.n = len(signal)

    def values(self, node: Formula) -> np.ndarray:
        return self.slots[self.slot_of[id(node)]]

    def window(self, node, i: int) -> range:
        if node.interval is None:
            return range(i, self.n)
        bounds = window_samples(node.interval, self.signal.period)
        if bounds is None:
            return range(0)
        lo, hi = bounds
        end = self.n - 1 if hi is None else min(self.n - 1, i + hi)
        return range(min(i + lo, self.n), end + 1)

    def moment(self, i: int) -> str:
        if getattr(self.signal, "index_time", False):
            return f"at path point {i} of {self.n}"
        return f"at t = {_seconds(self.signal.t[i])} s"

    def place(self, i: int) -> str:
        position = self.signal.position(i)
        return "" if position is None else f"robot at ({position[0]:.2f}, {position[1]:.2f})"

    def decide(self, node: Formula, i: int, positive: bool, top: bool = False) -> tuple[int, str]:
        """Follow the value of `node` at sample i down to a predicate; returns (sample, reason).

        `positive`: the node must hold (False under an odd number of `not`s); `top`: it is the clause.
        """
        value = self.values(node)[i]
        if isinstance(node, Not):
            return self.decide(node.child, i, not positive, top)
        if isinstance(node, (And, Or)):
            children = [self.values(child)[i] for child in node.operands]
            # the value is the one of the operand that attains it: the min for and, the max for or
            target = node.operands[int(np.argmin(children) if isinstance(node, And) else np.argmax(children))]
            if _is_box(node):
                return i, self.leaf(node, i, positive, value)
            return self.decide(target, i, positive)
        if isinstance(node, Implies):
            # failing: the antecedent holds and the consequent fails; holding (under not): whichever
            # side attains max(-left, right)
            if positive or self.values(node.right)[i] > -self.values(node.left)[i]:
                return self.decide(node.right, i, positive)
            return self.decide(node.left, i, True)
        if isinstance(node, (Always, Eventually)):
            window = self.window(node, i)
            if len(window) == 0:
                return i, f"{self.moment(i)}: its time window lies past the end of the trace"
            child = self.values(node.child)[window.start : window.stop]
            pick_min = isinstance(node, Always)
            j = window.start + int(np.argmin(child) if pick_min else np.argmax(child))
            sample, reason = self.decide(node.child, j, positive)
            if pick_min == positive:
                return sample, reason
            # an eventually that never happens, or (under not) an always that never breaks
            if top:
                return sample, f"everywhere in its window; closest {reason}"
            what = "never holds" if positive else "holds throughout (it must not)"
            return sample, f"{self.moment(i)}: {_shorten(to_text(node), 60)} {what}; closest {reason}"
        if isinstance(node, Next):
            if i + 1 >= self.n:
                return i, f"{self.moment(i)}: there is no next sample"
            return self.decide(node.child, i + 1, positive)
        if isinstance(node, Until):
            return self.decide_until(node, i, positive)
        if isinstance(node, (Iff, Xor)):
            left = self.values(node.left)[i]
            right = self.values(node.right)[i]
            return i, f"{self.moment(i)}: the two sides score {_number(left)} and {_number(right)}"
        if isinstance(node, BoolConst):
            return i, f"{self.moment(i)}: the constant {to_text(node)}"
        return i, self.leaf(node, i, positive, value)

    def decide_until(self, node: Until, i: int, positive: bool) -> tuple[int, str]:
        window = self.window(node, i)
        if len(window) == 0:
            return i, f"{self.moment(i)}: its time window lies past the end of the trace"
        left = self.values(node.left)
        right = self.values(node.right)
        # before_j[k] = min(left[i .. j-1]) for j = window.start + k
        prefix = np.minimum.accumulate(np.concatenate([[np.inf], left[i : window.stop - 1]]))
        before = prefix[window.start - i :]
        candidates = np.minimum(right[window.start : window.stop], before)
        if not positive:
            k = int(np.argmax(candidates))  # an until that holds (under not): its best witness
            return self.decide(node.right, window.start + k, False)
        k = int(np.argmax(candidates))
        j = window.start + k
        if right[j] <= before[k]:
            return self.decide(node.right, j, True)
        blocking = i + int(np.argmin(left[i:j]))
        return self.decide(node.left, blocking, True)

    def leaf(self, node: Formula, i: int, positive: bool, value: float) -> str:
        margin = value if positive else -value
        place = self.place(i)
        if isinstance(node, (InRegion, DistancePredicate)) or _is_box(node):
            name = node.name if isinstance(node, (InRegion, DistancePredicate)) else _box_text(node)
            side = "outside" if positive else "inside"
            who = place or "the trace"
            return f"{self.moment(i)}: {who} is {abs(margin):.2f} m {side} {name}"
        prefix = f"{self.moment(i)}: {place + ', ' if place else ''}"
        if isinstance(node, LinearPredicate):
            readings = ", ".join(f"{name} = {self.signal.variable(name)[i]:.2f}" for name in node.variables)
            wanted = to_text(node) if positive else f"not ({to_text(node)})"
            return f"{prefix}{wanted} misses by {abs(margin):.2f} ({readings})"
        return f"{prefix}{to_text(node)} scores {_number(margin)}"


def _is_box(node: Formula) -> bool:
    return (
        isinstance(node, And)
        and all(isinstance(child, LinearPredicate) and len(child.terms) == 1 for child in node.operands)
        and {child.terms[0][0] for child in node.operands} <= {"x", "y"}
    )


def _box_text(node: And) -> str:
    return "the box " + " and ".join(to_text(child) for child in node.operands)


def explain(formula: Formula, signal: Signal, limit: int = 3) -> Explanation:
    """Rank the failing clauses of the top-level conjunction (worst first) and say why each fails."""
    walker = _Walker(formula, signal)
    rho = float(walker.values(formula)[0])
    if rho >= 0:
        return Explanation(rho, f"satisfied: rho = {_number(rho)}", ())
    failing = []
    clauses_seen = set()
    conjuncts = _conjuncts(formula)
    for clause in conjuncts:
        margin = float(walker.values(clause)[0])
        key = walker.slot_of[id(clause)]  # equal clauses (a rule restated by the instruction) share a slot
        if margin < 0 and key not in clauses_seen:
            clauses_seen.add(key)
            failing.append((margin, clause))
    failing.sort(key=lambda pair: pair[0])
    clauses = []
    for margin, clause in failing[: max(limit, 0)]:
        j, reason = walker.decide(clause, 0, True, top=True)
        position = signal.position(j)
        clauses.append(
            Clause(
                text=_shorten(to_text(clause)),
                time=float(signal.t[j]),
                x=None if position is None else position[0],
                y=None if position is None else position[1],
                margin=margin,
                reason=reason,
            )
        )
    total = len({walker.slot_of[id(clause)] for clause in conjuncts})
    lines = [f"violated: rho = {_number(rho)}; {len(failing)} of {total} clauses fail"]
    lines += [f"- {clause.message} (clause rho {_number(clause.margin)})" for clause in clauses]
    if len(failing) > len(clauses):
        lines.append(f"- and {len(failing) - len(clauses)} more failing clauses")
    return Explanation(rho, "\n".join(lines), tuple(clauses))
