"""Without an LLM, a refused plan says what is true once: instructions need an LLM (how to set one up),
or send `stl` over the scenario's regions; and the OpenAPI document's first example runs as it is."""

import json
import re

from tests.utils.problems import assert_problem


def test_an_instruction_without_an_llm_says_how_to_configure_one_or_send_stl(server):
    with server.client() as http:
        body = assert_problem(http.post("/plans", json={"scenario": "chip", "instruction": "reach goal1"}), 409,
                              "llm-not-configured")
    detail = body["detail"]
    assert "An instruction needs an LLM" in detail and "T3_LLM_BASE_URL and T3_LLM_MODEL" in detail
    assert "GET /scenarios/chip" in detail and "docs/formulas.md" in detail and "<" not in detail
    assert "choose a backend that needs no LLM" not in detail  # there is none for an instruction
    example = json.loads(re.search(r"for example (\{.*?\})", detail).group(1))  # pasted as it is, it runs
    with server.client() as http:
        created = http.post("/plans", json=example)
    assert created.status_code == 202, created.text
    assert example["scenario"] == "chip" and "in(key1)" in example["stl"]  # the nearest region a robot may enter


def test_the_solver_backend_with_an_instruction_and_no_llm_does_not_send_you_to_another_backend_alone(server):
    payload = {"scenario": "household", "instruction": "go to the kitchen", "backend": "solver"}
    with server.client() as http:
        detail = assert_problem(http.post("/plans", json=payload), 422, "stl-required")["detail"]
    assert "needs an LLM to translate it" in detail and "T3_LLM_BASE_URL" in detail
    assert "GET /scenarios/household" in detail


def test_the_solver_backend_with_an_llm_configured_offers_the_translating_backends(client):
    payload = {"scenario": "household", "instruction": "go to the kitchen", "backend": "solver"}
    detail = assert_problem(client.post("/plans", json=payload), 422, "stl-required")["detail"]
    assert "configured LLM translate" in detail and "T3_LLM_BASE_URL" not in detail


def test_backend_llm_without_an_llm_points_at_the_solver_for_stl(server):
    payload = {"scenario": "household", "stl": "eventually(in(Kitchen))", "backend": "llm"}
    with server.client() as http:
        detail = assert_problem(http.post("/plans", json=payload), 409, "llm-not-configured")["detail"]
    assert "task stage" in detail and "T3_LLM_TASK_BASE_URL" in detail and "leave `backend` out" in detail


def test_the_first_openapi_example_is_accepted_on_a_default_setup(server):
    with server.client() as http:
        schema = http.get("/openapi.json").json()["components"]["schemas"]["PlanCreate"]
        first = schema["examples"][0]
        response = http.post("/plans", json=first)
    assert response.status_code == 202, response.text
    assert response.json()["backend"] == "solver"
