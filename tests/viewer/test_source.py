"""DatabasePlanSource on a real SQLite database filled through the storage queue and sink."""

import asyncio
import math

from app.domain import Attempt
from app.storage import DatabaseSink, claim_next
from app.storage.sink import record_progress
from app.viewer import DatabasePlanSource
from tests.viewer.plans import (
    ACCEPTED_TASK,
    HOUSEHOLD_STL,
    household_attempts,
    older,
    queue_plan,
    store_household_plan,
)
from app.domain import PlanRequest


def test_recent_plans_newest_first_with_status(db, stored):
    plans = DatabasePlanSource(db).recent_plans()
    assert [p.id for p in plans] == [stored["household"], stored["chip"]]
    assert [p.status for p in plans] == ["succeeded", "failed"]
    assert [p.scenario for p in plans] == ["household", "chip"]
    assert DatabasePlanSource(db).recent_plans(limit=1)[0].id == stored["household"]


def test_plan_and_attempts_in_order(db, stored):
    source = DatabasePlanSource(db)
    plan = source.plan(stored["household"])
    assert plan.spec_stl == HOUSEHOLD_STL and plan.status == "succeeded"
    assert plan.attempts_count == 6 and plan.llm_calls == 4 and plan.prompt_tokens == 1600
    attempts = source.attempts(plan.id)
    assert [a.seq for a in attempts] == list(range(6))
    assert [a.stage for a in attempts] == ["task", "task", "time", "time", "controller", "trajectory"]
    assert attempts[1].parsed == ACCEPTED_TASK
    assert attempts[0].explanation.startswith("always not in(LivingRoom)")
    assert source.plan("0" * 32) is None
    assert source.attempts("0" * 32) == []


def test_changes_report_new_attempts_and_new_plans(db):
    source = DatabasePlanSource(db)
    first = source.changes(None)
    assert not first  # a cursor for "now", nothing else
    plan_id = queue_plan(db, PlanRequest(scenario="household", stl=HOUSEHOLD_STL))
    after_queue = source.changes(first.cursor)
    assert after_queue.new_plans and not after_queue.plan_ids
    assert not source.changes(after_queue.cursor)

    claimed = claim_next(db, "w", lease_seconds=60)
    after_claim = source.changes(after_queue.cursor)
    record_progress(db, claimed.lease, ("task", {"phase": "search", "effort_used": 10, "effort_budget": 100}))
    assert not source.changes(after_claim.cursor)  # a progress report changes nothing the page draws
    asyncio.run(DatabaseSink(db, claimed.lease).record(household_attempts()[0]))
    changed = source.changes(after_claim.cursor)
    assert changed.plan_ids == {plan_id} and not changed.new_plans
    assert not source.changes(changed.cursor)


def test_infinite_rho_survives_the_round_trip(db):
    attempt = Attempt(stage="task", index=0, backend="solver", parsed=ACCEPTED_TASK, verdict="pass", rho=math.inf)
    plan_id = store_household_plan(db, older(5), finish=False, attempts=[attempt])
    stored = DatabasePlanSource(db).attempts(plan_id)[0]
    assert stored.rho == math.inf and stored.data["rho"] == "Infinity"
