"""The cascade end to end against a scripted OpenAI-compatible server over real HTTP."""

from __future__ import annotations

import asyncio
import json
import math
import time
from dataclasses import FrozenInstanceError

import pytest

from app.cascade import LlmTaskPlanner, LlmTimePlanner, run_plan
from app.composition import make_planners, planners_for
from app.contracts import MemorySink, PlanRefused, Planners, Proposal, TrajectoryResult
from app.domain import Backend, Budgets, KinematicFlags, PlanRequest, TimedWaypoint, Waypoint
from app.evaluation import PlanRecord, failure_cause
from app.llm import LlmSettings
from app.llm.testing import ScriptedLlmServer, ScriptedReply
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
SKIPS_KITCHEN = waypoints_reply((3.5, 4.5))
TOO_FAST = times_reply(0.2, 0.4)


async def plan(server, script, household, llm_client, *, stage=None, cancel_event=None, settings=None, **request):
    request.setdefault("stl", SPEC)
    sink = MemorySink()
    outcome = await run_request(
        PlanRequest(scenario="household", backend="llm", **request),
        scenario=household,
        llm_client=llm_client,
        llm_settings=settings or FastStageSettings(server),
        trajectory_stage=stage or LinearTrajectoryStage(),
        sink=sink,
        cancel_event=cancel_event,
    )
    return outcome, sink.attempts


def assert_history_complete(outcome, attempts, server):
    assert [a.index for a in attempts] == list(range(len(attempts)))
    assert outcome.attempts == len(attempts)
    assert outcome.llm_calls == sum(a.llm_calls for a in attempts) == len(server.requests)
    assert outcome.prompt_tokens == sum(a.prompt_tokens for a in attempts)
    assert outcome.completion_tokens == sum(a.completion_tokens for a in attempts)


def assert_sent(explanation, prompt):
    """Every line of a verifier explanation reached the prompt (continuation lines are indented there)."""
    assert explanation
    for line in explanation.splitlines():
        assert line.strip() in prompt, line


async def test_run_plan_right_first_time_succeeds(household, llm_client, controller_stage):
    script = StageScript(task=[RIGHT_WAYPOINTS], time=[RIGHT_TIMES])
    with ScriptedLlmServer(responder=script) as server:
        outcome, attempts = await plan(server, script, household, llm_client, stage=controller_stage)
    assert outcome.status == "succeeded", outcome.reason
    assert [(a.stage, a.verdict) for a in attempts] == [
        ("task", "pass"), ("time", "pass"), ("controller", "pass"), ("trajectory", "pass"),
    ]
    assert attempts[0].parsed == [[3.5, 4.5], [0.5, 1.0]]
    assert attempts[1].parsed == [[3.5, 4.5, 3.0], [0.5, 1.0, 7.0]]
    assert outcome.rho is not None and outcome.rho >= 0
    assert outcome.trajectory and outcome.trajectory[-1].t >= 7.0
    assert outcome.rho == attempts[-1].rho
    assert outcome.best_attempt == len(attempts) - 1  # a success refers to its final trajectory attempt
    # eventually[0,20] looks to 20 s: the stored plan waits at its last waypoint until then
    assert [(w.x, w.y, w.t) for w in outcome.timed_waypoints] == [(3.5, 4.5, 3.0), (0.5, 1.0, 7.0), (0.5, 1.0, 20.0)]
    assert_history_complete(outcome, attempts, server)
    assert outcome.prompt_tokens > 0 and outcome.completion_tokens > 0
    # Fresh messages per attempt: one system and one user message, never an earlier reply.
    assert all([m["role"] for m in body["messages"]] == ["system", "user"] for body in server.requests)
    assert "LivingRoom" in user_text(script.bodies["task"][0])  # the scenario's environment block


