"""Specs drawn over any scenario's regions, by family, with the clauses each one is made of.

A draft picks regions by kind, never by name: targets are the areas a robot may be sent to (rooms,
keys, goals, chargers) that do not hold the start. Time bounds come from a travel estimate with random
slack, so most drafts are satisfiable: the time the solver took to reach the first region from the start
(`reach_s`, measured once per build: it knows the doors, keys and charging a map demands), then the
straight distance between region centres at `_PLANNING_SPEED_SHARE` of v_max, times a detour factor on
maps with walls, obstacles, doors or rules. The solver decides which drafts are satisfiable; the rest
are counted and left out.

Each spec is drawn from its own generator seeded by (seed, index), so spec `i` is the same whatever N is:
a larger N on a second run only adds specs.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field
from typing import Any

from app.scenarios import Scenario

TARGET_KINDS = ("room", "key", "goal", "charger")
HARD_KINDS = ("wall", "obstacle", "door")
FAMILIES = (
    "reach", "deadline", "dwell", "dwell-deadline", "sequence", "sequence-deadline", "any-order", "avoidance",
    "until", "time-window", "stay-out", "implies", "patrol", "choice",
)
_PLANNING_SPEED_SHARE = 0.6
_DETOUR_OPEN = 1.3
_DETOUR_OBSTRUCTED = 2.5


@dataclass(frozen=True)
class Clause:
    """One conjunct of the instruction's formula as a reader would state it."""

    text: str  # the STL of the clause
    meaning: str  # what it demands, in words
    regions: tuple[str, ...]  # the regions it names, in the order it names them
    window: tuple[float, float] | None = None  # the time window on the regions' visit, when it has one
    dwell_s: float = 0.0
    avoid: bool = False  # the regions must not be entered (within `window` when one is given)


@dataclass(frozen=True)
class SpecDraft:
    index: int
    family: str
    params: dict[str, Any]
    clauses: tuple[Clause, ...]
    order: tuple[str, ...] = ()  # regions the clauses force to be visited in this order
    order_reason: str = ""
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def stl(self) -> str:
        if len(self.clauses) == 1:
            return self.clauses[0].text
        return " and ".join(_grouped(clause.text) for clause in self.clauses)


def _grouped(text: str) -> str:
    return text if text.startswith("(") and text.endswith(")") and _balanced_inside(text) else f"({text})"


def _balanced_inside(text: str) -> bool:
    depth = 0
    for i, char in enumerate(text):
        depth += char == "("
        depth -= char == ")"
        if depth == 0 and i < len(text) - 1:
            return False
    return True


