"""The trajectory stage end to end: scripted LLM over real HTTP, sandbox, case library, cache, final check."""

import json
from dataclasses import replace
from pathlib import Path

import pytest

from app.contracts import AttemptRecorder, MemorySink, PlanContext
from app.controller import ControllerStage, FileControllerCache, SandboxSettings
from app.robot import reference_code
from app.composition import make_planners
from app.domain import Backend, Budgets, Pose, TimedWaypoint
from app.llm import LlmClient, LlmSettings
from app.llm.testing import ScriptedLlmServer
from app.scenarios import load_scenario
from tests.utils.planning import run_request

pytestmark = pytest.mark.anyio

CONTROLLERS = Path(__file__).parent / "controllers"
STL = "eventually[0, 2.5] always[0, 1] in(LivingRoom) and eventually[3, 6] in(Kitchen)"
# After the start (1, 3): the LivingRoom from 1.5 s to 2.5 s, then the Kitchen at 5 s.
WAYPOINTS = [TimedWaypoint(x=3.5, y=4.5, t=1.5), TimedWaypoint(x=3.5, y=4.5, t=2.5), TimedWaypoint(x=0.5, y=1.0, t=5.0)]


@pytest.fixture
def anyio_backend() -> str:
    return "asyncio"


def fenced(code: str) -> str:
    return f"Here is the controller.\n\n```python\n{code}```\n"


def context(llm_client=None, server=None, **budgets) -> tuple[PlanContext, MemorySink]:
    """A plan's context on the household robot, and the sink its attempts arrive in."""
    scenario = load_scenario("household")
    settings = LlmSettings(base_url=server.base_url, model="scripted", max_retries=0) if server else None
    memory = MemorySink()
    ctx = PlanContext(
        scenario=scenario, instruction=None, stl=STL, spec=scenario.spec(STL), start=Pose(x=1, y=3, theta=1.0),
        budgets=Budgets(**budgets), sink=AttemptRecorder(memory), llm_client=llm_client, llm_settings=settings,
    )
    return ctx, memory


def stage(tmp_path) -> ControllerStage:
    return ControllerStage(FileControllerCache(tmp_path / "controllers"), SandboxSettings(wall_s=10))


def attempts(memory: MemorySink) -> list[tuple[str, str, str]]:
    return [(a.stage, a.backend, a.verdict) for a in memory.attempts]


async def test_without_an_llm_the_verified_reference_drives_the_plan(tmp_path):
    ctx, memory = context()
    result = await stage(tmp_path).run(ctx, WAYPOINTS, asks_llm_for_controller=True)
    assert result.passed, result.explanation or result.reason
    assert result.rho > 0
    assert attempts(memory) == [("controller", "reference", "pass"), ("trajectory", "reference", "pass")]
    assert result.trajectory[0].t == 0 and (result.trajectory[0].x, result.trajectory[0].y) == (1, 3)
    assert memory.attempts[0].parsed["code"] == reference_code()


async def test_the_reference_is_verified_once_per_stage_and_a_plan_reusing_it_says_so(tmp_path):
    shared = stage(tmp_path)
    first_ctx, first = context()
    await shared.run(first_ctx, WAYPOINTS, asks_llm_for_controller=False)
    second_ctx, second = context()
    result = await shared.run(second_ctx, WAYPOINTS, asks_llm_for_controller=False)
    assert result.passed and result.controller_source == "reference"
    verified, reused = first.attempts[0], second.attempts[0]
    assert "reused_verification" not in verified.parsed and "not re-run" not in verified.explanation
    assert reused.verdict == "pass" and reused.rho == verified.rho
    assert reused.parsed["reused_verification"]["scope"] == "once per process for this robot and map"
    assert "verified once per process" in reused.explanation and "not re-run for this plan" in reused.explanation
    assert reused.parsed["verification"] == verified.parsed["verification"]
    # Another stage (another worker process) verifies afresh.
    other_ctx, other = context()
    await stage(tmp_path).run(other_ctx, WAYPOINTS, asks_llm_for_controller=False)
    assert "reused_verification" not in other.attempts[0].parsed


