"""`solve(spec, scenario, budget_s)`: timed waypoints that satisfy an STL spec, found without any LLM."""

from __future__ import annotations

import math
import random
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal

from app.domain import SOLVER_MAX_EFFORT, SOLVER_MAX_WALL_S, Pose, TimedWaypoint, Waypoint
import shapely

from app.solver._analysis import SpecInfo, Target, analyse
from app.solver._ir import Box, Shape, to_ir
from app.solver._proofs import beyond_plans_reason, unsatisfiable_reason
from app.solver._score import Objective
from app.solver._search import Effort, Evaluation, Plan, Planner, Visit, local_search
from app.stl import Formula, Signal, StlError
from app.verification import TRAJECTORY_TAIL_S, judged_robustness, judged_signal, path_step, timed_path_signal, violations

if TYPE_CHECKING:
    from app.scenarios import Scenario

SolverStatus = Literal["solved", "unsatisfiable", "gave_up"]
# The search's budget is effort (plan evaluations, paths planned, 25 per tracking check): the same spec
# gets the same answer on any machine load. A deadline is the caller's (a request's budget), never the
# solver's own: without one, nothing but the effort stops the search.
DEFAULT_EFFORT = 150_000
MAX_EFFORT = SOLVER_MAX_EFFORT  # the most a request may ask for (Budgets.solver_effort)
MAX_BUDGET_S = SOLVER_MAX_WALL_S
ProgressCallback = Callable[[dict], None]

# accept(timed_path) -> rho of whatever extra check the caller wants (e.g. tracking by a controller);
# timed_path is [(t, x, y), ...] starting with the start at t = 0.
AcceptCheck = Callable[[list[tuple[float, float, float]]], float]


@dataclass
class SolverResult:
    """How a solve ended. `timed_waypoints` come after the start (the cascade's convention).

    `rho` is the spec's robustness on the densified piecewise-linear timed path (for a solved spec
    always >= 0); `tracked_rho` the caller's acceptance check on it, when one was given.
    """

    status: SolverStatus
    reason: str | None = None
    timed_waypoints: list[TimedWaypoint] = field(default_factory=list)
    rho: float | None = None
    tracked_rho: float | None = None
    stats: dict = field(default_factory=dict)

    @property
    def solved(self) -> bool:
        return self.status == "solved"

    @property
    def waypoints(self) -> list[Waypoint]:
        return [Waypoint(x=p.x, y=p.y) for p in self.timed_waypoints]


def scenario_bounds(scenario: Scenario) -> Box:
    b = scenario.bounds
    return Box(b.x_min, b.x_max, b.y_min, b.y_max)


def region_names(scenario: Scenario) -> dict[Shape, str]:
    names: dict[Shape, str] = {}
    for region in scenario.regions:
        if region.box is not None:
            b = region.box
            names[Box(b.x_min, b.x_max, b.y_min, b.y_max)] = region.name
    return names


def region_shapes(scenario: Scenario) -> dict[str, shapely.Polygon]:
    """The polygon regions' geometry by name (boxes are read from their inequalities)."""
    return {region.name: region.geometry for region in scenario.regions if region.polygon is not None}


def spec_view(spec: Formula, scenario: Scenario, start: tuple[float, float]) -> SpecInfo:
    """The solver IR of `spec` on `scenario`, analysed from `start`."""
    return analyse(to_ir(spec, region_shapes(scenario)), scenario_bounds(scenario), start, region_names(scenario))


def timed_path(start: Pose, timed: Sequence[TimedWaypoint]) -> list[tuple[float, float, float]]:
    return [(0.0, start.x, start.y)] + [(p.t, p.x, p.y) for p in timed]


def judged_paths(spec: Formula, scenario: Scenario) -> Callable[[Sequence[tuple[float, float, float]]], Signal]:
    """The timed path `(t, x, y)` as temporal verification judges `spec` on it (sampled on the robot's time
    step, densified, held to the spec's horizon), with the scenario's sample step read once (a polygon
    map's thinnest region is a pole-of-inaccessibility search each time it is asked)."""
    period, step = float(scenario.robot.dt), path_step(scenario)

    def judged(points: Sequence[tuple[float, float, float]]) -> Signal:
        return judged_signal(spec, Signal.from_timed_waypoints(points, period=period, max_step=step))

    return judged


def path_rho(spec: Formula, scenario: Scenario, path: list[tuple[float, float, float]]) -> float:
    """The spec's robustness on the timed path as the cascade's temporal verification samples and holds it."""
    return judged_robustness(spec, timed_path_signal(scenario, path))


