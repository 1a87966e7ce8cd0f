"""POST /plans through real HTTP: what is accepted, every refusal (problem+json), idempotency."""

import json

import pytest

from tests.utils.api_server import live_server, make_settings
from tests.utils.problems import assert_problem
from tests.utils.submissions import STL


def test_create_plan_returns_202_location_and_queued_plan(client):
    response = client.post("/plans", json={"scenario": "household", "stl": STL, "instruction": "go to the kitchen"})
    assert response.status_code == 202, response.text
    body = response.json()
    assert response.headers["location"] == f"/plans/{body['id']}"
    assert len(body["id"]) == 32
    assert body["status"] == "queued"
    assert body["backend"] == "llm"  # resolved at submission: an LLM is configured
    assert body["stl"] == STL and body["instruction"] == "go to the kitchen"
    assert body["attempts"] == 0 and body["llm_calls"] == 0
    assert body["budgets"]["task_tries"] == 3
    assert body["links"]["events"] == f"/plans/{body['id']}/events"
    assert body["viewer_url"] == f"http://127.0.0.1:8080/?plan={body['id']}"
    fetched = client.get(response.headers["location"])
    assert fetched.status_code == 200
    assert fetched.json()["id"] == body["id"]


def test_create_plan_instruction_only_is_accepted(client):
    response = client.post("/plans", json={"scenario": "navigation", "instruction": "charge, then visit G1"})
    assert response.status_code == 202, response.text
    assert response.json()["stl"] is None


def test_create_plan_unknown_scenario_suggests_close_name(client):
    body = assert_problem(client.post("/plans", json={"scenario": "housefold", "stl": STL}), 422, "unknown-scenario")
    assert body["detail"] == "unknown scenario 'housefold'. Did you mean 'household'?"
    assert body["field"] == "scenario"
    assert body["instance"] == "/plans"


def test_create_plan_stl_syntax_error_points_at_column(client):
    stl = "eventually[0,20](in(Kitchen)) and always(not in(LivingRom))"
    body = assert_problem(client.post("/plans", json={"scenario": "household", "stl": stl}), 422, "stl-syntax-error")
    column = stl.index("LivingRom") + 1
    assert body["column"] == column
    assert body["field"] == "stl"
    assert body["caret"] == stl + "\n" + " " * (column - 1) + "^"
    assert "Did you mean 'LivingRoom'?" in body["detail"]
    assert f"(column {column})" in body["detail"]


def test_create_plan_unbalanced_parenthesis_is_a_syntax_error(client):
    stl = "always(not in(Kitchen)"
    body = assert_problem(client.post("/plans", json={"scenario": "household", "stl": stl}), 422, "stl-syntax-error")
    assert 1 <= body["column"] <= len(stl) + 1
    assert body["caret"].splitlines()[0] == stl


def test_create_plan_without_instruction_or_stl_is_refused(client):
    assert_problem(client.post("/plans", json={"scenario": "household"}), 422, "nothing-to-plan")
    assert_problem(client.post("/plans", json={"scenario": "household", "instruction": "   "}), 422, "nothing-to-plan")


@pytest.mark.parametrize(
    "payload, location",
    [
        ({"stl": STL}, "body.scenario"),
        ({"scenario": "household", "stl": STL, "budgets": {"task_tries": 0}}, "body.budgets.task_tries"),
        ({"scenario": "household", "stl": STL, "backend": "magic"}, "body.backend"),
        ({"scenario": "household", "stl": STL, "colour": "red"}, "body.colour"),
        ({"scenario": "household", "stl": STL, "start": {"x": "left", "y": 1}}, "body.start.x"),
    ],
)
def test_create_plan_invalid_body_is_a_validation_problem(client, payload, location):
    body = assert_problem(client.post("/plans", json=payload), 422, "validation-error")
    assert [error["loc"] for error in body["errors"]] == [location]
    assert body["detail"].startswith(location + ": ")


def test_create_plan_malformed_json_is_an_invalid_json_problem(client):
    response = client.post("/plans", content=b'{"scenario": ', headers={"content-type": "application/json"})
    assert_problem(response, 422, "invalid-json")


def test_create_plan_oversized_declared_body_is_413(client):
    payload = {"scenario": "household", "instruction": "x" * 70_000}
    body = assert_problem(client.post("/plans", json=payload), 413, "body-too-large")
    assert body["max_body_bytes"] == 65_536
    assert "Content-Length" in body["detail"]
    assert client.get("/plans").json()["count"] == 0


def test_create_plan_oversized_streamed_body_is_413(client):
    def chunks():
        yield b'{"scenario": "household", "instruction": "'
        for _ in range(20):
            yield b"y" * 4096
        yield b'"}'

    response = client.post("/plans", content=chunks(), headers={"content-type": "application/json"})
    assert "content-length" not in response.request.headers
    body = assert_problem(response, 413, "body-too-large")
    assert "more than 65536 bytes" in body["detail"]
    assert client.get("/plans").json()["count"] == 0


def test_create_plan_streamed_body_under_limit_is_accepted(client):
    def chunks():
        yield b'{"scenario": "household", '
        yield b'"stl": "eventually(in(Kitchen))"}'

    response = client.post("/plans", content=chunks(), headers={"content-type": "application/json"})
    assert response.status_code == 202, response.text


def test_create_plan_backend_llm_without_llm_names_the_settings(server):
    with server.client() as http:
        response = http.post("/plans", json={"scenario": "household", "stl": STL, "backend": "llm"})
        body = assert_problem(response, 409, "llm-not-configured")
        assert "T3_LLM_BASE_URL" in body["detail"] and "T3_LLM_MODEL" in body["detail"]
        assert body["stage"] == "task"


