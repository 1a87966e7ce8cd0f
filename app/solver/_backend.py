"""The solver behind the cascade's stage interfaces (`TaskPlanner`, `TimePlanner`).

The task stage solves the whole timed problem once, proposes its waypoints and keeps their times in
the plan's `SolvedTimes`; the time stage given the same `SolvedTimes` then proposes those times (or,
for waypoints it did not plan, searches times for them). `solver_planners()` makes the pair for one
plan. A plan is proposed only when its timed path and the reference controller's trajectory along
it both satisfy the spec, and its untimed path passes the cascade's logical verification. A proof of
unsatisfiability or a spent budget ends the stage (`give_up`) with the reason. While a search runs, its
progress (effort used of the budget, the best robustness so far, `search` or `tracking`) goes to the
plan's sink.
"""

from __future__ import annotations

import asyncio
import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from app.contracts import Feedback, PlanContext, Proposal
from app.domain import Stage, TimedWaypoint, Waypoint
from app.solver._solve import DEFAULT_EFFORT, AcceptCheck, SolverResult, solve, solve_times
from app.solver._tracking import reference_tracking, stage_acceptance
from app.stl import Formula

_RESERVE_S = 2.0  # left of the plan's deadline for the trajectory stage (at most a quarter of what is left)

_SolvedKey = tuple[Formula | None, tuple[tuple[float, float], ...]]


class SolvedTimes:
    """The hand-over from a plan's solver task stage to its solver time stage: the times the solver found
    with the waypoints it proposed, by spec and waypoints. One per plan (`solver_planners`): an entry per
    task try, at most `kept` (the oldest dropped first)."""

    def __init__(self, kept: int = 64) -> None:
        self._times: OrderedDict[_SolvedKey, list[TimedWaypoint]] = OrderedDict()
        self._kept = kept

    @staticmethod
    def _key(spec: Formula | None, waypoints: Sequence[Waypoint]) -> _SolvedKey:
        return spec, tuple((round(p.x, 6), round(p.y, 6)) for p in waypoints)

    def keep(self, spec: Formula | None, waypoints: Sequence[Waypoint], timed: list[TimedWaypoint]) -> None:
        self._times[self._key(spec, waypoints)] = timed
        while len(self._times) > self._kept:
            self._times.popitem(last=False)

    def get(self, spec: Formula | None, waypoints: Sequence[Waypoint]) -> list[TimedWaypoint] | None:
        return self._times.get(self._key(spec, waypoints))


@dataclass
class _Budget:
    """What one solver call may spend: effort (what decides the answer) and, when the request set one, a
    deadline in seconds from now, with what it came from."""

    effort: int
    deadline_s: float | None
    source: str | None


def _budget(context: PlanContext, effort: int, wall_s: float | None) -> _Budget:
    """The request's `budgets.solver_effort` (else the planner's), and the request's deadline: its
    `solver_wall_s` per search, or what is left of the plan's `deadline_s`, whichever comes first."""
    budgets = context.budgets
    effort = budgets.solver_effort or effort
    wall_s = budgets.solver_wall_s or wall_s
    named_by = "the request's solver_wall_s" if budgets.solver_wall_s else "the planner's deadline"
    deadline = _Budget(effort, wall_s, f"{named_by} of {wall_s:g} s" if wall_s else None)
    try:
        left = context.time_left()
    except RuntimeError:  # no running loop: no plan deadline to respect
        return deadline
    usable = max(0.0, left - min(_RESERVE_S, left / 4))
    if wall_s is None or usable < wall_s:
        return _Budget(
            effort, usable,
            f"the request's deadline_s of {budgets.deadline_s:g} s ({left:.3g} s left, less "
            f"{left - usable:.2g} s kept for the trajectory stage)",
        )
    return deadline


class _ProgressRelay:
    """Carries a solver thread's progress reports to the plan's sink on the event loop.

    The thread only replaces the waiting report (and wakes the loop when none was waiting); the relay
    sends the newest one when the loop gets to it and skips those it replaced, so a fast search costs
    one hand-over per loop turn.
    """

    def __init__(self, context: PlanContext, stage: Stage) -> None:
        self._sink = context.sink
        self._stage = stage
        self._loop = asyncio.get_running_loop()
        self._lock = threading.Lock()
        self._waiting: dict[str, Any] | None = None
        self._searched: dict[str, Any] = {}
        self._wake = asyncio.Event()
        self._done = False

    def searched(self, report: dict[str, Any]) -> None:
        """The search's report ({effort_used, effort_budget, best_rho}); called in the solver thread."""
        self._searched = report
        self._hand_over({"phase": "search", **report})

    def tracking(self, accept: AcceptCheck) -> AcceptCheck:
        """`accept`, reporting the `tracking` phase before each check (a controller simulation)."""

        def check(path: list[tuple[float, float, float]]) -> float:
            self._hand_over({"phase": "tracking", **self._searched})
            return accept(path)

        return check

    def _hand_over(self, data: dict[str, Any]) -> None:
        with self._lock:
            wake = self._waiting is None
            self._waiting = data
        if wake:
            self._loop.call_soon_threadsafe(self._wake.set)

    async def run(self) -> None:
        """Send the reports until `finish()`, the last one included."""
        while True:
            await self._wake.wait()
            self._wake.clear()
            with self._lock:
                data, self._waiting = self._waiting, None
            if data is not None:
                await self._sink.progress(self._stage, data)
            if self._done:
                return

    def finish(self) -> None:
        self._done = True
        self._wake.set()