async def test_run_plan_wrong_subgoals_then_right_sends_the_explanation(household, llm_client, controller_stage):
    script = StageScript(task=[SKIPS_KITCHEN, RIGHT_WAYPOINTS], time=[RIGHT_TIMES])
    with ScriptedLlmServer(responder=script) as server:
        outcome, attempts = await plan(server, script, household, llm_client, stage=controller_stage)
    assert outcome.status == "succeeded", outcome.reason
    assert [(a.stage, a.verdict) for a in attempts][:2] == [("task", "fail"), ("task", "pass")]
    refused = attempts[0]
    assert refused.rho < 0 and "Kitchen" in refused.explanation
    second = user_text(script.bodies["task"][1])
    assert_sent(refused.explanation, second)
    assert script.bodies["task"][1]["messages"][-2] == {"role": "assistant", "content": SKIPS_KITCHEN}
    assert SPEC in script.bodies["task"][1]["messages"][1]["content"]  # the conversation keeps the first prompt
    assert refused.explanation not in user_text(script.bodies["task"][0])
    assert_history_complete(outcome, attempts, server)


async def test_run_plan_impossible_times_then_right_retimes_with_the_explanation(
    household, llm_client, controller_stage
):
    script = StageScript(task=[RIGHT_WAYPOINTS], time=[TOO_FAST, RIGHT_TIMES])
    with ScriptedLlmServer(responder=script) as server:
        outcome, attempts = await plan(server, script, household, llm_client, stage=controller_stage)
    assert outcome.status == "succeeded", outcome.reason
    assert [(a.stage, a.verdict) for a in attempts] == [
        ("task", "pass"), ("time", "fail"), ("time", "pass"), ("controller", "pass"), ("trajectory", "pass"),
    ]
    too_fast = attempts[1]
    assert too_fast.rho < 0 and "v_max 3 m/s" in too_fast.explanation
    assert_sent(too_fast.explanation, user_text(script.bodies["time"][1]))
    assert script.bodies["time"][1]["messages"][-2] == {"role": "assistant", "content": TOO_FAST}
    assert len(script.bodies["task"]) == 1  # re-timed, not re-planned
    assert_history_complete(outcome, attempts, server)


async def test_run_plan_task_budget_exhausted_fails_with_reason(household, llm_client):
    script = StageScript(task=[SKIPS_KITCHEN])
    with ScriptedLlmServer(responder=script) as server:
        outcome, attempts = await plan(server, script, household, llm_client, budgets=Budgets(task_tries=2))
    assert outcome.status == "failed"
    assert "no waypoints passed logical and temporal verification in 2 tries" in outcome.reason
    assert "Kitchen" in outcome.reason
    assert [(a.stage, a.verdict) for a in attempts] == [("task", "fail"), ("task", "fail")]
    assert outcome.rho == attempts[0].rho and outcome.explanation == attempts[0].explanation
    assert outcome.best_attempt == 0 and outcome.reason.endswith(f"(best attempt: #0, task, rho {attempts[0].rho:.3g})")
    assert_history_complete(outcome, attempts, server)


async def test_run_plan_llm_call_budget_stops_the_plan(household, llm_client):
    script = StageScript(task=[SKIPS_KITCHEN])
    with ScriptedLlmServer(responder=script) as server:
        outcome, attempts = await plan(server, script, household, llm_client, budgets=Budgets(max_llm_calls=2))
    assert outcome.status == "failed"
    assert "LLM call budget (2 calls) is spent" in outcome.reason
    assert len(server.requests) == 2
    assert_history_complete(outcome, attempts, server)


async def test_run_plan_time_budget_spent_goes_back_to_the_task_planner(household, llm_client):
    script = StageScript(task=[RIGHT_WAYPOINTS], time=[TOO_FAST])
    with ScriptedLlmServer(responder=script) as server:
        outcome, attempts = await plan(
            server, script, household, llm_client, budgets=Budgets(task_tries=2, time_tries=2)
        )
    assert outcome.status == "failed"
    assert [a.stage for a in attempts] == ["task", "time", "time", "task", "time", "time"]
    replan = user_text(script.bodies["task"][1])
    # The waypoints time easily (3 s and 7 s pass): the task planner is told the truth, not blamed.
    assert "These waypoints can be timed" in replan and "The waypoints are not at fault" in replan
    assert "could not be timed within the deadlines" not in replan
    assert_sent(attempts[2].explanation, replan)
    # The same waypoints came back: the time planner's conversation went on instead of starting over.
    assert len(script.bodies["time"][2]["messages"]) > len(script.bodies["time"][1]["messages"])
    assert_history_complete(outcome, attempts, server)


