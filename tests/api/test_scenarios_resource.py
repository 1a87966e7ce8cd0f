"""Scenarios as a resource through the real API: a user's map is created (JSON or YAML), refused with the
field at fault, owned by its key, versioned, archived; a plan keeps the version it was planned on."""

import json

import pytest

from app.storage.plans import create_api_key
from app.storage.scenarios import plan_scenario
from tests.utils.problems import assert_problem
from tests.utils.user_maps import OFFICE, REFUSALS, as_yaml, office

YAML = {"content-type": "application/yaml"}
TO_MEETING_ROOM = "eventually[0,30](in(MeetingRoom))"


def _key(server, name: str) -> dict[str, str]:
    with server.database.write() as session:
        return {"Authorization": f"Bearer {create_api_key(session, name).raw_key}"}


def _moved_meeting_room() -> dict:
    document = office(title="Office floor, meeting room moved")
    document["regions"][1]["polygon"] = [[8, 5], [11, 5], [11, 7], [8, 7]]
    return document


def test_a_polygon_map_is_created_read_versioned_listed_and_archived(server):
    with server.client() as http:
        created = http.post("/scenarios", content=as_yaml(OFFICE), headers=YAML)
        assert created.status_code == 201, created.text
        body = created.json()
        assert created.headers["location"] == "/scenarios/office?version=1"
        assert (body["version"], body["latest_version"], body["builtin"]) == (1, 1, False)
        assert body["regions"][1]["polygon"]["vertices"][0] == [7.0, 5.0] and len(body["content_hash"]) == 64
        assert "MeetingRoom (room, blue): polygon" in body["environment"]

        again = http.post("/scenarios", json=OFFICE)
        assert_problem(again, 409, "scenario-exists")
        assert "PUT /scenarios/office makes a new version" in again.json()["detail"]

        second = http.put("/scenarios/office", json=_moved_meeting_room())
        assert second.status_code == 200, second.text
        assert (second.json()["version"], second.headers["location"]) == (2, "/scenarios/office?version=2")
        assert second.json()["content_hash"] != body["content_hash"]

        first = http.get("/scenarios/office", params={"version": 1}).json()
        assert first["content_hash"] == body["content_hash"] and first["latest_version"] == 2
        assert first["regions"][1]["polygon"]["vertices"][0] == [7.0, 5.0]
        assert http.get("/scenarios/office").json()["regions"][1]["polygon"]["vertices"][0] == [8.0, 5.0]
        assert_problem(http.get("/scenarios/office", params={"version": 3}), 404, "unknown-scenario")

        listed = http.get("/scenarios").json()
        assert [(item["name"], item["version"]) for item in listed["data"]] == [
            ("chip", None), ("household", None), ("navigation", None), ("office", 2)
        ]

        assert http.delete("/scenarios/office").status_code == 204
        assert_problem(http.get("/scenarios/office"), 404, "unknown-scenario")
        assert [item["name"] for item in http.get("/scenarios").json()["data"]] == ["chip", "household", "navigation"]
        kept = http.get("/scenarios/office", params={"version": 1}).json()
        assert kept["archived"] is True and kept["content_hash"] == body["content_hash"]
        assert_problem(http.delete("/scenarios/office"), 404, "unknown-scenario")
        assert_problem(http.delete("/scenarios/household"), 409, "builtin-scenario")

        reborn = http.post("/scenarios", json=OFFICE)
        assert reborn.status_code == 201 and reborn.json()["version"] == 3


def test_each_refusal_names_its_field_path(server):
    failures = []
    with server.client() as http:
        for number, (what, document, kind, path, words, setting) in enumerate(REFUSALS):
            # every other case as JSON: the two media types reach the same checks
            response = (
                http.post("/scenarios", content=as_yaml(document), headers=YAML) if number % 2
                else http.post("/scenarios", json=document)
            )
            body = assert_problem(response, 422, kind)
            shown = (body.get("field"), body.get("setting"))
            if shown != (path, setting) or f"{path}: " not in body["detail"] or words not in body["detail"]:
                failures.append((what, shown, body["detail"]))
        assert http.get("/scenarios").json()["count"] == 3, "nothing refused was stored"
    assert failures == []


def test_a_rule_that_does_not_parse_is_refused_with_its_column(server):
    document = office()
    document["rules"][0]["stl"] = "always (not in(Pillar)"
    with server.client() as http:
        body = assert_problem(http.post("/scenarios", json=document), 422, "rule-syntax-error")
    assert (body["field"], body["column"]) == ("rules[0].stl", 23)


