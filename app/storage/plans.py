"""The queries the API needs: plans (create with idempotency, get, list, cancel), attempts, events,
and API keys.

Ownership: every plan query takes `owner_key_id`, the id of the API key that is asking (None for
anonymous use while no key exists); a plan of another owner is indistinguishable from a missing one.

Each function runs in the caller's session; the caller (one route) owns the unit of work and its
commit (`Database.write()` / `Database.read()`).
"""

import functools
import hashlib
import hmac
import json
import secrets
from collections.abc import Collection
from dataclasses import dataclass
from datetime import datetime

from sqlalchemy import ColumnElement, and_, bindparam, func, or_, select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from app.domain import PlanRequest
from app.storage.db import rows_changed
from app.storage.models import ApiKey, Plan, PlanAttempt, PlanEvent, utcnow
from app.storage.scenarios import ScenarioPin
from app.storage.wakeups import announce_queued
from app.storage.queue import announce, request_cancel

API_KEY_PREFIX = "t3_"
_PREFIX_LENGTH = 8  # models.ApiKey.prefix
# Compared against when no key has the presented prefix, so a miss costs the same as a wrong key.
_DUMMY_KEY_HASH = hashlib.sha256(b"t3 timing-attack dummy").hexdigest()


class IdempotencyConflict(Exception):
    """The Idempotency-Key was already used by this owner for a different request body."""

    def __init__(self, idempotency_key: str, plan_id: str) -> None:
        self.idempotency_key = idempotency_key
        self.plan_id = plan_id
        super().__init__(
            f"Idempotency-Key {idempotency_key!r} was first used for plan {plan_id} with a different request body"
        )


