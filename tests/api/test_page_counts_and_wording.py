"""A page's `count` is the query's total (not the page size); a finished plan's cancel says how it ended."""

from tests.api import worker_steps as worker
from tests.utils.problems import assert_problem
from tests.utils.submissions import submit


def test_attempts_count_is_the_total_on_every_page(llm_server):
    with llm_server.client() as http:
        plan_id = submit(http)
        lease = worker.claim(llm_server.database, plan_id)
        worker.record(llm_server.database, lease, *[worker.attempt(s) for s in ["task", "task", "time", "time", "time"]])
        first = http.get(f"/plans/{plan_id}/attempts", params={"limit": 2}).json()
        assert len(first["data"]) == 2 and first["count"] == 5
        last = http.get(f"/plans/{plan_id}/attempts", params={"limit": 4, "cursor": first["next_cursor"]}).json()
        assert len(last["data"]) == 3 and last["count"] == 5
        times = http.get(f"/plans/{plan_id}/attempts", params={"stage": "time", "limit": 1}).json()
        assert len(times["data"]) == 1 and times["count"] == 3


def test_plans_count_is_the_total_of_the_filtered_query(llm_server):
    with llm_server.client() as http:
        for _ in range(3):
            submit(http)
        submit(http, "navigation", "eventually[0,30](in(G1))")
        assert http.get("/plans", params={"limit": 1}).json()["count"] == 4
        navigation = http.get("/plans", params={"scenario": "navigation", "limit": 1}).json()
        assert navigation["count"] == 1 and len(navigation["data"]) == 1


def test_cancelling_a_cancelled_plan_says_it_has_been_cancelled(client):
    plan_id = submit(client)
    assert client.post(f"/plans/{plan_id}/cancel").status_code == 200
    detail = assert_problem(client.post(f"/plans/{plan_id}/cancel"), 409, "plan-finished")["detail"]
    assert f"Plan {plan_id} has already been cancelled;" in detail


def test_cancelling_a_succeeded_plan_says_it_has_succeeded(llm_server):
    with llm_server.client() as http:
        plan_id = submit(http)
        worker.succeed(llm_server.database, worker.claim(llm_server.database, plan_id))
        detail = assert_problem(http.post(f"/plans/{plan_id}/cancel"), 409, "plan-finished")["detail"]
        assert f"Plan {plan_id} has already succeeded;" in detail
