"""Cheap following of a plan over real HTTP: ETag and If-None-Match (304) on GET /plans/{id} and its
attempts, and long-polls (`Prefer: wait=N`, `?wait=N`) woken by the event poller, bounded, keyed."""

import threading
import time

import httpx2
import pytest

from app.storage.plans import create_api_key
from tests.api import worker_steps as worker
from tests.utils.api_server import fresh_settings, live_server
from tests.utils.problems import assert_problem
from tests.utils.submissions import submit
from tests.utils.waiting import wait_for


@pytest.fixture
def fast_poller(tmp_path, migrated_sqlite):
    """An API whose event poller runs every 50 ms and whose long-polls wait at most 30 s."""
    with live_server(fresh_settings(tmp_path, migrated_sqlite, max_poll_wait_seconds=30), migrate=False) as live:
        yield live


def test_a_plan_is_304_while_unchanged_and_200_with_a_new_etag_once_it_changes(server):
    with server.client() as http:
        plan_id = submit(http)
        first = http.get(f"/plans/{plan_id}")
        etag = first.headers["etag"]
        assert etag.startswith('"') and first.headers["cache-control"] == "private, no-cache"

        unchanged = http.get(f"/plans/{plan_id}", headers={"If-None-Match": etag})
        assert unchanged.status_code == 304 and unchanged.content == b"" and unchanged.headers["etag"] == etag
        for also_held in (f'"elsewhere", W/{etag}', "*"):  # a list, a weak tag, any version
            assert http.get(f"/plans/{plan_id}", headers={"If-None-Match": also_held}).status_code == 304

        assert http.get("/plans").json()["data"][0]["status"] == "queued"
        worker.claim(server.database, plan_id)
        assert http.get("/plans").json()["data"][0]["status"] == "running"  # list pages follow the change too
        changed = http.get(f"/plans/{plan_id}", headers={"If-None-Match": etag})
        assert changed.status_code == 200 and changed.json()["status"] == "running"
        assert changed.headers["etag"] != etag
        assert changed.json() == http.get(f"/plans/{plan_id}").json()  # the stale tag got the current plan
        assert http.get(f"/plans/{plan_id}", headers={"If-None-Match": changed.headers["etag"]}).status_code == 304


def test_attempts_are_304_until_an_attempt_is_added(server):
    with server.client() as http:
        plan_id = submit(http)
        lease = worker.claim(server.database, plan_id)
        worker.record(server.database, lease, worker.attempt("task"))
        page = http.get(f"/plans/{plan_id}/attempts")
        etag = page.headers["etag"]
        assert page.json()["count"] == 1
        assert http.get(f"/plans/{plan_id}/attempts", headers={"If-None-Match": etag}).status_code == 304
        # Another page of the same plan is another resource: another ETag.
        assert http.get(f"/plans/{plan_id}/attempts", params={"stage": "time"}).headers["etag"] != etag

        worker.record(server.database, lease, worker.attempt("task", "pass", 0.3))
        changed = http.get(f"/plans/{plan_id}/attempts", headers={"If-None-Match": etag})
        assert changed.status_code == 200 and changed.json()["count"] == 2 and changed.headers["etag"] != etag


def test_a_conditional_get_of_another_keys_plan_is_404_not_304(server):
    with server.database.write() as session:
        alice, bob = create_api_key(session, "alice").raw_key, create_api_key(session, "bob").raw_key
    with server.client(headers={"X-API-Key": alice}) as http:
        plan_id = submit(http)
        etag = http.get(f"/plans/{plan_id}").headers["etag"]
    with server.client(headers={"X-API-Key": bob}) as http:
        for path in (f"/plans/{plan_id}", f"/plans/{plan_id}/attempts"):
            assert_problem(http.get(path, headers={"If-None-Match": "*"}), 404, "plan-not-found")
        assert_problem(http.get(f"/plans/{plan_id}", headers={"If-None-Match": etag}), 404, "plan-not-found")


def _long_poll_in_background(live, path: str, headers: dict) -> tuple[threading.Thread, dict]:
    answer: dict = {}

    def poll() -> None:
        with httpx2.Client(base_url=live.url, timeout=60) as http:
            started = time.monotonic()
            answer["response"] = http.get(path, headers=headers)
            answer["waited_s"] = time.monotonic() - started

    thread = threading.Thread(target=poll)
    thread.start()
    return thread, answer


def test_a_change_wakes_a_long_poll_before_its_wait_ends(fast_poller):
    hub = fast_poller.app.state.event_hub
    with fast_poller.client() as http:
        plan_id = submit(http)
        etag = http.get(f"/plans/{plan_id}").headers["etag"]
        thread, answer = _long_poll_in_background(
            fast_poller, f"/plans/{plan_id}", {"If-None-Match": etag, "Prefer": "return=minimal, wait=25"}
        )
        wait_for(lambda: hub.streams_held(None) == 1, what="the long-poll waiting")
        worker.claim(fast_poller.database, plan_id)
        thread.join(30)
    response = answer["response"]
    assert response.status_code == 200 and response.json()["status"] == "running"
    assert response.headers["preference-applied"] == "wait=25"
    assert response.headers["etag"] != etag
    assert answer["waited_s"] < 20  # woken by the change, not by the end of its wait
    assert hub.streams_held(None) == 0  # the wait let go of its slot


