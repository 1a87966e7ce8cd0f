"""The solver behind the cascade's stage interfaces (`TaskPlanner`, `TimePlanner`).

The task stage solves the whole timed problem once, proposes its waypoints and keeps their times;
the time stage then proposes those times (or, for waypoints it did not plan, searches times for
them). A plan is proposed only when its timed path and the reference controller's trajectory along
it both satisfy the spec, and its untimed path passes the cascade's logical verification. A proof of
unsatisfiability or a spent budget ends the stage (`give_up`) with the reason.
"""

from __future__ import annotations

import asyncio
import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from app.contracts import Feedback, PlanContext, Proposal
from app.domain import TimedWaypoint, Waypoint
from app.solver._solve import DEFAULT_BUDGET_S, DEFAULT_EFFORT, SolverResult, solve, solve_times
from app.solver._tracking import reference_tracking, stage_acceptance

_RESERVE_S = 2.0  # left of the plan's deadline for the trajectory stage (at most a quarter of what is left)
_SOLVED: OrderedDict[tuple, list[TimedWaypoint]] = OrderedDict()  # task stage -> time stage hand-over
_SOLVED_LIMIT = 256


def _key(context: PlanContext, waypoints: Sequence[Waypoint]) -> tuple:
    return (id(context), id(context.spec), tuple((round(p.x, 6), round(p.y, 6)) for p in waypoints))


@dataclass
class _Budget:
    """What one solver call may spend: effort (the real budget) and a wall-clock cap, with where the cap came from."""

    effort: int
    wall_s: float
    source: str


def _budget(context: PlanContext, effort: int, wall_s: float) -> _Budget:
    """The request's `budgets.solver_effort` / `solver_wall_s` (else the planner's), the cap cut to the plan's deadline."""
    budgets = context.budgets
    effort = budgets.solver_effort or effort
    wall_s = budgets.solver_wall_s or wall_s
    try:
        left = context.time_left()
    except RuntimeError:  # no running loop: no deadline to respect
        return _Budget(effort, wall_s, "the solver's wall-clock cap")
    usable = max(0.0, left - min(_RESERVE_S, left / 4))
    if usable < wall_s:
        return _Budget(
            effort, usable,
            f"the plan's deadline_s of {budgets.deadline_s:g} s ({left:.3g} s left, less "
            f"{left - usable:.2g} s kept for the trajectory stage)",
        )
    return _Budget(effort, wall_s, "the solver's wall-clock cap")


async def _in_thread(work: Callable[..., SolverResult], *args, **kwargs) -> SolverResult:
    """Run a solver call in a thread that stops (within one evaluation) when the stage is cancelled."""
    stop = threading.Event()
    try:
        return await asyncio.to_thread(work, *args, should_stop=stop.is_set, **kwargs)
    except asyncio.CancelledError:
        stop.set()  # the plan was cancelled or hit its deadline: the search notices between evaluations
        raise


def _stats(result: SolverResult) -> dict:
    return {"status": result.status, "rho": result.rho, "tracked_rho": result.tracked_rho, **result.stats}


def _proposal(result: SolverResult, started: float, budget: _Budget) -> Proposal:
    """A solver run as a proposal without output yet; unsolved, it gives up with the solver's reason."""
    stats = {**_stats(result), "wall_cap_s": round(budget.wall_s, 3)}
    proposal: Proposal = Proposal(output=None, backend="solver", solver_stats=stats, latency_s=time.perf_counter() - started)
    if not result.solved:
        reason = result.reason
        if result.stats.get("stopped_by") == "wall cap":
            reason = f"{reason}; the cap was set by {budget.source}"
        proposal.parse_error = f"solver: {result.status.replace('_', ' ')}: {reason}"
        proposal.give_up = True
    return proposal


def _refused(feedback: Sequence[Feedback]) -> list[list[TimedWaypoint]]:
    """Earlier timed answers the trajectory stage refused (so the solver does not offer them again)."""
    answers = []
    for item in feedback:
        if item.stage == "trajectory" and isinstance(item.output, list):
            try:
                answers.append([TimedWaypoint(x=p[0], y=p[1], t=p[2]) for p in item.output])
            except (IndexError, TypeError, ValueError):
                continue
    return answers


class SolverTaskPlanner:
    """Waypoints from the solver; each refusal in `feedback` asks for a more robust, different plan."""

    def __init__(self, budget_s: float = DEFAULT_BUDGET_S, effort: int = DEFAULT_EFFORT) -> None:
        """`effort` / `budget_s` (the wall-clock cap): used when the request's budgets name none."""
        self.budget_s = budget_s
        self.effort = effort

    async def plan_waypoints(self, context: PlanContext, feedback: Sequence[Feedback]) -> Proposal[list[Waypoint]]:
        started = time.perf_counter()
        spec, scenario, start = context.spec, context.scenario, context.start
        budget = _budget(context, self.effort, self.budget_s)
        result = await _in_thread(
            solve, spec, scenario, budget.wall_s, effort=budget.effort, start=start,
            accept=stage_acceptance(spec, scenario, start, context.logical_spec),
            seed=len(feedback), margin=0.25 + 0.15 * len(feedback), avoid=_refused(feedback),
        )
        proposal: Proposal[list[Waypoint]] = _proposal(result, started, budget)
        if not result.solved:
            return proposal
        waypoints = result.waypoints
        _SOLVED[_key(context, waypoints)] = result.timed_waypoints
        while len(_SOLVED) > _SOLVED_LIMIT:
            _SOLVED.popitem(last=False)
        proposal.output = waypoints
        proposal.raw_reply = f"solver visits: {', '.join(result.stats.get('visits', [])) or 'none (stay)'}"
        return proposal


class SolverTimePlanner:
    """Times for the waypoints: the task stage's own when it planned them, else a timing search."""

    def __init__(self, budget_s: float = DEFAULT_BUDGET_S, effort: int = DEFAULT_EFFORT) -> None:
        self.budget_s = budget_s
        self.effort = effort

    async def plan_times(
        self, context: PlanContext, waypoints: Sequence[Waypoint], feedback: Sequence[Feedback]
    ) -> Proposal[list[TimedWaypoint]]:
        started = time.perf_counter()
        known = _SOLVED.get(_key(context, waypoints))
        if known is not None and not feedback:
            return Proposal(
                output=list(known), backend="solver", latency_s=time.perf_counter() - started,
                solver_stats={"status": "solved", "source": "task stage"},
            )
        spec, scenario, start = context.spec, context.scenario, context.start
        budget = _budget(context, self.effort, self.budget_s)
        result = await _in_thread(
            solve_times, spec, scenario, list(waypoints), budget.wall_s, effort=budget.effort, start=start,
            accept=reference_tracking(spec, scenario, start), seed=len(feedback), margin=0.25 + 0.15 * len(feedback),
        )
        proposal: Proposal[list[TimedWaypoint]] = _proposal(result, started, budget)
        if result.solved:
            proposal.output = result.timed_waypoints
        return proposal