async def test_run_plan_malformed_json_is_sent_back_then_right(household, llm_client):
    script = StageScript(task=['{"waypoints": [[3.5, 4.5], [0.5', RIGHT_WAYPOINTS], time=[RIGHT_TIMES])
    with ScriptedLlmServer(responder=script) as server:
        outcome, attempts = await plan(server, script, household, llm_client)
    assert outcome.status == "succeeded", outcome.reason
    broken = attempts[0]
    assert (broken.stage, broken.verdict, broken.parsed) == ("task", "error", None)
    assert broken.raw_reply == '{"waypoints": [[3.5, 4.5], [0.5'
    assert broken.parse_error and broken.parse_error in user_text(script.bodies["task"][1])
    assert_history_complete(outcome, attempts, server)


@pytest.mark.parametrize(
    "trouble, statuses",
    [
        (ScriptedReply(status=429, content="slow down", headers={"Retry-After": "0"}), [429, 200]),
        (ScriptedReply(status=500, content="upstream broke"), [500, 200]),
        (ScriptedReply(content=RIGHT_WAYPOINTS, delay_s=1.5), [None, 200]),
    ],
    ids=["429-retry-after", "500", "timeout"],
)
async def test_run_plan_survives_provider_errors(household, llm_client, trouble, statuses):
    script = StageScript(task=[trouble, RIGHT_WAYPOINTS], time=[RIGHT_TIMES])
    with ScriptedLlmServer(responder=script) as server:
        settings = FastStageSettings(server, timeout_s=0.3)
        outcome, attempts = await plan(server, script, household, llm_client, settings=settings)
    assert outcome.status == "succeeded", outcome.reason
    assert [call.status_code for call in attempts[0].calls] == statuses
    assert attempts[0].calls[0].error
    assert_history_complete(outcome, attempts, server)


async def test_run_plan_provider_down_fails_with_reason_and_counts_the_calls(household, llm_client):
    script = StageScript(task=[ScriptedReply(status=503, content="down")])
    with ScriptedLlmServer(responder=script) as server:
        outcome, attempts = await plan(server, script, household, llm_client)
    assert outcome.status == "failed"
    assert "the LLM could not be used" in outcome.reason and "HTTP 503" in outcome.reason
    assert [(a.stage, a.verdict) for a in attempts] == [("task", "error")]
    assert attempts[0].llm_calls == 3  # the first call and two retries
    assert_history_complete(outcome, attempts, server)


@pytest.mark.parametrize("shape", ["reasoning_content", "reasoning", "think", "think_no_open"])
async def test_run_plan_keeps_reasoning_with_the_attempt(household, llm_client, shape):
    thought = "The LivingRoom is at (2-5, 3-6); then the Kitchen."
    script = StageScript(
        task=[ScriptedReply(content=RIGHT_WAYPOINTS, reasoning=thought, reasoning_shape=shape)], time=[RIGHT_TIMES]
    )
    with ScriptedLlmServer(responder=script) as server:
        outcome, attempts = await plan(server, script, household, llm_client)
    assert outcome.status == "succeeded", outcome.reason
    assert attempts[0].reasoning == thought
    assert attempts[0].raw_reply == RIGHT_WAYPOINTS


async def test_run_plan_translates_and_sends_parse_errors_back(household, llm_client, controller_stage):
    bad = SPEC.replace("Kitchen", "Kitchn")
    script = StageScript(
        translation=[f'{{"stl": "{bad}"}}', f'{{"stl": "{SPEC}"}}'], task=[RIGHT_WAYPOINTS], time=[RIGHT_TIMES]
    )
    with ScriptedLlmServer(responder=script) as server:
        outcome, attempts = await plan(
            server, script, household, llm_client, stl=None, instruction="Visit the LivingRoom and the Kitchen.",
            stage=controller_stage,
        )
    assert outcome.status == "succeeded", outcome.reason
    assert outcome.stl == SPEC
    assert [(a.stage, a.verdict) for a in attempts][:2] == [("translation", "fail"), ("translation", "pass")]
    error = attempts[0].explanation
    assert "Kitchn" in error and "^" in error
    assert_sent(error, user_text(script.bodies["translation"][1]))
    assert SPEC in user_text(script.bodies["task"][0])
    assert_history_complete(outcome, attempts, server)


