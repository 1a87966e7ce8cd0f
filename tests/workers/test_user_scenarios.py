"""The worker plans on the scenario version a plan was admitted on, read from the database (SQLite and
PostgreSQL), even after its owner made a new version and archived it."""

import os

import pytest

from app.composition import Configuration, cascade_runner
from app.core.config import Settings
from app.domain import PlanRequest
from app.scenarios import ScenarioLimits, validate_document
from app.storage import FINAL_STATUSES
from app.storage import scenarios as store
from app.storage.plans import create_api_key, create_plan
from tests.utils.planning import NO_LLM
from tests.utils.user_maps import office
from tests.utils.workers import FAST, finished_plans, run_worker
from workers import Worker

LIMITS = ScenarioLimits.from_settings(Settings())
# The built-in robot's limits: this test is about which map the worker reads, not about other robots.
ROBOT = {"kind": "unicycle", "dt": 0.1, "v_max": 3.0, "w_max": 5.0, "start": {"x": 1.0, "y": 1.0, "theta": 0.0}}


@pytest.fixture(autouse=True)
def _no_llm_configured(monkeypatch):
    for name in list(os.environ):
        if name.startswith(("T3_LLM_", "T3_SANDBOX_", "T3_SCENARIOS_")):
            monkeypatch.delenv(name)


def test_the_worker_plans_on_the_admitted_version_not_a_later_edit(db, database_url):
    first = office(robot=ROBOT)
    moved = office(robot=ROBOT)
    next(region for region in moved["regions"] if region["name"] == "Badge")["box"] = [9, 10, 6, 7]
    with db.write() as session:
        key_id = create_api_key(session, "alice").record.id
        store.create_scenario(session, validate_document(first, limits=LIMITS), owner_key_id=key_id)
        pinned = store.resolve_scenario(session, "office", owner_key_id=key_id)
        plan = create_plan(
            session, PlanRequest(scenario="office", stl="eventually[0,20](in(Badge))", backend="solver"),
            owner_key_id=key_id, pin=pinned.pin,
        ).plan
        plan_id = plan.id
        store.add_version(session, validate_document(moved, limits=LIMITS), owner_key_id=key_id)
        store.archive_scenario(session, "office", owner_key_id=key_id)

    settings = Settings(database_url=database_url, **{**FAST, "lease_seconds": 30.0, "heartbeat_seconds": 1.0})
    worker = Worker(db, settings, cascade_runner(Configuration.of(settings, NO_LLM), db))
    run_worker(worker, lambda: finished_plans(db)[plan_id].status in FINAL_STATUSES, timeout=60)

    done = finished_plans(db)[plan_id]
    assert done.status == "succeeded", done.reason
    end = done.outcome["trajectory"][-1]
    assert 2.5 < end["x"] < 3.2 and 5 < end["y"] < 5.7, "the trajectory ends in version 1's badge"
