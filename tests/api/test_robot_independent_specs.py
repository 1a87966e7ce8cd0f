"""A formula whose value cannot depend on the robot (a constant, a window holding no time step of the
scenario) is refused at submission naming the part and its column: judged on an infinite robustness,
such a plan would verify nothing."""

import pytest

from tests.utils.problems import assert_problem


@pytest.mark.parametrize(
    "stl, column, detail",
    [
        ("true", 1, "The formula is constant `true`: it asks nothing of the robot."),
        (
            "always[0.02,0.08](in(Kitchen))", 1,
            "`always[0.02,0.08]` (column 1) contains no time step of the scenario (dt 0.1 s): its value cannot "
            "depend on the robot, so the formula holds whatever the robot does (it asks nothing of the robot).",
        ),
        (
            "eventually[0,5] (in(Bedroom) or always[0.02, 0.08] in(Kitchen))", 33,
            "`always[0.02,0.08]` (column 33) contains no time step of the scenario (dt 0.1 s): its value cannot "
            "depend on the robot, so the formula holds whatever the robot does (it asks nothing of the robot).",
        ),
        (
            "eventually[0,30](in(Kitchen)) and not true", 39,
            "`true` (column 39) fixes the formula's value: the formula fails whatever the robot does (no robot "
            "can satisfy it).",
        ),
    ],
)
def test_a_formula_that_cannot_depend_on_the_robot_is_refused_naming_the_part_and_its_column(client, stl, column, detail):
    body = assert_problem(client.post("/plans", json={"scenario": "household", "stl": stl}), 422, "stl-independent-of-robot")
    assert (body["field"], body["column"], body["detail"]) == ("stl", column, detail)
    assert body["caret"] == f"{stl}\n{' ' * (column - 1)}^"


@pytest.mark.parametrize("stl", [
    "eventually[0,30](in(Kitchen))",
    "always[0.05,0.15](not in(Kitchen))",  # holds the time step 0.1 s
    "eventually[0,30](in(Kitchen)) and true",  # the constant does not decide it
])
def test_a_formula_that_depends_on_the_robot_is_admitted(client, stl):
    response = client.post("/plans", json={"scenario": "household", "stl": stl})
    assert response.status_code == 202, response.text


def test_a_constant_beside_the_scenarios_standing_rules_is_admitted(client):
    # chip's rules keep the robot out of its walls: `true` there asks that much, and is judged on it
    response = client.post("/plans", json={"scenario": "chip", "stl": "true"})
    assert response.status_code == 202, response.text
