"""`run_plan`: the T3 cascade for one plan request, bounded by its budgets, its deadline and a cancel event.

    translation (no STL given) --parse--> task planner --logical verification--> time planner
    --temporal verification--> trajectory stage --final trajectory--> succeeded
                                 ^ time budget spent: re-plan the task, with what went wrong
                                 ^ trajectory failed: restart at the task planner (budgets.restarts)

Every refusal becomes `Feedback` for the next try of the same stage, with the model's own reply (its
conversation goes on). After the time planner's tries fail, the task planner is told whether its
waypoints can be timed at all (a bounded search of schedules along them, the fastest first, then later
arrivals; when one passes, the time planner reads it too, and the task planner is not blamed); a
trajectory failure goes to the time planner of those waypoints (with turn and tracking facts) and to the
task planner, and to the trajectory stage when the timing was one the robot can follow (the controller is
at fault: that timing may be answered again); any other timing whose trajectory failed is never run
again. A backend that cannot go on (its tries, the LLM call budget, or a provider that stays down) hands
over to its fallback when it has one.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from datetime import datetime, timedelta, timezone
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

from app.cascade._timing import search_schedules, timing_is_followable, timing_key, tracking_facts
from app.contracts import (
    AttemptRecorder, BudgetExhausted, Feedback, FeedbackStage, PlanContext, Planners, Proposal, TrajectoryStage,
)
from app.admission import Inadmissible, check_depends_on_robot
from app.domain import (
    Attempt, AttemptSink, Backend, PlanOutcome, PlanRequest, Stage, TimedWaypoint, TrajectorySample, Waypoint,
)
from app.llm import LlmClient, LlmSettings
from app.scenarios import Scenario
from app.stl import Formula, StlError
from app.verification import (
    Check,
    LogicalMode,
    logical_check,
    logical_spec,
    logical_verification,
    held_timed_waypoints,
    path_points,
    temporal_verification,
)

logger = logging.getLogger("app.cascade")

# How long a cancelled cascade may take to unwind (a trajectory stage killing its sandbox) before
# run_plan reports anyway.
_UNWIND_S = 5.0


class _StageFailed(Exception):
    """A backend cannot produce verified output within its tries; `reason` says why."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


@dataclass
class _Progress:
    stage: str = "translation"
    waypoints: list[Waypoint] | None = None
    timed_waypoints: list[TimedWaypoint] | None = None
    trajectory: list[TrajectorySample] | None = None


async def run_plan(
    request: PlanRequest,
    *,
    scenario: Scenario,
    planners: Planners,
    trajectory_stage: TrajectoryStage,
    sink: AttemptSink,
    llm_client: LlmClient | None = None,
    llm_settings: LlmSettings | None = None,
    cancel_event: asyncio.Event | None = None,
    logical_mode: LogicalMode = "relaxed",
) -> PlanOutcome:
    """Run the cascade for `request` on `scenario` with `planners` and say how it ended; never raises for a
    plan's failure.

    The composition root chooses the planners (`app.composition.planners_for`). `logical_mode="untimed"`
    checks waypoints against the authors' bound-dropped spec instead of the sound relaxation.
    """
    recorder = AttemptRecorder(sink)
    loop = asyncio.get_running_loop()
    budgets = request.budgets
    start = request.start or scenario.robot.start
    context = PlanContext(
        scenario=scenario, instruction=request.instruction, stl=request.stl, spec=None, start=start,
        budgets=budgets, sink=recorder, llm_client=llm_client, llm_settings=llm_settings, model=request.model,
        deadline=loop.time() + budgets.deadline_s,
    )
    progress = _Progress()
    cascade = _Cascade(context, planners, trajectory_stage, logical_mode, progress)

    def outcome(status: str, reason: str | None = None, **fields: Any) -> PlanOutcome:
        # A success refers to its final trajectory attempt (the stage's last), a failure to the best one.
        if status == "succeeded":
            latest = recorder.latest
            best = latest if latest is not None and latest.stage == "trajectory" else None
        else:
            best = recorder.best
        values: dict[str, Any] = {
            "stl": cascade.context.stl,  # the translated formula once there is one
            "waypoints": progress.waypoints,
            "timed_waypoints": progress.timed_waypoints,
            "rho": best.rho if best else None,
            "explanation": best.explanation if best else None,
            "best_attempt": best.index if best else None,
        }
        values.update(fields)
        if reason and best is not None and status != "succeeded":
            reason = f"{reason} (best attempt: #{best.index}, {best.stage}, rho {_rho_text(best.rho)})"
        return PlanOutcome(
            status=status, reason=reason, attempts=recorder.count, llm_calls=recorder.llm_calls,
            prompt_tokens=recorder.prompt_tokens, completion_tokens=recorder.completion_tokens, **values,
        )

    work = asyncio.ensure_future(cascade.run())
    cancelled = asyncio.ensure_future(cancel_event.wait()) if cancel_event is not None else None
    try:
        waiters = {work} | ({cancelled} if cancelled else set())
        await asyncio.wait(waiters, timeout=max(0.0, context.time_left()), return_when=asyncio.FIRST_COMPLETED)
    finally:
        if cancelled is not None:
            cancelled.cancel()
        if not work.done():
            work.cancel()
            await asyncio.wait({work}, timeout=_UNWIND_S)
    if work.done() and not work.cancelled():
        error = work.exception()
        if error is None:
            status, reason, fields = work.result()
            return outcome(status, reason, **fields)
        logger.error("plan crashed in the %s stage", progress.stage, exc_info=error)
        return outcome("failed", f"internal error in the {progress.stage} stage: {type(error).__name__}: {error}")
    if cancel_event is not None and cancel_event.is_set():
        return outcome("cancelled", f"cancelled during the {progress.stage} stage")
    return outcome("failed", f"deadline of {budgets.deadline_s:g} s reached during the {progress.stage} stage")