@dataclass
class _Search:
    """What `solve` and `solve_times` share: the effort budget (with the caller's deadline and cancel
    check), the start, the analysed spec, and the check of a candidate timed path with its last verdicts."""

    spec: Formula
    scenario: Scenario
    start: Pose
    accept: AcceptCheck | None
    started: float
    budget: Effort
    info: SpecInfo
    verdicts: dict[str, float | None] = field(default_factory=dict)

    def planner(self, margin: float, *, timing_only: bool = False) -> Planner:
        robot = self.scenario.robot
        planner = Planner(
            self.info, Objective(self.spec, region_shapes(self.scenario)), float(robot.v_max), float(robot.dt),
            judged_paths(self.spec, self.scenario), timing_only=timing_only, w_max=float(robot.w_max),
            heading=self.start.theta, tail_s=TRAJECTORY_TAIL_S,
        )
        planner.margin = margin
        return planner

    def satisfied(self, timed: Sequence[TimedWaypoint]) -> bool:
        """Whether the timed path through `timed` satisfies the spec and the caller's `accept` (recorded in
        `verdicts` as `rho` and `tracked`)."""
        path = timed_path(self.start, timed)
        rho = path_rho(self.spec, self.scenario, path)
        tracked = self.accept(path) if self.accept is not None and rho >= 0 else None
        self.verdicts.update(rho=rho, tracked=tracked)
        return rho >= 0 and (tracked is None or tracked >= 0)

    def stats(self, planner: Planner) -> dict:
        return {
            **_effort_stats(self.budget),
            "evaluations": planner.stats.evaluations,
            "steps": planner.stats.steps,
            "kicks": planner.stats.kicks,
        }

    def elapsed_s(self) -> float:
        return round(time.monotonic() - self.started, 4)


def _start_search(
    spec: Formula, scenario: Scenario, budget_s: float | None, effort: int, start: Pose | None,
    accept: AcceptCheck | None, should_stop: Callable[[], bool] | None,
) -> _Search:
    started = time.monotonic()
    start = start or scenario.robot.start
    return _Search(
        spec, scenario, start, accept, started, Effort(max(int(effort), 1), _deadline(started, budget_s), should_stop),
        spec_view(spec, scenario, (start.x, start.y)),
    )


def solve(
    spec: Formula,
    scenario: Scenario,
    budget_s: float | None = None,
    *,
    effort: int = DEFAULT_EFFORT,
    start: Pose | None = None,
    accept: AcceptCheck | None = None,
    seed: int = 0,
    margin: float = 0.25,
    avoid: Sequence[Sequence[TimedWaypoint]] = (),
    should_stop: Callable[[], bool] | None = None,
    progress: ProgressCallback | None = None,
) -> SolverResult:
    """Search for timed waypoints satisfying `spec` (the full spec, standing rules included).

    Returns `solved` only for waypoints whose densified timed path has rho >= 0 and that `accept`
    (when given) scores >= 0; `unsatisfiable` with the reason when a necessary condition fails;
    `gave_up` when the `effort` budget is spent, the caller's deadline `budget_s` (seconds from now;
    None: none) passes or `should_stop()` turns true (with the best rho seen). `avoid` lists earlier answers a caller
    refused (they are not returned again). `progress` gets {effort_used, effort_budget, best_rho} (the
    highest so far) at every search step.
    """
    search = _start_search(spec, scenario, budget_s, effort, start, accept, should_stop)
    info, start, budget = search.info, search.start, search.budget
    stats: dict = {"targets": len(info.targets) - 1, "gates": len(info.gates), "hard_obstacles": len(info.hard)}

    def finish(status: SolverStatus, **kw) -> SolverResult:
        stats["time_s"] = search.elapsed_s()
        return SolverResult(status, stats=stats, **kw)

    reason = unsatisfiable_reason(info, float(scenario.robot.v_max))
    if reason is not None:
        return finish("unsatisfiable", reason=reason)
    reason = beyond_plans_reason(info)
    if reason is not None:
        return finish("gave_up", reason=reason)
    try:  # a spec over signals a path does not have (only x, y and time exist here) cannot be searched
        path_rho(spec, scenario, [(0.0, start.x, start.y), (1.0, start.x, start.y)])
    except StlError as exc:
        return finish("gave_up", reason=f"the solver cannot evaluate this spec on a path: {exc}")

    planner = search.planner(margin)
    refused = {tuple((round(p.x, 6), round(p.y, 6), round(p.t, 6)) for p in answer) for answer in avoid}

    def check(evaluation: Evaluation) -> bool:
        timed = to_timed(evaluation, info)
        if tuple((round(p.x, 6), round(p.y, 6), round(p.t, 6)) for p in timed) in refused:
            return False
        return search.satisfied(timed)

    accepted, best = local_search(planner, budget, random.Random(seed), accept=check, progress=progress)
    stats.update(search.stats(planner))
    stats.update(
        paths_planned=planner.stats.paths,
        candidates_checked=planner.stats.candidates_verified,
        final_margin=round(planner.margin, 3),
    )
    if accepted is not None:
        timed = to_timed(accepted, info)
        stats["visits"] = [info.targets[v.target].name for v in accepted.plan.visits]
        return finish(
            "solved", timed_waypoints=timed, rho=search.verdicts.get("rho"), tracked_rho=search.verdicts.get("tracked")
        )
    best_timed = to_timed(best, info) if best.timeline.feasible else []
    best_rho, closest = None, ""
    if best_timed:
        path = timed_path(start, best_timed)
        best_rho = path_rho(spec, scenario, path)
        if best_rho < 0:
            clauses = violations(spec, timed_path_signal(scenario, path), limit=1).clauses
            if clauses:
                closest = f"; worst: {clauses[0].message}"
    stats["best_rho"] = best_rho
    return finish(
        "gave_up",
        reason=(
            f"no plan met the spec: {_stopped_text(budget, budget_s)}, after {planner.stats.evaluations} plans "
            f"evaluated in {planner.stats.steps} search steps and {planner.stats.kicks} restarts (the best plan "
            f"found has robustness {_fmt(best_rho)}{closest}); the spec may be unsatisfiable, e.g. through what it "
            "requires at the end of the plan"
        ),
        rho=best_rho,
    )