async def test_a_wrong_controller_is_refused_with_its_failing_cases_then_a_right_one_is_cached(tmp_path):
    wrong = (CONTROLLERS / "sign_error_w.py").read_text()
    with ScriptedLlmServer([fenced(wrong), fenced(reference_code())]) as server:
        async with LlmClient() as client:
            ctx, memory = context(client, server)
            result = await stage(tmp_path).run(ctx, WAYPOINTS, asks_llm_for_controller=True)
        assert result.passed, result.explanation or result.reason
        assert len(server.requests) == 2
        first, second = (request["messages"][-1]["content"] for request in server.requests)
        assert "Your previous controller was refused" not in first
        assert "Your previous controller was refused" in second
        assert server.requests[1]["messages"][-2] == {"role": "assistant", "content": fenced(wrong).strip()}
        assert "Case facing_away_start (starts facing the opposite way" in second
        assert "fails at t = " in second or "fails everywhere" in second
    assert attempts(memory) == [("controller", "llm", "fail"), ("controller", "llm", "pass"), ("trajectory", "llm", "pass")]
    refused = memory.attempts[0]
    assert refused.rho < 0 and refused.llm_calls == 1 and refused.parsed["code"] == wrong
    assert refused.parsed["verification"]["summary"].endswith("cases passed")

    # A later plan for the same robot model, in a new process (a new stage on the same folder): no LLM call.
    with ScriptedLlmServer([]) as server:
        async with LlmClient() as client:
            again, again_memory = context(client, server)
            result = await stage(tmp_path).run(again, WAYPOINTS, asks_llm_for_controller=True)
        assert server.requests == []
    assert result.passed
    assert attempts(again_memory) == [("controller", "cache", "pass"), ("trajectory", "cache", "pass")]


async def test_the_third_try_goes_on_with_every_earlier_reply_and_refusal(tmp_path):
    """Try 3 reads try 1's reasoning and code and the refusals of tries 1 and 2; a very long reply comes back
    by its head and its tail (the code block), saying how much of it was left out."""
    codes = [(CONTROLLERS / f"{name}.py").read_text() for name in ("sign_error_w", "ignores_deadlines", "naive")]
    long_reasoning = "REASONING-TRY-2: " + "I check every deadline of every case once more. " * 300
    replies = [
        f"REASONING-TRY-1: the turn rate follows the heading error.\n\n```python\n{codes[0]}```\n",
        f"{long_reasoning}\n\n```python\n{codes[1]}```\n",
        f"REASONING-TRY-3: drive straight at each waypoint.\n\n```python\n{codes[2]}```\n",
    ]
    with ScriptedLlmServer(replies) as server:
        async with LlmClient() as client:
            ctx, memory = context(client, server)
            result = await stage(tmp_path).run(ctx, WAYPOINTS, asks_llm_for_controller=True)
    assert result.passed and result.controller_source == "reference"  # no LLM controller passed
    assert attempts(memory) == [("controller", "llm", "fail")] * 3 + [
        ("controller", "reference", "pass"), ("trajectory", "reference", "pass"),
    ]
    third = server.requests[2]["messages"]
    assert [m["role"] for m in third] == ["system", "user", "assistant", "user", "assistant", "user"]
    assert third[2]["content"] == replies[0].strip()  # try 1's reasoning and code, whole
    assert "Your previous controller was refused" in third[3]["content"]
    assert memory.attempts[0].explanation.strip() in third[3]["content"]
    assert memory.attempts[1].explanation.strip() in third[5]["content"]
    assert memory.attempts[0].explanation != memory.attempts[1].explanation
    shortened = third[4]["content"]
    left_out = len(replies[1].strip()) - 1500 - 6000
    assert shortened.startswith("REASONING-TRY-2: ") and f"\n[... {left_out} characters left out ...]\n" in shortened
    assert shortened.endswith(f"```python\n{codes[1]}```")  # the code block came back whole
    assert "REASONING-TRY-3" not in str(third)