class SpecGenerator:
    """Drafts of the instruction sets' kinds over `scenario`'s regions."""

    def __init__(self, scenario: Scenario, seed: int = 0, reach_s: dict[str, float] | None = None) -> None:
        self.scenario = scenario
        self.seed = seed
        start = scenario.robot.start
        self.start = (float(start.x), float(start.y))
        self.targets = [
            region for region in scenario.regions
            if region.kind in TARGET_KINDS and not region.geometry.contains(_point(self.start))
        ]
        if len(self.targets) < 2:
            raise ValueError(
                f"scenario {scenario.name!r} has {len(self.targets)} region(s) of kinds {', '.join(TARGET_KINDS)} "
                "away from the start; a dataset needs at least 2 to draw specs over"
            )
        obstructed = any(region.kind in HARD_KINDS for region in scenario.regions) or bool(scenario.rules)
        self.detour = _DETOUR_OBSTRUCTED if obstructed else _DETOUR_OPEN
        self.speed = float(scenario.robot.v_max) * _PLANNING_SPEED_SHARE
        self.reach_s = dict(reach_s or {})  # measured seconds from the start into a region (see `calibrate`)

    def draft(self, index: int, redraw: int = 0) -> SpecDraft:
        """Spec `index` (its `redraw`-th alternative, for when the first repeats an earlier spec)."""
        rng = random.Random(f"{self.seed}:{index}" + (f":{redraw}" if redraw else ""))
        family = FAMILIES[rng.randrange(len(FAMILIES))]
        picked = rng.sample(self.targets, min(3, len(self.targets)))
        names = [region.name for region in picked]
        return getattr(self, "_" + family.replace("-", "_"))(index, rng, names)

    def _travel(self, *names: str) -> float:
        """Estimated seconds from the start through the named regions' centres."""
        here, total = self.start, 0.0
        if names and names[0] in self.reach_s:
            here, total, names = self.scenario.region(names[0]).centre, self.reach_s[names[0]], names[1:]
        for name in names:  # never sooner than the region can be reached from the start at all
            there = self.scenario.region(name).centre
            total = max(total + math.dist(here, there) * self.detour / self.speed, self.reach_s.get(name, 0.0))
            here = there
        return total

    def _bound(self, rng: random.Random, seconds: float) -> float:
        return float(math.ceil(seconds * rng.uniform(1.2, 2.0) + rng.choice((1, 2, 4))))

    def _reach(self, index, rng, names):
        a = names[0]
        return SpecDraft(index, "reach", {"region": a}, (_reach(a),))

    def _deadline(self, index, rng, names):
        a = names[0]
        t = self._bound(rng, self._travel(a))
        return SpecDraft(index, "deadline", {"region": a, "deadline_s": t}, (_reach(a, (0.0, t)),))

    def _dwell(self, index, rng, names):
        a, d = names[0], float(rng.choice((1, 2, 3)))
        return SpecDraft(index, "dwell", {"region": a, "dwell_s": d}, (_dwell(a, d),))

    def _dwell_deadline(self, index, rng, names):
        a, d = names[0], float(rng.choice((1, 2, 3)))
        t = self._bound(rng, self._travel(a))
        return SpecDraft(index, "dwell-deadline", {"region": a, "dwell_s": d, "deadline_s": t}, (_dwell(a, d, t),))

    def _sequence(self, index, rng, names):
        count = rng.choice((2, 3)) if len(names) >= 3 else 2
        order = names[:count]
        return SpecDraft(
            index, "sequence", {"regions": order}, (_chain(order),), tuple(order),
            "the clause nests each visit inside the one before",
        )

    def _sequence_deadline(self, index, rng, names):
        a, b = names[:2]
        ta = self._bound(rng, self._travel(a))
        tb = max(self._bound(rng, self._travel(a, b)), ta + 1)
        clauses = (_reach(a, (0.0, ta)), _reach(b, (0.0, tb)), _until(b, a))
        return SpecDraft(
            index, "sequence-deadline", {"regions": [a, b], "deadlines_s": [ta, tb]}, clauses, (a, b),
            f"{b} may not be entered before {a} is reached",
        )

    def _any_order(self, index, rng, names):
        count = rng.choice((2, 3)) if len(names) >= 3 else 2
        chosen = names[:count]
        return SpecDraft(index, "any-order", {"regions": chosen}, tuple(_reach(name) for name in chosen))

    def _avoidance(self, index, rng, names):
        if len(names) < 3:
            return self._reach(index, rng, names)
        a, x = names[0], names[2]
        return SpecDraft(index, "avoidance", {"region": a, "avoid": x}, (_reach(a), _avoid(x)))

    def _until(self, index, rng, names):
        a, b = names[:2]
        return SpecDraft(
            index, "until", {"first": a, "then": b}, (_reach(b), _until(b, a)), (a, b),
            f"{b} may not be entered before {a} is reached",
        )

    def _time_window(self, index, rng, names):
        a = names[0]
        earliest = self._travel(a)
        lo = float(math.ceil(earliest * rng.uniform(1.5, 2.5) + 1))
        hi = lo + rng.choice((2, 3, 5))
        return SpecDraft(index, "time-window", {"region": a, "window_s": [lo, hi]}, (_reach(a, (lo, hi)),))

    def _stay_out(self, index, rng, names):
        a = names[0]
        out = float(math.ceil(self._travel(a) * rng.uniform(1.2, 2.0) + 1))
        t = out + self._bound(rng, self._travel(a))
        clauses = (_avoid(a, (0.0, out)), _reach(a, (0.0, t)))
        return SpecDraft(index, "stay-out", {"region": a, "stay_out_s": out, "deadline_s": t}, clauses)

    def _implies(self, index, rng, names):
        a, b = names[:2]
        t = self._bound(rng, self._travel(a, b) - self._travel(a)) + 1
        clauses = (
            _reach(a),
            Clause(
                f"always (in({a}) implies eventually[0,{t:g}] in({b}))",
                f"whenever the robot is in {a}, it must be in {b} within {t:g} s after", (a, b), (0.0, t),
            ),
        )
        return SpecDraft(
            index, "implies", {"trigger": a, "response": b, "within_s": t}, clauses, (a, b),
            f"being in {a} obliges a visit to {b} afterwards",
        )

    def _patrol(self, index, rng, names):
        a, b = names[:2]
        order = [a, b, a, b]
        return SpecDraft(
            index, "patrol", {"regions": [a, b], "rounds": 2}, (_chain(order),), tuple(order),
            "the clause nests each visit inside the one before",
        )

    def _choice(self, index, rng, names):
        a, b = names[:2]
        clause = Clause(f"eventually (in({a}) or in({b}))", f"be inside {a} or {b} at some moment", (a, b))
        return SpecDraft(index, "choice", {"regions": [a, b]}, (clause,))


def _point(xy: tuple[float, float]):
    import shapely

    return shapely.Point(*xy)


def _window_text(window: tuple[float, float] | None) -> str:
    return "" if window is None else f"[{window[0]:g},{window[1]:g}]"


def _reach(name: str, window: tuple[float, float] | None = None) -> Clause:
    if window is None:
        return Clause(f"eventually in({name})", f"be inside {name} at some moment", (name,))
    lo, hi = window
    when = f"by t = {hi:g} s" if lo == 0 else f"at some moment between t = {lo:g} and {hi:g} s"
    return Clause(f"eventually{_window_text(window)} in({name})", f"be inside {name} {when}", (name,), window)


def _dwell(name: str, seconds: float, deadline: float | None = None) -> Clause:
    window = (0.0, deadline) if deadline is not None else None
    when = f", starting by t = {deadline:g} s" if deadline is not None else ""
    return Clause(
        f"eventually{_window_text(window)} always[0,{seconds:g}] in({name})",
        f"stay inside {name} for {seconds:g} s without leaving{when}", (name,), window, dwell_s=seconds,
    )


def _avoid(name: str, window: tuple[float, float] | None = None) -> Clause:
    when = "" if window is None else f" until t = {window[1]:g} s"
    return Clause(f"always{_window_text(window)} not in({name})", f"never enter {name}{when}", (name,), window, avoid=True)


def _until(later: str, first: str) -> Clause:
    return Clause(f"(not in({later})) until in({first})", f"stay out of {later} until {first} is reached", (later, first))


def _chain(order: list[str]) -> Clause:
    text = f"in({order[-1]})"
    for name in reversed(order[:-1]):
        text = f"(in({name}) and eventually {text})"
    text = f"eventually {text}"
    return Clause(text, "visit " + ", then ".join(order), tuple(order))
