"""The solver on satisfiable specs of all three scenarios: solved, and verified independently."""

import pytest

from app.domain import Pose, Waypoint
from app.solver import solve, solve_times

from tests.utils.solver_checks import independent_check

HOUSEHOLD = [
    "eventually[0, 10] in(LivingRoom)",
    "eventually in(Kitchen) and eventually in(MasterBedroom) and always not in(LivingRoom)",
    "(not in(DiningRoom)) until in(RestRoom) and eventually[0, 40] in(DiningRoom)",
    "eventually (in(Bedroom) and eventually in(RestRoom))",
    "eventually[0, 20] always[0, 4] in(ExerciseRoom)",
    "always[10, 15] in(LivingRoom) and eventually[20, 30] in(Kitchen)",
    "(eventually[0, 5] in(LivingRoom) implies eventually in(ExerciseRoom)) and (always[0, 5] not in(LivingRoom) implies eventually in(RestRoom2))",
    "eventually[8, 12] in(Bedroom) and always (in(Bedroom) implies eventually[0, 10] in(MasterBedroom))",
]


@pytest.mark.parametrize("stl", HOUSEHOLD)
def test_household_specs_are_solved_and_verified(household, stl):
    spec = household.spec(stl)
    result = solve(spec, household, budget_s=10)
    assert result.status == "solved", result.reason
    assert result.rho >= 0
    rho, tracked = independent_check(spec, household, result.timed_waypoints)
    assert rho >= 0 and tracked >= 0


def test_chip_doors_are_crossed_only_after_their_keys(chip):
    spec = chip.spec("eventually in(goal2)")
    result = solve(spec, chip, budget_s=15)
    assert result.status == "solved", result.reason
    rho, tracked = independent_check(spec, chip, result.timed_waypoints)
    assert rho >= 0 and tracked >= 0
    # goal2 lies behind door2: the path must visit key2 (the box around (3, 3)) before it
    key2 = next(i for i, p in enumerate(result.timed_waypoints) if 2.45 < p.x < 3.55 and 2.45 < p.y < 3.55)
    door2 = next(i for i, p in enumerate(result.timed_waypoints) if p.x > 5.9)
    assert key2 < door2


def test_chip_far_goal_needs_every_key(chip):
    spec = chip.spec("eventually in(goal1)")
    result = solve(spec, chip, budget_s=20)
    assert result.status == "solved", result.reason
    assert {"key1", "key2", "key3", "key4", "key5"} <= set(result.stats["visits"])
    rho, tracked = independent_check(spec, chip, result.timed_waypoints)
    assert rho >= 0 and tracked >= 0


@pytest.mark.parametrize("stl", ["eventually in(G2)", "eventually in(G4) and eventually[0, 40] in(G3)"])
def test_navigation_charges_before_the_goals(navigation, stl):
    spec = navigation.spec(stl)
    result = solve(spec, navigation, budget_s=15)
    assert result.status == "solved", result.reason
    assert any(name.startswith("C") for name in result.stats["visits"][:1]), result.stats["visits"]
    rho, tracked = independent_check(spec, navigation, result.timed_waypoints)
    assert rho >= 0 and tracked >= 0


def test_a_request_start_is_used(household):
    start = Pose(x=8.5, y=7.5, theta=0.0)  # inside the MasterBedroom
    spec = household.spec("in(MasterBedroom) and eventually[0, 10] in(Kitchen)")
    result = solve(spec, household, budget_s=10, start=start)
    assert result.status == "solved", result.reason
    rho, tracked = independent_check(spec, household, result.timed_waypoints, start=start)
    assert rho >= 0 and tracked >= 0


def test_times_for_given_waypoints_meet_the_windows(household):
    spec = household.spec("eventually[6, 9] in(LivingRoom) and eventually[12, 20] in(Kitchen)")
    waypoints = [Waypoint(x=3.5, y=4.5), Waypoint(x=0.5, y=1.0)]
    result = solve_times(spec, household, waypoints, budget_s=10)
    assert result.status == "solved", result.reason
    assert [(p.x, p.y) for p in result.timed_waypoints] == [(3.5, 4.5), (0.5, 1.0)]
    # the robot may reach the Kitchen before its window opens at 12 s: it stays there, and is judged so
    rho, tracked = independent_check(spec, household, result.timed_waypoints)
    assert rho >= 0 and tracked >= 0


# Long key chains with tight or nested windows (rows of bench/solver_specs.py's generator, seed 11, with
# witnesses; not the held-out split): goal1 lies behind all five doors. A local search inserting one
# visit at a time gave up on each: visiting goal1 alone scores worse than waiting beside it through a
# wall, and the keys fetched nearest-first took 29.5 s where 27 s is the deadline. key5 within 11.5 s
# of goal2 (which needs key2 only) is only possible with key1, key3 and key4 fetched before goal2.
KEY_CHAINS = [
    "eventually[0, 27] in(goal1)",
    "eventually (always[0, 3] in(goal1) and eventually[0, 12] in(key3))",
    "eventually[84.5, 89.5] (in(goal1) and eventually[0, 9.5] in(key2))",
    "eventually[73.5, 78.5] (in(goal2) and eventually[0, 11.5] in(key5))",
]


@pytest.mark.parametrize("stl", KEY_CHAINS)
def test_chip_key_chains_with_windows_are_solved_with_little_effort(chip, stl):
    spec = chip.spec(stl)
    result = solve(spec, chip, budget_s=60, effort=20_000)
    assert result.status == "solved", result.reason
    rho, tracked = independent_check(spec, chip, result.timed_waypoints)
    assert rho >= 0 and tracked >= 0


def test_a_target_closed_until_another_visit_is_reached_after_it_with_little_effort(chip):
    # goal2 itself is gated by goal1 (behind all five doors). The plan through every door reaches
    # rho 0.22, short of the 0.25 margin: it is tracked after a tenth of the budget brings no progress,
    # not when the whole budget is spent.
    spec = chip.spec("(not in(goal2)) until in(goal1) and eventually in(goal2)")
    result = solve(spec, chip, budget_s=60, effort=40_000)
    assert result.status == "solved", result.reason
    assert result.stats["effort_used"] < 10_000
    assert result.stats["visits"].index("goal1") < result.stats["visits"].index("goal2")
    rho, tracked = independent_check(spec, chip, result.timed_waypoints)
    assert rho >= 0 and tracked >= 0