async def test_controller_tries_run_out_and_the_verified_reference_drives_the_plan(tmp_path):
    wrong = fenced((CONTROLLERS / "ignores_deadlines.py").read_text())
    with ScriptedLlmServer([wrong, "I cannot write code today."]) as server:
        async with LlmClient() as client:
            ctx, memory = context(client, server, controller_tries=2)
            result = await stage(tmp_path).run(ctx, WAYPOINTS, asks_llm_for_controller=True)
        assert len(server.requests) == 2
        assert "Case long_leg_full_speed (9 m straight" in server.requests[1]["messages"][-1]["content"]
    assert result.passed and result.controller_source == "reference"
    assert attempts(memory) == [
        ("controller", "llm", "fail"), ("controller", "llm", "error"),
        ("controller", "reference", "pass"), ("trajectory", "reference", "pass"),
    ]
    assert memory.attempts[1].parse_error == "the reply contained no ```python code block with a Controller class"
    assert FileControllerCache(tmp_path / "controllers").folder.exists() is False  # no LLM controller cached


async def test_the_llm_call_budget_is_respected_and_the_reference_takes_over(tmp_path):
    wrong = fenced((CONTROLLERS / "sign_error_w.py").read_text())
    with ScriptedLlmServer([wrong, wrong]) as server:
        async with LlmClient() as client:
            fallback, fallback_memory = context(client, server, max_llm_calls=1)
            result = await stage(tmp_path).run(fallback, WAYPOINTS, asks_llm_for_controller=True)
        assert len(server.requests) == 1
    assert result.passed
    assert attempts(fallback_memory) == [
        ("controller", "llm", "fail"), ("controller", "llm", "error"),
        ("controller", "reference", "pass"), ("trajectory", "reference", "pass"),
    ]
    # the try that could not be asked says why the reference controller drives the plan
    assert fallback_memory.attempts[1].parse_error == "the plan's LLM call budget (1 calls) is spent"


async def test_a_final_trajectory_that_violates_the_spec_goes_back_with_the_reason(tmp_path):
    late = [TimedWaypoint(x=3.5, y=4.5, t=1.5), TimedWaypoint(x=3.5, y=4.5, t=2.5), TimedWaypoint(x=0.5, y=1.0, t=8.0)]
    ctx, memory = context()
    # the Kitchen at 8 s misses eventually[3, 6]
    result = await stage(tmp_path).run(ctx, late, asks_llm_for_controller=True)
    assert not result.passed
    assert result.rho < 0
    assert "eventually[3, 6] (in(Kitchen)) fails everywhere in its window" in result.explanation
    assert attempts(memory)[-1] == ("trajectory", "reference", "fail")
    assert len(memory.attempts[-1].parsed) == len(result.trajectory)


async def whole_plan(tmp_path, stl, controller, waypoints, times, **request):
    """One plan through the cascade on a scripted LLM: `controller(prompt)` writes the controller's code, the
    task and time planners answer `waypoints` and `times`. Returns the outcome and the sink."""
    from tests.utils.planning import run_request
    from app.domain import PlanRequest

    def responder(body):
        text = "\n".join(message["content"] for message in body["messages"])
        if "You write Python controllers" in text:
            return fenced(controller(text))
        if "You are the task planner" in text:
            return json.dumps({"waypoints": waypoints})
        if "You are the time planner" in text:
            return json.dumps({"times": times})
        raise AssertionError(text[:200])

    with ScriptedLlmServer(responder=responder) as server:
        async with LlmClient() as client:
            sink = MemorySink()
            outcome = await run_request(
                PlanRequest(scenario="household", stl=stl, start=Pose(x=1, y=3, theta=1.0), **request),
                scenario=load_scenario("household"), llm_client=client,
                llm_settings=LlmSettings(base_url=server.base_url, model="scripted", max_retries=0),
                trajectory_stage=stage(tmp_path), sink=sink,
            )
    return outcome, sink


