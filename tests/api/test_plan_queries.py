"""app.storage.plans on both databases (SQLite file and PostgreSQL), and the API over PostgreSQL."""

import threading
from concurrent.futures import ThreadPoolExecutor

import pytest

from app.core.config import Settings
from app.domain import Backend, PlanRequest
from app.storage import Database
from app.storage import plans as store
from tests.api import worker_steps as worker
from tests.utils.api_server import CONFIGURED_LLM, live_server
from tests.utils.events import read_events
from tests.utils.submissions import STL

REQUEST = PlanRequest(scenario="household", stl=STL)


def test_request_hash_is_canonical():
    spelled_out = PlanRequest.model_validate({"stl": STL, "scenario": "household", "budgets": {"restarts": 2}})
    assert store.request_hash(REQUEST) == store.request_hash(spelled_out)
    assert store.request_hash(REQUEST) != store.request_hash(REQUEST.model_copy(update={"model": "other"}))


def test_create_plan_with_idempotency_key(db: Database):
    with db.write() as session:
        first = store.create_plan(session, REQUEST, idempotency_key="k")
    with db.write() as session:
        again = store.create_plan(session, REQUEST, idempotency_key="k")
        with pytest.raises(store.IdempotencyConflict) as conflict:
            store.create_plan(session, REQUEST.model_copy(update={"stl": "eventually(in(Bedroom))"}), idempotency_key="k")
    assert not first.replayed and again.replayed and again.plan.id == first.plan.id
    assert conflict.value.plan_id == first.plan.id
    with db.read() as session:
        assert [event.kind for event in store.events_after(session, first.plan.id)] == ["status"]


def test_concurrent_requests_with_one_key_make_one_plan(db: Database):
    barrier = threading.Barrier(6)

    def submit(_: int) -> str:
        barrier.wait()
        with db.write() as session:
            return store.create_plan(session, REQUEST, idempotency_key="race").plan.id

    with ThreadPoolExecutor(6) as pool:
        ids = list(pool.map(submit, range(6)))
    assert len(set(ids)) == 1
    with db.read() as session:
        assert len(store.list_plan_versions(session, limit=50)[0]) == 1


def test_stored_request_is_what_the_worker_runs(db: Database):
    with db.write() as session:
        created = store.create_plan(session, REQUEST, stored_request=REQUEST.model_copy(update={"backend": Backend.SOLVER}))
    with db.read() as session:
        plan = store.get_plan(session, created.plan.id)
        assert plan.request["backend"] == "solver"
        assert plan.request_hash == store.request_hash(REQUEST)


def test_list_plan_versions_pages_and_owners(db: Database):
    with db.write() as session:
        key = store.create_api_key(session, "alice").record.id
        mine = [store.create_plan(session, REQUEST, owner_key_id=key).plan.id for _ in range(5)]
        anonymous = store.create_plan(session, REQUEST).plan.id
    seen, after = [], None
    with db.read() as session:
        while True:
            page, after = store.list_plan_versions(session, owner_key_id=key, after=after, limit=2)
            seen += [plan_id for plan_id, _ in page]
            if after is None:
                break
        assert seen == mine[::-1]
        assert [plan_id for plan_id, _ in store.list_plan_versions(session)[0]] == [anonymous]
        assert store.get_plan(session, mine[0]) is None
        assert store.get_plan(session, anonymous, owner_key_id=key) is None


