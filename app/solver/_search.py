"""Local search over visit plans, guided by robustness.

A plan is a sequence of visits (target, slack before arrival, dwell after arrival), a final hold, a
pace and a turn share. Its timed path: from the start, each leg follows a shortest path that keeps clear of hard
obstacles, of gated boxes whose key has not been visited yet and (where possible) of every other
region; each segment takes its length at the pace plus time to turn onto it; slack slows a leg down,
dwell holds the robot at the target point. The search starts from the formula's visit sequences
(`sequence_plans`) and climbs the objective's shortfall (see
`_score`), with moves that insert a visit (fetching the keys of the gates the leg needs first, in the
order that makes the tour shortest),
delete, swap or retarget one, set a slack, a dwell or the final hold to a time the formula mentions,
or change the pace or the turn share. Plateaus are left by random kicks from the best plan.

The search spends an `Effort` budget: per plan evaluated one unit plus its signal's samples times the
formula's temporal work (`temporal_work`: 1 per eventually / always, 3 per until, whose windows cost
most) over `SAMPLE_WORK_PER_UNIT` (a chip spec with five door rules costs about ten times what a
household reach does, as it takes), one per search step or kick, two per path planned and
`TRACKING_COST` per acceptance check. Counting work instead of seconds makes the answer for a spec the same on any machine load; the
wall clock is only a safety cap (and a cancel check), both polled between evaluations.
"""

from __future__ import annotations

import heapq
import itertools
import math
import random
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from functools import partial

from app.solver._analysis import SpecInfo, Step, Target
from app.solver._geometry import PathPlanner
from app.solver._ir import Node, Shape, walk
from app.solver._score import Objective
from app.stl import Signal

HARD_MARGINS = (0.35, 0.22, 0.12, 0.06, 0.03)  # the last two: doorways narrower than 0.24 m
CLEARANCE_SHARE = 0.8  # the margin asked of a plan whose legs keep only clearance c: this share of c
SOFT_EXTRA = 0.1
TIME_MARGIN = 0.6
PACES = (0.7, 0.85, 0.95, 1.0)  # tight deadlines need more than the comfortable 70 % of v_max
TURN_ALLOWANCE = 1.5  # time to turn by an angle: this many times angle / w_max (raised on refusals)
# share of that allowance a plan gives its corners: 2/3 of 1.5 is just the time to turn at w_max, for
# deadlines the comfortable corners would miss (a tour through five doors has some thirty)
TURN_SHARES = (1.0, 2 / 3)


@dataclass(frozen=True)
class Visit:
    target: int
    slack: float = 0.0
    dwell: float = 0.0


@dataclass(frozen=True)
class Plan:
    visits: tuple[Visit, ...] = ()
    hold: float = 1.0
    pace: float = PACES[0]  # nominal speed as a fraction of v_max
    turn_share: float = TURN_SHARES[0]

    def signature(self) -> tuple:
        visits = tuple((v.target, round(v.slack, 2), round(v.dwell, 2)) for v in self.visits)
        return (visits, round(self.hold, 2), self.pace, round(self.turn_share, 3))


@dataclass
class Timeline:
    waypoints: list[tuple[float, float, float]]  # (x, y, t)
    arrivals: list[float]  # time each visit's target point is reached
    departures: list[float]
    earliest: list[float]  # arrival time with zero slack
    feasible: bool
    clearance: float = math.inf  # the least obstacle clearance a leg had to make do with (`HARD_MARGINS`)


@dataclass
class Evaluation:
    plan: Plan
    timeline: Timeline
    score: float  # shortfall minus a small preference for short, simple plans
    rho: float
    shortfall: float  # 0 when every top-level conjunct meets the margin


SAMPLE_WORK_PER_UNIT = 1000
TRACKING_COST = 25  # effort units of one acceptance check (a controller simulation and a verification)
MAX_TOUR_STATES = 400  # (targets reached, position, open gates) states a key tour may settle
WINDOW_WEIGHT = 10.0  # a key tour's cost per second on a stretch with a short window (see `_schedule`)
FLAT_SHARE = 0.1  # a tenth of the effort budget without robustness progress lowers the margin, as `patience` kicks do
LADDER_TRIES = 6  # untracked candidates with rho >= 0 tried when the search stops without an accepted plan


