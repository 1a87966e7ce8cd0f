"""What a model reads on each try, end to end over real HTTP against the scripted server (issue 13):
reasoning then the answer in every structured-output mode, its own reply quoted back with the true
parse error, diagnoses that name the unmet obligation, feedback routed to the stage that can fix it,
honest controller sources and a call budget that holds when the provider forces retries."""

from __future__ import annotations

import json
from datetime import datetime, timezone
from pathlib import Path

import pytest

from app.cascade._prompts import conversation
from app.contracts import AttemptRecorder, Feedback, MemorySink, PlanContext, TrajectoryResult
from app.dialogue import estimate_tokens
from app.controller import ControllerStage, FileControllerCache, SandboxSettings
from app.domain import Budgets, Pose, PlanRequest, TimedWaypoint
from app.evaluation import PlanRecord, is_reference_fallback
from app.llm.testing import ScriptedLlmServer, ScriptedReply
from app.resources import PlanResource, in_process_state, plan_resource
from app.robot import reference_code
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

SPEC = "eventually[0,10](in(LivingRoom)) and eventually[0,20](in(Kitchen)) and always(not in(Bedroom))"
RIGHT_WAYPOINTS = waypoints_reply((3.5, 4.5), (0.5, 1.0))
RIGHT_TIMES = times_reply(3.0, 7.0)
BAD_CONTROLLER = (Path(__file__).parents[1] / "controller" / "controllers" / "sign_error_w.py").read_text()


async def plan(server, household, llm_client, *, stage=None, settings=None, **request):
    request.setdefault("stl", SPEC)
    sink = MemorySink()
    plan_request = PlanRequest(scenario="household", backend="llm", **request)
    outcome = await run_request(
        plan_request, scenario=household, llm_client=llm_client,
        llm_settings=settings or FastStageSettings(server), trajectory_stage=stage or LinearTrajectoryStage(), sink=sink,
    )
    return outcome, sink.attempts


REASONING = "Clause 1 needs the LivingRoom (2-5, 3-6): (3.5, 4.5). Clause 2 the Kitchen: (0.5, 1). Checked."


@pytest.mark.parametrize(
    "accepted, reply",
    [
        (("json_schema", "json_object", "text"), json.dumps({"reasoning": REASONING, "waypoints": [[3.5, 4.5], [0.5, 1.0]]})),
        (("json_object", "text"), json.dumps({"reasoning": REASONING, "waypoints": [[3.5, 4.5], [0.5, 1.0]]})),
        (("text",), f"{REASONING}\n\n```json\n{RIGHT_WAYPOINTS}\n```"),
    ],
    ids=["json_schema", "json_object", "text"],
)
async def test_reasoning_then_the_answer_is_accepted_in_every_mode(household, llm_client, accepted, reply):
    script = StageScript(task=[reply], time=[times_reply(3.0, 7.0)])
    with ScriptedLlmServer(responder=script, accepted_formats=accepted) as server:
        outcome, attempts = await plan(server, household, llm_client)
    assert outcome.status == "succeeded", outcome.reason
    assert attempts[0].parsed == [[3.5, 4.5], [0.5, 1.0]]
    assert attempts[0].reasoning == REASONING
    sent = script.bodies["task"][-1]
    if accepted[0] == "json_schema":
        schema = sent["response_format"]["json_schema"]["schema"]
        assert list(schema["properties"])[:2] == ["reasoning", "waypoints"]  # the reasoning comes first
    elif accepted[0] == "json_object":
        assert "its reasoning field first" in sent["messages"][0]["content"]
    else:
        assert "Reason step by step in plain text first, then end your reply" in sent["messages"][0]["content"]
    assert "Reason step by step before you answer" in user_text(script.bodies["task"][0])


async def test_a_malformed_reply_is_quoted_back_with_its_json_error(household, llm_client):
    broken = 'Sure! {"waypoints": [[0.5, 1], [7.5, 1]}'
    script = StageScript(task=[broken, RIGHT_WAYPOINTS], time=[RIGHT_TIMES])
    with ScriptedLlmServer(responder=script) as server:
        outcome, attempts = await plan(server, household, llm_client)
    assert outcome.status == "succeeded", outcome.reason
    retry = script.bodies["task"][1]["messages"]
    assert retry[-2] == {"role": "assistant", "content": broken}  # the model's own reply, as its turn
    feedback = retry[-1]["content"]
    assert "Expecting ',' delimiter (line 1, column 40, char 39)" in feedback
    assert "[7.5, 1]<<HERE>>}" in feedback
    assert "valid tuple" not in feedback and "(no usable answer)" not in feedback
    assert attempts[0].parse_error in feedback