async def test_run_plan_translation_budget_exhausted(household, llm_client):
    script = StageScript(translation=['{"stl": "eventually[0,10](in(Garage))"}'])
    with ScriptedLlmServer(responder=script) as server:
        outcome, attempts = await plan(
            server, script, household, llm_client, stl=None, instruction="Go to the garage.",
            budgets=Budgets(translation_tries=2),
        )
    assert outcome.status == "failed"
    assert "no usable formula in 2 tries" in outcome.reason and "Garage" in outcome.reason
    assert [a.verdict for a in attempts] == ["fail", "fail"]


@pytest.mark.parametrize("stl", ["true", "always[0.02,0.08](in(Kitchen))"])
async def test_run_plan_a_given_formula_independent_of_the_robot_fails_before_any_attempt(household, llm_client, stl):
    """The API refuses these at submission; a plan that reaches the cascade another way (t3 eval's rows)
    fails naming why, not on the infinite-robustness assertion."""
    script = StageScript()
    with ScriptedLlmServer(responder=script) as server:
        outcome, attempts = await plan(server, script, household, llm_client, stl=stl)
    assert outcome.status == "failed" and attempts == [] and server.requests == []
    assert outcome.reason.startswith("the STL formula cannot be planned for: ")
    assert "it asks nothing of the robot" in outcome.reason or "contains no time step" in outcome.reason
    record = PlanRecord(row_id="r", scenario="household", difficulty="simple", plan_id="p", status="failed",
                        reason=outcome.reason)
    assert failure_cause(record) == "STL independent of the robot"


async def test_run_plan_a_translation_that_asks_nothing_of_the_robot_is_sent_back(household, llm_client):
    script = StageScript(
        translation=['{"stl": "true"}', '{"stl": "eventually[0,10](in(Kitchen))"}'],
        task=[waypoints_reply((0.5, 1.0))], time=[times_reply(3.0)],
    )
    with ScriptedLlmServer(responder=script) as server:
        outcome, attempts = await plan(server, script, household, llm_client, stl=None, instruction="Go to the Kitchen.")
    assert outcome.status == "succeeded", outcome.reason
    assert outcome.stl == "eventually[0,10](in(Kitchen))" and math.isfinite(outcome.rho)
    assert [(a.stage, a.verdict) for a in attempts][:2] == [("translation", "fail"), ("translation", "pass")]
    assert "The formula is constant `true`: it asks nothing of the robot." in attempts[0].explanation
    assert "it asks nothing of the robot" in user_text(script.bodies["translation"][1])


async def test_run_plan_trajectory_failure_restarts_at_the_task_planner(household, llm_client):
    script = StageScript(task=[RIGHT_WAYPOINTS], time=[RIGHT_TIMES, times_reply(3.5, 8.0)])
    stage = LinearTrajectoryStage(fail_first=1)
    with ScriptedLlmServer(responder=script) as server:
        outcome, attempts = await plan(server, script, household, llm_client, stage=stage)
    assert outcome.status == "succeeded", outcome.reason
    assert [a.stage for a in attempts] == ["task", "time", "trajectory", "task", "time", "trajectory"]
    replan = user_text(script.bodies["task"][1])
    assert "stand-in failure" in replan
    assert script.bodies["task"][1]["messages"][-2] == {"role": "assistant", "content": RIGHT_WAYPOINTS}
    assert "3.0]" not in replan  # the task planner is shown [x, y] pairs, never the timed triples
    # The time planner receives the trajectory failure, with the turn and tracking facts, after its own reply.
    retime = script.bodies["time"][1]["messages"]
    assert retime[-2] == {"role": "assistant", "content": RIGHT_TIMES}
    assert "stand-in failure" in retime[-1]["content"] and "Turns and tracking, leg by leg" in retime[-1]["content"]
    assert "needs at least" in retime[-1]["content"]
    assert [run[-2].t for run in stage.runs] == [7.0, 8.0]  # the restart did not repeat the failed pass
    assert [run[-1].t for run in stage.runs] == [20.0, 20.0]  # each driven plan waits to the spec's horizon
    # 3 s and 7 s leave every leg its turn and drive: the controller failed a followable timing and is told so
    assert [len(seen) for seen in stage.controller_failures] == [0, 1]
    assert "stand-in failure" in stage.controller_failures[1][0]
    assert "so the controller did not track a timing the robot can follow" in stage.controller_failures[1][0]
    assert stage.asks_llm_for_controller == [True, True]
    assert_history_complete(outcome, attempts, server)


