"""`ControllerStage`: the cascade's trajectory stage (the `TrajectoryStage` protocol of app.contracts).

For a plan's timed waypoints it
1. finds a controller for the robot model: the cache, else the LLM (only when the caller says
   `asks_llm_for_controller`, bounded by `budgets.controller_tries` and the plan's LLM call budget; the
   tries are one conversation: the model's reply, then its refusal with the failing cases), else, or
   when the LLM gives no passing controller (or the plan's LLM calls run out), the bundled reference;
   every candidate passes motional verification on the case library before it is used. After a
   controller-at-fault failure (`controller_failures`) it asks the LLM for a better one even when one is
   cached. The composition root sets the policy per backend (`Planners.asks_llm_for_controller`): plans
   on the `solver` and `translate+solver` backends (and an `llm` plan once its fallback solver has taken
   over) never ask an LLM for a controller: cache, then reference;
2. drives the accepted controller along the timed waypoints in the sandbox, re-simulates its controls
   with our model and checks the plan's full timed spec (`context.spec`) on that trajectory.
It emits a `controller` attempt per candidate and one `trajectory` attempt through `context.sink`.

Kinematic constraints (the paper's success = spatial, temporal and kinematic): the trajectory is never
the controller's; it is our simulator's, integrated with the requested controls clipped to v_max and
w_max, so every trajectory this stage judges respects the robot's limits by construction. A request
beyond them is therefore not a failure of its own: the final verdict is rho >= 0 of that clipped
trajectory on `context.spec`, and the clipping is reported as `kinematic_flags` (count and worst
excess) on the `trajectory` attempt and the `TrajectoryResult`. When a trajectory fails and the
controls were clipped, the flags are part of the refusal (the timing asked for more than the robot
can do), so they reach the task planner and the plan's failure reason.
"""

from __future__ import annotations

import asyncio
import hashlib
import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from datetime import datetime, timezone
from typing import Any

from app.contracts import BudgetExhausted, CachedController, ControllerCache, PlanContext, TrajectoryResult
from app.dialogue import request_within_budget
from app.controller.cache import FileControllerCache, robot_model_key
from app.controller.case_generator import load_case_library
from app.controller.cases import CaseLibrary, CaseLibraryError
from app.controller.prompting import RefusedController, controller_messages, extract_code
from app.controller.sandbox import SandboxSettings, SandboxUnavailable
from app.controller.simulation import samples_json
from app.controller.verification import MotionalReport, drive_plan, motional_verification
from app.domain import Attempt, ControllerSource, TimedWaypoint
from app.robot import RobotKinematics, reference_code
from app.verification import TRAJECTORY_TAIL_S, trajectory_step

logger = logging.getLogger("app.controller")

_TRACKING_FAILURE = (
    "This controller passed motional verification on the case library, but on this plan's timed waypoints "
    "its trajectory failed:\n"
)


@dataclass
class _Chosen:
    code: str
    source: ControllerSource


@dataclass(frozen=True)
class _ReferenceVerification:
    """A passing verification of the reference controller, remembered for the plans after it."""

    report: MotionalReport
    verified_at: datetime


