"""GET /plans/{id}/events: server-sent events over real HTTP, resumable with Last-Event-ID."""

import subprocess
import sys
import textwrap
import threading
import time

from tests.utils.paths import REPO_ROOT
from tests.api import worker_steps as worker
from tests.utils.events import read_events
from tests.utils.problems import assert_problem
from tests.utils.submissions import submit


def run_worker_later(database, plan_id: str, delay: float = 0.2) -> threading.Thread:
    def steps() -> None:
        time.sleep(delay)
        lease = worker.claim(database, plan_id)
        worker.record(database, lease, worker.attempt("task"), worker.attempt("task", "pass", 0.4), worker.attempt("time", "pass", 0.2))
        worker.succeed(database, lease)

    thread = threading.Thread(target=steps)
    thread.start()
    return thread


def test_events_follow_a_plan_to_its_end(llm_server):
    with llm_server.client() as http:
        plan_id = submit(http)
        thread = run_worker_later(llm_server.database, plan_id)
        with http.stream("GET", f"/plans/{plan_id}/events") as response:
            assert response.status_code == 200
            assert response.headers["content-type"].startswith("text/event-stream")
            events, _ = read_events(response)
        thread.join()
    kinds = [(event["event"], event["data"].get("status") or event["data"].get("stage")) for event in events]
    assert kinds == [
        ("status", "queued"),
        ("status", "running"),
        ("stage", "task"),
        ("attempt", "task"),
        ("attempt", "task"),
        ("stage", "time"),
        ("attempt", "time"),
        ("finished", "succeeded"),
    ]
    ids = [event["id"] for event in events]
    assert ids == sorted(ids) and len(set(ids)) == len(ids)
    assert events[-1]["data"]["rho"] == 0.25
    assert [event["data"]["seq"] for event in events if event["event"] == "attempt"] == [0, 1, 2]


def test_events_resume_after_last_event_id_without_repeats(llm_server):
    with llm_server.client() as http:
        plan_id = submit(http)
        lease = worker.claim(llm_server.database, plan_id)
        worker.record(llm_server.database, lease, worker.attempt("task"), worker.attempt("task"))
        with http.stream("GET", f"/plans/{plan_id}/events") as response:
            first, _ = read_events(response, stop_after=3)
        worker.record(llm_server.database, lease, worker.attempt("time", "pass", 0.1))
        worker.succeed(llm_server.database, lease)
        headers = {"Last-Event-ID": str(first[-1]["id"])}
        with http.stream("GET", f"/plans/{plan_id}/events", headers=headers) as response:
            rest, _ = read_events(response)
        with http.stream("GET", f"/plans/{plan_id}/events") as response:
            everything, _ = read_events(response)
    assert [event["id"] for event in first + rest] == [event["id"] for event in everything]
    assert rest[0]["id"] > first[-1]["id"]
    assert rest[-1]["event"] == "finished"


def test_events_after_the_end_close_at_once(llm_server):
    with llm_server.client() as http:
        plan_id = submit(http)
        http.post(f"/plans/{plan_id}/cancel")
        with http.stream("GET", f"/plans/{plan_id}/events") as response:
            events, _ = read_events(response)
        assert [event["event"] for event in events] == ["status", "finished"]
        assert events[-1]["data"]["status"] == "cancelled"
        started = time.monotonic()
        with http.stream("GET", f"/plans/{plan_id}/events", headers={"Last-Event-ID": str(events[-1]["id"])}) as response:
            assert read_events(response) == ([], [])
        assert time.monotonic() - started < 2


def test_events_send_heartbeats_while_idle(llm_server):
    # Heartbeat every 0.3 s in the test settings; cancel the plan after about a second.
    with llm_server.client() as http:
        plan_id = submit(http)

        def cancel() -> None:
            with llm_server.client() as other:
                other.post(f"/plans/{plan_id}/cancel")

        timer = threading.Timer(1.0, cancel)
        timer.start()
        with http.stream("GET", f"/plans/{plan_id}/events") as response:
            events, comments = read_events(response)
        timer.join()
    assert comments.count(": heartbeat") >= 2
    assert [event["event"] for event in events] == ["status", "finished"]


def test_events_written_by_another_process_arrive(llm_server):
    with llm_server.client() as http:
        plan_id = submit(http)
        script = textwrap.dedent(
            f"""
            import time
            from app.core.config import Settings
            from app.storage import Database
            from tests.api import worker_steps as worker
            time.sleep(0.3)
            database = Database.from_settings(Settings(data_dir={str(llm_server.settings.data_dir)!r}))
            lease = worker.claim(database, {plan_id!r})
            worker.record(database, lease, worker.attempt("task", "pass", 0.3))
            worker.succeed(database, lease)
            """
        )
        with http.stream("GET", f"/plans/{plan_id}/events") as response:
            process = subprocess.Popen([sys.executable, "-c", script], cwd=REPO_ROOT)
            # If the writer dies, cancelling ends the stream so the test fails instead of hanging.
            watchdog = threading.Thread(target=lambda: process.wait(60) and http_cancel(llm_server, plan_id))
            watchdog.start()
            events, _ = read_events(response)
        watchdog.join()
        assert process.returncode == 0
    assert [event["event"] for event in events] == ["status", "status", "stage", "attempt", "finished"]


def http_cancel(server, plan_id: str) -> None:
    with server.client() as http:
        http.post(f"/plans/{plan_id}/cancel")


def test_events_of_unknown_plan_or_bad_last_event_id(client):
    assert_problem(client.get("/plans/ffffffffffffffffffffffffffffffff/events"), 404, "plan-not-found")
    plan_id = submit(client)
    response = client.get(f"/plans/{plan_id}/events", headers={"Last-Event-ID": "yesterday"})
    assert_problem(response, 422, "invalid-last-event-id")


def test_a_stream_ends_within_a_poll_once_its_key_is_revoked(llm_server):
    from app.storage.plans import create_api_key, find_api_key, revoke_api_key

    with llm_server.database.write() as session:
        key = create_api_key(session, "alice").raw_key
    with llm_server.client(headers={"X-API-Key": key}) as http:
        plan_id = submit(http)
        lease = worker.claim(llm_server.database, plan_id)
        with http.stream("GET", f"/plans/{plan_id}/events") as response:
            lines = response.iter_lines()
            while next(lines) != "event: status" or "running" not in next(lines):
                pass  # the stream is live: it has sent the claim's `running` event
            with llm_server.database.write() as session:
                assert revoke_api_key(session, find_api_key(session, key).id)
            worker.record(llm_server.database, lease, worker.attempt("task"))  # an event after the revoke
            after_revoke = []
            for line in lines:  # heartbeats every 0.3 s, polls every 0.05 s: 20 lines is many polls late
                after_revoke.append(line)
                assert len(after_revoke) < 20, f"the stream went on after its key was revoked: {after_revoke}"
        assert ": stream ended: the API key is no longer valid" in after_revoke
        assert "event: attempt" not in after_revoke
        assert_problem(http.get(f"/plans/{plan_id}"), 401, "invalid-api-key")
    assert llm_server.app.state.event_hub.streams_held(None) == 0