def test_a_long_poll_without_a_version_waits_for_the_next_change(fast_poller):
    hub = fast_poller.app.state.event_hub
    with fast_poller.client() as http:
        plan_id = submit(http)
        thread, answer = _long_poll_in_background(fast_poller, f"/plans/{plan_id}?wait=25", {})
        wait_for(lambda: hub.streams_held(None) == 1, what="the long-poll waiting")
        http.post(f"/plans/{plan_id}/cancel")
        thread.join(30)
    assert answer["response"].status_code == 200 and answer["response"].json()["status"] == "cancelled"
    assert answer["waited_s"] < 20


def test_a_long_poll_is_bounded_by_the_operator_maximum(tmp_path, migrated_sqlite):
    with live_server(fresh_settings(tmp_path, migrated_sqlite, max_poll_wait_seconds=0.4), migrate=False) as live:
        with live.client() as http:
            plan_id = submit(http)
            etag = http.get(f"/plans/{plan_id}").headers["etag"]
            started = time.monotonic()
            unchanged = http.get(f"/plans/{plan_id}", headers={"If-None-Match": etag, "Prefer": "wait=600"})
            waited = time.monotonic() - started
            assert unchanged.status_code == 304 and unchanged.headers["preference-applied"] == "wait=0.4"
            assert 0.4 <= waited < 5
            # With no version sent, the end of the wait answers the current state.
            current = http.get(f"/plans/{plan_id}", params={"wait": 100})
            assert current.status_code == 200 and current.json()["status"] == "queued"
            assert current.headers["preference-applied"] == "wait=0.4"
            assert_problem(http.get(f"/plans/{plan_id}", params={"wait": -1}), 422, "validation-error")


def test_a_finished_plan_answers_a_long_poll_at_once(fast_poller):
    with fast_poller.client() as http:
        plan_id = submit(http)
        http.post(f"/plans/{plan_id}/cancel")
        etag = http.get(f"/plans/{plan_id}").headers["etag"]
        started = time.monotonic()
        held = http.get(f"/plans/{plan_id}", headers={"If-None-Match": etag, "Prefer": "wait=25"})
        fresh = http.get(f"/plans/{plan_id}", headers={"Prefer": "wait=25"})
        assert time.monotonic() - started < 5
    assert held.status_code == 304 and fresh.status_code == 200 and fresh.json()["status"] == "cancelled"


def test_a_long_poll_checks_the_key_and_the_owner_before_it_waits(fast_poller):
    with fast_poller.database.write() as session:
        alice, bob = create_api_key(session, "alice").raw_key, create_api_key(session, "bob").raw_key
    with fast_poller.client(headers={"X-API-Key": alice}) as http:
        plan_id = submit(http)
    wait = {"Prefer": "wait=25"}
    with fast_poller.client() as http:
        started = time.monotonic()
        assert_problem(http.get(f"/plans/{plan_id}", headers={**wait, "X-API-Key": alice[:-4] + "AAAA"}), 401, "invalid-api-key")
        assert_problem(http.get(f"/plans/{plan_id}", headers=wait), 401, "api-key-required")
        assert_problem(http.get(f"/plans/{plan_id}", headers={**wait, "X-API-Key": bob}), 404, "plan-not-found")
        assert_problem(http.get("/plans/" + "f" * 32, headers={**wait, "X-API-Key": alice}), 404, "plan-not-found")
        assert time.monotonic() - started < 5


def test_long_polls_count_against_the_keys_stream_limit(tmp_path, migrated_sqlite):
    settings = fresh_settings(tmp_path, migrated_sqlite, max_event_streams_per_key=1, max_poll_wait_seconds=30)
    with live_server(settings, migrate=False) as live:
        hub = live.app.state.event_hub
        with live.client() as http:
            plan_id = submit(http)
            etag = http.get(f"/plans/{plan_id}").headers["etag"]
            thread, answer = _long_poll_in_background(live, f"/plans/{plan_id}", {"If-None-Match": etag, "Prefer": "wait=25"})
            wait_for(lambda: hub.streams_held(None) == 1, what="the first long-poll waiting")
            # The key's one slot is taken: this poll is answered at once, its preference not applied.
            started = time.monotonic()
            unwaited = http.get(f"/plans/{plan_id}", headers={"If-None-Match": etag, "Prefer": "wait=25"})
            assert unwaited.status_code == 304 and "preference-applied" not in unwaited.headers
            assert time.monotonic() - started < 5
            assert_problem(http.get(f"/plans/{plan_id}/events"), 429, "too-many-event-streams")
            http.post(f"/plans/{plan_id}/cancel")
            thread.join(30)
    assert answer["response"].status_code == 200


def test_a_long_poll_whose_key_is_revoked_while_it_waits_gets_401(fast_poller):
    from app.storage.plans import find_api_key, revoke_api_key

    hub = fast_poller.app.state.event_hub
    with fast_poller.database.write() as session:
        key = create_api_key(session, "alice").raw_key
    with fast_poller.client(headers={"X-API-Key": key}) as http:
        plan_id = submit(http)
    thread, answer = _long_poll_in_background(fast_poller, f"/plans/{plan_id}", {"X-API-Key": key, "Prefer": "wait=25"})
    wait_for(lambda: hub.streams_held(find_api_key_id(fast_poller, key)) == 1, what="the long-poll waiting")
    with fast_poller.database.write() as session:
        assert revoke_api_key(session, find_api_key(session, key).id)
    thread.join(30)
    assert_problem(answer["response"], 401, "invalid-api-key")
    assert answer["waited_s"] < 20


def find_api_key_id(live, raw_key: str) -> str:
    from app.storage.plans import find_api_key

    with live.database.read() as session:
        return find_api_key(session, raw_key).id