def test_plan_versions_page_like_plans_and_change_with_every_write(db: Database):
    with db.write() as session:
        key = store.create_api_key(session, "alice").record.id
        mine = [store.create_plan(session, REQUEST, owner_key_id=key).plan.id for _ in range(5)]
        store.create_plan(session, REQUEST)
        store.create_plan(session, PlanRequest(scenario="chip", stl=STL), owner_key_id=key)
    seen, after = [], None
    with db.read() as session:
        while True:
            page, after = store.list_plan_versions(session, owner_key_id=key, scenario="household", after=after, limit=2)
            seen += [plan_id for plan_id, _ in page]
            if after is None:
                break
        assert seen == mine[::-1]
        assert store.count_plans(session, owner_key_id=key, scenario="household") == 5
        assert store.count_plans(session, owner_key_id=key, status="queued") == 6
        assert store.count_plans(session) == 1
        before = store.plan_version(session, mine[0], owner_key_id=key)
        assert store.plan_version(session, mine[0]) is None  # another owner's plan: no version
    lease = worker.claim(db, mine[0])
    with db.read() as session:
        claimed = store.plan_version(session, mine[0], owner_key_id=key)
    worker.record(db, lease, worker.attempt("task"))
    with db.read() as session:
        recorded = store.plan_version(session, mine[0], owner_key_id=key)
    assert before.status == "queued" and claimed.status == "running" and recorded.attempts_count == 1
    assert len({before, claimed, recorded}) == 3


def test_attempts_events_and_cancel(db: Database):
    with db.write() as session:
        plan_id = store.create_plan(session, REQUEST).plan.id
    lease = worker.claim(db, plan_id)
    worker.record(db, lease, worker.attempt("task"), worker.attempt("time"), worker.attempt("time"))
    with db.read() as session:
        page, last = store.list_attempts(session, plan_id, stage="time", limit=1)
        assert [row.seq for row in page] == [1] and last == 1
        assert [row.seq for row in store.list_attempts(session, plan_id, after_seq=last)[0]] == [2]
        kinds = [event.kind for event in store.events_after(session, plan_id)]
        assert kinds == ["status", "status", "stage", "attempt", "stage", "attempt", "attempt"]
        third = store.events_after(session, plan_id)[2].id
        assert [event.kind for event in store.events_after(session, plan_id, third)][:2] == ["attempt", "stage"]
    with db.write() as session:
        assert store.cancel_plan(session, plan_id).cancel_requested is True
    with db.write() as session:
        assert store.cancel_plan(session, "0" * 32) is None


def test_api_keys_lookup(db: Database):
    with db.write() as session:
        assert not store.any_active_api_key(session)
        new = store.create_api_key(session, "ops")
    with db.read() as session:
        assert store.any_active_api_key(session)
        assert store.find_api_key(session, new.raw_key).id == new.record.id
        assert store.find_api_key(session, new.raw_key + "x") is None
        assert store.find_api_key(session, "nope") is None
        assert new.record.key_hash == store.hash_api_key(new.raw_key) and new.raw_key not in new.record.key_hash
    with db.write() as session:
        assert store.revoke_api_key(session, new.record.id)
    with db.read() as session:
        assert store.find_api_key(session, new.raw_key) is None
        assert not store.any_active_api_key(session)


@pytest.mark.postgres
@pytest.mark.parametrize("database_url", ["postgresql"], indirect=True)
def test_api_over_postgresql(database_url, tmp_path):
    settings = Settings(data_dir=tmp_path, database_url=database_url, events_poll_seconds=0.05)
    with live_server(settings, llm_settings=CONFIGURED_LLM) as live, live.client() as http:
        assert http.get("/readyz").json()["detail"]["database"] == "postgresql"
        first = http.post("/plans", json={"scenario": "household", "stl": STL}, headers={"Idempotency-Key": "pg"})
        replay = http.post("/plans", json={"scenario": "household", "stl": STL}, headers={"Idempotency-Key": "pg"})
        assert (first.status_code, replay.status_code) == (202, 200)
        plan_id = first.json()["id"]
        assert replay.json()["id"] == plan_id
        lease = worker.claim(live.database, plan_id)
        worker.record(live.database, lease, worker.attempt("task", "pass", 0.2))
        worker.succeed(live.database, lease)
        with http.stream("GET", f"/plans/{plan_id}/events") as response:
            events, _ = read_events(response)
        assert [event["event"] for event in events] == ["status", "status", "stage", "attempt", "finished"]
        assert http.get(f"/plans/{plan_id}").json()["trajectory"][0]["x"] == 1.0
        assert http.post(f"/plans/{plan_id}/cancel").status_code == 409
