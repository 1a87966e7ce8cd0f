"""Progress events of long stages over GET /plans/{id}/events: a real API, a real worker running the real
cascade on SQLite, the scripted LLM server as the only stand-in."""

import threading
from datetime import datetime

import pytest

from app.composition import Configuration, cascade_runner
from app.llm import LlmSettings
from app.llm.testing import ScriptedLlmServer, ScriptedReply
from app.robot import reference_code
from app.storage import FINAL_STATUSES
from tests.utils.api_server import NO_LLM, fresh_settings, live_server
from tests.utils.stage_scripts import StageScript, times_reply, waypoints_reply
from tests.utils.events import read_events
from tests.utils.planning import SEAM
from tests.utils.workers import FAST, finished_plans, run_worker
from workers import Worker

SPEC = "eventually[0,10](in(LivingRoom)) and eventually[0,20](in(Kitchen)) and always(not in(Bedroom))"


def _follow(live, llm_settings, body: dict) -> tuple[str, list[dict]]:
    """Submit `body`, work it with an in-process worker on the real cascade, and read its whole event stream."""
    database = live.database
    with live.client() as http:
        created = http.post("/plans", json=body)
        assert created.status_code == 202, created.text
        plan_id = created.json()["id"]
        worker = Worker(database, live.settings, cascade_runner(Configuration.of(live.settings, llm_settings), database))
        working = threading.Thread(target=run_worker, args=(
            worker, lambda: all(plan.status in FINAL_STATUSES for plan in finished_plans(database).values()),
        ), kwargs={"timeout": 120})
        working.start()
        try:
            with http.stream("GET", f"/plans/{plan_id}/events", timeout=120) as response:
                events, _ = read_events(response)
        finally:
            working.join()
    return plan_id, events


def _at(event: dict) -> datetime:
    return datetime.fromisoformat(event["data"]["at"])


@pytest.mark.timeout(180)
def test_a_long_solver_stage_streams_its_growing_effort_before_the_plan_finishes(tmp_path, migrated_sqlite):
    # a lease long enough that a loaded machine never re-runs the plan: this test counts one run's events
    settings = fresh_settings(tmp_path, migrated_sqlite, **{**FAST, "lease_seconds": 10.0, "heartbeat_seconds": 1.0})
    body = {"scenario": "household", "stl": SEAM, "backend": "solver", "budgets": {"solver_effort": 10_000}}
    with live_server(settings, migrate=False) as live:
        plan_id, events = _follow(live, NO_LLM, body)
        with live.client() as http:
            kinds = [event["event"] for event in events]
            first_progress = kinds.index("progress")
            resumed_from = events[first_progress]["id"]
            with http.stream("GET", f"/plans/{plan_id}/events", headers={"Last-Event-ID": str(resumed_from)}) as response:
                resumed, _ = read_events(response)

    assert kinds[-1] == "finished" and events[-1]["data"]["status"] == "failed"
    progress = [event for event in events if event["event"] == "progress"]
    assert len(progress) >= 2, kinds
    # all of them during the task stage: after its `stage` event, the last one just before its attempt
    assert kinds.index("stage") < first_progress and kinds[kinds.index("attempt") - 1] == "progress"
    assert kinds.index("attempt") > max(i for i, kind in enumerate(kinds) if kind == "progress")
    data = [event["data"] for event in progress]
    assert {(d["stage"], d["effort_budget"], d["run"]) for d in data} == {("task", 10_000, 1)}
    assert data[0]["phase"] == "search" and {d["phase"] for d in data} <= {"search", "tracking"}
    used = [d["effort_used"] for d in data]
    assert used == sorted(used) and len(set(used)) == len(used) and used[-1] <= 10_000
    # the throttle: about a second between progress events (the last one goes with the attempt)
    gaps = [(_at(b) - _at(a)).total_seconds() for a, b in zip(progress, progress[1:-1])]
    assert all(gap >= 0.95 for gap in gaps), gaps
    assert [event["id"] for event in resumed] == [event["id"] for event in events[first_progress + 1:]]


@pytest.mark.timeout(180)
def test_a_slow_model_reply_streams_waiting_progress_while_the_stage_waits(tmp_path, migrated_sqlite):
    script = StageScript(
        task=[ScriptedReply(content=waypoints_reply((3.5, 4.5), (0.5, 1.0)), delay_s=5.0)],
        time=[times_reply(3.0, 7.0)],
        controller=[f"```python\n{reference_code()}\n```"],
    )
    settings = fresh_settings(tmp_path, migrated_sqlite, **FAST)
    with ScriptedLlmServer(responder=script) as llm:
        llm_settings = LlmSettings(base_url=llm.base_url, model="scripted-model", api_key=None, max_retries=1)
        with live_server(settings, llm_settings=llm_settings, migrate=False) as live:
            _, events = _follow(live, llm_settings, {"scenario": "household", "stl": SPEC})

    assert events[-1]["event"] == "finished" and events[-1]["data"]["status"] == "succeeded", events[-1]
    kinds = [(event["event"], event["data"].get("stage")) for event in events]
    task_attempt = kinds.index(("attempt", "task"))
    waiting = [event["data"] for event in events if event["event"] == "progress"]
    assert [(d["stage"], d["phase"], d["try"]) for d in waiting] == [("task", "waiting", 1)] * 2
    assert 2.0 <= waiting[0]["waiting_s"] < waiting[1]["waiting_s"] < 5.0
    assert kinds[task_attempt - 2:task_attempt] == [("progress", "task")] * 2  # while the task stage waited
