"""The worker in-process (one asyncio loop), on SQLite and PostgreSQL, with the scripted runner."""

import asyncio
import json
import time

import pytest
from datetime import timedelta

from sqlalchemy import func, select, update

from app.core.config import Settings
from app.storage import Plan, PlanAttempt, PlanEvent, claim_next, reap_expired_leases, request_cancel, utcnow
from app.storage.plans import create_plan
from tests.storage.databases import add_plans, make_request
from tests.utils.workers import FAST, run_worker, wait_until
from tests.workers.runners import run_scripted
from workers import Worker


def _settings(database_url: str, **overrides) -> Settings:
    return Settings(database_url=database_url, **{**FAST, **overrides})


def _script(**script) -> object:
    return make_request(json.dumps(script))


def _statuses(db) -> dict[str, str]:
    with db.read() as session:
        return dict(session.execute(select(Plan.id, Plan.status)).all())


def test_worker_runs_every_queued_plan_to_its_outcome_concurrently(db, database_url):
    plan_ids = add_plans(db, [_script(attempts=3, sleep=0.05) for _ in range(9)])
    running_now, most = [0], [0]

    async def counting_runner(plan, *, sink, cancel_event):
        running_now[0] += 1
        most[0] = max(most[0], running_now[0])
        try:
            return await run_scripted(plan, sink=sink, cancel_event=cancel_event)
        finally:
            running_now[0] -= 1

    worker = Worker(db, _settings(database_url), counting_runner, concurrency=3)
    run_worker(worker, lambda: set(_statuses(db).values()) == {"succeeded"})

    assert most[0] == 3
    with db.read() as session:
        for plan_id in plan_ids:
            plan = session.get(Plan, plan_id)
            assert (plan.attempts_count, plan.llm_calls, plan.claims, plan.rho, plan.lease_owner) == (3, 3, 1, 0.5, None)
            seqs = session.scalars(select(PlanAttempt.seq).where(PlanAttempt.plan_id == plan_id).order_by(PlanAttempt.seq)).all()
            assert seqs == [0, 1, 2]
            kinds = session.scalars(select(PlanEvent.kind).where(PlanEvent.plan_id == plan_id).order_by(PlanEvent.id)).all()
            assert kinds[0] == "status" and kinds[-1] == "finished" and kinds.count("attempt") == 3


def test_runner_crash_fails_that_plan_and_the_worker_goes_on(db, database_url):
    crashing, fine = add_plans(db, [_script(crash=True), _script()])
    worker = Worker(db, _settings(database_url), run_scripted, concurrency=1)
    run_worker(worker, lambda: _statuses(db)[fine] == "succeeded")

    with db.read() as session:
        plan = session.get(Plan, crashing)
    assert (plan.status, plan.reason, plan.attempts_count) == ("failed", "worker error: RuntimeError: scripted crash", 2)


def test_heartbeat_keeps_a_plan_longer_than_its_lease(db, database_url):
    (plan_id,) = add_plans(db, [_script(attempts=4, sleep=0.6)])  # 2.4 s with a 1 s lease
    worker = Worker(db, _settings(database_url), run_scripted)
    run_worker(worker, lambda: _statuses(db)[plan_id] == "succeeded")

    with db.read() as session:
        plan = session.get(Plan, plan_id)
    assert (plan.claims, plan.lease_token, plan.attempts_count) == (1, 1, 4)


def test_cancel_request_reaches_the_runner_through_the_heartbeat(db, database_url):
    (plan_id,) = add_plans(db, [_script(attempts=1, hang=True)])

    def attempted() -> bool:
        with db.read() as session:
            return session.get(Plan, plan_id).attempts_count == 1

    async def main():
        # a lease long enough that a heartbeat delayed on a loaded machine never lets the reaper take the plan first
        worker = Worker(db, _settings(database_url, lease_seconds=10.0), run_scripted)
        task = asyncio.create_task(worker.run())
        await wait_until(attempted)
        with db.write() as session:
            assert request_cancel(session, plan_id) == "running"
        await wait_until(lambda: _statuses(db)[plan_id] == "cancelled", timeout=5)
        worker.stop()
        await asyncio.wait_for(task, 5)

    asyncio.run(main())
    with db.read() as session:
        plan = session.get(Plan, plan_id)
    assert (plan.reason, plan.claims, plan.outcome["status"]) == ("cancelled by request", 1, "cancelled")


def test_runner_ignoring_a_cancel_is_stopped_after_the_grace_period(db, database_url):
    (plan_id,) = add_plans(db, [_script(attempts=1, hang=True, ignore_cancel=True)])
    with db.write() as session:
        session.execute(update(Plan).where(Plan.id == plan_id).values(cancel_requested=True))
    worker = Worker(db, _settings(database_url, cancel_grace_seconds=0.5), run_scripted)
    run_worker(worker, lambda: _statuses(db)[plan_id] == "cancelled", timeout=10)

    with db.read() as session:
        assert session.get(Plan, plan_id).reason == "cancelled by request (the run was stopped 0.5s after the cancel)"


