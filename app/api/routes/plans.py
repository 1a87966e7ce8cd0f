"""Plans: submit, read, list, follow, cancel."""

from typing import Annotated

from fastapi import APIRouter, Header, Request, Response
from fastapi.responses import StreamingResponse
from starlette.background import BackgroundTask
from starlette.concurrency import run_in_threadpool

from app.api import events
from app.api.deps import ApiKeyDep, BackendRuleDep, DatabaseDep, ScenariosDep, SessionDep, SettingsDep
from app.api.pagination import (
    MAX_ROW_NUMBER,
    CursorQuery,
    LimitQuery,
    decode_plan_cursor,
    decode_seq_cursor,
    encode_cursor,
    is_plan_id,
)
from app.api.presenters import attempt_public, plan_path, plan_public
from app.api.problems import Problem, problem_responses, readable_header
from app.api.schemas import AttemptsPublic, PlanCreate, PlanPublic, PlansPublic
from app.api.submission import check_plan_request, resolve_backend
from app.contracts.admission import with_operator_defaults
from app.domain import PlanRequest, PlanStatus, Stage
from app.storage import plans as store
from app.storage.models import FINAL_STATUSES, Plan

router = APIRouter(prefix="/plans", tags=["plans"])

IdempotencyKeyHeader = Annotated[
    str | None,
    Header(
        min_length=1,
        max_length=255,
        description="repeat a request safely: the same key and body return the same plan",
    ),
]


_FINISHED_AS = {"succeeded": "has already succeeded", "failed": "has already failed",
                "cancelled": "has already been cancelled"}


def _not_found(plan_id: str) -> Problem:
    return Problem(404, "plan-not-found", f"There is no plan {plan_id!r} (for this API key).", title="Plan not found")


def _owned_plan(session, plan_id: str, key_id: str | None) -> Plan:
    # Not a plan id (too long, a NUL byte PostgreSQL would refuse): it names no plan, so do not ask.
    plan = store.get_plan(session, plan_id, owner_key_id=key_id) if is_plan_id(plan_id) else None
    if plan is None:
        raise _not_found(plan_id)
    return plan


@router.post(
    "",
    status_code=202,
    responses={
        200: {"model": PlanPublic, "description": "Replay of an earlier request with the same Idempotency-Key"},
        **problem_responses(401, 409, 413, 422, 429),
    },
)
def create_plan(
    body: PlanCreate,
    request: Request,
    response: Response,
    caller: ApiKeyDep,
    database: DatabaseDep,
    settings: SettingsDep,
    scenarios: ScenariosDep,
    choose_backend: BackendRuleDep,
    idempotency_key: IdempotencyKeyHeader = None,
) -> PlanPublic:
    """Submit a plan; it is validated now and queued for a worker (202, Location: the plan)."""
    plan_request = PlanRequest.model_validate(with_operator_defaults(body, settings).model_dump())
    scenario = check_plan_request(plan_request, scenarios, settings, owner_key_id=caller.key_id)
    with database.write() as session:
        try:
            created = None
            if idempotency_key is not None:
                created = store.find_replay(session, plan_request, owner_key_id=caller.key_id, idempotency_key=idempotency_key)
            if created is None:
                backend = resolve_backend(plan_request, choose_backend)
                request.app.state.quotas.admit(session, caller.key_id)
                created = store.create_plan(
                    session,
                    plan_request,
                    stored_request=plan_request.model_copy(update={"backend": backend}),
                    owner_key_id=caller.key_id,
                    idempotency_key=idempotency_key,
                    scenario_version_id=scenario.version_id,
                    scenario_version=scenario.version,
                    scenario_hash=scenario.content_hash,
                )
        except store.IdempotencyConflict as exc:
            raise Problem(
                422,
                "idempotency-key-reused",
                f"The Idempotency-Key {exc.idempotency_key!r} was already used for plan {exc.plan_id} with a "
                "different request body; use a new key for a new request.",
                title="Idempotency-Key reused with another request",
                plan_id=exc.plan_id,
            ) from None
        public = plan_public(created.plan, settings, root_path=request.scope.get("root_path", ""))
    response.headers["Location"] = plan_path(public.id, request.scope.get("root_path", ""))
    if created.replayed:
        response.status_code = 200
        response.headers["Idempotent-Replayed"] = "true"
    return public


@router.get("", responses=problem_responses(401, 422))
def list_plans(
    request: Request,
    caller: ApiKeyDep,
    session: SessionDep,
    settings: SettingsDep,
    status: PlanStatus | None = None,
    scenario: str | None = None,
    cursor: CursorQuery = None,
    limit: LimitQuery = 50,
) -> PlansPublic:
    """List plans, newest first, filtered by status and scenario; cursor-paginated."""
    after = store.PlanPosition(*decode_plan_cursor(cursor)) if cursor is not None else None
    rows, position = store.list_plans(
        session, owner_key_id=caller.key_id, status=status, scenario=scenario, after=after, limit=limit
    )
    root_path = request.scope.get("root_path", "")
    data = [plan_public(row, settings, root_path=root_path, geometry=False) for row in rows]
    next_cursor = encode_cursor([position.created_at.isoformat(), position.plan_id]) if position else None
    total = store.count_plans(session, owner_key_id=caller.key_id, status=status, scenario=scenario)
    return PlansPublic(data=data, count=total, next_cursor=next_cursor)