async def test_a_prose_translation_is_quoted_back_without_a_fragment(household, llm_client):
    prose = "The formula is eventually in(Kitchen) within [0, 10] seconds."
    script = StageScript(
        translation=[prose, json.dumps({"reasoning": "one deadline", "stl": "eventually[0,10](in(Kitchen))"})],
        task=[waypoints_reply((0.5, 1.0))], time=[times_reply(3.0)],
    )
    with ScriptedLlmServer(responder=script) as server:
        outcome, _ = await plan(server, household, llm_client, stl=None, instruction="Go to the Kitchen within 10 s.")
    assert outcome.status == "succeeded", outcome.reason
    retry = script.bodies["translation"][1]["messages"]
    assert retry[-2] == {"role": "assistant", "content": prose}
    assert "the reply contains no JSON object or array; expected one JSON value matching the StlAnswer schema" in (
        retry[-1]["content"]
    )
    assert "Input should be a valid string" not in retry[-1]["content"] and "got [0, 10]" not in retry[-1]["content"]


@pytest.mark.parametrize(
    "stl, wrong, named",
    [
        (
            "eventually(in(Kitchen) and eventually(in(Bedroom)))",
            waypoints_reply((7.5, 1.0), (0.5, 1.0)),
            ["in(Kitchen) holds at waypoint 2", "but in(Bedroom) never holds after it", "outside Bedroom"],
        ),
        (
            "(not in(Bedroom)) until in(Kitchen)",
            waypoints_reply((7.5, 1.0), (0.5, 1.0)),
            ["in(Kitchen) holds first", "not in(Bedroom) must hold until then", "at waypoint 1: robot at (7.50, 1.00) is 1.00 m inside Bedroom"],
        ),
        (
            "always(in(Bedroom) implies eventually(in(Kitchen)))",
            waypoints_reply((0.5, 1.0), (7.5, 1.0)),
            ["because in(Bedroom) holds", "so eventually (in(Kitchen)) is required, but it never holds", "outside Kitchen"],
        ),
    ],
    ids=["order", "until", "implies"],
)
async def test_order_until_and_implies_diagnoses_name_the_unmet_region(household, llm_client, stl, wrong, named):
    script = StageScript(task=[wrong], time=[RIGHT_TIMES])
    with ScriptedLlmServer(responder=script) as server:
        await plan(server, household, llm_client, stl=stl, budgets=Budgets(task_tries=2))
    feedback = user_text(script.bodies["task"][1])
    for phrase in named:
        assert phrase in feedback, (phrase, feedback)
    assert "path point" not in feedback  # the model's waypoint numbers, not densified samples


async def test_timeable_waypoints_are_never_called_untimeable(household, llm_client):
    """Three times for two waypoints, three times over: the time planner failed, not the waypoints."""
    script = StageScript(task=[RIGHT_WAYPOINTS], time=[times_reply(3.0, 7.0, 9.0)])
    with ScriptedLlmServer(responder=script) as server:
        outcome, _ = await plan(server, household, llm_client, budgets=Budgets(task_tries=2))
    assert outcome.status == "failed"
    replan = user_text(script.bodies["task"][1])
    assert "These waypoints can be timed" in replan and "The waypoints are not at fault" in replan
    assert "expected 2 times, one per waypoint, but the answer has 3" in replan
    assert "Choose waypoints that allow it" not in replan
    # the time planner's conversation went on with the same waypoints: its earlier replies came back
    assert [m["role"] for m in script.bodies["time"][3]["messages"]].count("assistant") == 3