async def test_run_plan_restart_refuses_a_timing_whose_trajectory_failed(household, llm_client):
    # 1 s for the first leg is within v_max but short of its turn and drive (1.06 s): the robot cannot
    # follow it, so the timing, not the controller, failed (a followable one may come back: test_timing_routing).
    unfollowable = times_reply(1.0, 7.0)
    script = StageScript(task=[RIGHT_WAYPOINTS], time=[unfollowable, unfollowable, times_reply(3.5, 8.0)])
    stage = LinearTrajectoryStage(fail_first=1)
    with ScriptedLlmServer(responder=script) as server:
        outcome, attempts = await plan(server, script, household, llm_client, stage=stage)
    assert outcome.status == "succeeded", outcome.reason
    assert [(a.stage, a.verdict) for a in attempts] == [
        ("task", "pass"), ("time", "pass"), ("trajectory", "fail"),
        ("task", "pass"), ("time", "fail"), ("time", "pass"), ("trajectory", "pass"),
    ]
    assert "whose final trajectory already failed" in attempts[4].explanation
    assert len(stage.runs) == 2


async def test_run_plan_trajectory_failure_without_restarts_fails(household, llm_client):
    script = StageScript(task=[RIGHT_WAYPOINTS], time=[RIGHT_TIMES])
    with ScriptedLlmServer(responder=script) as server:
        outcome, attempts = await plan(
            server, script, household, llm_client, stage=LinearTrajectoryStage(fail_first=5),
            budgets=Budgets(restarts=0),
        )
    assert outcome.status == "failed"
    assert outcome.reason.startswith("the final trajectory failed after 0 restart(s)")
    assert outcome.timed_waypoints is not None and outcome.trajectory


async def test_run_plan_deadline_ends_a_hanging_plan(household, llm_client):
    script = StageScript(task=[ScriptedReply(content=RIGHT_WAYPOINTS, delay_s=4)])
    with ScriptedLlmServer(responder=script) as server:
        started = time.perf_counter()
        outcome, attempts = await plan(server, script, household, llm_client, budgets=Budgets(deadline_s=0.4))
        elapsed = time.perf_counter() - started
    assert outcome.status == "failed"
    assert outcome.reason == "deadline of 0.4 s reached during the task stage"
    assert elapsed < 3


async def test_run_plan_cancel_event_cancels(household, llm_client):
    script = StageScript(task=[ScriptedReply(content=RIGHT_WAYPOINTS, delay_s=4)])
    cancel = asyncio.Event()
    asyncio.get_running_loop().call_later(0.2, cancel.set)
    with ScriptedLlmServer(responder=script) as server:
        outcome, _ = await plan(server, script, household, llm_client, cancel_event=cancel)
    assert outcome.status == "cancelled"
    assert outcome.reason == "cancelled during the task stage"


def test_llm_backend_without_llm_configured_is_refused_before_any_work(monkeypatch):
    for name in ("T3_LLM_BASE_URL", "T3_LLM_MODEL", "T3_LLM_TASK_BASE_URL", "T3_LLM_TASK_MODEL"):
        monkeypatch.delenv(name, raising=False)
    with pytest.raises(PlanRefused) as refused:
        planners_for(PlanRequest(scenario="household", stl=SPEC, backend="llm"), LlmSettings())
    assert refused.value.status == 409 and refused.value.code == "llm-not-configured"
    assert "T3_LLM_BASE_URL" in refused.value.message


async def test_run_plan_unparseable_stl_fails_with_the_caret(household, llm_client):
    with ScriptedLlmServer(responder=StageScript()) as server:
        outcome, attempts = await plan(server, None, household, llm_client, stl="eventually[0,10](in(LivingRoom)")
    assert outcome.status == "failed"
    assert outcome.reason.startswith("the STL formula does not parse:") and "^" in outcome.reason
    assert attempts == [] and server.requests == []


