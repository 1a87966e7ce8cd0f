"""The database AttemptSink: seq across re-runs, LLM call rows, counters, events, fencing, batching."""

import asyncio
from datetime import timedelta

import pytest
from sqlalchemy import event, select, update

from app.domain import Attempt, LlmCallRecord, PlanOutcome
from app.storage import (
    DatabaseSink,
    LeaseLost,
    LlmCall,
    Plan,
    PlanAttempt,
    PlanEvent,
    claim_next,
    finish_plan,
    reap_expired_leases,
    utcnow,
)
from tests.storage.databases import add_plans, make_request


def _call(tokens: int) -> LlmCallRecord:
    return LlmCallRecord(model="qwen3:8b", latency_s=0.5, prompt_tokens=tokens, completion_tokens=tokens // 2, status_code=200)


def _attempt(index: int, stage: str, verdict: str = "fail", rho: float | None = -1.0, calls: int = 1) -> Attempt:
    records = [_call(100) for _ in range(calls)]
    return Attempt(
        stage=stage, index=index, backend="llm", verdict=verdict, rho=rho, calls=records,
        prompt_tokens=100 * calls, completion_tokens=50 * calls, raw_reply=f"reply {index}",
    )


def _rerun(db, plan_id: str):
    with db.write() as session:
        session.execute(update(Plan).where(Plan.id == plan_id).values(lease_expires_at=utcnow() - timedelta(seconds=1)))
    reap_expired_leases(db, max_claims=5)
    return claim_next(db, "worker-b", lease_seconds=30).lease


def test_sink_numbers_attempts_across_runs_and_keeps_counters(db):
    (plan_id,) = add_plans(db, [make_request()])
    first = claim_next(db, "worker-a", lease_seconds=30).lease

    async def run_one(lease, attempts):
        sink = DatabaseSink(db, lease)
        for attempt in attempts:
            await sink.record(attempt)

    asyncio.run(run_one(first, [_attempt(0, "translation", "pass", 0.0), _attempt(1, "task", calls=2)]))
    second = _rerun(db, plan_id)
    asyncio.run(run_one(second, [_attempt(0, "translation", "pass", 0.0), _attempt(1, "task", "pass", float("inf"))]))

    with db.read() as session:
        rows = session.execute(
            select(PlanAttempt.seq, PlanAttempt.run, PlanAttempt.stage, PlanAttempt.rho, PlanAttempt.data)
            .where(PlanAttempt.plan_id == plan_id).order_by(PlanAttempt.seq)
        ).all()
        plan = session.get(Plan, plan_id)
        calls = session.scalars(select(LlmCall).where(LlmCall.plan_id == plan_id)).all()
        events = session.execute(
            select(PlanEvent.kind, PlanEvent.data).where(PlanEvent.plan_id == plan_id).order_by(PlanEvent.id)
        ).all()

    assert [(r.seq, r.run, r.stage) for r in rows] == [(0, 1, "translation"), (1, 1, "task"), (2, 2, "translation"), (3, 2, "task")]
    assert rows[3].rho == float("inf") and rows[3].data["rho"] == "Infinity"
    assert rows[1].data["raw_reply"] == "reply 1" and rows[1].data["index"] == 1
    assert (plan.attempts_count, plan.llm_calls, plan.prompt_tokens, plan.completion_tokens) == (4, 5, 500, 250)
    assert plan.stage == "task"
    assert len(calls) == 5 and {c.status_code for c in calls} == {200}
    assert [c.model for c in calls] == ["qwen3:8b"] * 5
    kinds = [kind for kind, _ in events]
    # claim, stage, attempt, stage, attempt | re-queue, claim, stage, attempt, stage, attempt
    assert kinds == ["status", "stage", "attempt", "stage", "attempt", "status", "status", "stage", "attempt", "stage", "attempt"]
    assert events[-1][1] == {"seq": 3, "run": 2, "stage": "task", "verdict": "pass", "rho": "Infinity"}


def test_sink_with_lost_lease_raises_and_stores_nothing(db):
    (plan_id,) = add_plans(db, [make_request()])
    stale = claim_next(db, "worker-a", lease_seconds=30).lease
    _rerun(db, plan_id)

    with pytest.raises(LeaseLost, match="record a task attempt"):
        asyncio.run(DatabaseSink(db, stale).record(_attempt(0, "task")))

    with db.read() as session:
        assert session.scalars(select(PlanAttempt).where(PlanAttempt.plan_id == plan_id)).all() == []
        assert session.scalars(select(LlmCall)).all() == []
        assert session.get(Plan, plan_id).attempts_count == 0


def test_nul_characters_from_an_llm_are_stored_on_both_databases(db):
    """PostgreSQL refuses NUL in text columns; a reply or error holding one must not lose the attempt."""
    (plan_id,) = add_plans(db, [make_request()])
    lease = claim_next(db, "worker-a", lease_seconds=30).lease
    attempt = _attempt(0, "task").model_copy(update={
        "raw_reply": "bad\x00reply",
        "calls": [LlmCallRecord(model="m", latency_s=0.1, status_code=500, error="upstream\x00error")],
    })

    asyncio.run(DatabaseSink(db, lease).record(attempt))
    finish_plan(db, lease, PlanOutcome(status="failed", reason="gave up: bad\x00reply"))

    with db.read() as session:
        stored = session.scalars(select(PlanAttempt).where(PlanAttempt.plan_id == plan_id)).one()
        call = session.scalars(select(LlmCall).where(LlmCall.plan_id == plan_id)).one()
        plan = session.get(Plan, plan_id)
    assert stored.data["raw_reply"] == "bad\x00reply"  # JSON escapes it: kept exactly
    assert call.error == "upstream\ufffderror"
    assert plan.reason == "gave up: bad\ufffdreply"


def test_a_started_stage_shows_on_the_plan_and_as_an_event_before_its_first_attempt(db):
    (plan_id,) = add_plans(db, [make_request()])
    lease = claim_next(db, "worker-a", lease_seconds=30).lease

    async def start_then_record():
        sink = DatabaseSink(db, lease)
        await sink.stage_started("task")
        with db.read() as session:
            stage_before_any_attempt = session.get(Plan, plan_id).stage
        await sink.record(_attempt(0, "task"))
        await sink.stage_started("time")
        return stage_before_any_attempt

    assert asyncio.run(start_then_record()) == "task"
    with db.read() as session:
        events = session.scalars(select(PlanEvent).where(PlanEvent.plan_id == plan_id).order_by(PlanEvent.id)).all()
        assert session.get(Plan, plan_id).stage == "time"
    kinds = [(event.kind, event.data.get("stage")) for event in events if event.kind in ("stage", "attempt")]
    assert kinds == [("stage", "task"), ("attempt", "task"), ("stage", "time")]  # no second event for "task"


def test_a_stage_start_under_a_lost_lease_is_refused(db):
    add_plans(db, [make_request()])
    lease = claim_next(db, "worker-a", lease_seconds=30).lease
    with db.write() as session:
        session.execute(update(Plan).values(lease_token=Plan.lease_token + 1))
    with pytest.raises(LeaseLost):
        asyncio.run(DatabaseSink(db, lease).stage_started("task"))


def _progress_events(db, plan_id: str) -> list[tuple[str, dict]]:
    with db.read() as session:
        events = session.scalars(select(PlanEvent).where(PlanEvent.plan_id == plan_id).order_by(PlanEvent.id)).all()
    return [(event.kind, event.data) for event in events if event.kind in ("stage", "attempt", "progress")]


def test_progress_is_stored_at_most_once_an_interval_and_its_last_report_before_the_attempt(db):
    (plan_id,) = add_plans(db, [make_request()])
    lease = claim_next(db, "worker-a", lease_seconds=30).lease

    async def search_for_a_second():
        sink = DatabaseSink(db, lease, progress_interval_s=0.25)
        await sink.stage_started("task")
        for used in range(1, 101):
            await sink.progress("task", {"phase": "search", "effort_used": used, "effort_budget": 100, "best_rho": -1.0})
            await asyncio.sleep(0.01)
        await sink.record(_attempt(0, "task"))

    asyncio.run(search_for_a_second())
    events = _progress_events(db, plan_id)
    progress = [data for kind, data in events if kind == "progress"]
    # 100 reports over about 1.1 s: one an interval (none in the first), and the last one
    assert 2 <= len(progress) <= 1.1 / 0.25 + 1, progress
    assert [data["effort_used"] for data in progress] == sorted({data["effort_used"] for data in progress})
    assert events[-2] == ("progress", {
        "stage": "task", "run": lease.token, "phase": "search", "effort_used": 100, "effort_budget": 100, "best_rho": -1.0,
    })
    assert events[-1][0] == "attempt" and events[0] == ("stage", {"stage": "task", "run": lease.token})


def test_a_try_shorter_than_the_progress_interval_stores_no_progress(db):
    (plan_id,) = add_plans(db, [make_request()])
    lease = claim_next(db, "worker-a", lease_seconds=30).lease

    async def quick_try():
        sink = DatabaseSink(db, lease, progress_interval_s=5.0)
        await sink.stage_started("task")
        for used in range(50):
            await sink.progress("task", {"phase": "search", "effort_used": used, "effort_budget": 50, "best_rho": 0.1})
        await sink.record(_attempt(0, "task", "pass", 0.1))

    asyncio.run(quick_try())
    assert [kind for kind, _ in _progress_events(db, plan_id)] == ["stage", "attempt"]


def test_progress_under_a_lost_lease_is_refused(db):
    add_plans(db, [make_request()])
    lease = claim_next(db, "worker-a", lease_seconds=30).lease
    with db.write() as session:
        session.execute(update(Plan).values(lease_token=Plan.lease_token + 1))
    report = {"phase": "waiting", "try": 1, "waiting_s": 2.0}
    with pytest.raises(LeaseLost, match="report the task stage's progress"):
        asyncio.run(DatabaseSink(db, lease, progress_interval_s=0).progress("task", report))


def _commits(db) -> list[int]:
    """A list that grows by one at every commit of `db`."""
    commits: list[int] = []
    event.listen(db.engine, "commit", lambda connection: commits.append(1))
    return commits


def test_a_batching_sink_stores_a_windows_writes_in_one_transaction_each_at_its_own_time(db):
    (plan_id,) = add_plans(db, [make_request()])
    lease = claim_next(db, "worker-a", lease_seconds=30).lease
    commits = _commits(db)

    async def quick_stages():
        sink = DatabaseSink(db, lease, batch_window_s=0.3)
        await sink.stage_started("task")
        await asyncio.sleep(0.02)
        await sink.record(_attempt(0, "task", "pass", 0.1))
        await sink.stage_started("time")
        held = _progress_events(db, plan_id)
        await asyncio.sleep(0.6)
        return held

    assert asyncio.run(quick_stages()) == []  # nothing stored within the window
    assert len(commits) == 1
    with db.read() as session:
        events = session.scalars(select(PlanEvent).where(PlanEvent.plan_id == plan_id, PlanEvent.kind != "status").order_by(PlanEvent.id)).all()
        plan = session.get(Plan, plan_id)
    assert [(e.kind, e.data.get("stage")) for e in events] == [("stage", "task"), ("attempt", "task"), ("stage", "time")]
    assert events[1].created_at - events[0].created_at >= timedelta(seconds=0.02)  # when each happened, not when stored
    assert (plan.stage, plan.attempts_count) == ("time", 1)


def test_finishing_a_batching_sinks_run_stores_what_it_holds_and_the_outcome_in_one_transaction(db):
    (plan_id,) = add_plans(db, [make_request()])
    lease = claim_next(db, "worker-a", lease_seconds=30).lease
    commits = _commits(db)

    async def run_and_finish():
        sink = DatabaseSink(db, lease, batch_window_s=5.0)
        await sink.stage_started("task")
        await sink.record(_attempt(0, "task", "pass", 0.2))
        return await sink.finish(PlanOutcome(status="succeeded", rho=0.2, attempts=1))

    assert asyncio.run(run_and_finish()) == "succeeded"
    assert len(commits) == 1
    kinds = [kind for kind, _ in _progress_events(db, plan_id)]
    assert kinds == ["stage", "attempt"]
    with db.read() as session:
        plan = session.get(Plan, plan_id)
        last = session.scalars(select(PlanEvent.kind).where(PlanEvent.plan_id == plan_id).order_by(PlanEvent.id.desc())).first()
    assert (plan.status, plan.attempts_count, last) == ("succeeded", 1, "finished")


def test_releasing_a_batching_sinks_run_keeps_its_held_attempts(db):
    (plan_id,) = add_plans(db, [make_request()])
    lease = claim_next(db, "worker-a", lease_seconds=30).lease

    async def run_and_release():
        sink = DatabaseSink(db, lease, batch_window_s=5.0)
        await sink.record(_attempt(0, "task"))
        return await sink.release("worker shutting down")

    assert asyncio.run(run_and_release()) == "queued"
    with db.read() as session:
        assert session.get(Plan, plan_id).status == "queued"
        assert len(session.scalars(select(PlanAttempt).where(PlanAttempt.plan_id == plan_id)).all()) == 1


def test_a_batching_sink_under_a_lost_lease_stores_none_of_its_window_and_raises_at_the_next_call(db):
    (plan_id,) = add_plans(db, [make_request()])
    lease = claim_next(db, "worker-a", lease_seconds=30).lease

    async def lose_the_lease_meanwhile():
        sink = DatabaseSink(db, lease, batch_window_s=0.2)
        await sink.stage_started("task")
        await sink.record(_attempt(0, "task"))
        with db.write() as session:
            session.execute(update(Plan).values(lease_token=Plan.lease_token + 1))
        await asyncio.sleep(0.5)
        with pytest.raises(LeaseLost, match="start the task stage"):
            await sink.record(_attempt(1, "task"))
        with pytest.raises(LeaseLost):  # the finish is refused too: nothing more is written
            await sink.finish(PlanOutcome(status="failed", reason="x"))

    asyncio.run(lose_the_lease_meanwhile())
    assert _progress_events(db, plan_id) == []
    with db.read() as session:
        assert session.get(Plan, plan_id).attempts_count == 0
