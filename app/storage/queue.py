"""The job queue on the `plans` table: claims, leases, heartbeats, fencing, the reaper, finishing, cancelling.

A claim is one atomic statement (UPDATE ... WHERE id = (SELECT ... LIMIT 1 [FOR UPDATE SKIP LOCKED])
AND status = 'queued' RETURNING): no plan is ever claimed twice, on SQLite or PostgreSQL. Each claim
increments `lease_token`, the fencing token; every later write of the worker is conditioned on
`id = ? AND lease_token = ? AND status = 'running'`, so a worker whose lease expired and whose plan was
claimed again (or cancelled, or reaped) cannot write: its write matches no row and raises `LeaseLost`.

Each function is one short transaction: no transaction is held open while a plan runs. Times come
from this host's clock; keep leases long compared with the clock skew between worker hosts.

Events: every status change writes a `plan_events` row in the same transaction. A plan reaching a
final status is announced by one `finished` event ({status, reason, rho}); other changes by `status`.
"""

import json
from collections.abc import Callable, Collection
from dataclasses import dataclass
from datetime import datetime, timedelta

from sqlalchemy import Float, String, Text, Update, and_, bindparam, func, insert, or_, select, update
from sqlalchemy.orm import Session

from app.domain import PlanOutcome, PlanRequest
from app.storage.db import Database, EncodedJson, clean_text, jsonable
from app.storage.models import Plan, PlanEvent, UtcDateTime, table_of, utcnow
from app.storage.wakeups import announce_queued


class LeaseLost(Exception):
    """This worker no longer holds the plan (lease expired and re-claimed, reaped, cancelled or finished).

    Stop working on the plan and write nothing more for it.
    """

    def __init__(self, lease: "Lease", action: str) -> None:
        self.lease = lease
        self.action = action
        super().__init__(
            f"lease lost on plan {lease.plan_id} (run {lease.token}, worker {lease.owner}) while trying to "
            f"{action}: the plan was re-claimed, reaped, cancelled or finished; this write was rejected"
        )


@dataclass(frozen=True)
class Lease:
    """The right to write one run of one plan; `token` is the fencing token of that run."""

    plan_id: str
    token: int
    owner: str


@dataclass(frozen=True)
class ClaimedPlan:
    lease: Lease
    request: PlanRequest
    claims: int  # 1 on the first run, more after a lost worker
    attempts_before: int  # attempts stored by earlier runs
    cancel_requested: bool


@dataclass(frozen=True)
class ReapReport:
    requeued: list[str]
    failed: list[str]  # their worker was lost max_claims times
    cancelled: list[str]  # their worker was lost after a cancel was requested


def announce(session: Session, plan_id: str, kind: str, data: dict, *, at: datetime | None = None) -> None:
    """Write a plan event (the SSE stream's source) in the caller's transaction.

    Call it after the transaction changed the plan's row: that row lock orders the plan's
    transactions, so its event ids commit in increasing order and resuming after Last-Event-ID
    never skips one (ids of different plans may interleave; streams are per plan).
    """
    session.connection().execute(_INSERT_EVENT, {"plan_id": plan_id, "kind": kind, "data": jsonable(data), "created_at": at or utcnow()})


_INSERT_EVENT = insert(table_of(PlanEvent))  # built once: a statement built per event cost more than the write


def held_by(lease: Lease):
    """The fencing condition: the plan is running under exactly this lease."""
    return and_(Plan.id == lease.plan_id, Plan.lease_token == lease.token, Plan.status == "running")


_PLANS = table_of(Plan)
_NOW = bindparam("now", type_=UtcDateTime())
_OLDEST_QUEUED = (
    select(_PLANS.c.id)
    .where(_PLANS.c.status == "queued")
    .order_by(_PLANS.c.created_at, _PLANS.c.id)
    .limit(1)
    .with_for_update(skip_locked=True)  # PostgreSQL only; SQLite's BEGIN IMMEDIATE already serialises
    .scalar_subquery()
)
# Built once, run with the claim's values as parameters (building it per claim cost more than running it).
_CLAIM = (
    update(_PLANS)
    .where(_PLANS.c.id == _OLDEST_QUEUED, _PLANS.c.status == "queued")
    .values(
        status="running",
        lease_owner=bindparam("owner", type_=String()),
        lease_token=_PLANS.c.lease_token + 1,
        lease_expires_at=bindparam("expires", type_=UtcDateTime()),
        claims=_PLANS.c.claims + 1,
        started_at=func.coalesce(_PLANS.c.started_at, _NOW),
        updated_at=_NOW,
    )
    .returning(
        _PLANS.c.id, _PLANS.c.lease_token, _PLANS.c.request, _PLANS.c.claims, _PLANS.c.attempts_count,
        _PLANS.c.cancel_requested,
    )
)


