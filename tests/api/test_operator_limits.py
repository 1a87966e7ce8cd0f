"""Issue 15, items 11, 12 and 15: operator maxima for budgets, per-key quotas (429 + Retry-After), one
shared poller for event streams with a per-key stream cap, and the sandbox isolation in /readyz."""

import threading
import time

import httpx2
import pytest
from sqlalchemy import event

from app.storage.plans import create_api_key
from tests.utils.api_server import CONFIGURED_LLM, fresh_settings, live_server, make_settings
from tests.utils.problems import assert_problem
from tests.utils.submissions import STL

PLAN = {"scenario": "household", "stl": STL}


def serve(tmp_path, migrated_sqlite, **settings):
    return live_server(fresh_settings(tmp_path, migrated_sqlite, **settings), llm_settings=CONFIGURED_LLM, migrate=False)


@pytest.mark.parametrize(
    "budgets, setting",
    [
        ({"task_tries": 20}, "T3_MAX_STAGE_TRIES"),
        ({"controller_tries": 6}, "T3_MAX_STAGE_TRIES"),
        ({"restarts": 10}, "T3_MAX_RESTARTS"),
        ({"max_llm_calls": 500}, "T3_MAX_LLM_CALLS"),
        ({"deadline_s": 86_400}, "T3_MAX_DEADLINE_S"),
    ],
)
def test_budgets_over_the_operators_maxima_are_refused_naming_the_setting(client, budgets, setting):
    body = assert_problem(client.post("/plans", json={**PLAN, "budgets": budgets}), 422, "budget-over-maximum")
    (name,) = budgets
    assert body["field"] == f"budgets.{name}" and body["setting"] == setting
    assert setting in body["detail"]


def test_operator_maxima_come_from_the_settings(tmp_path, migrated_sqlite):
    with serve(tmp_path, migrated_sqlite, max_stage_tries=20, max_deadline_s=86_400) as live, live.client() as http:
        response = http.post("/plans", json={**PLAN, "budgets": {"task_tries": 20, "deadline_s": 86_400}})
    assert response.status_code == 202, response.text


def test_plans_in_flight_per_key_are_capped_with_retry_after(tmp_path, migrated_sqlite):
    with serve(tmp_path, migrated_sqlite, max_plans_in_flight_per_key=2) as live:
        with live.database.write() as session:
            alice, bob = create_api_key(session, "alice").raw_key, create_api_key(session, "bob").raw_key
        with live.client(headers={"X-API-Key": alice}) as http:
            first = http.post("/plans", json=PLAN).json()["id"]
            assert http.post("/plans", json=PLAN).status_code == 202
            refused = http.post("/plans", json=PLAN)
            body = assert_problem(refused, 429, "too-many-plans-in-flight")
            assert refused.headers["retry-after"] == "5" and body["limit"] == 2
            assert "T3_MAX_PLANS_IN_FLIGHT_PER_KEY" in body["detail"]
            assert http.post(f"/plans/{first}/cancel").status_code == 200  # one leaves the queue ...
            assert http.post("/plans", json=PLAN).status_code == 202  # ... and there is room again
        with live.client(headers={"X-API-Key": bob}) as http:
            assert http.post("/plans", json=PLAN).status_code == 202  # another key has its own quota


def test_plans_per_minute_per_key_are_rate_limited_and_replays_are_free(tmp_path, migrated_sqlite):
    with serve(tmp_path, migrated_sqlite, max_plans_per_minute_per_key=3) as live, live.client() as http:
        statuses = [http.post("/plans", json=PLAN, headers={"Idempotency-Key": f"k{n}"}).status_code for n in range(3)]
        refused = http.post("/plans", json=PLAN)
        replay = http.post("/plans", json=PLAN, headers={"Idempotency-Key": "k0"})
    assert statuses == [202, 202, 202]
    body = assert_problem(refused, 429, "too-many-plans-per-minute")
    assert 1 <= int(refused.headers["retry-after"]) <= 60
    assert body["limit"] == 3 and "T3_MAX_PLANS_PER_MINUTE_PER_KEY" in body["detail"]
    assert replay.status_code == 200  # the same plan again: not a new one


def _open_stream(live, plan_id: str, opened: threading.Event, stop: threading.Event) -> threading.Thread:
    def follow() -> None:
        with live.client() as http, http.stream("GET", f"/plans/{plan_id}/events", timeout=30) as response:
            assert response.status_code == 200
            opened.set()
            try:
                for _ in response.iter_lines():
                    if stop.is_set():
                        return
            except httpx2.TransportError:
                assert stop.is_set()  # the server went away at the end of the test, not before

    thread = threading.Thread(target=follow, daemon=True)
    thread.start()
    return thread


