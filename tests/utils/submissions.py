"""Submitting plans over HTTP: a household STL spec and `submit`, which posts one and returns its id."""

STL = "eventually[0,20](in(Kitchen)) and always(not in(LivingRoom))"


def submit(http, scenario: str = "household", stl: str = STL) -> str:
    response = http.post("/plans", json={"scenario": scenario, "stl": stl})
    assert response.status_code == 202, response.text
    return response.json()["id"]