class ControllerStage:
    """The T3 trajectory planner with motional verification; one instance serves many plans."""

    def __init__(self, cache: ControllerCache | None = None, sandbox: SandboxSettings | None = None) -> None:
        self.cache: ControllerCache = cache if cache is not None else FileControllerCache()
        self.sandbox = sandbox or SandboxSettings()
        # Passing verifications of the reference controller, per (robot model key, hash of its code).
        self._reference_verifications: dict[tuple[str, str], _ReferenceVerification] = {}

    async def run(
        self, context: PlanContext, timed_waypoints: Sequence[TimedWaypoint], *, asks_llm_for_controller: bool,
        controller_failures: Sequence[str] = (),
    ) -> TrajectoryResult:
        robot = context.scenario.robot.kinematics()
        try:
            library = load_case_library(robot, scenario=context.scenario)
        except CaseLibraryError as exc:
            return TrajectoryResult(passed=False, reason=f"no motional verification possible: {exc}")
        try:
            asks_llm = asks_llm_for_controller and _llm_configured(context)
            chosen, why_not = await self._controller(context, library, asks_llm, controller_failures)
            if chosen is None:
                return TrajectoryResult(passed=False, reason=why_not)
            return await self._final_trajectory(context, robot, chosen, list(timed_waypoints))
        except SandboxUnavailable as exc:
            return TrajectoryResult(passed=False, reason=f"generated code cannot be run safely here: {exc}")

    def _sandbox(self, context: PlanContext) -> SandboxSettings:
        """The sandbox limits, with the wall clock cut to what is left of the plan's deadline."""
        left = context.time_left()
        if left >= self.sandbox.wall_s:
            return self.sandbox
        return replace(self.sandbox, wall_s=max(1.0, left))

    # --- choosing a controller -------------------------------------------------------------------

    async def _controller(
        self, context: PlanContext, library: CaseLibrary, asks_llm: bool, controller_failures: Sequence[str]
    ) -> tuple[_Chosen | None, str | None]:
        key = robot_model_key(library.robot, library)
        cached = self.cache.get(key)
        failed: RefusedController | None
        why_not: str | None
        if cached is not None and controller_failures and asks_llm:
            # The controller drove a timing the robot can follow and failed it: ask for a better one.
            failed = RefusedController(_TRACKING_FAILURE + controller_failures[-1], code=cached.code)
            code, why_not = await self._llm_controller(context, library, key, failed)
            if code is not None:
                return _Chosen(code, "llm"), None
            logger.info("no better LLM controller (%s); keeping the cached one", why_not)
        if cached is not None:
            await context.sink.record(
                Attempt(
                    stage="controller", index=0, backend="cache", model=cached.model, parsed={"code": cached.code},
                    verdict="pass", rho=cached.min_rho,
                    explanation=(
                        f"reused the {cached.source} controller verified for {library.robot.describe()} on "
                        f"{cached.verified_at:%Y-%m-%d %H:%M} UTC ({cached.cases_passed} cases passed)"
                    ),
                )
            )
            return _Chosen(cached.code, "cache"), None
        why_not = None
        if asks_llm:
            failed = None
            if controller_failures:
                failed = RefusedController(_TRACKING_FAILURE + controller_failures[-1], code=reference_code())
            code, why_not = await self._llm_controller(context, library, key, failed)
            if code is not None:
                return _Chosen(code, "llm"), None
            logger.info("no LLM controller passed (%s); using the reference controller", why_not)
        code = reference_code()
        report = await self._verified_reference(context, library, key)
        if not report.passed:
            reason = f"the reference controller failed motional verification: {report.summary()}"
            return None, f"{why_not}; {reason}" if why_not else reason
        return _Chosen(code, "reference"), None

    async def _verified_reference(self, context: PlanContext, library: CaseLibrary, key: str) -> MotionalReport:
        """The reference is verified by the same library. A pass is remembered per stage instance (one per
        worker process), robot model key (robot, limits, simulator, cases) and hash of the reference's code;
        a plan that reuses it records an attempt saying when it was verified, and that it was not re-run.
        A failure (perhaps a sandbox timeout on a loaded machine) is retried by the next plan."""
        started = time.perf_counter()
        code = reference_code()
        memo_key = (key, hashlib.sha256(code.encode()).hexdigest())
        remembered = self._reference_verifications.get(memo_key)
        if remembered is None:
            report = await asyncio.to_thread(motional_verification, code, library, self._sandbox(context))
            if report.passed:
                self._reference_verifications[memo_key] = _ReferenceVerification(report, datetime.now(timezone.utc))
            parsed = _controller_json(code, report)
            explanation = report.feedback() or f"reference controller: {report.summary()}"
        else:
            report = remembered.report
            reused = (
                f"verified once per process for {library.robot.describe()} on this case library at "
                f"{remembered.verified_at:%Y-%m-%d %H:%M:%S} UTC; not re-run for this plan"
            )
            parsed = {**_controller_json(code, report), "reused_verification": {
                "scope": "once per process for this robot and map", "verified_at": remembered.verified_at.isoformat(),
            }}
            explanation = f"reference controller: {report.summary()} ({reused})"
        await context.sink.record(
            Attempt(
                stage="controller", index=0, backend="reference", parsed=parsed, verdict=report.verdict,
                rho=report.rho, explanation=explanation, latency_s=time.perf_counter() - started,
            )
        )
        return report

    async def _llm_controller(
        self, context: PlanContext, library: CaseLibrary, key: str, failed: RefusedController | None = None
    ) -> tuple[str | None, str | None]:
        """An LLM controller that passes the case library (else None and why not); `failed` is one to improve on."""
        assert context.llm_settings is not None  # asked only where _llm_configured(context) holds
        settings = context.llm_settings.for_stage("controller", context.model)
        tries = context.budgets.controller_tries
        refused = [failed] if failed is not None else []
        last = "no try was made"
        for _ in range(tries):
            messages = controller_messages(library, refused)
            started = time.perf_counter()
            try:
                asked = await request_within_budget(context, "controller", messages)
            except BudgetExhausted as spent:
                # Recorded, so the plan shows why the reference controller drives it: no LLM call was
                # left to write one (t3 eval counts the success as a reference fallback).
                await context.sink.record(Attempt(
                    stage="controller", index=0, backend="llm", model=settings.model, messages=messages,
                    verdict="error", parse_error=str(spent),
                ))
                return None, str(spent)
            attempt = dict(stage="controller", index=0, **asked.attempt_fields())
            attempt.pop("latency_s")
            reply = asked.reply
            if reply is None:
                await context.sink.record(
                    Attempt(**attempt, verdict="error", parse_error=asked.error, latency_s=time.perf_counter() - started)
                )
                return None, asked.error
            code = extract_code(reply.content)
            # A reply cut off inside its code block holds half a controller: say so, not "SyntaxError".
            cut_inside = reply.cut_off is not None and _ends_inside_a_fence(reply.content)
            if code is None or cut_inside:
                last = "the reply contained no ```python code block with a Controller class"
                if reply.cut_off is not None:
                    last = (
                        f"the reply was {reply.cut_off} before its code block was complete: reason more briefly "
                        "and give the whole code block"
                    )
                await context.sink.record(
                    Attempt(**attempt, verdict="error", parse_error=last, latency_s=time.perf_counter() - started)
                )
                refused.append(RefusedController(last, reply=reply.content))
                continue
            report = await asyncio.to_thread(motional_verification, code, library, self._sandbox(context))
            await context.sink.record(
                Attempt(
                    **attempt, parsed=_controller_json(code, report), verdict=report.verdict, rho=report.rho,
                    explanation=report.feedback() or report.summary(), latency_s=time.perf_counter() - started,
                    parse_error="\n".join(map(str, report.syntax_issues)) or None,
                )
            )
            if report.passed:
                self.cache.put(
                    CachedController(
                        key=key, code=code, robot=library.robot, source="llm", model=reply.model,
                        cases_passed=report.cases_passed, min_rho=_finite(report.rho),
                    )
                )
                return code, ""
            last = report.summary()
            refused.append(RefusedController(report.feedback(), reply=reply.content))
        return None, f"no LLM controller passed motional verification in {tries} tries (last: {last})"

    # --- the final trajectory --------------------------------------------------------------------

    async def _final_trajectory(
        self, context: PlanContext, robot: RobotKinematics, chosen: _Chosen, timed_waypoints: list[TimedWaypoint]
    ) -> TrajectoryResult:
        started = time.perf_counter()
        max_step = trajectory_step(context.scenario)
        check = await asyncio.to_thread(
            drive_plan, chosen.code, robot, context.start, timed_waypoints, context.require_spec(),
            self._sandbox(context), max_step, TRAJECTORY_TAIL_S,
        )
        if check.verdict == "error":
            result = TrajectoryResult(
                passed=False, trajectory=check.trajectory, reason=check.explanation, kinematic_flags=check.flags,
                controller_source=chosen.source,
            )
        else:
            result = TrajectoryResult(
                passed=check.verdict == "pass", trajectory=check.trajectory, rho=check.rho,
                explanation=check.explanation, kinematic_flags=check.flags, controller_source=chosen.source,
            )
        await context.sink.record(
            Attempt(
                stage="trajectory", index=0, backend=chosen.source,
                parsed=samples_json(check.trajectory), verdict=check.verdict,
                rho=check.rho, explanation=result.describe(), latency_s=time.perf_counter() - started,
                kinematic_flags=check.flags, check="trajectory" if check.verdict != "error" else None,
            )
        )
        return result


def _llm_configured(context: PlanContext) -> bool:
    settings = context.llm_settings
    return (
        context.llm_client is not None and settings is not None and settings.stage_configured("controller", context.model)
    )


def _controller_json(code: str, report: MotionalReport) -> dict[str, Any]:
    return {"code": code, "verification": report.to_json()}



def _finite(value: float | None) -> float | None:
    """The cache keeps rho as a plain JSON number; an infinite one is not worth keeping."""
    return value if value is None or math.isfinite(value) else None


def _ends_inside_a_fence(text: str) -> bool:
    """Whether `text` ends inside an unclosed ``` block (an odd number of fence lines)."""
    return sum(line.lstrip().startswith("```") for line in text.splitlines()) % 2 == 1