def _open_streams(live, plan_id: str, count: int, stop: threading.Event) -> list[threading.Thread]:
    """`count` event streams of `plan_id`, each open (its 200 received) before the next one starts."""
    threads = []
    for _ in range(count):
        opened = threading.Event()
        threads.append(_open_stream(live, plan_id, opened, stop))
        assert opened.wait(5)
    return threads


def test_event_streams_per_key_are_capped_and_freed_when_closed(tmp_path, migrated_sqlite):
    with serve(tmp_path, migrated_sqlite, max_event_streams_per_key=2, events_heartbeat_seconds=0.1) as live:
        with live.client() as http:
            plan_id = http.post("/plans", json=PLAN).json()["id"]
        stop = threading.Event()
        threads = _open_streams(live, plan_id, 2, stop)
        with live.client() as http:
            refused = http.get(f"/plans/{plan_id}/events")
            body = assert_problem(refused, 429, "too-many-event-streams")
            assert refused.headers["retry-after"] and body["limit"] == 2
            stop.set()
            for thread in threads:
                thread.join(5)
            deadline = time.monotonic() + 5
            while time.monotonic() < deadline:
                with http.stream("GET", f"/plans/{plan_id}/events") as response:
                    if response.status_code == 200:
                        break
                time.sleep(0.1)
            else:
                raise AssertionError("closed streams were never released")


def test_idle_event_streams_share_one_poller(tmp_path, migrated_sqlite):
    with serve(tmp_path, migrated_sqlite, events_poll_seconds=0.05, events_heartbeat_seconds=30) as live:
        with live.client() as http:
            plan_id = http.post("/plans", json=PLAN).json()["id"]
        stop = threading.Event()
        threads = _open_streams(live, plan_id, 20, stop)
        time.sleep(0.3)  # every stream has sent what there is and waits
        queries = []

        def count(_conn, _cursor, statement, *_args) -> None:
            if "plan_events" in statement:
                queries.append(statement)

        event.listen(live.database.engine, "before_cursor_execute", count)
        time.sleep(1.0)
        event.remove(live.database.engine, "before_cursor_execute", count)
        stop.set()
    # 20 streams polling on their own: 20 queries per 0.05 s, about 400 in this second; shared: about 20.
    assert len(queries) <= 40, f"{len(queries)} event queries in one idle second"


def test_an_event_reaches_every_idle_stream_through_the_shared_poller(tmp_path, migrated_sqlite):
    from tests.api import worker_steps as worker
    from tests.utils.events import read_events

    with serve(tmp_path, migrated_sqlite, events_poll_seconds=0.05, events_heartbeat_seconds=30) as live:
        with live.client() as http:
            plan_id = http.post("/plans", json=PLAN).json()["id"]
        results: list[list[str]] = []

        def follow() -> None:
            with live.client() as http, http.stream("GET", f"/plans/{plan_id}/events", timeout=10) as response:
                events, _ = read_events(response)
                results.append([item["event"] for item in events])

        threads = [threading.Thread(target=follow) for _ in range(5)]
        for thread in threads:
            thread.start()
        time.sleep(0.3)
        lease = worker.claim(live.database, plan_id)
        worker.succeed(live.database, lease)
        for thread in threads:
            thread.join(10)
    assert results == [["status", "status", "finished"]] * 5


def test_readyz_shows_how_generated_code_is_isolated(tmp_path, migrated_sqlite):
    with serve(tmp_path, migrated_sqlite, sandbox_bubblewrap="off") as live, live.client() as http:
        sandbox = http.get("/readyz").json()["detail"]["sandbox"]
    assert sandbox["isolation"] == "seccomp+rlimits" and sandbox["bubblewrap"] == "off"
    assert "without bubblewrap" in sandbox["warning"]


@pytest.mark.parametrize("stl", [
    "eventually[99990, 100000](in(Kitchen))",  # windows past the cap: a plan would wait there for hours
    "eventually[1e300, 1e301](in(Kitchen))",
])
def test_a_spec_looking_past_the_horizon_cap_is_refused_naming_it(client, stl):
    body = assert_problem(client.post("/plans", json={"scenario": "household", "stl": stl}), 422, "horizon-too-long")
    assert body["field"] == "stl" and "T3_MAX_HORIZON_S" in body["detail"] and "1000 s" in body["detail"]


