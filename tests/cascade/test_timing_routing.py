"""Time-stage feedback routed to the stage that can fix it (issue 13): waypoints that can be timed only
with a wait are never blamed on the path, and a followable timing that the controller failed to track
may come back, end to end against the scripted server."""

from __future__ import annotations

import re

import pytest

from app.cascade._timing import search_schedules, timing_key
from app.contracts import MemorySink
from app.domain import Budgets, PlanRequest, TimedWaypoint, Waypoint
from app.llm.testing import ScriptedLlmServer
from app.verification import temporal_verification
from tests.utils.stage_scripts import (
    FastStageSettings,
    LinearTrajectoryStage,
    StageScript,
    times_reply,
    user_text,
    waypoints_reply,
)
from tests.utils.planning import run_request

pytestmark = pytest.mark.anyio

# From the start (1, 3) the Kitchen (0-1, 0-2) is a 2 m drive away; it must not be entered before
# t = 12 but must be by t = 20: the fastest arrival (1.38 s) is too early.
WAIT_SPEC = "always[0,12](not in(Kitchen)) and eventually[0,20](in(Kitchen))"
KITCHEN = [Waypoint(x=0.5, y=1.0)]
TWO_ROOMS = "eventually[0,10](in(LivingRoom)) and eventually[0,20](in(Kitchen)) and always(not in(Bedroom))"
RIGHT_WAYPOINTS = waypoints_reply((3.5, 4.5), (0.5, 1.0))
RIGHT_TIMES = times_reply(3.0, 7.0)


async def plan(server, household, llm_client, *, stage=None, **request):
    sink = MemorySink()
    outcome = await run_request(
        PlanRequest(scenario="household", backend="llm", **request), scenario=household, llm_client=llm_client,
        llm_settings=FastStageSettings(server), trajectory_stage=stage or LinearTrajectoryStage(), sink=sink,
    )
    return outcome, sink.attempts


def named_times(text: str, lead: str) -> list[float]:
    found = re.search(re.escape(lead) + r" \[([0-9., ]+)\]", text)
    assert found, (lead, text)
    return [float(t) for t in found.group(1).split(",")]


def test_a_spec_that_makes_the_robot_wait_is_timed_by_a_later_arrival(household):
    spec = household.spec(WAIT_SPEC)
    search = search_schedules(spec, household, household.robot.start, KITCHEN)
    assert not search.fastest_verdict.passed and search.fastest[0].t < 12
    assert search.passing is not None and search.passing[0].t > 12
    assert temporal_verification(spec, household, household.robot.start, search.passing).passed
    assert search_schedules(spec, household, household.robot.start, KITCHEN) == search  # deterministic
    # A refused timing (one whose trajectory failed) never counts: the search goes on to another.
    other = search_schedules(spec, household, household.robot.start, KITCHEN, refused={timing_key(search.passing)})
    assert other.passing is not None and other.passing != search.passing
    assert temporal_verification(spec, household, household.robot.start, other.passing).passed


def test_the_search_is_bounded_and_finds_nothing_for_a_deadline_no_speed_meets(household):
    spec = household.spec("eventually[0,1](in(Bedroom))")
    search = search_schedules(spec, household, household.robot.start, [Waypoint(x=7.5, y=1.0)])
    assert search.passing is None and 1 < search.tried <= 1 + 2 * 16 + 8


async def test_waypoints_that_need_a_wait_are_never_called_untimeable(household, llm_client):
    """The time planner arrives too early twice; a wait passes: the task planner is told its waypoints are
    fine (no path advice) and the time planner reads passing times, and uses them."""
    early, waited = times_reply(1.5), times_reply(30.0)
    script = StageScript(task=[waypoints_reply((0.5, 1.0))], time=[early, early, waited])
    with ScriptedLlmServer(responder=script) as server:
        outcome, attempts = await plan(
            server, household, llm_client, stl=WAIT_SPEC, budgets=Budgets(task_tries=2, time_tries=2)
        )
    assert outcome.status == "succeeded", outcome.reason
    assert [(a.stage, a.verdict) for a in attempts] == [
        ("task", "pass"), ("time", "fail"), ("time", "fail"),
        ("task", "pass"), ("time", "pass"), ("trajectory", "pass"),
    ]
    replan = user_text(script.bodies["task"][1])
    assert "These waypoints can be timed" in replan and "The waypoints are not at fault" in replan
    passing = named_times(replan, "These waypoints can be timed: the times")
    spec = household.spec(WAIT_SPEC)
    hinted = [TimedWaypoint(x=0.5, y=1.0, t=passing[0])]
    assert temporal_verification(spec, household, household.robot.start, hinted).passed
    assert named_times(replan, "The fastest schedule") == [1.38] and "arrives too early" in replan
    assert "The time planner did not find such times; its last refusal" in replan
    assert "always[0, 12] (not in(Kitchen)) fails at waypoint 1 (t = 1.5 s)" in replan  # its own error
    for advice in ("Even the fastest", "choose shorter legs", "path is too long", "No schedule along"):
        assert advice not in replan
    # The time planner's conversation went on with its two replies, the last refusal naming passing times.
    retime = script.bodies["time"][2]["messages"]
    assert [m["role"] for m in retime].count("assistant") == 2
    assert named_times(retime[-1]["content"], "These waypoints can be timed: the times") == passing
    assert "choose shorter legs" not in retime[-1]["content"]


async def test_untimeable_waypoints_get_path_advice_only_after_every_schedule_fails(household, llm_client):
    script = StageScript(task=[waypoints_reply((7.5, 1.0))], time=[times_reply(3.0)])
    with ScriptedLlmServer(responder=script) as server:
        outcome, _ = await plan(
            server, household, llm_client, stl="eventually[0,1](in(Bedroom))",
            budgets=Budgets(task_tries=2, time_tries=1),
        )
    assert outcome.status == "failed"
    replan = user_text(script.bodies["task"][1])
    assert "No schedule along these waypoints passes temporal verification: neither the fastest" in replan
    assert "with later arrivals (up to t = " in replan and "choose shorter legs" in replan
    assert "These waypoints can be timed" not in replan
    assert "These waypoints can be timed" not in user_text(script.bodies["time"][1])


async def test_a_followable_timing_the_controller_failed_may_be_answered_again(household, llm_client):
    """3 s and 7 s give every leg its turn and drive: the controller is at fault, so the same timing is not
    refused on the restart; it is driven again with the controller told."""
    script = StageScript(task=[RIGHT_WAYPOINTS], time=[RIGHT_TIMES])
    stage = LinearTrajectoryStage(fail_first=1)
    with ScriptedLlmServer(responder=script) as server:
        outcome, attempts = await plan(server, household, llm_client, stage=stage, stl=TWO_ROOMS)
    assert outcome.status == "succeeded", outcome.reason
    assert [(a.stage, a.verdict) for a in attempts] == [
        ("task", "pass"), ("time", "pass"), ("trajectory", "fail"),
        ("task", "pass"), ("time", "pass"), ("trajectory", "pass"),
    ]
    assert stage.runs[0] == stage.runs[1]
    assert "so the controller did not track a timing the robot can follow" in stage.controller_failures[1][0]
    retime = user_text(script.bodies["time"][1])
    assert "stand-in failure" in retime and "so you may answer them again" in retime
