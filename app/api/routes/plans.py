"""Plans: submit, read, list, follow, cancel."""

import re
import time
from dataclasses import dataclass
from functools import partial
from typing import Annotated, Any

from fastapi import APIRouter, Header, Query, Request, Response
from fastapi.responses import StreamingResponse
from starlette.background import BackgroundTask
from sqlalchemy.orm import Session

from app.api import events
from app.api.deps import ApiKeyDep, BackendRuleDep, Caller, DatabaseDep, Reader, ReaderDep, ScenariosDep, SettingsDep
from app.api.pagination import (
    MAX_ROW_NUMBER,
    CursorQuery,
    LimitQuery,
    decode_plan_cursor,
    decode_seq_cursor,
    encode_cursor,
    is_plan_id,
)
from app.api.presenters import (
    PlanJsonCache,
    attempt_public,
    attempts_etag,
    plan_etag,
    plan_json,
    plan_path,
    plan_public,
    plans_page_json,
    version_of,
)
from app.api.problems import Problem, problem_responses, readable_header
from app.api.schemas import AttemptsPublic, PlanCreate, PlanPublic, PlansPublic
from app.api.submission import check_plan_request, resolve_backend
from app.admission import with_operator_defaults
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
                created = store.insert_plan(
                    session,
                    plan_request,
                    stored_request=plan_request.model_copy(update={"backend": backend}),
                    owner_key_id=caller.key_id,
                    idempotency_key=idempotency_key,
                    pin=scenario.pin,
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
    if not created.replayed:
        request.app.state.plan_queued()
    response.headers["Location"] = plan_path(public.id, request.scope.get("root_path", ""))
    if created.replayed:
        response.status_code = 200
        response.headers["Idempotent-Replayed"] = "true"
    return public


@router.get("", response_model=PlansPublic, responses=problem_responses(401, 422))
async def list_plans(
    request: Request,
    reader: ReaderDep,
    status: PlanStatus | None = None,
    scenario: str | None = None,
    cursor: CursorQuery = None,
    limit: LimitQuery = 50,
) -> Response:
    """List plans, newest first, filtered by status and scenario; cursor-paginated."""
    after = store.PlanPosition(*decode_plan_cursor(cursor)) if cursor is not None else None

    cache: PlanJsonCache = request.app.state.plan_json_cache

    def read(session: Session, caller: Caller) -> bytes:
        page, position = store.list_plan_versions(
            session, owner_key_id=caller.key_id, status=status, scenario=scenario, after=after, limit=limit
        )
        keys = ["list" + plan_etag(plan_id, version, reader.settings, root_path=reader.root_path) for plan_id, version in page]
        cached = [cache.get(key) for key in keys]
        missing = [plan_id for (plan_id, _), item in zip(page, cached) if item is None]
        rows = store.plans_by_id(session, missing) if missing else {}
        items: list[bytes] = []
        for key, (plan_id, version), item in zip(keys, page, cached):
            if item is None:
                row = rows[plan_id]
                item = plan_public(row, reader.settings, root_path=reader.root_path, geometry=False).model_dump_json().encode()
                if version_of(row) == version:  # not changed between the two reads
                    cache.put(key, item)
            items.append(item)
        next_cursor = encode_cursor([position.created_at.isoformat(), position.plan_id]) if position else None
        total = store.count_plans(session, owner_key_id=caller.key_id, status=status, scenario=scenario)
        return plans_page_json(items, total, next_cursor)

    return _json(await reader.run(read))


_NOT_MODIFIED: dict[int | str, dict[str, Any]] = {
    304: {"description": "Not modified: the resource still has the ETag sent in `If-None-Match` (no body)"}
}
IfNoneMatchHeader = Annotated[
    str | None,
    Header(description="ETags of a version the client holds: answered 304 while the resource has one of them"),
]
PreferHeader = Annotated[
    str | None,
    Header(description="`wait=N` (RFC 7240): long-poll, answer when the plan changes or after N seconds"),
]
WaitQuery = Annotated[
    float | None,
    Query(ge=0, allow_inf_nan=False, description="long-poll, as `Prefer: wait=N`: seconds to wait for a change"),
]


@router.get(
    "/{plan_id}",
    response_model=PlanPublic,
    responses={
        200: {"headers": {"ETag": {"description": "this version of the plan", "schema": {"type": "string"}}}},
        **_NOT_MODIFIED,
        **problem_responses(401, 404, 422),
    },
)
async def get_plan(
    plan_id: str,
    request: Request,
    reader: ReaderDep,
    if_none_match: IfNoneMatchHeader = None,
    prefer: PreferHeader = None,
    wait: WaitQuery = None,
) -> Response:
    """A plan: status, stage, counts, final rho and explanation, verified trajectory, viewer link.

    Conditional (`If-None-Match` with an `ETag` it sent: 304 while unchanged) and long-polled with
    `Prefer: wait=N` or `?wait=N` (at most `T3_MAX_POLL_WAIT_SECONDS`): a running plan is answered as
    soon as it changes (from the version in `If-None-Match`, else from the version when the request
    came), or after N seconds with its state then (304 if that is still the one in `If-None-Match`); a
    finished plan at once. `Preference-Applied: wait=N` says the wait was granted.
    """
    wait_s = _requested_wait(prefer, wait, reader.settings)
    cache: PlanJsonCache = request.app.state.plan_json_cache
    if not wait_s or not is_plan_id(plan_id):
        return (await reader.run(partial(_read_plan, plan_id, reader, cache, unless=if_none_match))).response()
    hub: events.PlanEventHub = request.app.state.event_hub
    watch = hub.follow(plan_id)  # before the first read: a change after it moves the generation
    slot = None
    try:
        generation = watch.generation
        first = await reader.run(partial(_read_plan, plan_id, reader, cache, unless=if_none_match, waiting=True))
        if first.body is not None or first.status in FINAL_STATUSES:
            return first.response(applied_wait=wait_s)
        slot = hub.try_hold(first.key_id, plan_id)
        if slot is None:  # the key holds as many streams and waits as allowed: answer now, unwaited
            return (await reader.run(partial(_read_plan, plan_id, reader, cache, unless=if_none_match))).response()
        deadline = time.monotonic() + wait_s
        while not slot.ended and (left := deadline - time.monotonic()) > 0:
            if not await watch.wait_past(generation, left):
                break
            generation = watch.generation
            # The caller is resolved again at each read: a key revoked while waiting gets its 401 now.
            moved = await reader.run(partial(_read_plan, plan_id, reader, cache, unless=first.etag))
            if moved.body is not None:
                return moved.response(applied_wait=wait_s)
        last = await reader.run(partial(_read_plan, plan_id, reader, cache, unless=if_none_match))
        return last.response(applied_wait=wait_s)
    finally:
        hub.unfollow(plan_id)
        if slot is not None:
            slot.release()


@dataclass(frozen=True)
class _PlanRead:
    """One read of a plan: its ETag, and its JSON unless the client holds that version already."""

    key_id: str | None
    status: str
    etag: str
    body: bytes | None

    def response(self, *, applied_wait: float | None = None) -> Response:
        headers = {"ETag": self.etag, "Cache-Control": "private, no-cache"}
        if applied_wait is not None:
            headers["Preference-Applied"] = f"wait={applied_wait:g}"
        if self.body is None:
            return Response(status_code=304, headers=headers)
        return _json(self.body, headers)


def _read_plan(
    plan_id: str,
    reader: Reader,
    cache: PlanJsonCache,
    session: Session,
    caller: Caller,
    *,
    unless: str | None,
    waiting: bool = False,
) -> _PlanRead:
    """The plan's ETag and, unless `unless` names it (or `waiting` for a change of a running plan the
    client sent no version of), its JSON (from `cache` when built before); a 404 for a plan the caller
    does not own."""
    version = store.plan_version(session, plan_id, owner_key_id=caller.key_id) if is_plan_id(plan_id) else None
    if version is None:
        raise _not_found(plan_id)
    etag = plan_etag(plan_id, version, reader.settings, root_path=reader.root_path)
    held = unless is not None and _etag_matches(unless, etag)
    if held or (waiting and unless is None and version.status not in FINAL_STATUSES):
        return _PlanRead(caller.key_id, version.status, etag, None)
    if (body := cache.get(etag)) is not None:
        return _PlanRead(caller.key_id, version.status, etag, body)
    plan = _owned_plan(session, plan_id, caller.key_id)
    # The row read second may be newer than the version: name the version of the bytes sent.
    etag = plan_etag(plan_id, version_of(plan), reader.settings, root_path=reader.root_path)
    body = plan_json(plan, reader.settings, root_path=reader.root_path)
    cache.put(etag, body)
    return _PlanRead(caller.key_id, plan.status, etag, body)


def _etag_matches(if_none_match: str, etag: str) -> bool:
    """RFC 9110's weak comparison, as If-None-Match uses it: `*`, or any listed tag equal to `etag`."""
    tags = [tag.strip() for tag in if_none_match.split(",")]
    return "*" in tags or any(tag.removeprefix("W/") == etag for tag in tags)


_PREFER_WAIT = re.compile(r"(?:^|[,;\s])wait\s*=\s*\"?(\d{1,9}(?:\.\d{1,6})?)\"?\s*(?:$|[,;])", re.IGNORECASE)


def _requested_wait(prefer: str | None, wait: float | None, settings) -> float | None:
    """Seconds to long-poll: `?wait=N`, else `Prefer: wait=N` (a malformed preference is ignored, as RFC
    7240 asks), at most `T3_MAX_POLL_WAIT_SECONDS`; None for no wait."""
    if wait is None and prefer is not None and (match := _PREFER_WAIT.search(prefer)):
        wait = float(match.group(1))
    if not wait:
        return None
    return min(wait, settings.max_poll_wait_seconds) or None


def _json(body: bytes, headers: dict[str, str] | None = None) -> Response:
    return Response(body, media_type="application/json", headers=headers)


@router.get(
    "/{plan_id}/attempts",
    response_model=AttemptsPublic,
    responses={**_NOT_MODIFIED, **problem_responses(401, 404, 422)},
)
async def list_attempts(
    plan_id: str,
    request: Request,
    reader: ReaderDep,
    stage: Stage | None = None,
    cursor: CursorQuery = None,
    limit: LimitQuery = 50,
    if_none_match: IfNoneMatchHeader = None,
) -> Response:
    """A plan's retry history in order, optionally one stage only; cursor-paginated; conditional with
    `If-None-Match` (304 while no attempt was added)."""
    after_seq = decode_seq_cursor(cursor) if cursor is not None else None
    cache: PlanJsonCache = request.app.state.plan_json_cache

    def read(session: Session, caller: Caller) -> Response:
        version = store.plan_version(session, plan_id, owner_key_id=caller.key_id) if is_plan_id(plan_id) else None
        if version is None:
            raise _not_found(plan_id)
        headers = {"ETag": attempts_etag(plan_id, version, (stage, cursor, limit)), "Cache-Control": "private, no-cache"}
        if if_none_match is not None and _etag_matches(if_none_match, headers["ETag"]):
            return Response(status_code=304, headers=headers)
        if (body := cache.get(headers["ETag"])) is None:
            rows, last_seq = store.list_attempts(session, plan_id, stage=stage, after_seq=after_seq, limit=limit)
            count = store.count_attempts(session, plan_id, stage=stage)
            page = AttemptsPublic(
                data=[attempt_public(row) for row in rows],
                count=count,
                next_cursor=encode_cursor([last_seq]) if last_seq is not None else None,
            )
            body = page.model_dump_json().encode()
            # Attempts are added with `attempts_count` in one transaction: a count equal to it means the
            # rows read are the version the ETag names.
            if stage is None and count == version.attempts_count:
                cache.put(headers["ETag"], body)
        return _json(body, headers)

    return await reader.run(read)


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
    reader: ReaderDep,
    last_event_id: Annotated[str | None, Header(description="the id of the last event received")] = None,
) -> StreamingResponse:
    """Follow a plan's progress as server-sent events; reconnect with Last-Event-ID to resume. The
    stream ends after `finished`, when its API key is revoked, and when the server shuts down."""

    def check(session: Session, caller: Caller) -> Caller:
        _owned_plan(session, plan_id, caller.key_id)
        return caller

    caller = await reader.run(check)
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
    slot = hub.open_stream(caller.key_id, plan_id)
    stream = events.plan_event_stream(
        reader.database,
        hub,
        plan_id,
        after_id=after,
        heartbeat_seconds=reader.settings.events_heartbeat_seconds,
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
        cancelled = store.cancel_plan(session, plan_id, owner_key_id=caller.key_id)
        assert cancelled is not None  # it was found in this same transaction
        # On PostgreSQL a worker may finish the plan between the read and the cancel: no 202 then.
        if cancelled.status in FINAL_STATUSES and cancelled.status != "cancelled":
            raise _already_finished(plan_id, cancelled.status)
        public = plan_public(cancelled, settings, root_path=request.scope.get("root_path", ""))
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
