"""GET /plans, /plans/{id}, /plans/{id}/attempts and POST /plans/{id}/cancel through real HTTP."""

import math

import pytest

from app.domain import PlanOutcome
from app.storage import finish_plan, release_plan
from tests.api import worker_steps as worker
from tests.utils.problems import assert_problem
from tests.utils.submissions import submit


def test_get_plan_unknown_id_is_404(client):
    body = assert_problem(client.get("/plans/0123456789abcdef0123456789abcdef"), 404, "plan-not-found")
    assert body["instance"] == "/plans/0123456789abcdef0123456789abcdef"


def test_unknown_route_is_problem_json(client):
    assert_problem(client.get("/nowhere"), 404, "not-found")
    assert_problem(client.delete("/plans"), 405, "method-not-allowed")


def test_get_plan_shows_progress_and_the_verified_outcome(llm_server):
    with llm_server.client() as http:
        plan_id = submit(http)
        lease = worker.claim(llm_server.database, plan_id)
        running = http.get(f"/plans/{plan_id}").json()
        assert running["status"] == "running" and running["started_at"] is not None
        worker.record(
            llm_server.database, lease, worker.attempt("task"), worker.attempt("task", "pass", 0.5), worker.attempt("time", "pass", 0.3)
        )
        midway = http.get(f"/plans/{plan_id}").json()
        assert (midway["stage"], midway["attempts"], midway["llm_calls"]) == ("time", 3, 3)
        assert midway["prompt_tokens"] == 300 and midway["completion_tokens"] == 60
        assert midway["trajectory"] is None and midway["rho"] is None
        worker.succeed(llm_server.database, lease)
        done = http.get(f"/plans/{plan_id}").json()
    assert done["status"] == "succeeded" and done["finished_at"] is not None
    assert done["rho"] == 0.25
    assert done["explanation"] == "every clause holds with margin 0.25"
    assert [sample["x"] for sample in done["trajectory"]] == pytest.approx([1.0, 1.1, 1.2, 1.3, 1.4])
    assert done["viewer_url"].endswith(f"?plan={plan_id}")


def test_best_attempt_is_the_seq_of_the_attempt_the_outcome_names_across_runs(llm_server):
    """A worker gave the plan back after two attempts; the next run's outcome counts its own three."""
    with llm_server.client() as http:
        plan_id = submit(http)
        first = worker.claim(llm_server.database, plan_id)
        worker.record(llm_server.database, first, worker.attempt("task"), worker.attempt("task", "pass", 0.5))
        assert http.get(f"/plans/{plan_id}").json()["best_attempt"] is None
        release_plan(llm_server.database, first, "worker stopping")
        second = worker.claim(llm_server.database, plan_id)
        worker.record(
            llm_server.database, second,
            worker.attempt("task", "fail", -0.9), worker.attempt("task", "fail", -0.1), worker.attempt("task", "fail", -0.4),
        )
        finish_plan(llm_server.database, second, PlanOutcome(
            status="failed", reason="task planning failed (best attempt: #1, task, rho -0.1)", rho=-0.1,
            best_attempt=1, attempts=3, llm_calls=3,
        ))
        plan = http.get(f"/plans/{plan_id}").json()
        history = http.get(f"/plans/{plan_id}/attempts").json()["data"]
    assert plan["status"] == "failed" and plan["attempts"] == len(history) == 5
    assert plan["best_attempt"] == 3
    best = history[plan["best_attempt"]]
    assert (best["seq"], best["run"], best["rho"]) == (3, second.token, plan["rho"])


def test_infinite_robustness_is_sent_as_a_json_string(llm_server):
    with llm_server.client() as http:
        plan_id = submit(http)
        lease = worker.claim(llm_server.database, plan_id)
        worker.record(llm_server.database, lease, worker.attempt("task", "pass", math.inf))
        worker.succeed(llm_server.database, lease, rho=math.inf)
        assert '"rho":"Infinity"' in http.get(f"/plans/{plan_id}").text
        assert http.get(f"/plans/{plan_id}/attempts").json()["data"][0]["rho"] == "Infinity"


def test_list_plans_newest_first_with_cursor_pages(client):
    ids = [submit(client) for _ in range(5)]
    seen, cursor = [], None
    for expected_count in (2, 2, 1):
        params = {"limit": 2, **({"cursor": cursor} if cursor else {})}
        page = client.get("/plans", params=params).json()
        assert page["count"] == 5 and len(page["data"]) == expected_count  # count: all pages
        seen += [plan["id"] for plan in page["data"]]
        cursor = page["next_cursor"]
    assert cursor is None
    assert seen == ids[::-1]
    assert all(plan["trajectory"] is None for plan in page["data"])


