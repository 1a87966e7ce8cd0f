"""A model's reply is untrusted input (issue 21): numbers that would make a worker allocate terabytes, or
loop for ever, are refused with feedback that names them, over real HTTP against the scripted server,
and the next good answer plans. Memory stays bounded while they are refused."""

from __future__ import annotations

import json
import tracemalloc

import pytest

from app.contracts import MemorySink
from app.domain import Budgets, PlanRequest
from app.llm.testing import ScriptedLlmServer
from app.scenarios import Scenario
from tests.utils.planning import run_request
from tests.utils.stage_scripts import FastStageSettings, LinearTrajectoryStage, StageScript, times_reply, waypoints_reply

pytestmark = pytest.mark.anyio

SPEC = "eventually[0,10](in(LivingRoom)) and eventually[0,20](in(Kitchen)) and always(not in(Bedroom))"
RIGHT_WAYPOINTS = waypoints_reply((3.5, 4.5), (0.5, 1.0))
RIGHT_TIMES = times_reply(3.0, 7.0)
HOUSEHOLD_EXTENT = "it spans x from 0 to 10 m and y from 0 to 10 m"
PEAK_BYTES = 4_000_000  # a whole plan, scripted server included; one path at 1e7 m would need gigabytes


async def plan(scenario, llm_client, script, stl=SPEC, settings=None, **request):
    sink = MemorySink()
    with ScriptedLlmServer(responder=script) as server:
        outcome = await run_request(
            PlanRequest(scenario=scenario.name, backend="llm", stl=stl, **request), scenario=scenario,
            llm_client=llm_client, llm_settings=FastStageSettings(server, **(settings or {})),
            trajectory_stage=LinearTrajectoryStage(), sink=sink,
        )
    return outcome, sink.attempts


async def traced(coroutine):
    """(result, peak bytes allocated while it ran)."""
    tracemalloc.start()
    try:
        result = await coroutine
        return result, tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


@pytest.mark.parametrize("far", [1e12, 1e7, 31e68], ids=["1e12", "1e7", "31e68"])
async def test_a_waypoint_off_the_map_is_refused_naming_it_and_the_extent_then_a_good_answer_plans(
    household, llm_client, far
):
    bad = waypoints_reply((3.5, 4.5), (far, 5))
    script = StageScript(task=[bad, RIGHT_WAYPOINTS], time=[RIGHT_TIMES])
    (outcome, attempts), peak = await traced(plan(household, llm_client, script))

    assert outcome.status == "succeeded", outcome.reason
    refused = attempts[0]
    assert (refused.stage, refused.verdict, refused.rho, refused.check) == ("task", "error", None, None)
    named = f"waypoint 2 [{far:g}, 5] of your answer lies off the map: {HOUSEHOLD_EXTENT}"
    assert named in refused.parse_error
    retry = script.bodies["task"][1]["messages"]
    assert retry[-2] == {"role": "assistant", "content": bad}
    assert named in retry[-1]["content"]
    assert attempts[1].stage == "task" and attempts[1].verdict == "pass"
    assert peak < PEAK_BYTES, f"peak {peak:,} bytes"


async def test_every_waypoint_off_the_map_is_counted(household, llm_client):
    bad = waypoints_reply((-1, 5), (3.5, 4.5), (11, 5), (5, -0.5), (5, 10.5), (20, 20))
    script = StageScript(task=[bad, RIGHT_WAYPOINTS], time=[RIGHT_TIMES])
    outcome, attempts = await plan(household, llm_client, script)
    assert outcome.status == "succeeded", outcome.reason
    assert attempts[0].parse_error.startswith(
        "waypoint 1 [-1, 5], waypoint 3 [11, 5], waypoint 4 [5, -0.5] and 2 more of your answer lie off the map"
    )


@pytest.mark.parametrize(
    "bad_times, named",
    [
        ((3.0, 1e30), "time 2 (1e+30 s) of your answer is outside 0 to 3600 s, the longest plan this service makes"),
        ((-2.0, 7.0), "time 1 (-2 s) of your answer is outside 0 to 3600 s"),
    ],
    ids=["1e30", "negative"],
)
async def test_a_time_outside_the_longest_plan_is_refused_naming_it(household, llm_client, bad_times, named):
    bad = times_reply(*bad_times)
    script = StageScript(task=[RIGHT_WAYPOINTS], time=[bad, RIGHT_TIMES])
    (outcome, attempts), peak = await traced(plan(household, llm_client, script))

    assert outcome.status == "succeeded", outcome.reason
    refused = next(attempt for attempt in attempts if attempt.stage == "time")
    assert refused.verdict == "error" and named in refused.parse_error
    retry = script.bodies["time"][1]["messages"]
    assert retry[-2] == {"role": "assistant", "content": bad} and named in retry[-1]["content"]
    assert peak < PEAK_BYTES, f"peak {peak:,} bytes"