async def test_the_history_is_bounded_by_tokens_and_older_turns_are_summarised(household, llm_client):
    long_wrong = "Let me think. " + "The Bedroom is red. " * 400 + waypoints_reply((3.5, 4.5))
    script = StageScript(task=[long_wrong] * 5 + [RIGHT_WAYPOINTS], time=[RIGHT_TIMES])
    with ScriptedLlmServer(responder=script) as server:
        outcome, _ = await plan(server, household, llm_client, budgets=Budgets(task_tries=6, max_llm_calls=20))
    assert outcome.status == "succeeded", outcome.reason
    last = script.bodies["task"][5]["messages"]
    assert [m["role"] for m in last] == ["system", "user"] + ["assistant", "user"] * 5  # nothing dropped
    assert "characters left out" in last[-2]["content"]  # a long reply is quoted by its head and tail
    assert last[-2]["content"].endswith(waypoints_reply((3.5, 4.5)))  # with its answer
    # Beyond the token bound the oldest turns are summarised in the first prompt, never dropped.
    feedback = [Feedback("task", [[3.5, 4.5]], f"refusal {n}: the Kitchen is never reached", -1.0, reply=long_wrong) for n in range(5)]
    bounded = conversation("FIRST PROMPT", feedback, "task", history_tokens=2000)
    assert bounded[1]["content"].startswith("FIRST PROMPT\n\nYour 3 earliest answers to this request were refused")
    assert all(f"refusal {n}: the Kitchen is never reached" in bounded[1]["content"] for n in range(3))
    assert [m["role"] for m in bounded][2:] == ["assistant", "user"] * 2
    assert sum(estimate_tokens(m["content"]) for m in bounded[2:]) <= 2000


def controller_stage(tmp_path) -> ControllerStage:
    return ControllerStage(FileControllerCache(tmp_path / "controllers"), SandboxSettings(wall_s=10))


async def test_controller_source_is_reference_after_three_bad_controllers(household, llm_client, tmp_path):
    script = StageScript(
        task=[RIGHT_WAYPOINTS], time=[RIGHT_TIMES], controller=[f"```python\n{BAD_CONTROLLER}```"]
    )
    started = datetime.now(timezone.utc)
    with ScriptedLlmServer(responder=script) as server:
        outcome, attempts = await plan(server, household, llm_client, stage=controller_stage(tmp_path))
    assert outcome.status == "succeeded", outcome.reason
    assert len(script.bodies["controller"]) == 3
    third = script.bodies["controller"][2]["messages"]  # the tries are one conversation, as in the other stages
    assert [m["role"] for m in third] == ["system", "user", "assistant", "user", "assistant", "user"]
    assert [(a.stage, a.backend, a.verdict) for a in attempts][-5:] == [
        ("controller", "llm", "fail"), ("controller", "llm", "fail"), ("controller", "llm", "fail"),
        ("controller", "reference", "pass"), ("trajectory", "reference", "pass"),
    ]
    assert outcome.controller_source == "reference"
    request = PlanRequest(scenario="household", backend="llm", stl=SPEC)
    state = in_process_state(request, outcome, attempts, started_at=started, finished_at=datetime.now(timezone.utc))
    resource = plan_resource(request, outcome, state, resource_type=PlanResource)
    assert resource.model_dump(mode="json")["controller_source"] == "reference"


async def test_max_llm_calls_holds_when_the_provider_forces_retries(household, llm_client, tmp_path):
    down = ScriptedReply(status=503, content="overloaded")
    script = StageScript(task=[RIGHT_WAYPOINTS], time=[RIGHT_TIMES], controller=[down])
    with ScriptedLlmServer(responder=script) as server:
        settings = FastStageSettings(server, max_retries=5)
        outcome, attempts = await plan(
            server, household, llm_client, stage=controller_stage(tmp_path), settings=settings,
            budgets=Budgets(max_llm_calls=4),
        )
    assert len(server.requests) == 4  # task, time, and two controller calls: the retries stop at the budget
    assert outcome.llm_calls == 4 == sum(a.llm_calls for a in attempts)
    assert outcome.status == "succeeded" and outcome.controller_source == "reference"