def temporal_work(root: Node) -> int:
    """How much verifying one sample of the formula costs, in eventually/always-equivalents."""
    return max(1, sum(3 if n.op == "until" else 1 for n in walk(root) if n.op in ("ev", "alw", "until")))


class Effort:
    """A deterministic work budget, with the caller's deadline (a request's budget, if it set one) and a
    cancel check.

    `spend(n)` counts work; `exhausted()` is true once the units are spent, the caller's deadline has
    passed or `should_stop()` says so; `stopped_by` names which ("effort", "deadline", "cancelled").
    Without a deadline nothing reads the clock: the effort alone decides the answer."""

    def __init__(self, units: int, wall_deadline: float | None, should_stop: Callable[[], bool] | None = None) -> None:
        self.units = units
        self.used = 0
        self.wall_deadline = wall_deadline
        self.should_stop = should_stop
        self.stopped_by: str | None = None

    def spend(self, units: int = 1) -> None:
        self.used += units

    def exhausted(self) -> bool:
        if self.stopped_by is None:
            if self.used >= self.units:
                self.stopped_by = "effort"
            elif self.wall_deadline is not None and time.monotonic() >= self.wall_deadline:
                self.stopped_by = "deadline"
            elif self.should_stop is not None and self.should_stop():
                self.stopped_by = "cancelled"
        return self.stopped_by is not None

    def interrupted(self) -> bool:
        """Stopped by something other than spent effort: no further work at all, not even the ladder."""
        return self.exhausted() and self.stopped_by != "effort"


@dataclass
class SearchStats:
    evaluations: int = 0
    steps: int = 0
    kicks: int = 0
    paths: int = 0
    candidates_verified: int = 0