def claim_next(db: Database, owner: str, lease_seconds: float) -> ClaimedPlan | None:
    """Claim the oldest queued plan for `owner`, or None when the queue is empty."""
    now = utcnow()
    with db.write() as session:
        row = session.connection().execute(_CLAIM, {"owner": owner, "expires": now + timedelta(seconds=lease_seconds), "now": now}).first()
        if row is None:
            return None
        announce(session, row.id, "status", {"status": "running", "run": row.lease_token, "claims": row.claims}, at=now)
    return ClaimedPlan(
        lease=Lease(row.id, row.lease_token, owner),
        request=PlanRequest.model_validate(row.request),
        claims=row.claims,
        attempts_before=row.attempts_count,
        cancel_requested=bool(row.cancel_requested),
    )


def renew_lease(db: Database, lease: Lease, lease_seconds: float) -> bool:
    """Heartbeat: extend the lease; returns whether a cancel was requested. Raises LeaseLost."""
    now = utcnow()
    with db.write() as session:
        cancel_requested = session.execute(
            update(Plan)
            .where(held_by(lease))
            .values(lease_expires_at=now + timedelta(seconds=lease_seconds))
            .returning(Plan.cancel_requested)
            .execution_options(synchronize_session=False)
        ).scalar()
    if cancel_requested is None:
        raise LeaseLost(lease, "renew the lease")
    return bool(cancel_requested)


def finish_plan(db: Database, lease: Lease, outcome: PlanOutcome) -> str:
    """Store the outcome and end the run (fenced); returns the status stored. The plan's counters are
    the sink's, kept across runs.

    A cancel requested before this write wins: the plan ends `cancelled` whatever the runner returned,
    so a client that was told its cancel was accepted (202) never sees the plan succeed.
    """
    with db.write() as session:
        return finish_run(session, lease, outcome)


def finish_run(session: Session, lease: Lease, outcome: PlanOutcome) -> str:
    """`finish_plan` in the caller's transaction (a sink's held writes go first in it). Raises LeaseLost."""
    now = utcnow()
    if _end_run(session, lease, False, outcome, now):
        return outcome.status
    cancelled = outcome if outcome.status == "cancelled" else outcome.model_copy(
        update=dict(
            status="cancelled",
            reason=f"cancelled by request (the run ended as {outcome.status} after the cancel was requested)",
            waypoints=None, timed_waypoints=None, trajectory=None, rho=None, explanation=None,
        )
    )
    if _end_run(session, lease, True, cancelled, now):
        return "cancelled"
    raise LeaseLost(lease, f"finish the plan as {outcome.status}")


def _end_run_statement(cancel_requested: bool) -> Update:
    held = (
        (_PLANS.c.id == bindparam("held_plan_id")) & (_PLANS.c.lease_token == bindparam("held_token"))
        & (_PLANS.c.status == "running") & (_PLANS.c.cancel_requested == cancel_requested)
    )
    return (
        update(_PLANS)
        .where(held)
        .values(
            status=bindparam("new_status", type_=String()),
            outcome=bindparam("new_outcome", type_=_PLANS.c.outcome.type),
            rho=bindparam("new_rho", type_=Float()),
            reason=bindparam("new_reason", type_=Text()),
            stl=func.coalesce(bindparam("new_stl", type_=Text()), _PLANS.c.stl),
            finished_at=_NOW,
            updated_at=_NOW,
            lease_owner=None,
            lease_expires_at=None,
        )
        .returning(_PLANS.c.id)
    )


# Ending a run whose plan has no cancel request, and one whose plan has: built once each.
_END_RUN = {cancel_requested: _end_run_statement(cancel_requested) for cancel_requested in (False, True)}


def _end_run(session: Session, lease: Lease, cancel_requested: bool, outcome: PlanOutcome, now: datetime) -> bool:
    plan_id = session.connection().execute(_END_RUN[cancel_requested], {
        "held_plan_id": lease.plan_id, "held_token": lease.token, "now": now,
        "new_status": outcome.status, "new_outcome": EncodedJson(outcome.model_dump_json()), "new_rho": outcome.rho,
        "new_reason": clean_text(outcome.reason), "new_stl": clean_text(outcome.stl),
    }).scalar()
    if plan_id is None:
        return False
    announce(session, plan_id, "finished", {"status": outcome.status, "reason": outcome.reason, "rho": outcome.rho}, at=now)
    return True


def release_plan(db: Database, lease: Lease, why: str) -> str:
    """Give the plan back to the queue (fenced), keeping its attempts; another worker runs it again.

    A plan whose cancel was requested is not run again: it ends `cancelled`. Returns the status stored.
    """
    with db.write() as session:
        return release_run(session, lease, why)


def release_run(session: Session, lease: Lease, why: str) -> str:
    """`release_plan` in the caller's transaction (a sink's held writes go first in it). Raises LeaseLost."""
    now = utcnow()
    released = session.execute(
        update(Plan).where(held_by(lease) & ~Plan.cancel_requested)
        .values(status="queued", lease_owner=None, lease_expires_at=None, updated_at=now)
        .returning(Plan.id)
        .execution_options(synchronize_session=False)
    ).scalar()
    if released is not None:
        announce(session, lease.plan_id, "status", {"status": "queued", "reason": why}, at=now)
        announce_queued(session)
        return "queued"
    reason = f"cancelled by request (the run was stopped: {why})"
    if _end_run(session, lease, True, PlanOutcome(status="cancelled", reason=reason), now):
        return "cancelled"
    raise LeaseLost(lease, "release the plan")


