"""Crafted requests get a 4xx problem, never a 500, on SQLite and on PostgreSQL alike (issue 15, items 4-9)."""

import base64
import http.client
import json
from urllib.parse import urlsplit

import pytest

from app.storage import plans as store
from tests.utils.api_server import CONFIGURED_LLM, live_server, make_settings
from tests.utils.problems import assert_problem
from tests.utils.submissions import STL, submit


@pytest.fixture
def any_db_server(tmp_path, database_url):
    """An API on SQLite and (when reachable) on PostgreSQL."""
    with live_server(make_settings(tmp_path, database_url=database_url), llm_settings=CONFIGURED_LLM) as live:
        yield live


def _cursor(position) -> str:
    return base64.urlsafe_b64encode(json.dumps(position).encode()).decode().rstrip("=")


def _post_raw(http, text: str):
    return http.post("/plans", content=text.encode(), headers={"Content-Type": "application/json"})


@pytest.mark.parametrize(
    "body, location",
    [
        ('{"scenario": "household", "stl": "%s", "start": {"x": NaN, "y": 1}}' % STL, "body.start.x"),
        ('{"scenario": "household", "stl": "%s", "start": {"x": 1, "y": Infinity}}' % STL, "body.start.y"),
        ('{"scenario": "household", "stl": "%s", "start": {"x": 1, "y": 1, "theta": -Infinity}}' % STL, "body.start.theta"),
        ('{"scenario": "household", "stl": "%s", "start": {"x": "NaN", "y": 1}}' % STL, "body.start.x"),
        ('{"scenario": "household", "stl": "%s", "budgets": {"deadline_s": "Infinity"}}' % STL, "body.budgets.deadline_s"),
    ],
)
def test_non_finite_numbers_are_refused_anywhere_in_the_request(client, body, location):
    problem = assert_problem(_post_raw(client, body), 422, "validation-error")
    assert [error["loc"] for error in problem["errors"]] == [location]
    assert client.get("/plans").json()["count"] == 0


@pytest.mark.parametrize(
    "path, position",
    [
        ("/plans", ["2020-01-01", None]),  # no plan id
        ("/plans", ["2020-01-01T00:00:00", "f" * 32]),  # naive datetime
        ("/plans", [12, "f" * 32]),
        ("/plans", ["2020-01-01T00:00:00+00:00", "f" * 33]),
        ("/plans", ["9999-12-31T23:59:59-23:59", "f" * 32]),  # beyond year 9999 in UTC
        ("/plans/{id}/attempts", [99999999999999999999999]),  # beyond any row number
        ("/plans/{id}/attempts", [2**31]),
        ("/plans/{id}/attempts", [True]),
        ("/plans/{id}/attempts", [-1]),
        ("/plans", ["2024-01-01T00:00:00+00:00", "\ud800"]),  # a lone surrogate (issue 25 item 14: a 500)
        ("/plans", ["2024-01-01T00:00:00+00:00", "ab\udfff"]),
        ("/plans", ["2024-01-01T00:00:00\ud800+00:00", "f" * 32]),
        ("/plans/{id}/attempts", ["\ud800"]),
    ],
)
def test_crafted_cursor_contents_are_an_invalid_cursor_problem(any_db_server, path, position):
    with any_db_server.client() as http:
        plan_id = submit(http)
        response = http.get(path.format(id=plan_id), params={"cursor": _cursor(position)})
        assert http.get("/plans").status_code == 200  # the service is fine afterwards
    body = assert_problem(response, 422, "invalid-cursor")
    assert body["field"] == "cursor" and "`cursor` query parameter" in body["detail"]


@pytest.mark.parametrize("last_event_id", ["99999999999999999999999", str(2**31), "-1"])
def test_last_event_id_out_of_range_is_refused_before_the_stream_starts(any_db_server, last_event_id):
    with any_db_server.client() as http:
        plan_id = submit(http)
        response = http.get(f"/plans/{plan_id}/events", headers={"Last-Event-ID": last_event_id})
    body = assert_problem(response, 422, "invalid-last-event-id")
    assert "2147483647" in body["detail"]