async def test_waypoints_a_picosecond_apart_are_refused_by_temporal_verification_not_a_crash(household, llm_client):
    bad = times_reply(1e-300, 7.0)  # finite, in range, and a leg at 1e300 m/s: samples past any cap
    script = StageScript(task=[RIGHT_WAYPOINTS], time=[bad, RIGHT_TIMES])
    (outcome, attempts), peak = await traced(plan(household, llm_client, script))

    assert outcome.status == "succeeded", outcome.reason
    refused = next(attempt for attempt in attempts if attempt.stage == "time")
    assert refused.verdict == "fail" and refused.check == "temporal"
    assert refused.explanation.startswith("Impossible times: segment 1 from (1, 3) at t=0 s to (3.5, 4.5) at t=1e-300 s")
    assert "the timed path cannot be checked: the timed path to t = 7 s on a 0.1 s grid" in refused.explanation
    assert "more than the 2,000,000 a trace may have" in script.bodies["time"][1]["messages"][-1]["content"]
    assert peak < PEAK_BYTES, f"peak {peak:,} bytes"


CORRIDOR = Scenario.model_validate({
    "name": "corridor",
    "title": "A corridor twenty thousand kilometres long (invented: a map larger than any sample budget)",
    "bounds": [0, 2e7, 0, 10],
    "robot": {"kind": "unicycle", "dt": 0.1, "v_max": 1.0, "w_max": 2.0, "start": {"x": 1, "y": 5, "theta": 0}},
    "regions": [
        {"name": "Dock", "kind": "goal", "colour": "green", "box": [0.5, 2, 4, 6]},
        {"name": "Gate", "kind": "door", "colour": "brown", "box": [3, 3.2, 0, 10]},
    ],
})


async def test_a_path_on_the_map_too_long_to_sample_is_refused_by_logical_verification_with_feedback(llm_client):
    bad = waypoints_reply((1e7, 5))  # on this map, but 1e7 m at 0.1 m steps is 1e8 samples
    script = StageScript(task=[bad, waypoints_reply((1.5, 4.5))], time=[times_reply(1.0)])
    (outcome, attempts), peak = await traced(plan(CORRIDOR, llm_client, script, stl="eventually[0,5](in(Dock))"))

    assert outcome.status == "succeeded", outcome.reason
    refused = attempts[0]
    assert (refused.stage, refused.verdict, refused.check) == ("task", "fail", "logical_relaxed")
    assert refused.explanation == (
        "The waypoint path cannot be checked: the path with samples at most 0.1 m apart (its longest segment, "
        "from point 0 (1, 5) to point 1 (1e+07, 5), is 1e+07 m long) needs 99,999,991 samples, more than the "
        "2,000,000 a trace may have."
    )
    assert refused.explanation in script.bodies["task"][1]["messages"][-1]["content"]
    assert peak < PEAK_BYTES, f"peak {peak:,} bytes"


async def test_a_right_answer_after_a_very_long_reasoning_plans_with_the_reasoning_cut_and_noted(household, llm_client):
    long = json.dumps({"reasoning": "Checking the clauses again. " * 2_000, "waypoints": [[3.5, 4.5], [0.5, 1.0]]})
    script = StageScript(task=[long], time=[RIGHT_TIMES])
    outcome, attempts = await plan(household, llm_client, script, settings={"max_tokens": 32_768})  # room for it

    assert outcome.status == "succeeded", outcome.reason
    assert attempts[0].verdict == "pass" and attempts[0].parsed == [[3.5, 4.5], [0.5, 1.0]]
    assert "[reasoning truncated: 56,000 characters, the first 40,000 kept]" in attempts[0].reasoning


async def test_an_integer_of_thousands_of_digits_is_a_parse_error_sent_back(household, llm_client):
    bad = '{"waypoints": [[3.5, 4.5], [' + "9" * 5000 + ", 1]]}"
    script = StageScript(task=[bad, RIGHT_WAYPOINTS], time=[RIGHT_TIMES])
    outcome, attempts = await plan(household, llm_client, script, budgets=Budgets(task_tries=2))

    assert outcome.status == "succeeded", outcome.reason
    assert "a number in it is far too long (Exceeds the limit (4300 digits)" in attempts[0].parse_error
    assert attempts[0].parse_error in script.bodies["task"][1]["messages"][-1]["content"]