async def test_a_budget_spent_before_the_controller_is_recorded_and_counted_as_a_reference_fallback(
    household, llm_client, tmp_path
):
    script = StageScript(task=[RIGHT_WAYPOINTS], time=[RIGHT_TIMES], controller=[f"```python\n{reference_code()}```"])
    with ScriptedLlmServer(responder=script) as server:
        outcome, attempts = await plan(
            server, household, llm_client, stage=controller_stage(tmp_path), budgets=Budgets(max_llm_calls=2)
        )
    assert outcome.status == "succeeded" and outcome.controller_source == "reference"
    assert script.bodies["controller"] == []  # no call was left to ask for one
    refused = [a for a in attempts if a.stage == "controller" and a.backend == "llm"]
    assert [a.parse_error for a in refused] == ["the plan's LLM call budget (2 calls) is spent"]
    record = PlanRecord(row_id="r", scenario="household", difficulty="simple", plan_id="p", status=outcome.status,
                        rho=outcome.rho, attempts=attempts)
    assert is_reference_fallback(record)


async def test_a_controller_at_fault_is_replaced_not_reused_from_the_cache(household, llm_client, tmp_path):
    """After a trajectory failure on a timing the robot can follow, the stage asks the LLM for a better
    controller with that failure instead of taking the cached one again."""
    stage = controller_stage(tmp_path)
    script = StageScript(task=[RIGHT_WAYPOINTS], time=[RIGHT_TIMES], controller=[f"```python\n{reference_code()}```"])
    with ScriptedLlmServer(responder=script) as server:
        first, _ = await plan(server, household, llm_client, stage=stage)  # writes and caches the controller
        assert first.controller_source == "llm" and len(script.bodies["controller"]) == 1
        again, _ = await plan(server, household, llm_client, stage=stage)
        assert again.controller_source == "cache" and len(script.bodies["controller"]) == 1
        context = PlanContext(
            scenario=household, instruction=None, stl=SPEC, spec=household.spec(SPEC), start=Pose(x=1, y=3, theta=1.0),
            budgets=Budgets(), sink=AttemptRecorder(MemorySink()), llm_client=llm_client,
            llm_settings=FastStageSettings(server),
        )
        result = await stage.run(
            context, [TimedWaypoint(x=3.5, y=4.5, t=3.0), TimedWaypoint(x=0.5, y=1.0, t=7.0)],
            asks_llm_for_controller=True, controller_failures=["the robot reached the Kitchen at 7.9 s, late"],
        )
    assert result.passed and result.controller_source == "llm"
    prompt = script.bodies["controller"][1]["messages"][-1]["content"]
    assert "its trajectory failed:\nthe robot reached the Kitchen at 7.9 s, late" in prompt
    assert "Your previous controller was refused" in prompt


class FirstRunNotTracked:
    """The real trajectory stage behind a first run that reports an LLM controller off a followable timing."""

    def __init__(self, stage: ControllerStage) -> None:
        self.stage = stage
        self.failures_given: list[list[str]] = []

    async def run(self, context, timed_waypoints, *, asks_llm_for_controller, controller_failures=()):
        self.failures_given.append(list(controller_failures))
        if len(self.failures_given) == 1:
            return TrajectoryResult(
                passed=False, rho=-0.3, explanation="the robot reached the Kitchen at 7.9 s, late", controller_source="llm"
            )
        return await self.stage.run(
            context, timed_waypoints, asks_llm_for_controller=asks_llm_for_controller,
            controller_failures=controller_failures,
        )


async def test_a_replan_after_a_controller_at_fault_hands_the_failure_to_the_trajectory_stage(
    household, llm_client, tmp_path
):
    """The cascade passes what it learned from the failed trajectory to the stage's next run as an argument,
    and the stage asks the LLM for a controller that tracks it."""
    stage = FirstRunNotTracked(controller_stage(tmp_path))
    script = StageScript(task=[RIGHT_WAYPOINTS], time=[RIGHT_TIMES], controller=[f"```python\n{reference_code()}```"])
    with ScriptedLlmServer(responder=script) as server:
        outcome, attempts = await plan(server, household, llm_client, stage=stage)
    assert outcome.status == "succeeded", outcome.reason
    assert outcome.controller_source == "llm"
    assert stage.failures_given[0] == [] and len(stage.failures_given[1]) == 1
    assert stage.failures_given[1][0].startswith("the robot reached the Kitchen at 7.9 s, late\n")
    prompt = script.bodies["controller"][0]["messages"][-1]["content"]
    assert "its trajectory failed:\nthe robot reached the Kitchen at 7.9 s, late" in prompt
    assert "Your previous controller was refused" in prompt