def request_hash(request: PlanRequest) -> str:
    """sha256 of the request's canonical JSON (sorted keys, no spaces, defaults filled in)."""
    canonical = json.dumps(request.model_dump(mode="json"), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(canonical.encode()).hexdigest()


def _owned_by(owner_key_id: str | None) -> ColumnElement[bool]:
    return Plan.owner_key_id.is_(None) if owner_key_id is None else Plan.owner_key_id == owner_key_id


# --- plans ------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class CreatedPlan:
    plan: Plan
    replayed: bool  # True: the Idempotency-Key named an existing plan with this same request


def create_plan(
    session: Session,
    request: PlanRequest,
    *,
    stored_request: PlanRequest | None = None,
    owner_key_id: str | None = None,
    idempotency_key: str | None = None,
    pin: ScenarioPin = ScenarioPin(),
) -> CreatedPlan:
    """Queue a plan (and announce it), or return the one this owner made with this Idempotency-Key:
    `find_replay`, then `insert_plan`. Raises `IdempotencyConflict`."""
    if idempotency_key is not None:
        replay = find_replay(session, request, owner_key_id=owner_key_id, idempotency_key=idempotency_key)
        if replay is not None:
            return replay
    return insert_plan(
        session, request, stored_request=stored_request, owner_key_id=owner_key_id, idempotency_key=idempotency_key,
        pin=pin,
    )


def insert_plan(
    session: Session,
    request: PlanRequest,
    *,
    stored_request: PlanRequest | None = None,
    owner_key_id: str | None = None,
    idempotency_key: str | None = None,
    pin: ScenarioPin = ScenarioPin(),
) -> CreatedPlan:
    """Queue a plan and announce it, once `find_replay` found none for its Idempotency-Key (the API checks
    its quotas between the two).

    `request` is what the client sent (its hash decides replays); `stored_request` is what the worker
    will run (e.g. with the backend resolved), `request` itself when None. `pin` is the scenario version it
    plans on (`app.storage.scenarios.resolve_scenario`'s `pin`). Raises `IdempotencyConflict`.
    """
    fingerprint = request_hash(request)
    to_run = stored_request or request
    plan = Plan(
        owner_key_id=owner_key_id,
        idempotency_key=idempotency_key,
        request_hash=fingerprint,
        status="queued",
        scenario=to_run.scenario,
        instruction=to_run.instruction,
        stl=to_run.stl,
        request=json.loads(to_run.model_dump_json()),
        scenario_version_id=pin.version_id,
        scenario_version=pin.version,
        scenario_hash=pin.content_hash,
    )
    if idempotency_key is None:  # nothing unique to collide on
        session.add(plan)
        session.flush()
    else:
        try:
            with session.begin_nested():
                session.add(plan)
                session.flush()
        except IntegrityError:
            # Two requests with one key raced (PostgreSQL; SQLite's BEGIN IMMEDIATE serialises them).
            existing = _by_idempotency_key(session, owner_key_id, idempotency_key)
            if existing is None:
                raise
            return _replay(existing, idempotency_key, fingerprint)
    announce(session, plan.id, "status", {"status": "queued"}, at=plan.created_at)
    announce_queued(session)
    return CreatedPlan(plan, replayed=False)


def find_replay(
    session: Session, request: PlanRequest, *, owner_key_id: str | None, idempotency_key: str
) -> CreatedPlan | None:
    """The plan this owner already made with this Idempotency-Key (None: new key); `IdempotencyConflict`
    when the key was used for a different request."""
    _lock_idempotency_key(session, owner_key_id, idempotency_key)
    existing = _by_idempotency_key(session, owner_key_id, idempotency_key)
    return None if existing is None else _replay(existing, idempotency_key, request_hash(request))


def _lock_idempotency_key(session: Session, owner_key_id: str | None, key: str) -> None:
    # The unique constraint cannot serialise anonymous requests (NULL owners are distinct), so on
    # PostgreSQL two requests with one key queue on a transaction-scoped advisory lock. SQLite's
    # BEGIN IMMEDIATE already serialises every write transaction.
    if session.get_bind().dialect.name == "postgresql":
        digest = hashlib.sha256(f"{owner_key_id}\0{key}".encode()).digest()
        session.execute(select(func.pg_advisory_xact_lock(int.from_bytes(digest[:8], "big", signed=True))))


_PLAN_BY_KEY = {
    owned: select(Plan.id).where(
        Plan.owner_key_id == bindparam("owner") if owned else Plan.owner_key_id.is_(None),
        Plan.idempotency_key == bindparam("key"),
    )
    for owned in (False, True)
}


def _by_idempotency_key(session: Session, owner_key_id: str | None, key: str) -> Plan | None:
    # Every keyed POST asks; the answer is almost always "none": a prebuilt statement, the row only if found.
    found = session.connection().execute(
        _PLAN_BY_KEY[owner_key_id is not None], {"owner": owner_key_id, "key": key}
    ).scalar()
    return None if found is None else session.get(Plan, found)


def _replay(existing: Plan, idempotency_key: str, fingerprint: str) -> CreatedPlan:
    if not hmac.compare_digest(existing.request_hash, fingerprint):
        raise IdempotencyConflict(idempotency_key, existing.id)
    return CreatedPlan(existing, replayed=True)


def get_plan(session: Session, plan_id: str, *, owner_key_id: str | None = None) -> Plan | None:
    return session.scalars(select(Plan).where(Plan.id == plan_id, _owned_by(owner_key_id))).first()


@dataclass(frozen=True)
class PlanVersion:
    """The columns that change whenever a plan's row does (every write sets `updated_at`), read without
    the request and outcome JSON: what an ETag is made of."""

    status: str
    updated_at: datetime
    attempts_count: int
    cancel_requested: bool
    stage: str | None


_VERSION_COLUMNS = (Plan.status, Plan.updated_at, Plan.attempts_count, Plan.cancel_requested, Plan.stage)
_OWNED_VERSION = select(*_VERSION_COLUMNS).where(Plan.id == bindparam("plan_id"), Plan.owner_key_id == bindparam("owner"))
_ANONYMOUS_VERSION = select(*_VERSION_COLUMNS).where(Plan.id == bindparam("plan_id"), Plan.owner_key_id.is_(None))


def plan_version(session: Session, plan_id: str, *, owner_key_id: str | None = None) -> PlanVersion | None:
    if owner_key_id is None:
        row = session.connection().execute(_ANONYMOUS_VERSION, {"plan_id": plan_id}).first()
    else:
        row = session.connection().execute(_OWNED_VERSION, {"plan_id": plan_id, "owner": owner_key_id}).first()
    return None if row is None else PlanVersion(*row)


@dataclass(frozen=True)
class PlanPosition:
    """Where a newest-first page of plans stopped: the last plan's creation time and id."""

    created_at: datetime
    plan_id: str


def list_plan_versions(
    session: Session,
    *,
    owner_key_id: str | None = None,
    status: str | None = None,
    scenario: str | None = None,
    after: PlanPosition | None = None,
    limit: int = 50,
) -> tuple[list[tuple[str, PlanVersion]], PlanPosition | None]:
    """One page of plans, newest first, as ids and versions only (no request or outcome JSON read), and the
    position to continue from (None on the last page)."""
    filters = _Filters(owner_key_id is not None, status is not None, scenario is not None, after is not None)
    params = _filter_params(owner_key_id, status, scenario) | {"limit": limit + 1}
    if after is not None:
        params |= {"after_created_at": after.created_at, "after_id": after.plan_id}
    rows = session.connection().execute(_version_page_statement(filters), params).all()
    page = [(plan_id, PlanVersion(*version)) for plan_id, _, *version in rows[:limit]]
    return page, (PlanPosition(rows[limit - 1].created_at, rows[limit - 1].id) if len(rows) > limit else None)


def plans_by_id(session: Session, plan_ids: Collection[str]) -> dict[str, Plan]:
    return {plan.id: plan for plan in session.scalars(select(Plan).where(Plan.id.in_(list(plan_ids))))}


@dataclass(frozen=True)
class _Filters:
    """Which filters a list query has: each combination's statement is built once, its values bound."""

    owner: bool
    status: bool
    scenario: bool
    after: bool = False


def _filter_params(owner_key_id: str | None, status: str | None, scenario: str | None) -> dict:
    given = {"owner": owner_key_id, "status": status, "scenario": scenario}
    return {name: value for name, value in given.items() if value is not None}


def _bound_filters(filters: _Filters) -> list:
    bound = [Plan.owner_key_id == bindparam("owner") if filters.owner else Plan.owner_key_id.is_(None)]
    if filters.status:
        bound.append(Plan.status == bindparam("status"))
    if filters.scenario:
        bound.append(Plan.scenario == bindparam("scenario"))
    if filters.after:
        created_at = bindparam("after_created_at", type_=Plan.created_at.type)
        bound.append(or_(Plan.created_at < created_at, and_(Plan.created_at == created_at, Plan.id < bindparam("after_id"))))
    return bound


@functools.cache
def _version_page_statement(filters: _Filters):
    return (
        select(Plan.id, Plan.created_at, *_VERSION_COLUMNS)
        .where(*_bound_filters(filters))
        .order_by(Plan.created_at.desc(), Plan.id.desc())
        .limit(bindparam("limit"))
    )


@functools.cache
def _count_statement(filters: _Filters):
    return select(func.count()).select_from(Plan).where(*_bound_filters(filters))


def count_plans(
    session: Session, *, owner_key_id: str | None = None, status: str | None = None, scenario: str | None = None
) -> int:
    """How many plans `list_plan_versions` pages through with these filters (all pages)."""
    filters = _Filters(owner_key_id is not None, status is not None, scenario is not None)
    statement = _count_statement(filters)
    return session.connection().execute(statement, _filter_params(owner_key_id, status, scenario)).scalar_one()


_IN_FLIGHT = {
    owned: select(func.count()).select_from(Plan).where(
        Plan.owner_key_id == bindparam("owner") if owned else Plan.owner_key_id.is_(None),
        Plan.status.in_(("queued", "running")),
    )
    for owned in (False, True)
}


def count_plans_in_flight(session: Session, *, owner_key_id: str | None) -> int:
    """How many of this owner's plans are queued or running (every POST's quota asks)."""
    return session.connection().execute(_IN_FLIGHT[owner_key_id is not None], {"owner": owner_key_id}).scalar_one()


def cancel_plan(session: Session, plan_id: str, *, owner_key_id: str | None = None) -> Plan | None:
    """Cancel a queued plan at once, or ask the worker of a running one to stop; None if not found.

    The returned plan's status says which happened; a finished plan comes back unchanged.
    """
    if get_plan(session, plan_id, owner_key_id=owner_key_id) is None:
        return None
    request_cancel(session, plan_id)
    session.expire_all()
    return get_plan(session, plan_id, owner_key_id=owner_key_id)


# --- attempts and events ---------------------------------------------------------------------------


def list_attempts(
    session: Session,
    plan_id: str,
    *,
    stage: str | None = None,
    after_seq: int | None = None,
    limit: int = 50,
) -> tuple[list[PlanAttempt], int | None]:
    """One page of a plan's attempts in history order, and the seq to continue after (None: last page)."""
    query = select(PlanAttempt).where(PlanAttempt.plan_id == plan_id)
    if stage is not None:
        query = query.where(PlanAttempt.stage == stage)
    if after_seq is not None:
        query = query.where(PlanAttempt.seq > after_seq)
    rows = list(session.scalars(query.order_by(PlanAttempt.seq).limit(limit + 1)))
    if len(rows) <= limit:
        return rows, None
    return rows[:limit], rows[limit - 1].seq


def count_attempts(session: Session, plan_id: str, *, stage: str | None = None) -> int:
    """How many attempts `list_attempts` pages through for the plan (and stage)."""
    query = select(func.count()).select_from(PlanAttempt).where(PlanAttempt.plan_id == plan_id)
    if stage is not None:
        query = query.where(PlanAttempt.stage == stage)
    return session.scalar(query) or 0


def events_after(session: Session, plan_id: str, after_id: int = 0, *, limit: int = 100) -> list[PlanEvent]:
    """The plan's events with an id above `after_id`, oldest first."""
    query = (
        select(PlanEvent)
        .where(PlanEvent.plan_id == plan_id, PlanEvent.id > after_id)
        .order_by(PlanEvent.id)
        .limit(limit)
    )
    return list(session.scalars(query))


def newest_event_ids(session: Session, plan_ids: list[str]) -> dict[str, int]:
    """The id of each plan's newest event (plans without events are left out), in one query per 500."""
    newest: dict[str, int] = {}
    for start in range(0, len(plan_ids), 500):
        chunk = plan_ids[start:start + 500]
        rows = session.execute(
            select(PlanEvent.plan_id, func.max(PlanEvent.id)).where(PlanEvent.plan_id.in_(chunk)).group_by(PlanEvent.plan_id)
        )
        newest.update({plan_id: event_id for plan_id, event_id in rows})
    return newest


def plan_status(session: Session, plan_id: str) -> str | None:
    return session.scalar(select(Plan.status).where(Plan.id == plan_id))


# --- API keys --------------------------------------------------------------------------------------


def hash_api_key(raw_key: str) -> str:
    return hashlib.sha256(raw_key.encode()).hexdigest()


@dataclass(frozen=True)
class NewApiKey:
    record: ApiKey
    raw_key: str  # shown once to its owner; only its sha256 is stored


def create_api_key(session: Session, name: str) -> NewApiKey:
    raw_key = API_KEY_PREFIX + secrets.token_urlsafe(32)
    record = ApiKey(name=name, key_hash=hash_api_key(raw_key), prefix=raw_key[:_PREFIX_LENGTH])
    session.add(record)
    session.flush()
    return NewApiKey(record, raw_key)


@dataclass(frozen=True)
class ActiveApiKey:
    id: str
    name: str


# Built once: the two queries every authenticated read makes cost a fifth of a freshly built statement.
_ACTIVE_KEYS_BY_PREFIX = select(ApiKey.id, ApiKey.name, ApiKey.key_hash).where(
    ApiKey.prefix == bindparam("prefix"), ApiKey.revoked_at.is_(None)
)


def find_api_key(session: Session, raw_key: str) -> ActiveApiKey | None:
    """The active key matching `raw_key`, compared in constant time; None for unknown or revoked keys.

    Candidates are found by their non-secret display prefix; the hash comparison is `compare_digest`,
    so the time taken does not reveal how much of a guessed key was right.
    """
    presented = hash_api_key(raw_key)
    candidates = session.connection().execute(_ACTIVE_KEYS_BY_PREFIX, {"prefix": raw_key[:_PREFIX_LENGTH]}).all()
    match = None
    for key_id, name, key_hash in candidates:
        if hmac.compare_digest(key_hash, presented):
            match = ActiveApiKey(key_id, name)
    if not candidates:
        hmac.compare_digest(_DUMMY_KEY_HASH, presented)
    return match


def inactive_api_key_ids(session: Session, key_ids: Collection[str]) -> set[str]:
    """Which of `key_ids` no longer name an active key (revoked, or gone)."""
    active = set(session.scalars(select(ApiKey.id).where(ApiKey.id.in_(list(key_ids)), ApiKey.revoked_at.is_(None))))
    return set(key_ids) - active


_ANY_ACTIVE_KEY = select(ApiKey.id).where(ApiKey.revoked_at.is_(None)).limit(1)


def any_active_api_key(session: Session) -> bool:
    """Whether any key is active (an anonymous request is refused then): every anonymous read asks it."""
    return session.connection().execute(_ANY_ACTIVE_KEY).first() is not None


def revoke_api_key(session: Session, key_id: str) -> bool:
    record = session.get(ApiKey, key_id)
    if record is None or record.revoked_at is not None:
        return False
    record.revoked_at = utcnow()
    return True


def list_api_keys(session: Session) -> list[ApiKey]:
    return list(session.scalars(select(ApiKey).order_by(ApiKey.created_at)))


def assign_unowned_plans(session: Session, key_id: str) -> int | None:
    """Give every plan without an owner (made before the first API key) to the active key `key_id`, so
    that key reads them again; the number given, or None when no active key has that id.

    Idempotency keys are per owner: a given plan whose idempotency key the new owner already used for
    a plan of its own loses it (the owner's plan keeps it).
    """
    record = session.get(ApiKey, key_id)
    if record is None or record.revoked_at is not None:
        return None
    taken = select(Plan.idempotency_key).where(Plan.owner_key_id == key_id, Plan.idempotency_key.is_not(None))
    session.execute(
        update(Plan).where(Plan.owner_key_id.is_(None), Plan.idempotency_key.in_(taken)).values(idempotency_key=None)
    )
    return rows_changed(session, update(Plan).where(Plan.owner_key_id.is_(None)).values(owner_key_id=key_id))