async def test_a_whole_plan_through_the_cascade_uses_the_llm_controller_after_one_refusal(tmp_path):
    def controller(prompt):
        refused_before = "Your previous controller was refused" in prompt
        return reference_code() if refused_before else (CONTROLLERS / "naive.py").read_text()

    outcome, sink = await whole_plan(tmp_path, STL, controller, [[3.5, 4.5], [3.5, 4.5], [0.5, 1.0]], [1.5, 2.5, 5.0])
    assert outcome.status == "succeeded", outcome.reason
    assert outcome.rho >= 0 and outcome.trajectory
    stages = [(a.stage, a.backend, a.verdict) for a in sink.attempts]
    assert stages[-3:] == [("controller", "llm", "fail"), ("controller", "llm", "pass"), ("trajectory", "llm", "pass")]
    assert [a.index for a in sink.attempts] == list(range(len(sink.attempts)))


# The reference, asking for twice a limit whenever it uses the full one: clipped, these are its own controls.
OVER_ASKING = reference_code() + '''

_Reference = Controller


class Controller:
    def __init__(self, v_max, w_max, dt):
        self.inner = _Reference(v_max, w_max, dt)
        self.v_max, self.w_max = v_max, w_max

    def control(self, state, t, waypoints):
        v, w = self.inner.control(state, t, waypoints)
        v = 2 * v if abs(v) >= self.v_max else v
        w = 2 * w if abs(w) >= self.w_max else w
        return v, w
'''
# The Kitchen behind the robot (it faces 1 rad) at 2.9 m/s: the turn makes it late, at full turn rate.
KITCHEN_AT_ONCE = "eventually[0, 0.7] in(Kitchen)"
TIGHT = [TimedWaypoint(x=0.5, y=1.0, t=0.7)]


@pytest.mark.parametrize(("backend", "asked"), [(Backend.LLM, 1), (Backend.SOLVER, 0), (Backend.TRANSLATE_SOLVER, 0)])
async def test_only_the_llm_backend_asks_the_llm_for_a_controller(tmp_path, backend, asked):
    policy = make_planners(backend).asks_llm_for_controller  # the composition root's choice for the backend
    with ScriptedLlmServer(responder=lambda body: fenced(reference_code())) as server:
        async with LlmClient() as client:
            ctx, memory = context(client, server)
            result = await stage(tmp_path).run(ctx, WAYPOINTS, asks_llm_for_controller=policy)
        assert len(server.requests) == asked
    assert result.passed, result.explanation or result.reason
    source = "llm" if asked else "reference"
    assert attempts(memory) == [("controller", source, "pass"), ("trajectory", source, "pass")]


async def test_a_solver_plan_reuses_a_cached_controller(tmp_path):
    with ScriptedLlmServer([fenced(OVER_ASKING)]) as server:
        async with LlmClient() as client:
            await stage(tmp_path).run(context(client, server)[0], WAYPOINTS, asks_llm_for_controller=True)  # caches it
            ctx, memory = context(client, server)
            result = await stage(tmp_path).run(ctx, WAYPOINTS, asks_llm_for_controller=False)  # a solver plan
        assert len(server.requests) == 1
    assert result.passed
    assert attempts(memory) == [("controller", "cache", "pass"), ("trajectory", "cache", "pass")]


