"""Claims, leases, fencing, the reaper and cancellation, on SQLite and PostgreSQL."""

import threading
from collections import Counter
from datetime import timedelta

import pytest
from sqlalchemy import select, update

from app.domain import Attempt, PlanOutcome
from app.storage import (
    Lease,
    LeaseLost,
    Plan,
    PlanAttempt,
    PlanEvent,
    claim_next,
    finish_plan,
    reap_expired_leases,
    record_attempt,
    release_plan,
    renew_lease,
    request_cancel,
    utcnow,
)
from tests.storage.databases import add_plans, make_request


def _plan(db, plan_id: str) -> Plan:
    with db.read() as session:
        return session.get(Plan, plan_id)


def _events(db, plan_id: str) -> list[tuple[str, dict]]:
    with db.read() as session:
        rows = session.execute(select(PlanEvent.kind, PlanEvent.data).where(PlanEvent.plan_id == plan_id).order_by(PlanEvent.id))
        return [(kind, data) for kind, data in rows]


def _expire(db, plan_id: str) -> None:
    with db.write() as session:
        session.execute(update(Plan).where(Plan.id == plan_id).values(lease_expires_at=utcnow() - timedelta(seconds=1)))


def _attempt(index: int = 0, stage: str = "task", rho: float | None = -0.5) -> Attempt:
    return Attempt(stage=stage, index=index, backend="llm", verdict="fail" if (rho or 0) < 0 else "pass", rho=rho)


def test_claim_next_takes_oldest_queued_plan_and_starts_its_lease(db):
    older, newer = add_plans(db, [make_request("first"), make_request("second")])

    claimed = claim_next(db, "worker-a", lease_seconds=30)

    assert claimed.lease == Lease(older, 1, "worker-a")
    assert claimed.request.instruction == "first"
    assert (claimed.claims, claimed.attempts_before, claimed.cancel_requested) == (1, 0, False)
    plan = _plan(db, older)
    assert (plan.status, plan.lease_owner, plan.lease_token, plan.claims) == ("running", "worker-a", 1, 1)
    assert timedelta(seconds=29) < plan.lease_expires_at - utcnow() <= timedelta(seconds=30)
    assert plan.started_at is not None
    assert _plan(db, newer).status == "queued"
    assert _events(db, older) == [("status", {"status": "running", "run": 1, "claims": 1})]


def test_claim_next_on_empty_queue_returns_none(db):
    assert claim_next(db, "worker-a", lease_seconds=30) is None
    (plan_id,) = add_plans(db, [make_request()])
    claim_next(db, "worker-a", lease_seconds=30)
    assert claim_next(db, "worker-b", lease_seconds=30) is None
    assert _plan(db, plan_id).lease_owner == "worker-a"