def solve_times(
    spec: Formula,
    scenario: Scenario,
    waypoints: Sequence[Waypoint],
    budget_s: float | None = None,
    *,
    effort: int = DEFAULT_EFFORT,
    start: Pose | None = None,
    accept: AcceptCheck | None = None,
    seed: int = 0,
    margin: float = 0.25,
    should_stop: Callable[[], bool] | None = None,
    progress: ProgressCallback | None = None,
) -> SolverResult:
    """One time per given waypoint (straight legs between them) so that the timed path satisfies `spec`
    (budgets as for `solve`)."""
    search = _start_search(spec, scenario, budget_s, effort, start, accept, should_stop)
    search.info.targets = [
        Target(i, f"waypoint {i + 1}", Box(p.x, p.x, p.y, p.y), (p.x, p.y), 0.0) for i, p in enumerate(waypoints)
    ]
    search.info.gates = []
    planner = search.planner(margin, timing_only=True)

    def times_of(evaluation: Evaluation) -> list[TimedWaypoint]:
        arrivals = evaluation.timeline.arrivals
        return [TimedWaypoint(x=p.x, y=p.y, t=round(t, 6)) for p, t in zip(waypoints, arrivals)]

    initial = Plan(tuple(Visit(i) for i in range(len(waypoints))), hold=0.0)
    accepted, best = local_search(
        planner, search.budget, random.Random(seed), accept=lambda evaluation: search.satisfied(times_of(evaluation)),
        initial=[initial], progress=progress,
    )
    stats = {**search.stats(planner), "time_s": search.elapsed_s()}
    if accepted is not None:
        return SolverResult(
            "solved", timed_waypoints=times_of(accepted), rho=search.verdicts.get("rho"),
            tracked_rho=search.verdicts.get("tracked"), stats=stats,
        )
    best_rho = path_rho(spec, scenario, timed_path(search.start, times_of(best))) if best.timeline.feasible else None
    return SolverResult(
        "gave_up",
        reason=(
            f"no timing of these waypoints met the spec: {_stopped_text(search.budget, budget_s)}, after "
            f"{planner.stats.evaluations} timings evaluated (best robustness {_fmt(best_rho)})"
        ),
        rho=best_rho,
        stats=stats,
    )


def to_timed(evaluation: Evaluation, info: SpecInfo) -> list[TimedWaypoint]:
    points = [list(p) for p in evaluation.timeline.waypoints[1:]]
    if points and math.dist(points[0][:2], info.start) < 1e-6:
        # a wait at the start: the cascade drops a first waypoint equal to the start (and the wait with
        # it), so hold 1 mm beside it instead
        points[0][0] += 1e-3
    return [TimedWaypoint(x=round(x, 6), y=round(y, 6), t=round(t, 6)) for x, y, t in points]


def _effort_stats(budget: Effort) -> dict:
    return {"effort_used": budget.used, "effort_budget": budget.units, "stopped_by": budget.stopped_by}


def _deadline(started: float, budget_s: float | None) -> float | None:
    return None if budget_s is None else started + max(budget_s, 0.0)


def _stopped_text(budget: Effort, budget_s: float | None) -> str:
    spent = f"{budget.used} of {budget.units} effort units spent"
    if budget.stopped_by == "cancelled":
        return f"the solve was cancelled ({spent})"
    if budget.stopped_by == "deadline":
        return f"stopped at the caller's deadline of {budget_s:g} s ({spent})"
    return (
        f"gave up at the effort budget of {budget.units} units ({budget.used} used: plan evaluations, paths, "
        "tracking checks)"
    )


def _fmt(value: float | None) -> str:
    if value is None:
        return "none: no feasible path"
    if math.isinf(value):
        return "-inf" if value < 0 else "inf"
    return f"{value:.3g}"


__all__ = [
    "DEFAULT_EFFORT",
    "MAX_BUDGET_S",
    "MAX_EFFORT",
    "AcceptCheck",
    "ProgressCallback",
    "SolverResult",
    "SolverStatus",
    "solve",
    "solve_times",
]
