"""A slice of the T3 authors' household dev rows (read from ../shared, skipped when absent)."""

import pytest

from app.solver import solve, stage_acceptance
from app.stl import StlError

from tests.utils.solver_checks import independent_check

pytestmark = pytest.mark.shared_data

ROWS = 20


def test_the_first_dev_rows_are_solved_and_verified(household_dev_rows, household):
    solved = attempted = 0
    for row in household_dev_rows[:ROWS]:
        try:
            spec = household.spec(row["STL"])
        except StlError:
            continue
        attempted += 1
        start = household.robot.start
        result = solve(spec, household, budget_s=5, accept=stage_acceptance(spec, household, start))
        if result.status != "solved":
            assert result.timed_waypoints == [] and result.reason, row["id"]
            continue
        solved += 1
        rho, tracked = independent_check(spec, household, result.timed_waypoints)
        assert rho >= 0 and tracked >= 0, row["id"]
    assert attempted >= ROWS - 2
    assert solved >= 0.9 * attempted, f"{solved} of {attempted} solved"
