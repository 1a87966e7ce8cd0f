"""`GET /scenarios/{name}` carries example formulas over the scenario's own regions (docs/formulas.md)."""

from app.scenarios import example_formulas, load_scenario


def test_get_scenario_carries_the_examples_and_the_first_one_is_accepted(client):
    household = client.get("/scenarios/household").json()
    assert household["examples"] == [
        {"stl": e.stl, "meaning": e.meaning} for e in example_formulas(load_scenario("household"))
    ]
    created = client.post("/plans", json={"scenario": "household", "stl": household["examples"][0]["stl"]})
    assert created.status_code == 202, created.text