@router.get("/{plan_id}", responses=problem_responses(401, 404))
def get_plan(plan_id: str, request: Request, caller: ApiKeyDep, session: SessionDep, settings: SettingsDep) -> PlanPublic:
    """A plan: status, stage, counts, final rho and explanation, verified trajectory, viewer link."""
    plan = _owned_plan(session, plan_id, caller.key_id)
    return plan_public(plan, settings, root_path=request.scope.get("root_path", ""))


@router.get("/{plan_id}/attempts", responses=problem_responses(401, 404, 422))
def list_attempts(
    plan_id: str,
    caller: ApiKeyDep,
    session: SessionDep,
    stage: Stage | None = None,
    cursor: CursorQuery = None,
    limit: LimitQuery = 50,
) -> AttemptsPublic:
    """A plan's retry history in order, optionally one stage only; cursor-paginated."""
    _owned_plan(session, plan_id, caller.key_id)
    after_seq = decode_seq_cursor(cursor) if cursor is not None else None
    rows, last_seq = store.list_attempts(session, plan_id, stage=stage, after_seq=after_seq, limit=limit)
    data = [attempt_public(row) for row in rows]
    return AttemptsPublic(
        data=data, count=store.count_attempts(session, plan_id, stage=stage),
        next_cursor=encode_cursor([last_seq]) if last_seq is not None else None,
    )


@router.get(
    "/{plan_id}/events",
    response_class=StreamingResponse,
    responses={
        200: {
            "description": "Server-sent events: `status`, `stage`, `attempt`, `progress` (a long stage's "
            "`phase`: solver `search`/`tracking` with `effort_used`, `effort_budget`, `best_rho`, or LLM "
            "`waiting` with `try`, `waiting_s`; at most about one a second), then one `finished`; "
            "each `id:` is resumable with Last-Event-ID",
            "content": {"text/event-stream": {"schema": {"type": "string"}}},
        },
        **problem_responses(401, 404, 422, 429),
    },
)
async def follow_plan(
    plan_id: str,
    request: Request,
    caller: ApiKeyDep,
    database: DatabaseDep,
    settings: SettingsDep,
    last_event_id: Annotated[str | None, Header(description="the id of the last event received")] = None,
) -> StreamingResponse:
    """Follow a plan's progress as server-sent events; reconnect with Last-Event-ID to resume."""

    def check() -> None:
        with database.read() as session:
            _owned_plan(session, plan_id, caller.key_id)

    await run_in_threadpool(check)
    after = 0
    if last_event_id is not None and last_event_id.strip():
        text = last_event_id.strip()
        if not (text.isascii() and text.isdigit() and len(text) <= 10 and int(text) <= MAX_ROW_NUMBER):
            raise Problem(
                422,
                "invalid-last-event-id",
                "Last-Event-ID must be an event id sent by this stream (a whole number up to "
                f"{MAX_ROW_NUMBER}), got {readable_header(last_event_id)[:40]!r}.",
            )
        after = int(text)
    hub: events.PlanEventHub = request.app.state.event_hub
    slot = hub.open_stream(caller.key_id)
    stream = events.plan_event_stream(
        database,
        hub,
        plan_id,
        after_id=after,
        heartbeat_seconds=settings.events_heartbeat_seconds,
        final_statuses=FINAL_STATUSES,
        slot=slot,
    )
    return StreamingResponse(
        stream,
        media_type="text/event-stream",
        headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"},
        # A stream cancelled before its first chunk never runs its generator's cleanup.
        background=BackgroundTask(slot.release),
    )


@router.post(
    "/{plan_id}/cancel",
    responses={
        202: {"model": PlanPublic, "description": "Running: the worker was asked to stop it"},
        **problem_responses(401, 404, 409),
    },
)
def cancel_plan(
    plan_id: str, request: Request, response: Response, caller: ApiKeyDep, database: DatabaseDep, settings: SettingsDep
) -> PlanPublic:
    """Cancel a plan: a queued one at once (200), a running one by its worker (202)."""
    with database.write() as session:
        plan = _owned_plan(session, plan_id, caller.key_id)
        if plan.status in FINAL_STATUSES:
            raise _already_finished(plan_id, plan.status)
        plan = store.cancel_plan(session, plan_id, owner_key_id=caller.key_id)
        assert plan is not None  # it was found in this same transaction
        # On PostgreSQL a worker may finish the plan between the read and the cancel: no 202 then.
        if plan.status in FINAL_STATUSES and plan.status != "cancelled":
            raise _already_finished(plan_id, plan.status)
        public = plan_public(plan, settings, root_path=request.scope.get("root_path", ""))
    response.status_code = 200 if public.status == "cancelled" else 202
    return public


def _already_finished(plan_id: str, status: str) -> Problem:
    return Problem(
        409,
        "plan-finished",
        f"Plan {plan_id} {_FINISHED_AS[status]}; only a queued or running plan can be cancelled.",
        title="Plan already finished",
        plan_status=status,
    )
