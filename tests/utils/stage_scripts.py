"""Cascade test doubles: a scripted model that answers each stage from its list of replies, fast stage
settings, and a trajectory stage that follows the timed path exactly."""

from __future__ import annotations

import json
from collections import deque
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from app.contracts import PlanContext, TrajectoryResult, TrajectoryStage
from app.domain import Attempt, KinematicFlags, TimedWaypoint, TrajectorySample
from app.llm import ModelSettings
from app.llm.testing import ScriptedLlmServer, ScriptedReply
from app.stl import Signal, explain, robustness
from tests.utils.scripted_llm import fast_settings


STAGE_MARKERS = {
    "translation": "You translate a robot instruction",
    "task": "You are the task planner",
    "time": "You are the time planner",
    "controller": "You write Python controllers",  # app.controller's prompt
}


def stage_of(body: dict[str, Any]) -> str:
    """Which cascade stage sent a chat-completion request (from its prompt template)."""
    text = "\n".join(str(message.get("content", "")) for message in body["messages"])
    for stage, marker in STAGE_MARKERS.items():
        if marker in text:
            return stage
    raise AssertionError(f"a request from no known stage: {text[:200]!r}")


def user_text(body: dict[str, Any]) -> str:
    return body["messages"][-1]["content"]


def waypoints_reply(*points: Sequence[float]) -> str:
    return json.dumps({"waypoints": [list(p) for p in points]})


def times_reply(*times: float) -> str:
    return json.dumps({"times": list(times)})


class StageScript:
    """A responder for `ScriptedLlmServer`: each stage answers from its own queue, in order.

    An exhausted queue repeats its last reply (so a budget test needs one wrong answer only).
    """

    def __init__(self, **queues: Iterable[ScriptedReply | str]) -> None:
        self.queues = {stage: deque(replies) for stage, replies in queues.items()}
        self.last: dict[str, ScriptedReply | str] = {}
        self.bodies: dict[str, list[dict[str, Any]]] = {stage: [] for stage in STAGE_MARKERS}

    def __call__(self, body: dict[str, Any]) -> ScriptedReply | str:
        stage = stage_of(body)
        self.bodies[stage].append(body)
        queue = self.queues.get(stage)
        if queue:
            self.last[stage] = queue.popleft()
        if stage not in self.last:
            raise LookupError(f"no scripted reply for the {stage} stage")
        return self.last[stage]


class FastStageSettings:
    """Per-stage LLM settings pointing at a scripted server, with millisecond backoffs."""

    configured = True

    def __init__(self, server: ScriptedLlmServer, **overrides: Any) -> None:
        self.server = server
        self.overrides = overrides

    def stage_configured(self, stage: str, model_override: str | None = None) -> bool:
        return True

    def for_stage(self, stage: str, model_override: str | None = None) -> ModelSettings:
        fields = dict(self.overrides)
        if model_override:
            fields["model"] = model_override
        return fast_settings(self.server, **fields)


class ReferenceControllerStage:
    """`app.controller`'s real stage for scripts that answer only the translation, task and time stages: it
    is run as the solver backends' policy runs it (never asking the LLM for a controller: cache, then the
    verified reference), whatever policy the plan's planners name."""

    def __init__(self, stage: TrajectoryStage) -> None:
        self.stage = stage

    async def run(
        self, context: PlanContext, timed_waypoints: Sequence[TimedWaypoint], *, asks_llm_for_controller: bool,
        controller_failures: Sequence[str] = (),
    ) -> TrajectoryResult:
        return await self.stage.run(
            context, timed_waypoints, asks_llm_for_controller=False, controller_failures=controller_failures
        )


class LinearTrajectoryStage:
    """Stand-in for `app.controller`'s stage: follows the timed path exactly, sampled at the robot's dt.

    It verifies the sampled trajectory on `context.spec` like the real stage and emits one `trajectory`
    attempt. `fail_first` makes its first n runs report a failure (to exercise restarts), with
    `kinematic_flags` as the simulator's clipping when given. Per run it records the `asks_llm_for_controller`
    and `controller_failures` it was given.
    """

    def __init__(self, fail_first: int = 0, kinematic_flags: KinematicFlags | None = None) -> None:
        self.fail_first = fail_first
        self.kinematic_flags = kinematic_flags
        self.runs: list[list[TimedWaypoint]] = []
        self.asks_llm_for_controller: list[bool] = []
        self.controller_failures: list[list[str]] = []

    async def run(
        self, context: PlanContext, timed_waypoints: Sequence[TimedWaypoint], *, asks_llm_for_controller: bool,
        controller_failures: Sequence[str] = (),
    ) -> TrajectoryResult:
        self.runs.append(list(timed_waypoints))
        self.asks_llm_for_controller.append(asks_llm_for_controller)
        self.controller_failures.append(list(controller_failures))
        dt = float(context.scenario.robot.dt)
        points = [(0.0, context.start.x, context.start.y)] + [(p.t, p.x, p.y) for p in timed_waypoints]
        t_end = points[-1][0]
        times = np.arange(0.0, t_end + dt / 2, dt)
        knots = np.array(points)
        xs = np.interp(times, knots[:, 0], knots[:, 1])
        ys = np.interp(times, knots[:, 0], knots[:, 2])
        signal = Signal.from_samples(times, xs, ys)
        rho = float(robustness(context.spec, signal))
        explanation = explain(context.spec, signal, limit=3).text if rho < 0 else ""
        flags = None
        if len(self.runs) <= self.fail_first:
            rho, explanation = -0.5, "the robot left the LivingRoom too early (stand-in failure)"
            flags = self.kinematic_flags
        samples = [
            TrajectorySample(t=float(t), x=float(x), y=float(y), theta=0.0) for t, x, y in zip(times, xs, ys)
        ]
        result = TrajectoryResult(
            passed=rho >= 0, trajectory=samples, rho=rho, explanation=explanation or None, kinematic_flags=flags,
            controller_source="reference",
        )
        await context.sink.record(Attempt(
            stage="trajectory", index=0, backend="reference", parsed=[[s.t, s.x, s.y] for s in samples[:3]],
            verdict="pass" if rho >= 0 else "fail", rho=rho, explanation=result.describe(), kinematic_flags=flags,
        ))
        return result