class Planner:
    """Builds timelines for plans of one spec, with caches for paths and evaluations."""

    def __init__(
        self, info: SpecInfo, objective: Objective, v_max: float, period: float,
        judged_signal: Callable[[Sequence[tuple[float, float, float]]], Signal],
        timing_only: bool = False, w_max: float = math.inf, heading: float = 0.0, tail_s: float = 0.0,
    ) -> None:
        """`judged_signal(timed_path)`: the signal temporal verification judges for a timed path `(t, x, y)`
        (from `app.verification`). `timing_only`: the visits are given waypoints joined by straight legs;
        only times are searched. `tail_s`: how long the final trajectory goes on after the last waypoint."""
        self.temporal_work = temporal_work(info.root)
        self.tail_s = tail_s
        self.info = info
        self.objective = objective
        self.timing_only = timing_only
        self.w_max = w_max
        self.judged_signal = judged_signal
        self.turn_allowance = TURN_ALLOWANCE
        self.heading = heading
        self.v_max = v_max
        self.period = period
        self._planners: dict[tuple, PathPlanner] = {}
        self._paths: dict[tuple, list | None] = {}
        self._clearances: dict[tuple, float] = {}
        self._reaches: dict[tuple, tuple[Visit, ...] | None] = {}
        self._evals: dict[tuple, Evaluation] = {}
        self._opened_by: dict[tuple[int, float], set[int]] = {}
        self.stats = SearchStats()
        self.margin = 0.25
        self.effort = Effort(10**12, math.inf)  # replaced by the search's budget
        self.found: dict[tuple, Evaluation] = {}  # plans with rho >= 0, by timed path: the margin ladder

    # --- geometry -------------------------------------------------------------------------------
    def _planner(self, obstacles: tuple[Shape, ...], margin: float) -> PathPlanner:
        key = (obstacles, margin)
        planner = self._planners.get(key)
        if planner is None:
            planner = PathPlanner(self.info.bounds, list(obstacles), margin)
            self._planners[key] = planner
        return planner

    def closed_boxes(self, open_gates: frozenset[int]) -> list[Shape]:
        return [b for i, g in enumerate(self.info.gates) if i not in open_gates for b in g.boxes]

    def leg(self, start: tuple[float, float], goal: tuple[float, float], open_gates: frozenset[int]) -> list | None:
        if self.timing_only:
            return [start, goal]
        key = (start, goal, open_gates)
        if key in self._paths:
            return self._paths[key]
        self.stats.paths += 1
        self.effort.spend(2)
        closed = self.closed_boxes(open_gates)
        opened = [b for i, g in enumerate(self.info.gates) if i in open_gates for b in g.boxes]
        ends = [start, goal]

        def free_of_ends(boxes: list[Shape], extra: float) -> list[Shape]:
            return [b for b in boxes if not any(b.contains(x, y, extra) for x, y in ends)]

        soft = free_of_ends(self.info.soft + opened, HARD_MARGINS[0] + SOFT_EXTRA)
        soft_no_doors = free_of_ends(self.info.soft, HARD_MARGINS[0] + SOFT_EXTRA)
        result = None
        attempts = [(soft, SOFT_EXTRA, HARD_MARGINS[0]), (soft_no_doors, SOFT_EXTRA, HARD_MARGINS[0])]
        attempts += [([], 0.0, m) for m in HARD_MARGINS]
        for soft_set, extra, margin in attempts:
            obstacles = tuple(
                [b.inflate(margin) for b in self.info.hard + closed]
                + [b.inflate(margin + extra) for b in soft_set]
            )
            result = self._planner(obstacles, margin).path(start, goal)
            if result is not None:
                self._clearances[key] = margin
                break
        self._paths[key] = result
        return result

    def leg_clearance(self, start: tuple[float, float], goal: tuple[float, float], open_gates: frozenset[int]) -> float:
        """The clearance the (already planned) leg keeps from the obstacles: a narrow passage's."""
        return self._clearances.get((start, goal, open_gates), math.inf)

    def gates_opened_by(self, target: Target, dwell: float) -> set[int]:
        key = (target.index, dwell)
        found = self._opened_by.get(key)
        if found is None:
            x, y = target.point
            found = self._opened_by[key] = {
                i
                for i, g in enumerate(self.info.gates)
                if dwell >= g.dwell + 0.3 * (g.dwell > 0) and any(k.contains(x, y) for k in g.keys)
            }
        return found

    # --- timelines ------------------------------------------------------------------------------
    def timeline(self, plan: Plan) -> Timeline:
        targets = self.info.targets
        pos = self.info.start
        t = 0.0
        waypoints = [(pos[0], pos[1], 0.0)]
        open_gates: frozenset[int] = frozenset()
        arrivals: list[float] = []
        departures: list[float] = []
        earliest: list[float] = []
        heading = self.heading
        clearance = math.inf
        for visit in plan.visits:
            target = targets[visit.target]
            path = self.leg(pos, target.point, open_gates)
            if path is None:
                return Timeline(waypoints, arrivals, departures, earliest, False)
            if not self.timing_only:
                clearance = min(clearance, self.leg_clearance(pos, target.point, open_gates))
            # each segment: its length at the nominal speed plus the turn onto it at (nearly) w_max
            pieces = []
            for a, b in zip(path, path[1:]):
                length = math.dist(a, b)
                if length < 1e-9:
                    continue
                direction = math.atan2(b[1] - a[1], b[0] - a[0])
                turn = abs((direction - heading + math.pi) % (2 * math.pi) - math.pi)
                heading = direction
                turn_time = self.turn_allowance * plan.turn_share * turn / self.w_max
                pieces.append((b, length / (self.v_max * plan.pace) + turn_time))
            travel = sum(d for _, d in pieces)
            earliest.append(t + travel)
            duration = travel + visit.slack
            if pieces:
                run = 0.0
                for b, d in pieces:
                    run += d
                    waypoints.append((b[0], b[1], t + duration * run / travel))
            elif visit.slack > 0:
                waypoints.append((pos[0], pos[1], t + duration))
            t += duration
            arrivals.append(t)
            if visit.dwell > 0:
                t += visit.dwell
                waypoints.append((target.point[0], target.point[1], t))
            departures.append(t)
            pos = target.point
            open_gates = open_gates | self.gates_opened_by(target, visit.dwell)
        # The final trajectory runs on `tail_s` past the last waypoint, the controller still closing in
        # on it: a window that opens in that tail is judged on the path's robot standing at the last
        # waypoint but on a trajectory that may not be there yet, so hold past it. (A window that opens
        # after both end is judged on both held at their final state, never met vacuously.)
        if self.timing_only:  # the answer is one time per given waypoint: no hold after the last
            return Timeline(_dedupe(waypoints), arrivals, departures, earliest, True, clearance)
        end = t + max(plan.hold, self.period)
        for c in self.info.times:
            if end < c <= end + self.tail_s + 1e-9:
                end = c + TIME_MARGIN
        waypoints.append((pos[0], pos[1], end))
        return Timeline(_dedupe(waypoints), arrivals, departures, earliest, True, clearance)

    def signal(self, waypoints: list[tuple[float, float, float]]) -> Signal:
        """The timed path as temporal verification samples and holds it (thin regions are not stepped over,
        the robot stays at its last waypoint as far as the spec looks)."""
        return self.judged_signal([(t, x, y) for x, y, t in waypoints])

    def evaluate(self, plan: Plan) -> Evaluation:
        key = plan.signature()
        cached = self._evals.get(key)
        if cached is not None:
            return cached
        self.stats.evaluations += 1
        self.effort.spend()
        timeline = self.timeline(plan)
        if not timeline.feasible:
            result = Evaluation(plan, timeline, -1e9, -math.inf, -1e9)
        else:
            signal = self.signal(timeline.waypoints)
            self.effort.spend(len(signal) * self.temporal_work // SAMPLE_WORK_PER_UNIT)
            # a plan through a passage narrower than the comfortable clearance cannot be more robust than
            # the passage allows: ask for that much (as a thin region caps what its requirement asks)
            margin = min(self.margin, CLEARANCE_SHARE * timeline.clearance)
            score = self.objective.shortfall(signal, margin)
            rho = self.objective.rho(signal)
            total = timeline.waypoints[-1][2]
            simplicity = 1e-4 * total + 1e-3 * len(plan.visits) + 1e-3 * (plan.turn_share < 1)
            result = Evaluation(plan, timeline, score - simplicity, rho, score)
            if rho >= 0:
                self.found.setdefault((key, total), result)
        self._evals[key] = result
        return result

    def reset_scores(self, margin: float) -> None:
        self.margin = margin
        self._evals.clear()

    # --- moves ----------------------------------------------------------------------------------
    def open_gates_before(self, plan: Plan, index: int) -> frozenset[int]:
        opened: set[int] = set()
        for visit in plan.visits[:index]:
            opened |= self.gates_opened_by(self.info.targets[visit.target], visit.dwell)
        return frozenset(opened)

    def position_before(self, plan: Plan, index: int) -> tuple[float, float]:
        return self.info.targets[plan.visits[index - 1].target].point if index > 0 else self.info.start

    def key_dwell(self, target: Target) -> float:
        dwell = 0.0
        for g in self.info.gates:
            if g.dwell > 0 and any(k.contains(*target.point) for k in g.keys):
                dwell = max(dwell, g.dwell + TIME_MARGIN)
        return dwell

    def reach(self, pos, open_gates: frozenset[int], target: Target) -> list[Visit] | None:
        """Visits that reach `target` from `pos`: the keys of the gates on its way first, then the target.

        The keys are fetched in the order that makes the whole tour shortest (`_key_tour`)."""
        cache_key = (pos, open_gates, target.index)
        if cache_key not in self._reaches:
            tour = self._key_tour(pos, open_gates, (target,), (1.0,))
            self._reaches[cache_key] = None if tour is None else tour[0]
        found = self._reaches[cache_key]
        return None if found is None else list(found)

    def _key_tour(
        self, pos, open_gates: frozenset[int], targets: tuple[Target, ...], weights: tuple[float, ...]
    ) -> tuple[tuple[Visit, ...], list[int]] | None:
        """Visits of `targets` in order, with stops at keys wherever they make the way cheaper or possible
        (a target inside a closed gate's box only once that gate is open):
        Dijkstra over (targets reached, position, open gates). A leg costs its length over v_max plus the
        stop's dwell, times the weight of the target it leads towards (a heavy weight: that stretch has a
        short window, so keys the later targets need are fetched before it). Returns the visits and the
        index of each target's visit."""
        keys = [t for t in self.info.targets if self._opens(t)]
        tie = itertools.count()
        frontier: list = [(0.0, next(tie), 0, pos, open_gates, (), ())]
        settled: set[tuple] = set()
        while frontier and len(settled) < MAX_TOUR_STATES:
            cost, _, stage, here, opened, visits, marks = heapq.heappop(frontier)
            if stage == len(targets):
                return visits, list(marks)
            if (stage, here, opened) in settled:
                continue
            settled.add((stage, here, opened))
            target = targets[stage]
            path = None if self._gated(target, opened) else self.leg(here, target.point, opened)
            if path is not None:
                dwell = self.key_dwell(target)
                cost_to = cost + (_length(path) / self.v_max + dwell) * weights[stage]
                state = (stage + 1, target.point, opened | self.gates_opened_by(target, dwell))
                step = (Visit(target.index, dwell=dwell),)
                heapq.heappush(frontier, (cost_to, next(tie), *state, visits + step, marks + (len(visits),)))
            for key in keys:
                dwell = self.key_dwell(key)
                newly = self.gates_opened_by(key, dwell) - opened
                if not newly or key.point == here or self._gated(key, opened):
                    continue
                path = self.leg(here, key.point, opened)
                if path is None:
                    continue
                cost_to = cost + (_length(path) / self.v_max + dwell) * weights[stage]
                step = (Visit(key.index, dwell=dwell),)
                heapq.heappush(frontier, (cost_to, next(tie), stage, key.point, opened | newly, visits + step, marks))
        return None

    def _gated(self, target: Target, open_gates: frozenset[int]) -> bool:
        """Whether `target` lies in a box closed until a key (`(not in(A)) until in(B)` with A the target
        itself): the path planner lets a leg end inside any box, the tour must not."""
        x, y = target.point
        return any(b.contains(x, y) for b in self.closed_boxes(open_gates))

    def _opens(self, target: Target) -> bool:
        return bool(self.gates_opened_by(target, self.key_dwell(target)))

    def sequence_plans(self) -> list[Plan]:
        """Plans that follow the formula's visit sequences (`SpecInfo.sequences`), one per sequence, pace
        and turn share."""
        plans = []
        for steps in self.info.sequences:
            for pace in PACES:
                for share in TURN_SHARES:
                    plan = self._schedule(steps, Plan(pace=pace, turn_share=share))
                    if plan is not None:
                        plans.append(plan)
        return plans

    def _schedule(self, steps: tuple[Step, ...], plan: Plan) -> Plan | None:
        """The steps visited group by group (a requirement and the steps nested in it), each group as one
        key tour, each arrival slowed to land in its step's window.

        Groups go in the order of their windows' ends. Within a group, a step with a finite window after
        its anchor weighs `WINDOW_WEIGHT` in the tour, so the keys it needs are fetched before the anchor."""
        by_box = {t.box: t for t in self.info.targets}
        groups: list[list[int]] = []
        for i, step in enumerate(steps):
            if step.box not in by_box:
                continue
            if step.anchor is None:
                groups.append([i])
            elif groups and step.anchor in groups[-1]:
                groups[-1].append(i)
        groups.sort(key=lambda g: (steps[g[0]].hi, steps[g[0]].lo))
        arrival: dict[int, float] = {}
        for group in groups:
            k = len(plan.visits)
            targets = tuple(by_box[steps[i].box] for i in group)
            weights = tuple(
                WINDOW_WEIGHT if steps[i].anchor is not None and math.isfinite(steps[i].hi) else 1.0 for i in group
            )
            tour = self._key_tour(self.position_before(plan, k), self.open_gates_before(plan, k), targets, weights)
            if tour is None:
                continue
            visits, marks = tour
            plan = replace(plan, visits=plan.visits + visits)
            for i, mark in zip(group, marks):
                step, index = steps[i], k + mark
                timeline = self.timeline(plan)
                if not timeline.feasible:
                    return None
                origin = 0.0 if step.anchor is None else arrival[step.anchor]
                lo, hi = origin + step.lo, origin + step.hi
                if step.early:
                    goal = lo - TIME_MARGIN
                elif hi - lo > 2 * TIME_MARGIN:
                    goal = lo + TIME_MARGIN
                else:
                    goal = (lo + hi) / 2
                slack = max(0.0, round(goal - timeline.earliest[index], 3))
                new_visits = list(plan.visits)
                dwell = new_visits[index].dwell
                if step.dwell > 0:
                    dwell = max(dwell, step.dwell + 2 * TIME_MARGIN)
                new_visits[index] = replace(new_visits[index], slack=slack, dwell=dwell)
                plan = replace(plan, visits=tuple(new_visits))
                arrival[i] = timeline.earliest[index] + slack
        return plan if plan.visits else None

    def neighbours(self, plan: Plan, current: Evaluation) -> list[Callable[[], Plan | None]]:
        """The moves from `plan`, each a thunk building the neighbour (inserts plan paths: built lazily)."""
        out: list[Callable[[], Plan | None]] = []
        visits = list(plan.visits)
        n = len(visits)
        info = self.info
        timeline = current.timeline

        def with_visits(new_visits: list[Visit]) -> Callable[[], Plan | None]:
            return lambda: replace(plan, visits=tuple(new_visits))

        def insert(k: int, target: Target) -> Callable[[], Plan | None]:
            def build() -> Plan | None:
                inserted = self.reach(self.position_before(plan, k), self.open_gates_before(plan, k), target)
                return None if inserted is None else replace(plan, visits=tuple(visits[:k] + inserted + visits[k:]))

            return build

        def insert_after_waiting(k: int, target: Target) -> Callable[[], Plan | None]:
            """Insert, and move every wait before it onto the new visit: a late window is best met by
            waiting just before the visit it is about (and a key chain before the wait still opens doors)."""

            def build() -> Plan | None:
                inserted = self.reach(self.position_before(plan, k), self.open_gates_before(plan, k), target)
                if inserted is None:
                    return None
                moved = sum(v.slack + max(0.0, v.dwell - self.key_dwell(info.targets[v.target])) for v in visits[:k])
                if moved <= 0:
                    return None
                earlier = [replace(v, slack=0.0, dwell=min(v.dwell, self.key_dwell(info.targets[v.target]))) for v in visits[:k]]
                last = k + len(inserted) - 1
                draft = replace(plan, visits=tuple(earlier + inserted + visits[k:]))
                timeline = self.timeline(draft)
                if not timeline.feasible:
                    return None
                base = timeline.earliest[last]
                # arrive where the moved wait would land, or at the nearest time the formula names after it
                goals = [c + TIME_MARGIN for c in info.times if c + TIME_MARGIN >= base]
                arrive = min(goals, key=lambda g: abs(g - (base + moved)), default=base + moved)
                new_visits = list(draft.visits)
                new_visits[last] = replace(new_visits[last], slack=round(arrive - base, 3))
                return replace(plan, visits=tuple(new_visits))

            return build

        if not self.timing_only:
            for k in range(n + 1):
                for target in info.targets:
                    if not (k > 0 and visits[k - 1].target == target.index):
                        out.append(insert(k, target))
                        if k > 0:
                            out.append(insert_after_waiting(k, target))
            for k in range(n):
                out.append(with_visits(visits[:k] + visits[k + 1 :]))
                if k + 1 < n:
                    out.append(with_visits(visits[:k] + [visits[k + 1], visits[k]] + visits[k + 2 :]))
                for target in info.targets:
                    if target.index != visits[k].target:
                        out.append(with_visits(visits[:k] + [replace(visits[k], target=target.index)] + visits[k + 1 :]))
        if not timeline.feasible:
            return out
        times = info.times
        for k in range(n):
            arrive = timeline.arrivals[k]
            base = timeline.earliest[k]
            slack_options = {0.0}
            dwell_options = {0.0}
            for c in times:
                for goal in (c + TIME_MARGIN, c - TIME_MARGIN):
                    if goal > base:
                        slack_options.add(round(goal - base, 3))
                    if goal > arrive:
                        dwell_options.add(round(goal - arrive, 3))
            for d in info.dwells:
                dwell_options.add(d + TIME_MARGIN)
                dwell_options.add(d + 2 * TIME_MARGIN)
            if self.timing_only:  # one time per given waypoint: a wait is slack, never a dwell
                dwell_options = {visits[k].dwell}
            for value in slack_options:
                if abs(value - visits[k].slack) > 1e-6:
                    out.append(with_visits(visits[:k] + [replace(visits[k], slack=value)] + visits[k + 1 :]))
            for value in dwell_options:
                if abs(value - visits[k].dwell) > 1e-6:
                    out.append(with_visits(visits[:k] + [replace(visits[k], dwell=value)] + visits[k + 1 :]))
        for pace in PACES:
            if pace != plan.pace:
                out.append(partial(replace, plan, pace=pace))
        for share in TURN_SHARES:
            if share != plan.turn_share:
                out.append(partial(replace, plan, turn_share=share))
        end = timeline.waypoints[-1][2] - plan.hold
        for hold in {0.5, 1.0, 3.0, *(c + TIME_MARGIN - end for c in times)}:
            if hold > 0 and abs(hold - plan.hold) > 1e-6:
                out.append(partial(replace, plan, hold=hold))
        return out


def _length(path: list[tuple[float, float]]) -> float:
    return sum(math.dist(a, b) for a, b in zip(path, path[1:]))


def _dedupe(waypoints: list[tuple[float, float, float]]) -> list[tuple[float, float, float]]:
    out = [waypoints[0]]
    for w in waypoints[1:]:
        if w[2] > out[-1][2] + 1e-9:
            out.append(w)
    return out


def local_search(
    planner: Planner,
    effort: Effort,
    rng: random.Random,
    accept=None,
    initial: list[Plan] | None = None,
    patience: int = 12,
    progress: Callable[[dict], None] | None = None,
) -> tuple[Evaluation | None, Evaluation]:
    """Climb until a plan meets the margin and `accept` (e.g. a tracking check) or the effort is spent.

    The margin is a wish, not a requirement (a ladder, not a wall): after `patience` kicks or
    `FLAT_SHARE` of the effort without progress in robustness it is lowered (down to 0, where only
    rho >= 0 is asked) and the most robust plan found so far with rho >= 0 is tried; when the effort
    is spent, the best untried ones are (up to `LADDER_TRIES` in all). A plan `accept` refuses raises
    the margin again.
    Returns (accepted evaluation or None, best evaluation seen).
    """
    stats = planner.stats
    planner.effort = effort
    seeds = list(initial) if initial else [Plan(), *planner.sequence_plans()]
    current = max((planner.evaluate(p) for p in seeds), key=lambda e: e.score)
    best = current
    tabu: set[tuple] = {current.plan.signature()}
    rejected: set[tuple] = set()
    ladder_tries = 0
    stale = 0
    progress_at = 0  # effort used when the shortfall last improved (or the margin last changed)
    best_rho = -math.inf

    def tried(e: Evaluation) -> bool:
        return (e.plan.signature(), e.timeline.waypoints[-1][2]) in rejected

    def attempt(e: Evaluation) -> bool:
        stats.candidates_verified += 1
        effort.spend(TRACKING_COST)
        if accept is None or accept(e):
            return True
        rejected.add((e.plan.signature(), e.timeline.waypoints[-1][2]))
        return False

    def ladder(limit: int) -> Evaluation | None:
        """The most robust untried plans with rho >= 0 found so far, tracked in turn (at most `limit`)."""
        nonlocal ladder_tries
        found = sorted((e for e in planner.found.values() if not tried(e)), key=lambda e: -e.rho)
        for e in found[:limit]:
            if ladder_tries >= LADDER_TRIES or effort.interrupted():
                break
            ladder_tries += 1
            if attempt(e):
                return e
        return None

    def report() -> None:
        nonlocal best_rho
        best_rho = max(best_rho, best.rho)
        if progress is not None:
            progress({"effort_used": effort.used, "effort_budget": effort.units, "best_rho": best_rho})

    while not effort.exhausted():
        report()
        if current.shortfall >= 0 and current.timeline.feasible and not tried(current):
            if attempt(current):
                return current, best
            # refused (the controller could not follow it): ask for more margin and slower corners
            planner.turn_allowance = min(planner.turn_allowance * 1.5, 4.5)
            planner.reset_scores(planner.margin + 0.15)
            current = best = planner.evaluate(current.plan)
            stale = 0
            progress_at = effort.used
        if planner.margin > 0 and effort.used - progress_at >= FLAT_SHARE * effort.units:
            # long plans of a costly spec climb a few steps per tenth of the budget, each by the
            # tie-breaker alone: the kicks that count `patience` would never come
            stale = patience
        elif stale < patience or planner.margin <= 0:
            stats.steps += 1
            effort.spend()
            improved = _best_neighbour(planner, current, rng, effort)
            if improved is not None:
                current = improved
                tabu.add(current.plan.signature())
                if current.score > best.score:
                    if current.shortfall > best.shortfall + 1e-6:  # progress is robustness, not the tie-breaker
                        stale = 0
                        progress_at = effort.used
                    best = current
                continue
            stale += 1
        if stale >= patience and planner.margin > 0:
            planner.reset_scores(planner.margin * 0.4 if planner.margin > 0.05 else 0.0)
            accepted = ladder(1)
            if accepted is not None:
                return accepted, best
            best = planner.evaluate(best.plan)
            current = planner.evaluate(current.plan)
            stale = 0
            progress_at = effort.used
            continue
        # plateau: kick from the best plan (or the current one) with a few random moves
        stats.kicks += 1
        effort.spend()
        plan = (best if stale % 3 else current).plan
        for _ in range(rng.randint(1, 3)):
            moves = planner.neighbours(plan, planner.evaluate(plan))
            rng.shuffle(moves)
            chosen = None
            for move in moves[:20]:
                candidate = move()
                if candidate is not None:
                    chosen = candidate
                    if candidate.signature() not in tabu:
                        break
            if chosen is None or effort.exhausted():
                break
            plan = chosen
        current = planner.evaluate(plan)
        tabu.add(plan.signature())
    if current.shortfall >= 0 and current.timeline.feasible and not tried(current) and not effort.interrupted():
        if attempt(current):
            return current, best
    accepted = ladder(LADDER_TRIES)
    return accepted, best


def _best_neighbour(planner: Planner, current: Evaluation, rng: random.Random, effort: Effort) -> Evaluation | None:
    """The best improving neighbour among a random sample: stop early once one improves and enough were seen."""
    moves = planner.neighbours(current.plan, current)
    rng.shuffle(moves)
    enough = max(24, len(moves) // 3)
    improved = None
    for count, move in enumerate(moves, start=1):
        if effort.exhausted():
            break
        plan = move()
        if plan is None:
            continue
        e = planner.evaluate(plan)
        if e.score > current.score + 1e-9 and (improved is None or e.score > improved.score):
            improved = e
        if improved is not None and count >= enough:
            break
    return improved