def test_worker_that_lost_its_lease_stops_the_run_and_writes_nothing_more(db, database_url):
    (plan_id,) = add_plans(db, [_script(attempts=40, sleep=0.1)])

    def attempted() -> bool:
        with db.read() as session:
            return session.get(Plan, plan_id).attempts_count >= 2

    async def main():
        # concurrency 1: this worker cannot claim the plan back itself while its run is going
        worker = Worker(db, _settings(database_url, heartbeat_seconds=0.1), run_scripted, concurrency=1)
        task = asyncio.create_task(worker.run())
        await wait_until(attempted)
        # Another worker takes the plan over, as after a stall longer than the lease.
        with db.write() as session:
            session.execute(update(Plan).where(Plan.id == plan_id).values(lease_expires_at=utcnow() - timedelta(seconds=1)))
        assert reap_expired_leases(db, max_claims=3).requeued == [plan_id]
        thief = claim_next(db, "thief", lease_seconds=60)
        assert thief.lease.token == 2
        await wait_until(lambda: not worker._runs, timeout=5)
        worker.stop()
        await asyncio.wait_for(task, 5)

    asyncio.run(main())
    with db.read() as session:
        plan = session.get(Plan, plan_id)
        written = plan.attempts_count
        runs = session.scalars(select(func.max(PlanAttempt.run)).where(PlanAttempt.plan_id == plan_id)).one()
    assert (plan.status, plan.lease_owner, plan.lease_token) == ("running", "thief", 2)
    assert 2 <= written < 40 and runs == 1


def test_stop_finishes_quick_plans_and_releases_long_ones_within_the_grace_period(db, database_url):
    quick, long = add_plans(db, [_script(attempts=2, sleep=0.3), _script(attempts=1, hang_on_first_claim=True)])

    def both_running() -> bool:
        with db.read() as session:
            return session.get(Plan, long).attempts_count == 1 and session.get(Plan, quick).status == "running"

    worker = Worker(db, _settings(database_url, grace_seconds=2.0), run_scripted, concurrency=2)
    stopping_took = run_worker(worker, both_running)

    assert stopping_took < 2.0
    with db.read() as session:
        quick_plan, long_plan = session.get(Plan, quick), session.get(Plan, long)
        last_event = session.execute(
            select(PlanEvent.kind, PlanEvent.data).where(PlanEvent.plan_id == long).order_by(PlanEvent.id.desc()).limit(1)
        ).one()
    assert quick_plan.status == "succeeded"
    assert (long_plan.status, long_plan.lease_owner, long_plan.attempts_count) == ("queued", None, 1)
    assert tuple(last_event) == ("status", {"status": "queued", "reason": "worker shutting down"})

    second = Worker(db, _settings(database_url), run_scripted)
    run_worker(second, lambda: _statuses(db)[long] == "succeeded")
    with db.read() as session:
        assert (session.get(Plan, long).claims, session.get(Plan, long).attempts_count) == (2, 2)


def test_second_stop_releases_in_flight_plans_without_waiting_for_the_grace_period(db, database_url):
    (plan_id,) = add_plans(db, [_script(attempts=1, hang_on_first_claim=True)])

    async def main() -> float:
        worker = Worker(db, _settings(database_url, grace_seconds=30.0), run_scripted)
        task = asyncio.create_task(worker.run())
        await wait_until(lambda: _plan_attempts(db, plan_id) == 1)
        worker.stop()
        await asyncio.sleep(0.2)
        assert not task.done()  # still inside its 30 s grace period
        started = time.monotonic()
        worker.stop()
        await asyncio.wait_for(task, 5)
        return time.monotonic() - started

    assert asyncio.run(main()) < 2.0
    assert _statuses(db)[plan_id] == "queued"


def _plan_attempts(db, plan_id: str) -> int:
    with db.read() as session:
        return session.get(Plan, plan_id).attempts_count


def test_an_idle_worker_claims_a_new_plan_when_woken_and_not_before_its_idle_wait_ends(db, database_url, monkeypatch):
    monkeypatch.setattr("workers.worker.IDLE_POLL_MIN_SECONDS", 5.0)  # its first idle wait lasts 5 s
    worker = Worker(db, _settings(database_url, idle_poll_max_seconds=10.0), run_scripted, concurrency=1)

    async def main() -> str:
        task = asyncio.create_task(worker.run())
        await asyncio.sleep(0.3)  # the queue was empty: the worker waits
        (unannounced,) = await asyncio.to_thread(add_plans, db, [_script(attempts=1)])
        await asyncio.sleep(1.5)
        before_wake = (await asyncio.to_thread(_statuses, db))[unannounced]
        worker.wake()
        await wait_until(lambda: _statuses(db)[unannounced] == "succeeded", timeout=3.0)  # before the 5 s were up
        worker.stop()
        await asyncio.wait_for(task, 5)
        return before_wake

    assert asyncio.run(main()) == "queued"


def test_on_postgresql_an_idle_worker_claims_a_plan_the_moment_it_is_queued(db, database_url, monkeypatch):
    """NOTIFY in the transaction that queues a plan wakes every listening worker (SQLite has none: `t3 serve`
    tells its own workers on their stdin, tested with `t3 worker`)."""
    if db.is_sqlite:
        pytest.skip("SQLite has no NOTIFY")
    monkeypatch.setattr("workers.worker.IDLE_POLL_MIN_SECONDS", 5.0)  # its first idle wait lasts 5 s
    worker = Worker(db, _settings(database_url, idle_poll_max_seconds=10.0), run_scripted, concurrency=1)

    async def main() -> float:
        task = asyncio.create_task(worker.run())
        await asyncio.sleep(0.5)  # listening, and waiting on an empty queue
        queued = time.monotonic()
        plan_id = await asyncio.to_thread(_queue_as_the_api_does, db, _script(attempts=1))
        await wait_until(lambda: _statuses(db)[plan_id] == "succeeded", timeout=4.0)  # before the 5 s were up
        took = time.monotonic() - queued
        worker.stop()
        await asyncio.wait_for(task, 5)
        return took

    assert asyncio.run(main()) < 4.0


def _queue_as_the_api_does(db, request) -> str:
    with db.write() as session:
        return create_plan(session, request).plan.id
