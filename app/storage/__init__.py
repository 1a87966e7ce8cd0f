"""Storage: the schema, engine and sessions, the job queue (claims, leases, fencing) and the attempt sink.

    db = Database.from_settings(Settings())          # one per process; `t3 migrate` has run before
    with db.write() as session: ...                  # one unit of work: BEGIN IMMEDIATE on SQLite, commits
    with db.read() as session: ...                   # reads: deferred BEGIN, never waits for writers

Plan lifecycle (`queue`): the API inserts a `Plan` (status queued); `claim_next` -> running under a
`Lease` (its `lease_token` is the fencing token); the `DatabaseSink` stores attempts; `renew_lease`
is the heartbeat; `finish_plan` / `release_plan`; `reap_expired_leases` re-queues lost plans;
`request_cancel` cancels. Every change writes a `plan_events` row (`announce`) in its transaction:
kinds `status` {status, ...}, `stage` {stage, run}, `attempt` {seq, run, stage, verdict, rho},
`finished` {status, reason, rho} (the last event of a plan).
"""

from app.storage.controllers import DatabaseControllerCache
from app.storage.db import Database, create_database_engine, jsonable
from app.storage.migrate import current_revision, head_revision, upgrade
from app.storage.models import (
    FINAL_STATUSES,
    PLAN_STATUSES,
    ApiKey,
    Base,
    CachedController,
    LlmCall,
    Plan,
    PlanAttempt,
    PlanEvent,
    new_id,
    utcnow,
)
from app.storage.queue import (
    ClaimedPlan,
    Lease,
    LeaseLost,
    ReapReport,
    announce,
    cancels_requested,
    claim_next,
    finish_plan,
    reap_expired_leases,
    release_leases_of_gone_owners,
    release_plan,
    renew_lease,
    request_cancel,
)
from app.storage.sink import DatabaseSink, record_attempt

__all__ = [
    "FINAL_STATUSES",
    "PLAN_STATUSES",
    "ApiKey",
    "Base",
    "CachedController",
    "ClaimedPlan",
    "Database",
    "DatabaseControllerCache",
    "DatabaseSink",
    "Lease",
    "LeaseLost",
    "LlmCall",
    "Plan",
    "PlanAttempt",
    "PlanEvent",
    "ReapReport",
    "announce",
    "cancels_requested",
    "claim_next",
    "create_database_engine",
    "current_revision",
    "finish_plan",
    "head_revision",
    "jsonable",
    "new_id",
    "reap_expired_leases",
    "release_leases_of_gone_owners",
    "record_attempt",
    "release_plan",
    "renew_lease",
    "request_cancel",
    "upgrade",
    "utcnow",
]