class _Cascade:
    def __init__(
        self, context: PlanContext, planners: Planners, trajectory_stage: TrajectoryStage,
        logical_mode: LogicalMode, progress: _Progress,
    ) -> None:
        self.context = context
        self.planners = planners
        self.trajectory_stage = trajectory_stage
        self.logical_mode = logical_mode
        self.logical_check: Check = logical_check(logical_mode)
        self.progress = progress
        # The time planner's conversation per set of waypoints: it goes on when the task planner answers
        # the same waypoints again (after a time failure or a failed trajectory).
        self.time_feedback: dict[tuple[tuple[float, float], ...], list[Feedback]] = {}
        # Timings whose trajectory failed where the controller was not at fault: a restart never runs the
        # same pass again.
        self.failed_timings: dict[tuple[tuple[float, float, float], ...], str] = {}
        self.replies: dict[str, str | None] = {}  # the latest passing reply of each stage
        # Why earlier final trajectories failed where the controller was at fault, for the trajectory stage.
        self.controller_failures: list[str] = []

    @property
    def spec(self) -> Formula:
        """The plan's timed spec, for the stages after the specification (which sets it)."""
        return self.context.require_spec()

    def _route_trajectory_failure(
        self, timed: list[TimedWaypoint], why: str, result: Any, task_feedback: list[Feedback]
    ) -> None:
        """A trajectory failure after a temporal pass goes to the time planner (with the turn and tracking
        facts: these waypoints' conversation) and to the task planner (in its own [x, y] form)."""
        waypoints = self.progress.waypoints or []
        facts = tracking_facts(self.context, timed, result.trajectory)
        for_time = f"{why}\n{facts}" if facts else why
        if result.controller_source is not None and timing_is_followable(self.context, timed):
            # The controller is at fault: the same timing may come back for a better controller to drive.
            self.controller_failures.append(
                f"{why}\nThe timing gives every leg at least its shortest time (turn at w_max, drive at v_max), "
                f"so the controller did not track a timing the robot can follow.\n{facts}"
            )
            for_time += (
                "\nThese times give every leg at least its shortest time: the controller stage is told that it did "
                "not track them, so you may answer them again."
            )
        else:
            self.failed_timings[timing_key(timed)] = why
        self.time_feedback.setdefault(_waypoints_key(waypoints), []).append(Feedback(
            "trajectory", _timed_json(timed), for_time, result.rho, reply=self.replies.get("time"),
        ))
        task_feedback.append(Feedback(
            "trajectory", [[p.x, p.y] for p in waypoints],
            f"{why}\nThe time planner is told the same and will re-time these waypoints if you answer them again; "
            "change them if the path itself is the problem (tight turns, legs too long for the deadlines).",
            result.rho, reply=self.replies.get("task"),
        ))

    async def run(self) -> tuple[str, str | None, dict[str, Any]]:
        try:
            await self._specification()
        except _StageFailed as failed:
            return "failed", failed.reason, {}
        logical = logical_spec(self.spec, self.logical_mode)
        context = self.context = replace(self.context, logical_spec=logical)
        task_feedback: list[Feedback] = []
        planners = self.planners
        restarts_left = context.budgets.restarts
        while True:
            try:
                timed = await self._task_and_time(planners, logical, task_feedback)
            except (_StageFailed, BudgetExhausted) as failed:
                reason = failed.reason if isinstance(failed, _StageFailed) else str(failed)
                if planners.fallback is None:
                    return "failed", reason, {}
                logger.info("%s backend gave up (%s); falling back to %s", planners.name, reason, planners.fallback.name)
                planners = planners.fallback
                continue
            await self._start("controller")
            # The robot waits at its last waypoint as long as the spec looks: that is what is driven and stored.
            driven = held_timed_waypoints(self.spec, context.scenario, context.start, timed)
            self.progress.timed_waypoints = driven
            try:
                result = await self.trajectory_stage.run(
                    context, driven, asks_llm_for_controller=planners.asks_llm_for_controller,
                    controller_failures=tuple(self.controller_failures),
                )
            except BudgetExhausted as exhausted:
                return "failed", f"trajectory stage: {exhausted}", {}
            source = {"controller_source": result.controller_source}
            if result.passed and result.rho is not None and result.rho >= 0:
                if not math.isfinite(result.rho):
                    raise AssertionError(
                        f"a trajectory judged on the held final state has infinite robustness ({result.rho}): "
                        "the verdict would be vacuous"
                    )
                return "succeeded", None, {
                    "trajectory": result.trajectory, "rho": result.rho, "explanation": result.describe(), **source,
                }
            why = result.describe() or "the final trajectory does not satisfy the specification"
            self.progress.trajectory = result.trajectory or None
            if restarts_left == 0:
                return "failed", (
                    f"the final trajectory failed after {context.budgets.restarts} restart(s) at the task "
                    f"planner: {why}"
                ), {"trajectory": result.trajectory or None, **source}
            restarts_left -= 1
            self._route_trajectory_failure(timed, why, result, task_feedback)

    async def _start(self, stage: Stage) -> None:
        self.progress.stage = stage
        await self.context.sink.stage_started(stage)

    async def _specification(self) -> None:
        """The timed spec: the request's STL, or the instruction translated until it gives one, that parses
        and whose value depends on the robot."""
        context = self.context
        if context.stl is not None:
            try:
                spec = context.scenario.spec(context.stl)
                check_depends_on_robot(spec, context.stl, context.scenario, context.start)
            except StlError as exc:
                raise _StageFailed(f"the STL formula does not parse:\n{exc}") from None
            except Inadmissible as refused:  # the API refuses these at once; t3 eval's rows come here
                raise _StageFailed(f"the STL formula cannot be planned for: {refused}") from None
            self.context = replace(context, spec=spec)
            return
        if self.planners.translator is None:
            raise _StageFailed(
                f"the {self.planners.name} backend needs an STL formula: give `stl`, or choose a backend that "
                f"translates instructions ({Backend.LLM}, {Backend.TRANSLATE_SOLVER})"
            )
        await self._start("translation")
        feedback: list[Feedback] = []
        tries = context.budgets.translation_tries
        for _ in range(tries):
            started = time.perf_counter()
            try:
                proposal = await self.planners.translator.translate(context, feedback)
            except BudgetExhausted as exhausted:
                raise _StageFailed(f"translation: {exhausted}") from None
            if proposal.output is None:
                await self._refuse_empty("translation", proposal, started, feedback, "no formula in the reply")
                continue
            try:
                spec = context.scenario.spec(proposal.output)
                check_depends_on_robot(spec, proposal.output, context.scenario, context.start)
            except (StlError, Inadmissible) as exc:
                await self._record("translation", proposal, started, proposal.output, "fail", explanation=str(exc))
                feedback.append(Feedback("translation", proposal.output, str(exc), reply=proposal.raw_reply))
                continue
            await self._record("translation", proposal, started, proposal.output, "pass")
            self.context = replace(context, stl=proposal.output, spec=spec)
            return
        raise _StageFailed(
            f"translation: no usable formula in {tries} tries; the last error: {feedback[-1].explanation}"
        )

    async def _task_and_time(
        self, planners: Planners, logical: Formula, feedback: list[Feedback]
    ) -> list[TimedWaypoint]:
        context = self.context
        tries = context.budgets.task_tries
        for _ in range(tries):
            await self._start("task")
            started = time.perf_counter()
            proposal = await planners.task.plan_waypoints(context, feedback)
            waypoints = [] if proposal.output is None else _after_start(context, proposal.output)
            if not waypoints:
                if proposal.output is not None:
                    proposal.output, proposal.parse_error = None, "the answer has no waypoint besides the start"
                await self._refuse_empty(
                    "task", proposal, started, feedback, "no waypoints in the reply", f"task planner ({planners.name})"
                )
                continue
            points = [[p.x, p.y] for p in waypoints]
            verdict = logical_verification(logical, context.scenario, context.start, waypoints, self.logical_check)
            await self._record(
                "task", proposal, started, points, "pass" if verdict.passed else "fail",
                rho=verdict.rho, explanation=verdict.explanation or None, check=verdict.check,
            )
            if not verdict.passed:
                feedback.append(Feedback("task", points, verdict.explanation, verdict.rho, reply=proposal.raw_reply))
                if proposal.give_up:
                    raise _StageFailed(f"task planner ({planners.name}): {verdict.explanation}")
                continue
            self.progress.waypoints = waypoints
            self.replies["task"] = proposal.raw_reply
            timed, why = await self._time(planners, waypoints)
            if timed is not None:
                return timed
            untimed = await self._why_untimed(waypoints, why)
            feedback.append(Feedback("time", points, untimed, reply=proposal.raw_reply))
        raise _StageFailed(
            f"task planner ({planners.name}): no waypoints passed logical and temporal verification in "
            f"{tries} tries; the last refusal ({feedback[-1].stage}): {feedback[-1].explanation}"
        )

    async def _time(self, planners: Planners, waypoints: Sequence[Waypoint]) -> tuple[list[TimedWaypoint] | None, str]:
        context = self.context
        await self._start("time")
        feedback = self.time_feedback.setdefault(_waypoints_key(waypoints), [])
        for _ in range(context.budgets.time_tries):
            started = time.perf_counter()
            proposal = await planners.time.plan_times(context, waypoints, feedback)
            if proposal.output is None:
                await self._record("time", proposal, started, None, "error", explanation=proposal.parse_error)
                feedback.append(Feedback(
                    "time", None, proposal.parse_error or "no times in the reply", reply=proposal.raw_reply
                ))
                if proposal.give_up:
                    break
                continue
            timed = list(proposal.output)
            verdict = temporal_verification(self.spec, context.scenario, context.start, timed)
            explanation = verdict.explanation
            passed = verdict.passed
            if passed and (failed := self.failed_timings.get(timing_key(timed))) is not None:
                passed, explanation = False, (
                    "these are the times whose final trajectory already failed; the same pass would fail "
                    f"again. That failure: {failed}"
                )
            await self._record(
                "time", proposal, started, _timed_json(timed), "pass" if passed else "fail",
                rho=verdict.rho, explanation=explanation or None, check=verdict.check,
            )
            if passed:
                self.progress.timed_waypoints = timed
                self.replies["time"] = proposal.raw_reply
                return timed, ""
            feedback.append(Feedback("time", _timed_json(timed), explanation, verdict.rho, reply=proposal.raw_reply))
            if proposal.give_up:
                break
        return None, feedback[-1].explanation if feedback else "no timing was proposed."

    async def _why_untimed(self, waypoints: Sequence[Waypoint], why: str) -> str:
        """What the task planner is told after the time planner's tries failed: whether the waypoints can be
        timed at all (a search of schedules along them, the fastest first, against the timed spec). When
        some schedule passes, the time planner's last refusal names it too (for its next try)."""
        context = self.context
        # Off the event loop: up to a few dozen verifications per waypoint.
        search = await asyncio.to_thread(
            search_schedules, self.spec, context.scenario, context.start, waypoints, dict(self.failed_timings)
        )
        if search.passing is not None:
            times = _times_text(search.passing)
            self._hint_time_planner(waypoints, times)
            lines = [f"These waypoints can be timed: the times [{times}] pass temporal verification."]
            if search.passing != search.fastest:
                lines.append(
                    f"The fastest schedule [{_times_text(search.fastest)}] arrives too early: "
                    f"{search.fastest_verdict.explanation}"
                )
            lines.append(f"The time planner did not find such times; its last refusal: {why}")
            lines.append("The waypoints are not at fault: answer them again unless you see a better path.")
            return "\n".join(lines)
        return (
            f"The time planner's last refusal: {why}\nNo schedule along these waypoints passes temporal "
            f"verification: neither the fastest (turns at w_max, legs at v_max, dwells held) nor {search.tried - 1} "
            f"with later arrivals (up to t = {search.latest_s:g} s). The fastest fails: "
            f"{search.fastest_verdict.explanation}\nIf a deadline is missed even so, the path is too long for it: "
            "choose shorter legs, another order or other positions inside the regions."
        )

    def _hint_time_planner(self, waypoints: Sequence[Waypoint], times: str) -> None:
        """Add passing times to the time planner's last refusal for `waypoints`: its next try (when the task
        planner answers them again) reads them."""
        feedback = self.time_feedback.get(_waypoints_key(waypoints))
        if feedback:
            last = feedback[-1]
            feedback[-1] = replace(last, explanation=(
                f"{last.explanation}\nThese waypoints can be timed: the times [{times}] pass temporal verification."
            ))

    async def _refuse_empty(
        self, stage: FeedbackStage, proposal: Proposal[Any], started: float, feedback: list[Feedback], missing: str,
        failing: str | None = None,
    ) -> None:
        """A try with no usable output: record it; then end the stage (`failing` names it in the reason) when
        the planner gave up, else add the refusal (`parse_error`, or `missing`) to `feedback`."""
        await self._record(stage, proposal, started, None, "error", explanation=proposal.parse_error)
        if proposal.give_up:
            raise _StageFailed(f"{failing or stage}: {proposal.parse_error}")
        feedback.append(Feedback(stage, None, proposal.parse_error or missing, reply=proposal.raw_reply))

    async def _record(
        self, stage: str, proposal: Proposal[Any], started: float, parsed: Any, verdict: str,
        *, rho: float | None = None, explanation: str | None = None, check: Check | None = None,
    ) -> None:
        elapsed = time.perf_counter() - started
        latency = proposal.latency_s if proposal.calls or proposal.latency_s else elapsed
        await self.context.sink.record(Attempt(
            stage=stage, index=0, backend=proposal.backend, model=proposal.model, messages=proposal.messages,
            raw_reply=proposal.raw_reply, reasoning=proposal.reasoning, parsed=parsed,
            parse_error=proposal.parse_error if proposal.output is None else None, verdict=verdict, rho=rho,
            explanation=explanation, check=check, latency_s=latency, prompt_tokens=proposal.prompt_tokens,
            completion_tokens=proposal.completion_tokens, calls=proposal.calls, solver_stats=proposal.solver_stats,
            started_at=datetime.now(timezone.utc) - timedelta(seconds=elapsed),
        ))


def _after_start(context: PlanContext, waypoints: Sequence[Waypoint]) -> list[Waypoint]:
    kept = path_points(context.start, waypoints)[1:]
    return [Waypoint(x=x, y=y) for x, y in kept]


def _times_text(timed: Sequence[TimedWaypoint]) -> str:
    return ", ".join(f"{p.t:g}" for p in timed)


def _timed_json(timed: Sequence[TimedWaypoint]) -> list[list[float]]:
    return [[p.x, p.y, p.t] for p in timed]


def _waypoints_key(waypoints: Sequence[Waypoint]) -> tuple[tuple[float, float], ...]:
    return tuple((p.x, p.y) for p in waypoints)


def _rho_text(rho: float | None) -> str:
    return "n/a" if rho is None else f"{rho:.3g}"