async def test_run_plan_many_plans_concurrently_keep_their_own_histories(household, llm_client):
    script = StageScript(
        task=[ScriptedReply(content=RIGHT_WAYPOINTS, delay_s=0.2)], time=[ScriptedReply(content=RIGHT_TIMES, delay_s=0.2)]
    )
    with ScriptedLlmServer(responder=script) as server:
        results = await asyncio.gather(*(plan(server, script, household, llm_client) for _ in range(40)))
    assert all(outcome.status == "succeeded" for outcome, _ in results)
    for outcome, attempts in results:
        assert [a.stage for a in attempts] == ["task", "time", "trajectory"]
        assert [a.index for a in attempts] == [0, 1, 2] and outcome.llm_calls == 2
    assert len(server.requests) == 80


class FixedTaskPlanner:
    """A deterministic backend of ours (like the solver): always the same waypoints, no LLM."""

    def __init__(self, points):
        self.points = points
        self.feedback_seen = []

    async def plan_waypoints(self, context, feedback):
        self.feedback_seen.append(list(feedback))
        return Proposal(output=[Waypoint(x=x, y=y) for x, y in self.points], backend="solver",
                        solver_stats={"nodes": 3}, latency_s=0.001)


class FixedTimePlanner:
    def __init__(self, times):
        self.times = times

    async def plan_times(self, context, waypoints, feedback):
        return Proposal(output=[TimedWaypoint(x=p.x, y=p.y, t=t) for p, t in zip(waypoints, self.times)],
                        backend="solver", solver_stats={"lp_iterations": 7})


class RecordingTranslator:
    def __init__(self, stl):
        self.stl = stl
        self.contexts = []

    async def translate(self, context, feedback):
        self.contexts.append(context)
        return Proposal(output=self.stl, raw_reply=json.dumps({"stl": self.stl}))


class RecordingTaskPlanner(FixedTaskPlanner):
    def __init__(self, points):
        super().__init__(points)
        self.contexts = []

    async def plan_waypoints(self, context, feedback):
        self.contexts.append(context)
        return await super().plan_waypoints(context, feedback)


async def test_each_stage_reads_a_frozen_context_of_what_the_plan_knew_when_it_was_called(household):
    translated = "eventually[0,10](in(Kitchen))"
    translator, task = RecordingTranslator(translated), RecordingTaskPlanner([(0.5, 1.0)])
    outcome = await run_plan(
        PlanRequest(scenario="household", instruction="Go to the Kitchen."), scenario=household,
        trajectory_stage=LinearTrajectoryStage(), sink=MemorySink(), planners=Planners(
            Backend.TRANSLATE_SOLVER, translator, task, FixedTimePlanner([3.0]), asks_llm_for_controller=False
        ),
    )
    assert outcome.status == "succeeded", outcome.reason
    assert outcome.stl == translated
    asked = translator.contexts[0]
    assert (asked.stl, asked.spec, asked.logical_spec) == (None, None, None)  # not rewritten after translation
    planned = task.contexts[0]
    assert planned.stl == translated and planned.spec == household.spec(translated)
    assert planned.logical_spec is not None and planned.sink is asked.sink and planned.deadline == asked.deadline
    with pytest.raises(FrozenInstanceError):
        planned.spec = None


async def test_run_plan_falls_back_when_the_llm_budget_is_spent(household, llm_client):
    script = StageScript(task=[SKIPS_KITCHEN])
    solver_task = FixedTaskPlanner([(3.5, 4.5), (0.5, 1.0)])
    planners = Planners(
        Backend.LLM, None, LlmTaskPlanner(), LlmTimePlanner(), asks_llm_for_controller=True,
        fallback=Planners(Backend.SOLVER, None, solver_task, FixedTimePlanner([3.0, 7.0]), asks_llm_for_controller=False),
    )
    stage = LinearTrajectoryStage()
    with ScriptedLlmServer(responder=script) as server:
        sink = MemorySink()
        outcome = await run_plan(
            PlanRequest(scenario="household", stl=SPEC, budgets=Budgets(task_tries=2)), scenario=household,
            llm_client=llm_client, llm_settings=FastStageSettings(server), trajectory_stage=stage,
            sink=sink, planners=planners,
        )
    assert stage.asks_llm_for_controller == [False]  # the fallback's policy, not the LLM backend's
    attempts = sink.attempts
    assert outcome.status == "succeeded", outcome.reason
    assert [(a.stage, a.backend, a.verdict) for a in attempts] == [
        ("task", "llm", "fail"), ("task", "llm", "fail"), ("task", "solver", "pass"), ("time", "solver", "pass"),
        ("trajectory", "reference", "pass"),
    ]
    assert attempts[2].solver_stats == {"nodes": 3} and attempts[2].llm_calls == 0
    assert len(solver_task.feedback_seen[0]) == 2  # the solver sees what the LLM got wrong
    assert_history_complete(outcome, attempts, server)


