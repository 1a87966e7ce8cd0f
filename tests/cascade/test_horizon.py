"""No vacuous successes (issue 17): a plan is judged on the robot that stays at its final pose, over the
specification's whole horizon, and the stored trajectory is the one that was judged."""

import pytest

from app.contracts import MemorySink
from app.domain import PlanRequest
from app.stl import Signal, robustness
from tests.utils.planning import run_request

pytestmark = pytest.mark.anyio

HOLD_LATE = "always[10,15](in(Kitchen))"
VISIT_THEN_LEAVE = "eventually[0,5](in(Kitchen)) and always[20,25](not in(Kitchen))"


def in_kitchen(household, sample) -> bool:
    return robustness(household.parse("in(Kitchen)"), Signal.from_samples([0.0], [sample.x], [sample.y])) > 0


async def solve(household, controller_stage, stl):
    sink = MemorySink()
    outcome = await run_request(
        PlanRequest(scenario="household", stl=stl, backend="solver"), scenario=household,
        trajectory_stage=controller_stage, sink=sink,
    )
    assert outcome.status == "succeeded", outcome.reason
    return outcome


async def test_a_window_after_the_plan_would_end_is_planned_for_and_held(household, controller_stage):
    outcome = await solve(household, controller_stage, HOLD_LATE)
    trajectory = outcome.trajectory
    assert trajectory[-1].t >= 15
    assert all(in_kitchen(household, s) for s in trajectory if 10 <= s.t <= 15)
    assert outcome.timed_waypoints[-1].t >= 15  # the stored timed waypoints wait to the horizon too


async def test_a_late_avoidance_window_is_checked_on_where_the_robot_stops(household, controller_stage):
    outcome = await solve(household, controller_stage, VISIT_THEN_LEAVE)
    trajectory = outcome.trajectory
    assert trajectory[-1].t >= 25
    assert any(in_kitchen(household, s) for s in trajectory if s.t <= 5)
    assert not any(in_kitchen(household, s) for s in trajectory if 20 <= s.t <= 25)


async def test_a_held_success_never_has_infinite_robustness(household, controller_stage):
    outcome = await solve(household, controller_stage, HOLD_LATE)
    assert outcome.rho is not None and outcome.rho != float("inf")


async def test_each_stage_is_announced_as_it_starts(household, controller_stage):
    sink = MemorySink()
    await run_request(
        PlanRequest(scenario="household", stl=HOLD_LATE, backend="solver"), scenario=household,
        trajectory_stage=controller_stage, sink=sink,
    )
    assert sink.stages == ["task", "time", "controller"]
    assert [a.stage for a in sink.attempts][:2] == ["task", "time"]