def test_create_plan_without_stl_needs_the_translation_stage(server):
    with server.client() as http:
        response = http.post("/plans", json={"scenario": "household", "instruction": "go", "backend": "llm"})
        assert assert_problem(response, 409, "llm-not-configured")["stage"] == "translation"


def test_create_plan_no_llm_defaults_to_the_solver_backend(server):
    with server.client() as http:
        response = http.post("/plans", json={"scenario": "household", "stl": STL})
        assert response.status_code == 202, response.text
        assert response.json()["backend"] == "solver"
        assert http.get(response.headers["location"]).json()["backend"] == "solver"  # stored, not re-resolved


def test_create_plan_no_llm_instruction_only_says_which_llm_settings_translation_needs(server):
    with server.client() as http:
        response = http.post("/plans", json={"scenario": "household", "instruction": "go to the kitchen"})
        body = assert_problem(response, 409, "llm-not-configured")
        assert body["stage"] == "translation"
        assert "T3_LLM_BASE_URL" in body["detail"] and "T3_LLM_MODEL" in body["detail"]
        assert http.get("/plans").json()["count"] == 0


def test_create_plan_solver_backend_without_stl_is_422(client):
    """Even with an LLM configured: the solver backend plans from a formula and translates nothing."""
    response = client.post("/plans", json={"scenario": "household", "instruction": "go", "backend": "solver"})
    assert assert_problem(response, 422, "stl-required")["field"] == "stl"
    assert client.get("/plans").json()["count"] == 0


def test_create_plan_translate_then_solve_needs_only_the_translation_llm(client, server):
    payload = {"scenario": "household", "instruction": "go to the kitchen", "backend": "translate+solver"}
    assert client.post("/plans", json=payload).status_code == 202
    with server.client() as http:
        assert assert_problem(http.post("/plans", json=payload), 409, "llm-not-configured")["stage"] == "translation"
        with_stl = http.post("/plans", json={**payload, "stl": STL})
        assert with_stl.status_code == 202 and with_stl.json()["backend"] == "translate+solver"


# --- Idempotency-Key ----------------------------------------------------------------------------------


def test_idempotent_replay_returns_the_same_plan(client):
    payload = {"scenario": "household", "stl": STL}
    first = client.post("/plans", json=payload, headers={"Idempotency-Key": "order-1"})
    assert first.status_code == 202
    # Same request, keys in another order and defaults spelled out: the canonical form is equal.
    spelled_out = json.dumps({"stl": STL, "budgets": {"task_tries": 3}, "scenario": "household"})
    replay = client.post(
        "/plans", content=spelled_out, headers={"Idempotency-Key": "order-1", "content-type": "application/json"}
    )
    assert replay.status_code == 200, replay.text
    assert replay.headers["idempotent-replayed"] == "true"
    assert replay.json()["id"] == first.json()["id"]
    assert replay.headers["location"] == first.headers["location"]
    assert client.get("/plans").json()["count"] == 1


def test_idempotency_key_with_another_body_is_422(client):
    first = client.post("/plans", json={"scenario": "household", "stl": STL}, headers={"Idempotency-Key": "k"})
    other = client.post(
        "/plans", json={"scenario": "household", "stl": "eventually(in(Bedroom))"}, headers={"Idempotency-Key": "k"}
    )
    body = assert_problem(other, 422, "idempotency-key-reused")
    assert body["plan_id"] == first.json()["id"]
    assert client.get("/plans").json()["count"] == 1


def test_distinct_idempotency_keys_make_distinct_plans(client):
    payload = {"scenario": "household", "stl": STL}
    a = client.post("/plans", json=payload, headers={"Idempotency-Key": "a"}).json()["id"]
    b = client.post("/plans", json=payload, headers={"Idempotency-Key": "b"}).json()["id"]
    c = client.post("/plans", json=payload).json()["id"]
    assert len({a, b, c}) == 3


def test_idempotency_key_too_long_is_refused(client):
    response = client.post("/plans", json={"scenario": "household", "stl": STL}, headers={"Idempotency-Key": "k" * 300})
    assert assert_problem(response, 422, "validation-error")["errors"][0]["loc"] == "header.idempotency-key"


def test_idempotent_replay_survives_an_llm_configuration_change(tmp_path):
    from app.llm import LlmSettings

    settings = make_settings(tmp_path)
    payload = {"scenario": "household", "stl": STL, "backend": "llm"}
    configured = LlmSettings(base_url="http://127.0.0.1:9/v1", model="m")
    with live_server(settings, llm_settings=configured) as live, live.client() as http:
        first = http.post("/plans", json=payload, headers={"Idempotency-Key": "x"}).json()["id"]
    with live_server(settings, migrate=False) as live, live.client() as http:
        replay = http.post("/plans", json=payload, headers={"Idempotency-Key": "x"})
        assert replay.status_code == 200 and replay.json()["id"] == first
        fresh = http.post("/plans", json=payload, headers={"Idempotency-Key": "y"})
        assert_problem(fresh, 409, "llm-not-configured")


def test_a_queued_plan_is_announced_to_the_workers_once_and_a_replay_or_refusal_not_at_all(server):
    """`plan_queued` is how `t3 serve` wakes its idle workers: once per plan queued."""
    queued = []
    server.app.state.plan_queued = lambda: queued.append(1)
    body = {"scenario": "household", "stl": STL}
    with server.client() as http:
        assert http.post("/plans", json=body, headers={"Idempotency-Key": "k1"}).status_code == 202
        assert http.post("/plans", json=body, headers={"Idempotency-Key": "k1"}).status_code == 200  # replayed
        assert http.post("/plans", json={"scenario": "household", "stl": "eventually("}).status_code == 422
    assert queued == [1]
