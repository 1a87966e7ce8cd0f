"""Failures in words and numbers, short enough to paste into an LLM prompt.

The top-level conjunction is split into clauses; each failing clause is followed down to the
moment and the predicate that decide its value (the argmin of an `always`, the best attempt of an
`eventually`, the failing consequent of an `implies`, ...), and reported as e.g.
"always not in(Kitchen) fails at t = 3.5 s: robot at (0.60, 1.20) is 0.40 m inside Kitchen".
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TypeGuard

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
_ALTERNATIVES = 3
_MAX_CHARS = 2400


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


def _temporal(node: Formula) -> bool:
    """Whether `node` contains a temporal operator (its value at a moment depends on later moments)."""
    stack = [node]
    while stack:
        current = stack.pop()
        if isinstance(current, (Always, Eventually, Until, Next)):
            return True
        stack.extend(current.children)
    return False


class _Walker:
    def __init__(self, formula: Formula, signal: Signal, waypoint_times: Sequence[float] | None = None) -> None:
        self.signal = signal
        program = program_of(formula)
        self.slots = program.run(signal)
        self.slot_of = program.slot_of
        self.n = len(signal)
        self.waypoint_times = None if waypoint_times is None else np.asarray(waypoint_times, dtype=float)

    def values(self, node: Formula) -> np.ndarray:
        return self.slots[self.slot_of[id(node)]]

    def window(self, node: Always | Eventually | Until, i: int) -> range:
        if node.interval is None:
            return range(i, self.n)
        bounds = window_samples(node.interval, self.signal.period)
        if bounds is None:
            return range(0)
        lo, hi = bounds
        end = self.n - 1 if hi is None else min(self.n - 1, i + hi)
        return range(min(i + lo, self.n), end + 1)

    def moment(self, i: int) -> str:
        index_time = getattr(self.signal, "index_time", False)
        if self.waypoint_times is not None and len(self.waypoint_times):
            where = self.waypoint_place(float(self.signal.t[i]))
            return where if index_time else f"{where} (t = {_seconds(self.signal.t[i])} s)"
        if index_time:
            return f"at path point {i} of {self.n}"
        return f"at t = {_seconds(self.signal.t[i])} s"

    def waypoint_place(self, t: float) -> str:
        """"at waypoint k" (the planner's own numbering: the start is 0) or "between waypoint k and k + 1"."""
        times = self.waypoint_times
        assert times is not None  # only asked where moment() found waypoint times
        tolerance = 1e-6 + 1e-9 * abs(t)
        k = int(np.searchsorted(times, t - tolerance))
        if k < len(times) and abs(times[k] - t) <= tolerance:
            return "at the start" if k == 0 else f"at waypoint {k}"
        if k >= len(times):
            return "after the last waypoint"
        before = "the start" if k - 1 == 0 else f"waypoint {k - 1}"
        return f"between {before} and waypoint {k}"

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
        if isinstance(node, Or) and positive and not _is_box(node):
            # "not A or B" with A a state is how the parser writes "A implies B"
            if len(node.operands) == 2 and isinstance(node.operands[0], Not) and not _temporal(node.operands[0]):
                return self.conditional(node.operands[0].child, node.operands[1], i)
            # every alternative fails: name each one (the closest first)
            ranked = sorted(node.operands, key=lambda child: -self.values(child)[i])[:_ALTERNATIVES]
            parts = [f"{_shorten(to_text(child), 60)} fails: {self.nested(child, i)[1]}" for child in ranked]
            more = len(node.operands) - len(ranked)
            tail = f"; and {more} further alternatives fail too" if more > 0 else ""
            return self.decide(ranked[0], i, True)[0], "because no alternative holds: " + "; ".join(parts) + tail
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
            if positive:
                return self.conditional(node.left, node.right, i)
            if self.values(node.right)[i] > -self.values(node.left)[i]:
                return self.decide(node.right, i, positive)
            return self.decide(node.left, i, True)
        if isinstance(node, (Always, Eventually)):
            window = self.window(node, i)
            if len(window) == 0:
                return i, f"{self.moment(i)}: its time window lies past the end of the trace"
            if isinstance(node, Eventually) and positive and (sequence := self.sequence(node, window)) is not None:
                return sequence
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

    def nested(self, node: Formula, i: int) -> tuple[int, str]:
        """`decide` for a part already named in the sentence: its reason without restating it."""
        sample, reason = self.decide(node, i, True)
        restated = f"{self.moment(i)}: {_shorten(to_text(node), 60)} "
        if reason.startswith(restated):
            return sample, "it " + reason[len(restated) :]
        return sample, _clause_reason(reason)

    def conditional(self, condition: Formula, required: Formula, i: int) -> tuple[int, str]:
        """A failing `condition implies required` at sample i: the condition holds, the requirement fails."""
        sample, reason = self.nested(required, i)
        return sample, (
            f"because {_shorten(to_text(condition), 60)} holds {self.moment(i)}, so {_shorten(to_text(required), 60)} "
            f"is required, but {reason}"
        )

    def sequence(self, node: Eventually, window: range) -> tuple[int, str] | None:
        """A failing `eventually (A and <later part>)`: A holds somewhere, the later part never after it.

        Names the unmet obligation ("in(Kitchen) holds at waypoint 2, but in(Bedroom) never holds after
        it; closest afterwards ..."); None when A itself never holds (the usual "closest" says that).
        """
        child = node.child
        if not isinstance(child, And):
            return None
        now = [part for part in child.operands if not _temporal(part)]
        later = [part for part in child.operands if _temporal(part)]
        if not now or not later:
            return None
        span = slice(window.start, window.stop)
        now_values = np.min([self.values(part)[span] for part in now], axis=0)
        holds = np.flatnonzero(now_values >= 0)
        if len(holds) == 0:
            return None
        later_values = np.min([self.values(part)[span] for part in later], axis=0)
        j = window.start + int(holds[int(np.argmax(later_values[holds]))])  # where the later part comes closest
        first = window.start + int(holds[0])
        deepest = window.start + int(holds[int(np.argmax(now_values[holds]))])  # usually the waypoint inside it
        failing = min(later, key=lambda part: self.values(part)[j])
        now_text = " and ".join(_shorten(to_text(part), 60) for part in now)
        when = self.moment(deepest) if deepest == first else f"{self.moment(deepest)} (first {self.moment(first)})"
        if isinstance(failing, Eventually):
            after = self.window(failing, j)
            values = self.values(failing.child)[after.start : after.stop]
            if len(values) == 0:
                return j, f"because {now_text} holds {when}, but the trace ends before {_shorten(to_text(failing), 60)} can hold"
            k = after.start + int(np.argmax(values))
            sample, reason = self.decide(failing.child, k, True)
            return sample, (
                f"because {now_text} holds {when}, but {_shorten(to_text(failing.child), 60)} never holds after it; "
                f"closest afterwards {reason}"
            )
        sample, reason = self.decide(failing, j, True)
        return sample, (
            f"because {now_text} holds {when}, but {_shorten(to_text(failing), 60)} fails after it: {_clause_reason(reason)}"
        )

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
        right_text, left_text = _shorten(to_text(node.right), 60), _shorten(to_text(node.left), 60)
        reached = np.flatnonzero(right[window.start : window.stop] >= 0)
        if len(reached) == 0:
            j = window.start + int(np.argmax(right[window.start : window.stop]))
            sample, reason = self.decide(node.right, j, True)
            return sample, f"because {right_text} never holds; closest {reason}"
        j = window.start + int(reached[0])
        if j == i:  # the right side holds at once, so it is the left side's value here that decides
            return self.decide(node.left, i, True)
        blocking = i + int(np.argmin(left[i:j]))
        sample, reason = self.decide(node.left, blocking, True)
        return sample, (
            f"because {right_text} holds first {self.moment(j)}, but {left_text} must hold until then and fails "
            f"before it: {_clause_reason(reason)}"
        )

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


def _is_box(node: Formula) -> TypeGuard[And]:
    if not isinstance(node, And):
        return False
    sides = [child for child in node.operands if isinstance(child, LinearPredicate) and len(child.terms) == 1]
    return len(sides) == len(node.operands) and {side.terms[0][0] for side in sides} <= {"x", "y"}


def _box_text(node: And) -> str:
    return "the box " + " and ".join(to_text(child) for child in node.operands)


def _clause_reason(reason: str) -> str:
    """A nested reason as the rest of a sentence ("at t = 1 s: ..." stays, "because ..." loses its "because")."""
    return reason[len("because ") :] if reason.startswith("because ") else reason


def explain(
    formula: Formula, signal: Signal, limit: int = 3, waypoint_times: Sequence[float] | None = None,
    max_chars: int = _MAX_CHARS,
) -> Explanation:
    """Rank the failing clauses of the top-level conjunction (worst first) and say why each fails.

    `waypoint_times`: the signal time (the sample index for an index-time path) at which the start and
    each waypoint are reached, in order; moments are then named by the planner's own waypoint numbers
    ("at waypoint 2", "between waypoint 2 and waypoint 3"). The `limit` worst clauses get their full
    reason; every other failing clause is still named, within `max_chars`.
    """
    walker = _Walker(formula, signal, waypoint_times)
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
    rest = [f"{_shorten(to_text(clause), 60)} (clause rho {_number(margin)})" for margin, clause in failing[len(clauses) :]]
    if rest:
        # Every failing clause is named; only the size of each name is bounded.
        budget = max(0, max_chars - sum(len(line) + 1 for line in lines))
        width = max(24, budget // len(rest) - 4)
        lines.append("- also failing: " + "; ".join(_shorten(item, width) for item in rest))
    return Explanation(rho, "\n".join(lines), tuple(clauses))
