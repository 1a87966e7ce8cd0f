"""The plan resource: one plan as GET /plans/{id} and `t3 plan --json` both show it, built in one place.

`plan_resource(request, outcome, state, resource_type=...)` fills every field: from the request, the outcome, and a
`PlanState` (what a stored plan's row knows, or an in-process run's counters: `in_process_state`).
"""

from dataclasses import dataclass
from datetime import datetime
from typing import TypeVar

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

__all__ = [
    "AttemptResource",
    "PlanLinks",
    "PlanResource",
    "PlanState",
    "attempt_resource",
    "in_process_state",
    "plan_resource",
]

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
    scenario_version: int | None = Field(
        None, description="the version of the user's scenario the plan was planned on (null: a built-in or a file)"
    )
    scenario_hash: str | None = Field(
        None, description="sha256 of the canonical scenario document the plan was planned on"
    )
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


@dataclass(frozen=True)
class PlanState:
    """What the request and the outcome do not say: identity, progress and counters of one plan."""

    id: str | None
    status: PlanStatus
    stage: str | None
    stl: str | None
    cancel_requested: bool
    attempts: int
    best_attempt: int | None
    llm_calls: int
    prompt_tokens: int
    completion_tokens: int
    rho: float | None
    reason: str | None
    created_at: datetime
    updated_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    viewer_url: str | None = None
    links: PlanLinks | None = None


Resource = TypeVar("Resource", bound=PlanResource)


def plan_resource(
    request: PlanRequest,
    outcome: PlanOutcome | None,
    state: PlanState,
    *,
    geometry: bool = True,
    resource_type: type[Resource],
) -> Resource:
    """The plan resource, as `resource_type` (PlanResource, or the API's narrower model whose stored plans
    always have `id` and `links`); `geometry=False` leaves out waypoints and trajectory (list pages)."""
    shown = outcome if outcome is not None and geometry else None
    return resource_type(
        id=state.id,
        status=state.status,
        stage=state.stage,
        scenario=request.scenario,
        instruction=request.instruction,
        stl=state.stl,
        backend=request.backend,
        fallback=request.fallback,
        model=request.model,
        start=request.start,
        budgets=request.budgets,
        cancel_requested=state.cancel_requested,
        attempts=state.attempts,
        best_attempt=state.best_attempt,
        llm_calls=state.llm_calls,
        prompt_tokens=state.prompt_tokens,
        completion_tokens=state.completion_tokens,
        rho=state.rho,
        reason=state.reason,
        explanation=outcome.explanation if outcome else None,
        controller_source=outcome.controller_source if outcome else None,
        waypoints=shown.waypoints if shown else None,
        timed_waypoints=shown.timed_waypoints if shown else None,
        trajectory=shown.trajectory if shown else None,
        created_at=state.created_at,
        updated_at=state.updated_at,
        started_at=state.started_at,
        finished_at=state.finished_at,
        viewer_url=state.viewer_url,
        links=state.links,
    )


def in_process_state(
    request: PlanRequest, outcome: PlanOutcome, attempts: list[Attempt], *, started_at: datetime, finished_at: datetime
) -> PlanState:
    """The state of a plan run in-process (`t3 plan`): no id, no links, no viewer; counters from the outcome."""
    return PlanState(
        id=None,
        status=outcome.status,
        stage=attempts[-1].stage if attempts else None,
        stl=outcome.stl if outcome.stl is not None else request.stl,
        cancel_requested=False,
        attempts=outcome.attempts,
        best_attempt=outcome.best_attempt,
        llm_calls=outcome.llm_calls,
        prompt_tokens=outcome.prompt_tokens,
        completion_tokens=outcome.completion_tokens,
        rho=outcome.rho,
        reason=outcome.reason,
        created_at=started_at,
        updated_at=finished_at,
        started_at=started_at,
        finished_at=finished_at,
    )


def attempt_resource(attempt: Attempt, seq: int) -> AttemptResource:
    """An attempt of an in-process run as the attempts page lists it: no stored id, and `run` 1, the
    number a stored plan's first run has."""
    return AttemptResource.model_validate(
        {**dict(attempt), "id": None, "seq": seq, "run": 1, "created_at": attempt.started_at}
    )