async def test_run_plan_solver_backend_without_stl_is_refused(household, llm_client):
    outcome = await run_plan(
        PlanRequest(scenario="household", instruction="Go to the Kitchen."), scenario=household,
        llm_client=llm_client, llm_settings=None, trajectory_stage=LinearTrajectoryStage(), sink=MemorySink(),
        planners=Planners(
            Backend.SOLVER, None, FixedTaskPlanner([(0.5, 1.0)]), FixedTimePlanner([3.0]), asks_llm_for_controller=False
        ),
    )
    assert outcome.status == "failed"
    assert outcome.reason.startswith("the solver backend needs an STL formula")
    assert outcome.attempts == 0 and outcome.best_attempt is None


def test_make_planners_unknown_backend_names_the_known_ones():
    with pytest.raises(PlanRefused, match="unknown backend 'gpt'; the backends are llm, solver, translate\\+solver"):
        make_planners("gpt")


async def test_untimed_mode_reproduces_the_authors_rejection_of_a_dwell(household, llm_client):
    dwell = "eventually[0,20](always[0,2](in(ExerciseRoom))) and eventually[0,30](in(RestRoom2))"
    script = StageScript(task=[waypoints_reply((5.0, 9.0), (5.0, 9.0), (8.5, 3.0))], time=[times_reply(3.0, 5.5, 9.0)])
    results = {}
    for mode in ("relaxed", "untimed"):
        with ScriptedLlmServer(responder=script) as server:
            sink = MemorySink()
            outcome = await run_request(
                PlanRequest(scenario="household", stl=dwell, backend="llm", budgets=Budgets(task_tries=1)),
                scenario=household, llm_client=llm_client, llm_settings=FastStageSettings(server),
                trajectory_stage=LinearTrajectoryStage(), sink=sink, logical_mode=mode,
            )
        results[mode] = outcome.status
    assert results == {"relaxed": "succeeded", "untimed": "failed"}


async def test_run_plan_llm_call_budget_bounds_retries_too(household, llm_client):
    script = StageScript(task=[ScriptedReply(status=503, content="down")])
    with ScriptedLlmServer(responder=script) as server:
        outcome, attempts = await plan(server, script, household, llm_client, budgets=Budgets(max_llm_calls=2))
    assert outcome.status == "failed"
    assert len(server.requests) == 2 == outcome.llm_calls  # the client would have tried 3 times
    assert_history_complete(outcome, attempts, server)


async def test_run_plan_solver_backend_plans_without_an_llm(household):
    sink = MemorySink()
    outcome = await run_request(
        PlanRequest(scenario="household", stl=SPEC, backend="solver"), scenario=household, llm_client=None,
        llm_settings=None, trajectory_stage=LinearTrajectoryStage(), sink=sink,
    )
    assert outcome.status == "succeeded", outcome.reason
    assert {a.backend for a in sink.attempts if a.stage in ("task", "time")} == {"solver"}
    assert outcome.llm_calls == 0


async def test_run_plan_llm_with_solver_fallback_repairs_after_the_llm_gives_up(household, llm_client):
    script = StageScript(task=[SKIPS_KITCHEN])
    with ScriptedLlmServer(responder=script) as server:
        sink = MemorySink()
        outcome = await run_request(
            PlanRequest(scenario="household", stl=SPEC, backend="llm", fallback="solver", budgets=Budgets(task_tries=1)),
            scenario=household, llm_client=llm_client, llm_settings=FastStageSettings(server),
            trajectory_stage=LinearTrajectoryStage(), sink=sink,
        )
    assert outcome.status == "succeeded", outcome.reason
    assert [(a.stage, a.backend) for a in sink.attempts][:2] == [("task", "llm"), ("task", "solver")]
    assert_history_complete(outcome, sink.attempts, server)