async def test_clipped_controls_are_flagged_and_the_clipped_trajectory_is_what_is_judged(tmp_path):
    with ScriptedLlmServer([fenced(OVER_ASKING)]) as server:
        async with LlmClient() as client:
            ctx, memory = context(client, server)
            result = await stage(tmp_path).run(ctx, WAYPOINTS, asks_llm_for_controller=True)
    reference_ctx, _ = context()
    reference = await stage(tmp_path / "reference").run(reference_ctx, WAYPOINTS, asks_llm_for_controller=False)
    assert attempts(memory) == [("controller", "llm", "pass"), ("trajectory", "llm", "pass")]
    # Our simulator clipped every request, so the robot did what the reference does: feasible, and judged as such.
    assert result.passed and result.rho == reference.rho
    assert result.trajectory == reference.trajectory
    flags = result.kinematic_flags
    assert flags.w_exceeded > 0 and flags.worst_w == pytest.approx(2.0) and flags.steps == len(result.trajectory) - 1
    assert not reference.kinematic_flags.any and reference.describe() is None
    final = memory.attempts[-1]
    assert final.kinematic_flags == flags and final.solver_stats is None
    assert final.explanation == result.describe() == f"kinematic flags: {flags.describe()}"
    assert f"{flags.w_exceeded}/{flags.steps} asked for |w| > w_max (worst 2.00 x w_max); clipped" in final.explanation


async def test_a_violated_trajectory_with_clipped_controls_says_the_timing_asks_too_much(tmp_path):
    with ScriptedLlmServer([fenced(OVER_ASKING)]) as server:
        async with LlmClient() as client:
            ctx, memory = context(client, server)
            ctx = replace(ctx, spec=ctx.scenario.spec(KITCHEN_AT_ONCE))
            result = await stage(tmp_path).run(ctx, TIGHT, asks_llm_for_controller=True)
    assert not result.passed and result.rho < 0
    flags = result.kinematic_flags
    assert flags.w_exceeded > 0
    text = result.describe()
    assert text.startswith(result.explanation) and "eventually[0, 0.7] (in(Kitchen))" in result.explanation
    assert f"kinematic flags: {flags.describe()}. The controller asked for more than v_max / w_max allow" in text
    assert text.endswith("allow more time for the legs and the turns")
    final = memory.attempts[-1]
    assert (final.stage, final.verdict, final.kinematic_flags, final.explanation) == ("trajectory", "fail", flags, text)


async def test_a_plan_failing_on_clipped_controls_names_the_flags_in_its_reason(tmp_path):
    outcome, sink = await whole_plan(
        tmp_path, KITCHEN_AT_ONCE, lambda prompt: OVER_ASKING, [[0.5, 1.0]], [0.7], budgets=Budgets(restarts=0)
    )
    assert outcome.status == "failed"
    assert [(a.stage, a.verdict) for a in sink.attempts][-2:] == [("controller", "pass"), ("trajectory", "fail")]
    final = sink.attempts[outcome.best_attempt]
    assert final.stage == "trajectory" and final.kinematic_flags.w_exceeded > 0
    assert outcome.reason.startswith("the final trajectory failed after 0 restart(s) at the task planner: violated")
    assert f"kinematic flags: {final.kinematic_flags.describe()}" in outcome.reason
    assert outcome.reason.endswith(f"(best attempt: #{final.index}, trajectory, rho {final.rho:.3g})")
    assert outcome.explanation == final.explanation and outcome.rho == final.rho


async def test_a_plan_whose_trajectory_needed_clipped_controls_succeeds_and_says_so(tmp_path):
    outcome, sink = await whole_plan(
        tmp_path, STL, lambda prompt: OVER_ASKING, [[3.5, 4.5], [3.5, 4.5], [0.5, 1.0]], [1.5, 2.5, 5.0]
    )
    assert outcome.status == "succeeded", outcome.reason
    final = sink.attempts[outcome.best_attempt]
    assert (final.stage, final.verdict, outcome.best_attempt) == ("trajectory", "pass", len(sink.attempts) - 1)
    assert final.kinematic_flags.any and outcome.rho == final.rho >= 0
    assert outcome.explanation == final.explanation == f"kinematic flags: {final.kinematic_flags.describe()}"
