"""`GET /scenarios/{name}` carries example formulas over the scenario's own regions (docs/formulas.md)."""

import json
import re
import shutil
from pathlib import Path

from app.scenarios import example_formulas, load_scenario, load_scenario_file
from tests.utils.api_server import fresh_settings, live_server
from tests.utils.problems import assert_problem


def test_get_scenario_carries_the_examples_and_the_first_one_is_accepted(client):
    household = client.get("/scenarios/household").json()
    assert household["examples"] == [
        {"stl": e.stl, "meaning": e.meaning} for e in example_formulas(load_scenario("household"))
    ]
    created = client.post("/plans", json={"scenario": "household", "stl": household["examples"][0]["stl"]})
    assert created.status_code == 202, created.text


def test_a_users_map_gets_its_own_example_in_the_needs_an_llm_refusal(tmp_path, migrated_sqlite):
    """The refusal reads the service's scenarios folder: a map we do not ship gets a formula over its regions."""
    folder = tmp_path / "scenarios"
    folder.mkdir()
    office = Path(__file__).resolve().parents[1] / "solver" / "maps" / "office.yaml"
    shutil.copyfile(office, folder / "office.yaml")
    expected = example_formulas(load_scenario_file(office))[0].stl
    settings = fresh_settings(tmp_path, migrated_sqlite, scenarios_dir=folder)
    with live_server(settings, migrate=False) as live, live.client() as http:
        refused = http.post("/plans", json={"scenario": "office", "instruction": "go to the server room"})
        detail = assert_problem(refused, 409, "llm-not-configured")["detail"]
        example = json.loads(re.search(r"for example (\{.*?\})", detail).group(1))
        assert example == {"scenario": "office", "stl": expected}
        created = http.post("/plans", json=example)
        assert created.status_code == 202, created.text