def test_the_document_size_cap_names_its_setting(server):
    document = office(description="a long walk " * 3000)
    with server.client() as http:
        body = assert_problem(http.post("/scenarios", content=as_yaml(document), headers=YAML), 422, "scenario-over-limit")
    assert body["setting"] == "T3_MAX_SCENARIO_BYTES" and "field" not in body  # the whole document
    assert "more than this service accepts (32768, set by the operator as T3_MAX_SCENARIO_BYTES)" in body["detail"]


def test_other_media_types_and_a_renamed_version_are_refused(server):
    with server.client() as http:
        assert_problem(http.post("/scenarios", content=b"name: office", headers={"content-type": "text/plain"}),
                       415, "unsupported-media-type")
        assert_problem(http.post("/scenarios", content=b"regions: [", headers=YAML), 422, "not-a-document")
        assert http.post("/scenarios", json=OFFICE).status_code == 201
        renamed = http.put("/scenarios/office", json=office(name="office2"))
        assert assert_problem(renamed, 422, "scenario-name-mismatch")["field"] == "name"
        assert_problem(http.put("/scenarios/lab", json=office(name="lab")), 404, "unknown-scenario")


def test_a_scenario_belongs_to_the_key_that_made_it(server):
    alice, bob = _key(server, "alice"), _key(server, "bob")
    with server.client(headers=alice) as as_alice, server.client(headers=bob) as as_bob:
        assert as_alice.post("/scenarios", json=OFFICE).status_code == 201
        assert_problem(as_bob.get("/scenarios/office"), 404, "unknown-scenario")
        assert_problem(as_bob.get("/scenarios/office", params={"version": 1}), 404, "unknown-scenario")
        assert_problem(as_bob.put("/scenarios/office", json=OFFICE), 404, "unknown-scenario")
        assert_problem(as_bob.delete("/scenarios/office"), 404, "unknown-scenario")
        refused = as_bob.post("/plans", json={"scenario": "office", "stl": TO_MEETING_ROOM})
        assert assert_problem(refused, 422, "unknown-scenario")["field"] == "scenario"
        assert [item["name"] for item in as_bob.get("/scenarios").json()["data"]] == ["chip", "household", "navigation"]

        theirs = as_bob.post("/scenarios", json=_moved_meeting_room())
        assert theirs.status_code == 201 and theirs.json()["version"] == 1
        mine = as_alice.get("/scenarios/office").json()
        assert mine["title"] == "Office floor" and mine["content_hash"] != theirs.json()["content_hash"]
        assert as_alice.post("/plans", json={"scenario": "office", "stl": TO_MEETING_ROOM}).status_code == 202


def test_a_plan_keeps_the_version_it_was_planned_on_after_an_edit(server):
    with server.client() as http:
        first = http.post("/scenarios", json=OFFICE).json()
        plan = http.post("/plans", json={"scenario": "office", "stl": "eventually[0,30](in(Kitchenette))"})
        assert plan.status_code == 202, plan.text
        plan_id = plan.json()["id"]

        without_kitchenette = office()
        without_kitchenette["regions"] = [r for r in OFFICE["regions"] if r["name"] != "Kitchenette"]
        assert http.put("/scenarios/office", json=without_kitchenette).json()["version"] == 2
        refused = http.post("/plans", json={"scenario": "office", "stl": "eventually[0,30](in(Kitchenette))"})
        assert "unknown region 'Kitchenette'" in assert_problem(refused, 422, "stl-syntax-error")["detail"]

        with server.database.read() as session:  # what the worker and the replay page read for this plan
            planned = plan_scenario(session, plan_id, folder=server.settings.scenarios_dir)
        assert (planned.version, planned.content_hash) == (1, first["content_hash"])
        assert "Kitchenette" in [region.name for region in planned.scenario.regions]

        shown = http.get(f"/plans/{plan_id}").json()
        assert (shown["scenario"], shown["scenario_version"], shown["scenario_hash"]) == ("office", 1, first["content_hash"])
        assert shown["links"]["scenario"] == "/scenarios/office?version=1"
        planned_on = http.get(shown["links"]["scenario"]).json()
        assert "Kitchenette" in [region["name"] for region in planned_on["regions"]]

        newer = http.post("/plans", json={"scenario": "office", "stl": TO_MEETING_ROOM}).json()
        assert (newer["scenario_version"], newer["links"]["scenario"]) == (2, "/scenarios/office?version=2")
        builtin = http.post("/plans", json={"scenario": "household", "stl": "eventually[0,20](in(Kitchen))"}).json()
        assert builtin["scenario_version"] is None and builtin["links"]["scenario"] == "/scenarios/household"
        assert builtin["scenario_hash"] == http.get("/scenarios/household").json()["content_hash"]