async def _in_thread(
    work: Callable[..., SolverResult], context: PlanContext, stage: Stage, *args, accept: AcceptCheck, **kwargs
) -> SolverResult:
    """Run a solver call in a thread that stops (within one evaluation) when the stage is cancelled, its
    progress relayed to the plan's sink."""
    stop = threading.Event()
    relay = _ProgressRelay(context, stage)
    relaying = asyncio.create_task(relay.run())
    try:
        result = await asyncio.to_thread(
            work, *args, accept=relay.tracking(accept), should_stop=stop.is_set, progress=relay.searched, **kwargs
        )
    except BaseException:  # mostly the plan cancelled or at its deadline: the search notices between evaluations
        stop.set()
        relaying.cancel()
        raise
    relay.finish()
    await relaying
    return result


def _stats(result: SolverResult) -> dict:
    return {"status": result.status, "rho": result.rho, "tracked_rho": result.tracked_rho, **result.stats}


def _proposal(result: SolverResult, started: float, budget: _Budget) -> Proposal:
    """A solver run as a proposal without output yet; unsolved, it gives up with the solver's reason."""
    stats = {**_stats(result), "deadline_s": None if budget.deadline_s is None else round(budget.deadline_s, 3)}
    proposal: Proposal = Proposal(output=None, backend="solver", solver_stats=stats, latency_s=time.perf_counter() - started)
    if not result.solved:
        reason = result.reason
        if result.stats.get("stopped_by") == "deadline":
            reason = f"{reason}; the deadline was {budget.source}"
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

    def __init__(
        self, budget_s: float | None = None, effort: int = DEFAULT_EFFORT, *, solved: SolvedTimes | None = None
    ) -> None:
        """`effort` / `budget_s` (a deadline per search; None: none): used when the request's budgets name none. The times of
        each proposal go to `solved` (for the time stage that shares it)."""
        self.budget_s = budget_s
        self.effort = effort
        self.solved = solved if solved is not None else SolvedTimes()

    async def plan_waypoints(self, context: PlanContext, feedback: Sequence[Feedback]) -> Proposal[list[Waypoint]]:
        started = time.perf_counter()
        spec, scenario, start = context.require_spec(), context.scenario, context.start
        budget = _budget(context, self.effort, self.budget_s)
        result = await _in_thread(
            solve, context, "task", spec, scenario, budget.deadline_s, effort=budget.effort, start=start,
            accept=stage_acceptance(spec, scenario, start, context.logical_spec),
            seed=len(feedback), margin=0.25 + 0.15 * len(feedback), avoid=_refused(feedback),
        )
        proposal: Proposal[list[Waypoint]] = _proposal(result, started, budget)
        if not result.solved:
            return proposal
        waypoints = result.waypoints
        self.solved.keep(context.spec, waypoints, result.timed_waypoints)
        proposal.output = waypoints
        proposal.raw_reply = f"solver visits: {', '.join(result.stats.get('visits', [])) or 'none (stay)'}"
        return proposal


class SolverTimePlanner:
    """Times for the waypoints: the task stage's own when it planned them (kept in `solved`), else a timing
    search."""

    def __init__(
        self, budget_s: float | None = None, effort: int = DEFAULT_EFFORT, *, solved: SolvedTimes | None = None
    ) -> None:
        self.budget_s = budget_s
        self.effort = effort
        self.solved = solved if solved is not None else SolvedTimes()

    async def plan_times(
        self, context: PlanContext, waypoints: Sequence[Waypoint], feedback: Sequence[Feedback]
    ) -> Proposal[list[TimedWaypoint]]:
        started = time.perf_counter()
        known = self.solved.get(context.spec, waypoints)
        if known is not None and not feedback:
            return Proposal(
                output=list(known), backend="solver", latency_s=time.perf_counter() - started,
                solver_stats={"status": "solved", "source": "task stage"},
            )
        spec, scenario, start = context.require_spec(), context.scenario, context.start
        budget = _budget(context, self.effort, self.budget_s)
        result = await _in_thread(
            solve_times, context, "time", spec, scenario, list(waypoints), budget.deadline_s, effort=budget.effort,
            start=start, accept=reference_tracking(spec, scenario, start), seed=len(feedback), margin=0.25 + 0.15 * len(feedback),
        )
        proposal: Proposal[list[TimedWaypoint]] = _proposal(result, started, budget)
        if result.solved:
            proposal.output = result.timed_waypoints
        return proposal


def solver_planners(
    budget_s: float | None = None, effort: int = DEFAULT_EFFORT
) -> tuple[SolverTaskPlanner, SolverTimePlanner]:
    """The solver's task and time stages for one plan, handing the task stage's times to the time stage."""
    solved = SolvedTimes()
    return (
        SolverTaskPlanner(budget_s, effort, solved=solved),
        SolverTimePlanner(budget_s, effort, solved=solved),
    )