def reap_expired_leases(db: Database, *, max_claims: int) -> ReapReport:
    """Re-queue running plans whose lease expired (their worker is gone); attempts are kept.

    A plan whose worker was lost `max_claims` times fails instead (it may be what kills them), and one
    whose cancel was requested is cancelled. Each row moves in one atomic UPDATE, so reapers on several
    workers never double-handle a plan.
    """
    now = utcnow()
    with db.write() as session:
        return _reap_runs(session, (Plan.status == "running") & (Plan.lease_expires_at < now), max_claims, "lease expired", now)


def _reap_runs(session: Session, lost, max_claims: int, why: str, now: datetime) -> ReapReport:
    cleared = dict(lease_owner=None, lease_expires_at=None, updated_at=now)
    cancel_reason = "cancelled: its worker was lost after the cancel was requested"
    cancelled = _reap(session, lost & Plan.cancel_requested, "cancelled", cancel_reason, now, cleared)
    fail_reason = f"failed: its worker was lost {max_claims} times (killed or stalled while running it)"
    failed = _reap(session, lost & (Plan.claims >= max_claims), "failed", fail_reason, now, cleared)
    requeued = list(
        session.execute(
            update(Plan).where(lost).values(status="queued", **cleared).returning(Plan.id)
            .execution_options(synchronize_session=False)
        ).scalars()
    )
    for plan_id in requeued:
        announce(session, plan_id, "status", {"status": "queued", "reason": why}, at=now)
    return ReapReport(requeued=requeued, failed=failed, cancelled=cancelled)


def release_leases_of_gone_owners(
    db: Database, *, owner_prefix: str, gone: Callable[[str], bool], max_claims: int
) -> ReapReport:
    """End at once, instead of after they expire, the leases of running plans whose owner starts with
    `owner_prefix` and is `gone(owner)` (the worker that holds them no longer runs; `workers.liveness`
    judges that). Plans move as the reaper moves them (re-queued, failed after max_claims, cancelled
    when asked), each fenced by its owner and lease token."""
    now = utcnow()
    with db.write() as session:
        rows = session.execute(
            select(Plan.id, Plan.lease_owner, Plan.lease_token).where(
                Plan.status == "running", Plan.lease_owner.startswith(owner_prefix, autoescape=True)
            )
        ).all()
        dead = [row for row in rows if gone(row.lease_owner)]
        if not dead:
            return ReapReport(requeued=[], failed=[], cancelled=[])
        lost = (Plan.status == "running") & or_(
            *(and_(Plan.id == row.id, Plan.lease_owner == row.lease_owner, Plan.lease_token == row.lease_token) for row in dead)
        )
        return _reap_runs(session, lost, max_claims, "its worker process is gone", now)


def cancels_requested(db: Database, plan_ids: Collection[str]) -> set[str]:
    """Which of these running plans have a cancel request (one query for all of a worker's plans)."""
    if not plan_ids:
        return set()
    with db.read() as session:
        return set(
            session.scalars(
                select(Plan.id).where(Plan.id.in_(list(plan_ids)), Plan.status == "running", Plan.cancel_requested)
            )
        )


def _reap(session: Session, where, status: str, reason: str, now: datetime, cleared: dict) -> list[str]:
    outcome = json.loads(PlanOutcome(status=status, reason=reason).model_dump_json())
    plan_ids = list(
        session.execute(
            update(Plan).where(where)
            .values(status=status, reason=reason, outcome=outcome, finished_at=now, **cleared)
            .returning(Plan.id)
            .execution_options(synchronize_session=False)
        ).scalars()
    )
    for plan_id in plan_ids:
        announce(session, plan_id, "finished", {"status": status, "reason": reason, "rho": None}, at=now)
    return plan_ids


def request_cancel(session: Session, plan_id: str) -> str | None:
    """Cancel a plan in the caller's write transaction; returns its status after, None if it does not exist.

    A queued plan is cancelled at once. A running one gets `cancel_requested`; its worker sees it within
    `cancel_poll_seconds`, stops the cascade, and whatever the run ends with is stored as cancelled
    (`finish_plan`, `release_plan`, the reaper). A finished plan is unchanged.
    """
    now = utcnow()
    reason = "cancelled by request"
    outcome = json.loads(PlanOutcome(status="cancelled", reason=reason).model_dump_json())
    cancelled = session.execute(
        update(Plan).where(Plan.id == plan_id, Plan.status == "queued")
        .values(status="cancelled", cancel_requested=True, reason=reason, outcome=outcome,
                finished_at=now, updated_at=now)
        .returning(Plan.id)
        .execution_options(synchronize_session=False)
    ).scalar()
    if cancelled is not None:
        announce(session, plan_id, "finished", {"status": "cancelled", "reason": reason, "rho": None}, at=now)
        return "cancelled"
    session.execute(
        update(Plan).where(Plan.id == plan_id, Plan.status == "running")
        .values(cancel_requested=True, updated_at=now)
        .execution_options(synchronize_session=False)
    )
    return session.execute(select(Plan.status).where(Plan.id == plan_id)).scalar()
