"""The plan resource: one plan as GET /plans/{id} and `t3 plan --json` both show it.

The fields come from the request, the outcome and the attempts, so the cascade can build the resource
without a server; the API narrows `id` and `links`, which only a stored plan has.
"""

from datetime import datetime

from pydantic import BaseModel, ConfigDict, Field

from app.domain import (
    Attempt,
    Backend,
    Budgets,
    ControllerSource,
    PlanOutcome,
    PlanRequest,
    PlanStatus,
    Pose,
    TimedWaypoint,
    TrajectorySample,
    Waypoint,
)

__all__ = ["AttemptResource", "PlanLinks", "PlanResource", "attempt_resource", "plan_resource"]

_PUBLIC = ConfigDict(ser_json_inf_nan="strings")


class PlanLinks(BaseModel):
    self: str
    attempts: str
    events: str
    cancel: str


class PlanResource(BaseModel):
    """A plan as clients see it. `id`, `viewer_url` and `links` are null for an in-process run."""

    model_config = _PUBLIC

    id: str | None
    status: PlanStatus
    stage: str | None = Field(None, description="the stage running now, or the last one that ran")
    scenario: str
    instruction: str | None
    stl: str | None = Field(description="the formula given, or the one translated from the instruction")
    backend: Backend | None
    fallback: str | None = None
    model: str | None = None
    start: Pose | None = None
    budgets: Budgets
    cancel_requested: bool
    attempts: int = Field(description="attempts recorded so far")
    best_attempt: int | None = Field(
        None,
        description="`seq` of the attempt `reason`, `rho` and `explanation` refer to: the final trajectory's "
        "on a success, the best one (furthest stage, then highest rho) on a failure; null while running",
    )
    controller_source: ControllerSource | None = Field(
        None,
        description="which controller drove the final trajectory: `llm` (written by the LLM for this plan), "
        "`cache` (verified earlier) or `reference` (the bundled fallback); null before a trajectory ran",
    )
    llm_calls: int
    prompt_tokens: int
    completion_tokens: int
    rho: float | None = Field(description="robustness of the final trajectory (>= 0 when succeeded)")
    reason: str | None = Field(description="why the plan failed or was cancelled")
    explanation: str | None = Field(None, description="the verifier's explanation of the final rho")
    waypoints: list[Waypoint] | None = None
    timed_waypoints: list[TimedWaypoint] | None = None
    trajectory: list[TrajectorySample] | None = Field(None, description="the verified trajectory")
    created_at: datetime
    updated_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    viewer_url: str | None = Field(description="the replay page for this plan")
    links: PlanLinks | None


class AttemptResource(Attempt):
    """One try of one stage: what was sent, what came back, and the verifier's verdict."""

    id: int | None = Field(description="the stored attempt's id; null for an in-process run")
    seq: int = Field(description="0-based position in the plan's retry history")
    run: int | None = Field(
        None, description="the worker run that recorded it: 1 for the first claim, one more at each re-claim"
    )
    created_at: datetime


def plan_resource(
    request: PlanRequest,
    outcome: PlanOutcome,
    attempts: list[Attempt],
    *,
    started_at: datetime,
    finished_at: datetime,
) -> PlanResource:
    """The resource of a plan run in-process: no id, no links, no viewer; counters from the outcome."""
    return PlanResource(
        id=None,
        status=outcome.status,
        stage=attempts[-1].stage if attempts else None,
        scenario=request.scenario,
        instruction=request.instruction,
        stl=outcome.stl if outcome.stl is not None else request.stl,
        backend=request.backend,
        fallback=request.fallback,
        model=request.model,
        start=request.start,
        budgets=request.budgets,
        cancel_requested=False,
        attempts=outcome.attempts,
        best_attempt=outcome.best_attempt,
        controller_source=outcome.controller_source,
        llm_calls=outcome.llm_calls,
        prompt_tokens=outcome.prompt_tokens,
        completion_tokens=outcome.completion_tokens,
        rho=outcome.rho,
        reason=outcome.reason,
        explanation=outcome.explanation,
        waypoints=outcome.waypoints,
        timed_waypoints=outcome.timed_waypoints,
        trajectory=outcome.trajectory,
        created_at=started_at,
        updated_at=finished_at,
        started_at=started_at,
        finished_at=finished_at,
        viewer_url=None,
        links=None,
    )


def attempt_resource(attempt: Attempt, seq: int) -> AttemptResource:
    """An attempt of an in-process run as the attempts page lists it: no stored id, and `run` 1, the
    number a stored plan's first run has."""
    return AttemptResource.model_validate(
        {**dict(attempt), "id": None, "seq": seq, "run": 1, "created_at": attempt.started_at}
    )