def test_nul_characters_are_refused_in_the_body_the_path_and_the_query(any_db_server):
    with any_db_server.client() as http:
        plan_id = submit(http)
        body = assert_problem(
            http.post("/plans", json={"scenario": "household", "instruction": "go\x00 home"}), 422, "validation-error"
        )
        assert body["errors"][0]["loc"] == "body.instruction"
        for path in (f"/plans/{plan_id}%00", f"/plans/{plan_id}%00/attempts", f"/plans/{plan_id}%00/events"):
            assert_problem(http.get(path), 422, "nul-character")
        assert_problem(http.post(f"/plans/{plan_id}%00/cancel"), 422, "nul-character")
        assert_problem(http.get("/plans", params={"scenario": "house\x00hold"}), 422, "nul-character")
        assert http.get(f"/plans/{plan_id}").status_code == 200  # the connection and the service are fine


def test_plan_id_longer_than_any_plan_id_is_not_found_without_a_query(any_db_server):
    with any_db_server.client() as http:
        assert_problem(http.get("/plans/" + "f" * 5000), 404, "plan-not-found")


def test_a_handled_500_keeps_the_keep_alive_connection_usable(llm_server, monkeypatch):
    with llm_server.client() as api:
        plan_id = submit(api)

    def broken(*_args, **_kwargs):
        raise RuntimeError("the database driver broke")

    monkeypatch.setattr(store, "get_plan", broken)
    address = urlsplit(llm_server.url)
    connection = http.client.HTTPConnection(address.hostname, address.port, timeout=5)
    try:
        connection.request("GET", f"/plans/{plan_id}")
        failed = connection.getresponse()
        body = json.loads(failed.read())
        assert (failed.status, body["type"]) == (500, "urn:t3:problem:internal-error")
        assert "database driver" not in body["detail"]  # logged, not shown
        if failed.getheader("connection", "").lower() != "close":
            connection.request("GET", "/healthz")  # the same keep-alive connection
            after = connection.getresponse()
            assert (after.status, json.loads(after.read())["status"]) == (200, "ok")
    finally:
        connection.close()


@pytest.mark.parametrize("start", [{"x": 50, "y": 50}, {"x": 1e308, "y": 1}, {"x": 5, "y": -0.5}])
def test_start_outside_the_scenario_bounds_is_refused_naming_them(client, start):
    body = assert_problem(client.post("/plans", json={"scenario": "household", "stl": STL, "start": start}), 422, "start-outside-bounds")
    assert body["bounds"] == {"x_min": 0, "x_max": 10, "y_min": 0, "y_max": 10}
    assert "x in [0, 10], y in [0, 10]" in body["detail"] and "'household'" in body["detail"]
    assert body["field"] == "start"


def test_start_on_the_edge_of_the_map_is_accepted(client):
    response = client.post("/plans", json={"scenario": "household", "stl": STL, "start": {"x": 0, "y": 10}})
    assert response.status_code == 202, response.text


@pytest.mark.parametrize(
    "scenario, start, region, kind",
    [
        ("navigation", {"x": 2.5, "y": 3}, "O1", "obstacle"),
        ("chip", {"x": 2, "y": 2}, "wall6", "wall"),
    ],
)
def test_start_inside_a_wall_or_an_obstacle_is_refused_naming_it(client, scenario, start, region, kind):
    """Issue 25 item 9: such a start used to be queued (202) and fail in the worker."""
    stl = "eventually[0,30](in(G1))" if scenario == "navigation" else "eventually[0,30](in(goal1))"
    body = assert_problem(client.post("/plans", json={"scenario": scenario, "stl": stl, "start": start}), 422, "start-inside-obstacle")
    assert (body["field"], body["region"], body["region_kind"]) == ("start", region, kind)
    assert f"inside the {kind} '{region}'" in body["detail"]
    assert client.get("/plans").json()["count"] == 0


def test_start_beside_an_obstacle_is_accepted(client):
    response = client.post("/plans", json={"scenario": "navigation", "stl": "eventually[0,30](in(G1))", "start": {"x": 1.9, "y": 3}})
    assert response.status_code == 202, response.text


def test_a_flat_conjunction_of_64_parenthesised_regions_is_accepted(client):
    """Issue 25 item 7: refused as "nested more than 64 levels deep" by a depth count that never went down."""
    stl = " and ".join(["(in(Kitchen))", "eventually[0,20](in(Bedroom))"] * 32)
    response = client.post("/plans", json={"scenario": "household", "stl": stl})
    assert response.status_code == 202, response.text


def test_a_formula_nested_65_levels_deep_is_refused_at_the_level_too_many(client):
    stl = "(" * 65 + "in(Kitchen)" + ")" * 65
    body = assert_problem(client.post("/plans", json={"scenario": "household", "stl": stl}), 422, "stl-syntax-error")
    assert "nested more than 64 levels deep" in body["detail"] and body["column"] == 65