async def test_run_plan_answer_with_only_the_start_is_refused(household, llm_client):
    script = StageScript(task=[waypoints_reply((1.0, 3.0)), RIGHT_WAYPOINTS], time=[RIGHT_TIMES])
    with ScriptedLlmServer(responder=script) as server:
        outcome, attempts = await plan(server, script, household, llm_client)
    assert outcome.status == "succeeded", outcome.reason
    assert (attempts[0].verdict, attempts[0].parse_error) == ("error", "the answer has no waypoint besides the start")
    assert "the answer has no waypoint besides the start" in user_text(script.bodies["task"][1])


async def test_run_plan_a_trajectory_failing_with_clipped_controls_says_so(household, llm_client):
    flags = KinematicFlags(steps=70, v_exceeded=12, w_exceeded=3, worst_v=1.8, worst_w=1.2)
    script = StageScript(task=[RIGHT_WAYPOINTS], time=[RIGHT_TIMES])
    stage = LinearTrajectoryStage(fail_first=2, kinematic_flags=flags)
    with ScriptedLlmServer(responder=script) as server:
        outcome, attempts = await plan(
            server, script, household, llm_client, stage=stage, budgets=Budgets(restarts=1)
        )
    assert outcome.status == "failed"
    note = f"kinematic flags: {flags.describe()}. The controller asked for more than v_max / w_max allow"
    assert note in user_text(script.bodies["task"][1])  # the re-plan hears why
    assert note in outcome.reason and "stand-in failure" in outcome.reason
    final = attempts[outcome.best_attempt]
    assert (final.stage, final.kinematic_flags) == ("trajectory", flags)
    assert outcome.best_attempt == 2  # the first of two equally bad trajectories
    assert outcome.reason.endswith("(best attempt: #2, trajectory, rho -0.5)")
    assert_history_complete(outcome, attempts, server)


async def test_run_plan_solver_backends_never_ask_the_llm_for_a_controller(household, llm_client, tmp_path):
    from app.controller import ControllerStage, FileControllerCache

    stage = ControllerStage(FileControllerCache(tmp_path / "controllers"))  # LLM controllers allowed
    for request in (
        PlanRequest(scenario="household", stl=SPEC, backend="solver"),
        PlanRequest(scenario="household", stl=SPEC, backend="llm", fallback="solver", budgets=Budgets(task_tries=1)),
    ):
        script = StageScript(task=[SKIPS_KITCHEN])
        with ScriptedLlmServer(responder=script) as server:
            sink = MemorySink()
            outcome = await run_request(
                request, scenario=household, llm_client=llm_client, llm_settings=FastStageSettings(server),
                trajectory_stage=stage, sink=sink,
            )
        assert outcome.status == "succeeded", outcome.reason
        assert script.bodies["controller"] == []
        assert [(a.stage, a.backend) for a in sink.attempts][-2:] == [("controller", "reference"), ("trajectory", "reference")]


def test_trajectory_result_describe_adds_the_flags_only_when_controls_were_clipped():
    clipped = KinematicFlags(steps=10, w_exceeded=2, worst_v=0.9, worst_w=1.5)
    assert TrajectoryResult(passed=False, rho=-1.0, explanation="violated").describe() == "violated"
    assert TrajectoryResult(passed=True, rho=0.2, kinematic_flags=KinematicFlags(steps=10)).describe() is None
    assert TrajectoryResult(passed=True, rho=0.2, kinematic_flags=clipped).describe() == (
        "kinematic flags: 0/10 steps asked for |v| > v_max (worst 0.90 x v_max), "
        "2/10 asked for |w| > w_max (worst 1.50 x w_max); clipped"
    )
    failed = TrajectoryResult(passed=False, rho=-1.0, explanation="violated", kinematic_flags=clipped).describe()
    assert failed.startswith("violated\nkinematic flags: 0/10") and failed.endswith("the legs and the turns")
    crashed = TrajectoryResult(passed=False, reason="the controller raised", kinematic_flags=clipped).describe()
    assert crashed.startswith("the controller raised\nkinematic flags:") and "allow more time" not in crashed