def test_the_horizon_cap_comes_from_the_settings(tmp_path, migrated_sqlite):
    late = {"scenario": "household", "stl": "always[100,110](in(Kitchen))"}
    with serve(tmp_path, migrated_sqlite, max_horizon_s=60) as live, live.client() as http:
        assert_problem(http.post("/plans", json=late), 422, "horizon-too-long")
        assert http.post("/plans", json={"scenario": "household", "stl": "always[10,15](in(Kitchen))"}).status_code == 202


def test_budgets_a_request_does_not_name_follow_maxima_below_their_defaults(tmp_path, migrated_sqlite):
    """Issue 25 item 8: T3_MAX_DEADLINE_S=30 used to refuse every request naming no deadline (default 600 s)."""
    lowered = dict(max_deadline_s=30, max_stage_tries=2, max_restarts=0, max_llm_calls=5)
    with serve(tmp_path, migrated_sqlite, **lowered) as live, live.client() as http:
        accepted = http.post("/plans", json=PLAN)
        assert accepted.status_code == 202, accepted.text
        budgets = http.get(f"/plans/{accepted.json()['id']}").json()["budgets"]
        assert (budgets["deadline_s"], budgets["task_tries"], budgets["restarts"], budgets["max_llm_calls"]) == (30, 2, 0, 5)
        named = http.post("/plans", json={**PLAN, "budgets": {"deadline_s": 20}}).json()["id"]
        assert http.get(f"/plans/{named}").json()["budgets"]["deadline_s"] == 20
        body = assert_problem(http.post("/plans", json={**PLAN, "budgets": {"deadline_s": 600}}), 422, "budget-over-maximum")
        assert body["field"] == "budgets.deadline_s"  # a budget the client names is still checked


def test_a_trajectory_the_sample_cap_cannot_hold_is_refused_at_submission(tmp_path, migrated_sqlite):
    """Issue 25 item 9: horizon / dt + 1 samples over T3_MAX_TRAJECTORY_SAMPLES is known before planning."""
    with serve(tmp_path, migrated_sqlite, max_trajectory_samples=200) as live, live.client() as http:
        body = assert_problem(
            http.post("/plans", json={"scenario": "household", "stl": "eventually[0,30](in(Kitchen))"}), 422, "trajectory-too-long"
        )
        assert body["field"] == "stl" and (body["samples"], body["maximum"]) == (301, 200)
        assert "T3_MAX_TRAJECTORY_SAMPLES" in body["detail"] and "0.1 s" in body["detail"]
        fits = http.post("/plans", json={"scenario": "household", "stl": "eventually[0,19.9](in(Kitchen))"})
        assert fits.status_code == 202, fits.text  # 200 samples: exactly the cap
        assert http.get("/plans").json()["count"] == 1


def _simultaneous_posts(http: httpx2.Client, count: int, headers: dict[str, str]) -> list[int]:
    """`count` POST /plans released at once, each on its own connection of `http`'s pool; their status codes."""
    ready = threading.Barrier(count)
    codes: list[int] = []

    def post() -> None:
        ready.wait()
        codes.append(http.post("/plans", json=PLAN, headers=headers).status_code)

    threads = [threading.Thread(target=post) for _ in range(count)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=60)
    return codes


def test_simultaneous_posts_never_exceed_the_in_flight_quota(tmp_path, database_url):
    """Issue 25 item 12: on PostgreSQL 24 simultaneous POSTs against a limit of 5 got 20, 9 and 7 accepted."""
    settings = make_settings(tmp_path, database_url=database_url, max_plans_in_flight_per_key=5)
    with live_server(settings, llm_settings=CONFIGURED_LLM) as live:
        with live.database.write() as session:
            keys = [create_api_key(session, f"key{round}").raw_key for round in range(3)]
        with live.client(limits=httpx2.Limits(max_connections=24)) as http:
            for key in keys:  # three rounds, each on a fresh key's empty quota
                codes = _simultaneous_posts(http, 24, {"X-API-Key": key})
                assert sorted(codes) == [202] * 5 + [429] * 19, codes
        with live.client(headers={"X-API-Key": keys[0]}) as http:
            assert http.get("/plans").json()["count"] == 5


def test_the_per_minute_window_moves_and_a_refused_hit_does_not_count():
    from app.api.quotas import MovingWindow

    window = MovingWindow(2, window_s=0.4)
    assert window.hit("a") is None
    time.sleep(0.2)
    assert window.hit("a") is None
    wait = window.hit("a")
    assert wait is not None and 0.1 < wait <= 0.2  # until the first hit leaves the window
    assert window.hit("b") is None  # each key its own window
    time.sleep(wait + 0.02)
    assert window.hit("a") is None  # the first hit left; the refused one was never counted
    assert window.hit("a") is not None
