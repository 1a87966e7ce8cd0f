"""Honest outcomes: proofs of unsatisfiability with a reason, budgets respected, no success below rho 0."""

import time

import pytest

from app.solver import solve
from tests.utils.planning import SEAM

from tests.utils.solver_checks import independent_check


@pytest.mark.parametrize(
    ("stl", "words"),
    [
        ("eventually (in(LivingRoom) and in(Kitchen))", ["LivingRoom", "Kitchen", "no point"]),
        ("always in(Bedroom)", ["t = 0", "Bedroom", "starts at (1, 3)"]),
        ("always (not (x > 4 and x < 6)) and eventually in(MasterBedroom)", ["MasterBedroom", "cut off"]),
    ],
)
def test_unsatisfiable_specs_fail_fast_with_the_reason(household, stl, words):
    started = time.monotonic()
    result = solve(household.spec(stl), household, budget_s=10)
    assert result.status == "unsatisfiable"
    assert time.monotonic() - started < 2.0
    for word in words:
        assert word in result.reason
    assert result.timed_waypoints == []


def test_walls_that_enclose_a_goal_prove_it_unreachable(chip):
    # a key never visited keeps its door shut: with door2 forbidden outright goal2 is sealed off
    result = solve(chip.spec("always not in(door2) and eventually in(goal2)"), chip, budget_s=10)
    assert result.status == "unsatisfiable", result.reason
    assert "goal2" in result.reason


# Ping-pong between two rooms: every visit to one demands a later visit to the other, so the finite
# plan can never end.
PING_PONG = (
    "eventually in(Kitchen) and always (in(Kitchen) implies eventually in(MasterBedroom)) "
    "and always (in(MasterBedroom) implies eventually in(Kitchen))"
)
# Once in the LivingRoom the robot may never leave it (each moment inside needs 2 s more inside), yet
# it must reach the ExerciseRoom 2-7 s later.
TRAPPED = (
    "eventually in(LivingRoom) and always (in(LivingRoom) implies (always[0, 2] in(LivingRoom) "
    "and eventually[2, 7] in(ExerciseRoom)))"
)


def test_endless_responses_are_proved_unsatisfiable(household):
    result = solve(household.spec(PING_PONG), household, budget_s=10)
    assert result.status == "unsatisfiable"
    assert "never end" in result.reason and "Kitchen" in result.reason and "MasterBedroom" in result.reason


def test_a_region_that_keeps_the_robot_is_proved_a_trap(household):
    result = solve(household.spec(TRAPPED), household, budget_s=10)
    assert result.status == "unsatisfiable"
    assert "never leave" in result.reason and "LivingRoom" in result.reason


def test_a_response_that_can_end_is_not_claimed_impossible(household):
    # the MasterBedroom owes nothing back: visit the Kitchen, then end in the MasterBedroom
    spec = household.spec(
        "eventually in(Kitchen) and always (in(Kitchen) implies eventually in(MasterBedroom))"
    )
    assert solve(spec, household, budget_s=10).status == "solved"


def test_a_callers_deadline_is_respected_and_named_as_such(household):
    started = time.monotonic()
    result = solve(household.spec(SEAM), household, budget_s=0.3, effort=10**6)
    elapsed = time.monotonic() - started
    assert result.status == "gave_up"
    assert elapsed < 0.3 + 1.0
    assert result.stats["stopped_by"] == "deadline" and "stopped at the caller's deadline of 0.3 s" in result.reason
    assert result.timed_waypoints == [] and result.stats["evaluations"] > 0


def test_an_effort_budget_gives_the_same_answer_every_time(household):
    """No deadline: nothing but the effort stops the search, so two runs agree on everything."""
    first, second = (solve(household.spec(SEAM), household, effort=1500) for _ in range(2))
    for result in (first, second):
        assert result.status == "gave_up" and result.stats["stopped_by"] == "effort"
        assert "gave up at the effort budget of 1500 units" in result.reason
        assert f"after {result.stats['evaluations']} plans evaluated" in result.reason
    assert first.reason == second.reason and first.stats["steps"] == second.stats["steps"]
    assert first.stats["effort_used"] == second.stats["effort_used"] >= 1500
    assert first.stats["evaluations"] == second.stats["evaluations"] and first.rho == second.rho


def test_progress_reports_effort_and_the_best_robustness(household):
    reports = []
    solve(household.spec(SEAM), household, effort=800, progress=reports.append)
    assert reports
    assert all(set(r) == {"effort_used", "effort_budget", "best_rho"} for r in reports)
    rhos = [r["best_rho"] for r in reports]
    assert rhos == sorted(rhos) and reports[-1]["effort_used"] <= 800 + 100


def test_a_stop_request_ends_the_search_at_once(household):
    calls = []

    def stop() -> bool:
        calls.append(1)
        return len(calls) > 50

    result = solve(household.spec(SEAM), household, effort=10**6, should_stop=stop)
    assert result.status == "gave_up" and result.stats["stopped_by"] == "cancelled"
    assert "cancelled" in result.reason


@pytest.mark.parametrize(
    "stl",
    [
        SEAM,
        "eventually[0, 3] in(MasterBedroom)",  # 8.5 m away: too far for 3 s at 3 m/s
        "eventually[0, 30] in(ExerciseRoom) and always[0, 5] not in(ExerciseRoom)",
        "always (in(DiningRoom) implies always[0, 5] in(DiningRoom)) and eventually[0, 25] in(Kitchen) and eventually[0, 25] in(DiningRoom)",
    ],
)
def test_success_only_with_a_verified_nonnegative_rho(household, stl):
    spec = household.spec(stl)
    result = solve(spec, household, budget_s=3)
    if result.status == "solved":
        rho, tracked = independent_check(spec, household, result.timed_waypoints)
        assert rho >= 0 and tracked >= 0
    else:
        assert result.timed_waypoints == [] and result.reason


def test_an_impossible_deadline_is_proved_from_the_distance(household):
    result = solve(household.spec("eventually[0, 2] in(MasterBedroom)"), household, budget_s=1.0)
    assert result.status == "unsatisfiable"
    assert "MasterBedroom by t = 2 s" in result.reason and "3 m/s" in result.reason


def test_a_spec_over_a_signal_paths_lack_is_refused_clearly(household):
    result = solve(household.parse("eventually (v > 1)"), household, budget_s=5)
    assert result.status == "gave_up"
    assert "'v'" in result.reason and result.timed_waypoints == []