def test_list_plans_filters_by_status_and_scenario(llm_server):
    with llm_server.client() as http:
        first = submit(http)
        navigation = submit(http, "navigation", "eventually[0,30](in(G1))")
        third = submit(http)
        worker.claim(llm_server.database, first)

        def listed(**params) -> list[str]:
            return [plan["id"] for plan in http.get("/plans", params=params).json()["data"]]

        assert listed(status="running") == [first]
        assert listed(status="queued") == [third, navigation]
        assert listed(scenario="navigation") == [navigation]
        assert listed(scenario="household", status="queued") == [third]
        assert listed(status="succeeded") == []
        assert_problem(http.get("/plans", params={"status": "done"}), 422, "validation-error")


def test_list_plans_bad_cursor_or_limit_is_422(client):
    assert_problem(client.get("/plans", params={"cursor": "not-a-cursor"}), 422, "invalid-cursor")
    assert_problem(client.get("/plans", params={"cursor": "WzEsMiwzXQ"}), 422, "invalid-cursor")  # [1,2,3]
    assert_problem(client.get("/plans", params={"limit": 0}), 422, "validation-error")
    assert_problem(client.get("/plans", params={"limit": 501}), 422, "validation-error")


def test_attempts_in_order_paginated_and_filtered_by_stage(llm_server):
    with llm_server.client() as http:
        plan_id = submit(http)
        lease = worker.claim(llm_server.database, plan_id)
        stages = ["task", "task", "time", "time", "time", "task", "time", "controller"]
        worker.record(llm_server.database, lease, *[worker.attempt(stage) for stage in stages])

        seqs, cursor = [], None
        while True:
            page = http.get(f"/plans/{plan_id}/attempts", params={"limit": 3, **({"cursor": cursor} if cursor else {})})
            body = page.json()
            seqs += [(item["seq"], item["stage"]) for item in body["data"]]
            cursor = body["next_cursor"]
            if cursor is None:
                break
        assert seqs == list(enumerate(stages))

        times = http.get(f"/plans/{plan_id}/attempts", params={"stage": "time", "limit": 2}).json()
        assert [item["seq"] for item in times["data"]] == [2, 3]
        rest = http.get(f"/plans/{plan_id}/attempts", params={"stage": "time", "cursor": times["next_cursor"]}).json()
        assert [item["seq"] for item in rest["data"]] == [4, 6] and rest["next_cursor"] is None

        first = http.get(f"/plans/{plan_id}/attempts", params={"limit": 1}).json()["data"][0]
    assert first["verdict"] == "fail" and first["rho"] == -0.5
    assert first["explanation"] == "task: the kitchen is never reached"
    assert first["messages"] == [{"role": "user", "content": "plan the task"}]
    assert first["raw_reply"] == "[[1, 1], [2, 2]]" and first["parsed"] == [[1, 1], [2, 2]]
    assert first["calls"][0]["model"] == "scripted-model" and first["run"] == 1


def test_attempts_of_unknown_plan_or_bad_stage(client):
    assert_problem(client.get("/plans/ffffffffffffffffffffffffffffffff/attempts"), 404, "plan-not-found")
    plan_id = submit(client)
    assert_problem(client.get(f"/plans/{plan_id}/attempts", params={"stage": "dance"}), 422, "validation-error")
    assert client.get(f"/plans/{plan_id}/attempts").json() == {"data": [], "count": 0, "next_cursor": None}


def test_cancel_queued_plan_is_immediate(client):
    plan_id = submit(client)
    response = client.post(f"/plans/{plan_id}/cancel")
    assert response.status_code == 200, response.text
    assert response.json()["status"] == "cancelled"
    assert client.get(f"/plans/{plan_id}").json()["reason"] == "cancelled by request"
    assert_problem(client.post(f"/plans/{plan_id}/cancel"), 409, "plan-finished")


def test_cancel_running_plan_asks_the_worker(llm_server):
    with llm_server.client() as http:
        plan_id = submit(http)
        lease = worker.claim(llm_server.database, plan_id)
        response = http.post(f"/plans/{plan_id}/cancel")
        assert response.status_code == 202, response.text
        assert response.json()["status"] == "running" and response.json()["cancel_requested"] is True
        assert http.post(f"/plans/{plan_id}/cancel").status_code == 202  # asking twice is harmless
        worker.succeed(llm_server.database, lease)  # the worker finished before it saw the cancel
        body = assert_problem(http.post(f"/plans/{plan_id}/cancel"), 409, "plan-finished")
        assert body["plan_status"] == "cancelled"  # a 202 means the plan ends cancelled
        plan = http.get(f"/plans/{plan_id}").json()
    assert plan["trajectory"] is None and plan["rho"] is None
    assert plan["reason"] == "cancelled by request (the run ended as succeeded after the cancel was requested)"


def test_cancel_unknown_plan_is_404(client):
    assert_problem(client.post("/plans/ffffffffffffffffffffffffffffffff/cancel"), 404, "plan-not-found")