def test_concurrent_claims_never_hand_out_a_plan_twice(db):
    plan_ids = add_plans(db, [make_request(f"plan {n}") for n in range(120)])
    claimed: list[tuple[str, str]] = []
    errors: list[BaseException] = []
    start = threading.Barrier(8)

    def claim_all(owner: str) -> None:
        try:
            start.wait()
            while (plan := claim_next(db, owner, lease_seconds=30)) is not None:
                claimed.append((plan.lease.plan_id, owner))
        except BaseException as exc:  # surfaced below: a "database is locked" would land here
            errors.append(exc)

    threads = [threading.Thread(target=claim_all, args=(f"worker-{n}",)) for n in range(8)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()

    assert errors == []
    assert Counter(plan_id for plan_id, _ in claimed) == Counter(plan_ids)
    assert len({owner for _, owner in claimed}) > 1, "the threads did not actually compete"
    with db.read() as session:
        rows = session.execute(select(Plan.id, Plan.lease_owner, Plan.claims, Plan.lease_token)).all()
    owners = dict(claimed)
    assert all((row.claims, row.lease_token) == (1, 1) and row.lease_owner == owners[row.id] for row in rows)


def test_renew_lease_extends_the_lease_and_reports_cancel_requests(db):
    (plan_id,) = add_plans(db, [make_request()])
    lease = claim_next(db, "worker-a", lease_seconds=1).lease

    assert renew_lease(db, lease, lease_seconds=60) is False
    assert _plan(db, plan_id).lease_expires_at - utcnow() > timedelta(seconds=59)

    with db.write() as session:
        assert request_cancel(session, plan_id) == "running"
    assert renew_lease(db, lease, lease_seconds=60) is True


def test_stale_lease_cannot_write_after_the_plan_was_claimed_again(db):
    (plan_id,) = add_plans(db, [make_request()])
    stale = claim_next(db, "worker-a", lease_seconds=30).lease
    record_attempt(db, stale, _attempt(0), stage_changed=True)
    _expire(db, plan_id)
    assert reap_expired_leases(db, max_claims=3).requeued == [plan_id]
    current = claim_next(db, "worker-b", lease_seconds=30).lease
    assert current.token == stale.token + 1

    with pytest.raises(LeaseLost, match=f"plan {plan_id} \\(run 1, worker worker-a\\)"):
        renew_lease(db, stale, lease_seconds=30)
    with pytest.raises(LeaseLost):
        record_attempt(db, stale, _attempt(1), stage_changed=False)
    with pytest.raises(LeaseLost):
        finish_plan(db, stale, PlanOutcome(status="succeeded", rho=1.0))
    with pytest.raises(LeaseLost):
        release_plan(db, stale, "test")

    plan = _plan(db, plan_id)
    assert (plan.status, plan.lease_owner, plan.lease_token, plan.attempts_count) == ("running", "worker-b", 2, 1)
    with db.read() as session:
        assert session.scalars(select(PlanAttempt.run).where(PlanAttempt.plan_id == plan_id)).all() == [1]
    finish_plan(db, current, PlanOutcome(status="succeeded", rho=0.25))
    assert (_plan(db, plan_id).status, _plan(db, plan_id).rho) == ("succeeded", 0.25)


def test_finish_plan_stores_outcome_once_and_ends_the_lease(db):
    (plan_id,) = add_plans(db, [make_request()])
    lease = claim_next(db, "worker-a", lease_seconds=30).lease

    finish_plan(db, lease, PlanOutcome(status="failed", reason="no path", stl="F in(Kitchen)", rho=float("-inf")))

    plan = _plan(db, plan_id)
    assert (plan.status, plan.reason, plan.stl, plan.rho) == ("failed", "no path", "F in(Kitchen)", float("-inf"))
    assert plan.outcome["rho"] == "-Infinity"
    assert (plan.lease_owner, plan.lease_expires_at) == (None, None)
    assert plan.finished_at is not None
    with pytest.raises(LeaseLost):
        finish_plan(db, lease, PlanOutcome(status="succeeded"))
    with pytest.raises(LeaseLost):
        renew_lease(db, lease, lease_seconds=30)
    assert _events(db, plan_id)[-1] == ("finished", {"status": "failed", "reason": "no path", "rho": "-Infinity"})


def test_release_plan_requeues_and_the_next_claim_keeps_its_attempts(db):
    (plan_id,) = add_plans(db, [make_request()])
    lease = claim_next(db, "worker-a", lease_seconds=30).lease
    record_attempt(db, lease, _attempt(0), stage_changed=True)

    release_plan(db, lease, "worker shutting down")

    plan = _plan(db, plan_id)
    assert (plan.status, plan.lease_owner, plan.attempts_count) == ("queued", None, 1)
    again = claim_next(db, "worker-b", lease_seconds=30)
    assert (again.lease.token, again.claims, again.attempts_before) == (2, 2, 1)
    assert ("status", {"status": "queued", "reason": "worker shutting down"}) in _events(db, plan_id)


def test_reaper_requeues_only_expired_leases(db):
    expired_id, alive_id = add_plans(db, [make_request("expired"), make_request("alive")])
    claim_next(db, "worker-a", lease_seconds=30)
    claim_next(db, "worker-b", lease_seconds=30)
    _expire(db, expired_id)

    report = reap_expired_leases(db, max_claims=3)

    assert (report.requeued, report.failed, report.cancelled) == ([expired_id], [], [])
    assert (_plan(db, expired_id).status, _plan(db, expired_id).lease_owner) == ("queued", None)
    assert (_plan(db, alive_id).status, _plan(db, alive_id).lease_owner) == ("running", "worker-b")
    assert reap_expired_leases(db, max_claims=3).requeued == []


def test_reaper_fails_a_plan_whose_worker_was_lost_max_claims_times(db):
    (plan_id,) = add_plans(db, [make_request()])
    for _ in range(2):
        claim_next(db, "worker", lease_seconds=30)
        _expire(db, plan_id)
        assert reap_expired_leases(db, max_claims=2).requeued in ([plan_id], [])
    plan = _plan(db, plan_id)
    assert (plan.status, plan.claims) == ("failed", 2)
    assert plan.reason == "failed: its worker was lost 2 times (killed or stalled while running it)"
    assert plan.outcome["status"] == "failed"
    assert _events(db, plan_id)[-1][0] == "finished"


def test_reaper_cancels_an_expired_plan_whose_cancel_was_requested(db):
    (plan_id,) = add_plans(db, [make_request()])
    claim_next(db, "worker", lease_seconds=30)
    with db.write() as session:
        request_cancel(session, plan_id)
    _expire(db, plan_id)

    assert reap_expired_leases(db, max_claims=3).cancelled == [plan_id]
    assert _plan(db, plan_id).status == "cancelled"


def test_request_cancel_ends_a_queued_plan_at_once_and_leaves_finished_ones(db):
    queued_id, done_id = add_plans(db, [make_request("queued"), make_request("done")])
    with db.write() as session:
        session.execute(update(Plan).where(Plan.id == done_id).values(status="succeeded"))

    with db.write() as session:
        assert request_cancel(session, queued_id) == "cancelled"
        assert request_cancel(session, done_id) == "succeeded"
        assert request_cancel(session, "0" * 32) is None

    assert _plan(db, queued_id).status == "cancelled"
    assert _plan(db, done_id).cancel_requested is False
    assert _events(db, queued_id) == [("finished", {"status": "cancelled", "reason": "cancelled by request", "rho": None})]
    assert claim_next(db, "worker", lease_seconds=30) is None


def test_release_of_a_plan_whose_cancel_was_requested_ends_it_cancelled(db):
    (plan_id,) = add_plans(db, [make_request()])
    lease = claim_next(db, "worker-a", lease_seconds=30).lease
    with db.write() as session:
        request_cancel(session, plan_id)

    assert release_plan(db, lease, "shutting down") == "cancelled"
    plan = _plan(db, plan_id)
    assert (plan.status, plan.reason) == ("cancelled", "cancelled by request (the run was stopped: shutting down)")
    assert claim_next(db, "worker-b", lease_seconds=30) is None

