"""Probes, scenarios and the OpenAPI document."""

from sqlalchemy import text

from tests.utils.api_server import copy_scenario, fresh_settings, live_server, make_settings
from tests.utils.problems import PROBLEM, assert_problem


def test_healthz_and_readyz_on_a_migrated_database(client):
    assert client.get("/healthz").json() == {"status": "ok", "detail": {}}
    ready = client.get("/readyz")
    assert ready.status_code == 200
    assert ready.json()["status"] == "ready" and ready.json()["detail"]["database"] == "sqlite"


def test_readyz_refuses_an_unmigrated_database(tmp_path):
    with live_server(make_settings(tmp_path), migrate=False) as live, live.client() as http:
        assert http.get("/healthz").status_code == 200
        body = assert_problem(http.get("/readyz"), 503, "database-not-migrated")
        assert body["revision"] is None and "t3 migrate" in body["detail"]


def test_readyz_refuses_a_database_behind_head(server):
    with server.database.write() as session:
        session.execute(text("UPDATE alembic_version SET version_num = '0001'"))
    with server.client() as http:
        body = assert_problem(http.get("/readyz"), 503, "database-not-migrated")
        assert body["revision"] == "0001" and body["head"] != "0001"


def test_scenarios_list_and_detail(client):
    listed = client.get("/scenarios").json()
    names = [scenario["name"] for scenario in listed["data"]]
    assert {"household", "chip", "navigation"} <= set(names) and listed["count"] == len(names)
    household = client.get("/scenarios/household").json()
    kitchen = next(region for region in household["regions"] if region["name"] == "Kitchen")
    assert kitchen["box"] == {"x_min": 0.0, "x_max": 1.0, "y_min": 0.0, "y_max": 2.0}
    assert household["robot"]["v_max"] == 3.0 and household["robot"]["start"]["x"] == 1.0
    assert "Kitchen" in household["environment"]
    body = assert_problem(client.get("/scenarios/navigaton"), 404, "unknown-scenario")
    assert "Did you mean 'navigation'?" in body["detail"]


def test_scenarios_and_plans_use_the_configured_scenarios_folder(tmp_path, migrated_sqlite):
    folder = copy_scenario(tmp_path / "scenarios", "household", "lab")
    settings = fresh_settings(tmp_path, migrated_sqlite, scenarios_dir=folder)
    with live_server(settings, migrate=False) as live, live.client() as http:
        assert [scenario["name"] for scenario in http.get("/scenarios").json()["data"]] == ["lab"]
        assert http.get("/scenarios/lab").json()["robot"]["v_max"] == 3.0
        created = http.post("/plans", json={"scenario": "lab", "stl": "eventually(in(Kitchen))"})
        assert created.status_code == 202, created.text
        refused = http.post("/plans", json={"scenario": "household", "stl": "eventually(in(Kitchen))"})
        assert "unknown scenario 'household'" in assert_problem(refused, 422, "unknown-scenario")["detail"]


def test_openapi_documents_every_route_and_problem_bodies(client):
    spec = client.get("/openapi.json").json()
    operations = {
        (method.upper(), path): operation for path, item in spec["paths"].items() for method, operation in item.items()
    }
    assert set(operations) == {
        ("POST", "/plans"),
        ("GET", "/plans"),
        ("GET", "/plans/{plan_id}"),
        ("GET", "/plans/{plan_id}/attempts"),
        ("GET", "/plans/{plan_id}/events"),
        ("POST", "/plans/{plan_id}/cancel"),
        ("GET", "/scenarios"),
        ("GET", "/scenarios/{name}"),
        ("POST", "/scenarios"),
        ("PUT", "/scenarios/{name}"),
        ("DELETE", "/scenarios/{name}"),
        ("GET", "/healthz"),
        ("GET", "/readyz"),
    }
    for key, operation in operations.items():
        assert operation.get("description", operation.get("summary")), key
    create = operations[("POST", "/plans")]
    assert PROBLEM in create["responses"]["422"]["content"]
    assert PROBLEM in create["responses"]["413"]["content"]
    assert "text/event-stream" in operations[("GET", "/plans/{plan_id}/events")]["responses"]["200"]["content"]
    assert {"application/json", "application/yaml"} <= set(operations[("POST", "/scenarios")]["requestBody"]["content"])
    schemes = spec["components"]["securitySchemes"]
    assert {scheme["type"] for scheme in schemes.values()} >= {"http", "apiKey"}
