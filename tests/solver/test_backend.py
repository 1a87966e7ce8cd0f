"""The solver behind the cascade's stage interfaces: a whole plan offline, through the real trajectory stage."""

import asyncio
import threading
import time

import pytest
from pydantic import ValidationError

from app.contracts import MemorySink
from app.domain import SOLVER_MAX_EFFORT, Budgets, PlanRequest
from app.solver import SolverTaskPlanner, SolverTimePlanner
from tests.utils.planning import run_request

# unsatisfiable but for rho = 0 exactly, and not provably so: the solver searches until its budget ends
SEAM = (
    "eventually[0, 6] in(Bedroom) and always (in(Bedroom) implies eventually[0, 12] in(RestRoom2)) "
    "and always (in(RestRoom2) implies eventually[0, 20] in(Bedroom))"
)

pytestmark = pytest.mark.anyio


@pytest.fixture
def anyio_backend() -> str:
    return "asyncio"


@pytest.fixture(scope="module")
def controller_stage(tmp_path_factory):
    from app.controller import ControllerStage, FileControllerCache

    return ControllerStage(FileControllerCache(tmp_path_factory.mktemp("controllers")))


async def test_a_chip_plan_succeeds_offline_with_solver_attempts(chip, controller_stage):
    sink = MemorySink()
    request = PlanRequest(scenario="chip", stl="eventually in(goal2)", backend="solver")
    outcome = await run_request(
        request, scenario=chip, llm_client=None, llm_settings=None, trajectory_stage=controller_stage, sink=sink
    )
    assert outcome.status == "succeeded", outcome.reason
    assert outcome.rho >= 0 and outcome.llm_calls == 0
    stages = [(a.stage, a.backend, a.verdict) for a in sink.attempts]
    assert stages[:2] == [("task", "solver", "pass"), ("time", "solver", "pass")]
    assert stages[-1][0] == "trajectory" and stages[-1][2] == "pass"
    task = sink.attempts[0]
    assert task.solver_stats["status"] == "solved" and task.solver_stats["evaluations"] > 0
    assert task.calls == []


async def test_an_unsatisfiable_spec_fails_the_plan_with_the_proof(household, controller_stage):
    sink = MemorySink()
    request = PlanRequest(scenario="household", stl="eventually (in(Kitchen) and in(RestRoom))", backend="solver")
    outcome = await run_request(
        request, scenario=household, llm_client=None, llm_settings=None, trajectory_stage=controller_stage, sink=sink
    )
    assert outcome.status == "failed"
    assert "unsatisfiable" in outcome.reason and "Kitchen" in outcome.reason
    assert [(a.stage, a.verdict) for a in sink.attempts] == [("task", "error")]
    assert outcome.trajectory is None


async def test_the_plan_deadline_bounds_the_solver_and_its_message_says_so(household, controller_stage):
    request = PlanRequest(
        scenario="household", stl=SEAM, backend="solver", budgets=Budgets(deadline_s=2, solver_effort=10**5)
    )
    outcome = await run_request(
        request, scenario=household, llm_client=None, llm_settings=None, trajectory_stage=controller_stage,
        sink=MemorySink(),
    )
    assert outcome.status == "failed"
    assert "stopped at the caller's deadline" in outcome.reason
    assert "the deadline was the request's deadline_s of 2 s" in outcome.reason


async def test_the_request_sets_the_solver_effort_within_the_operator_maximum(household, controller_stage):
    with pytest.raises(ValidationError):
        Budgets(solver_effort=SOLVER_MAX_EFFORT + 1)
    sink = MemorySink()
    request = PlanRequest(scenario="household", stl=SEAM, backend="solver", budgets=Budgets(solver_effort=300))
    outcome = await run_request(
        request, scenario=household, llm_client=None, llm_settings=None, trajectory_stage=controller_stage, sink=sink,
    )
    assert outcome.status == "failed" and "effort budget of 300 units" in outcome.reason
    stats = sink.attempts[0].solver_stats
    assert stats["effort_budget"] == 300 and stats["stopped_by"] == "effort" and stats["effort_used"] >= 300


async def test_a_cancelled_solver_plan_is_cancelled_within_a_second(household, controller_stage, monkeypatch):
    from app.solver import _backend

    searched = threading.Event()
    real_solve = _backend.solve

    def solve_and_tell(*args, **kwargs):
        try:
            return real_solve(*args, **kwargs)
        finally:
            searched.set()

    monkeypatch.setattr(_backend, "solve", solve_and_tell)
    cancel = asyncio.Event()
    request = PlanRequest(
        scenario="household", stl=SEAM, backend="solver", budgets=Budgets(solver_effort=SOLVER_MAX_EFFORT, solver_wall_s=600)
    )
    plan = asyncio.ensure_future(run_request(
        request, scenario=household, llm_client=None, llm_settings=None, trajectory_stage=controller_stage,
        sink=MemorySink(), cancel_event=cancel,
    ))
    await asyncio.sleep(1.5)
    assert not searched.is_set() and not plan.done()  # the solver is still searching
    cancel.set()
    cancelled_at = time.monotonic()
    outcome = await plan
    assert outcome.status == "cancelled"
    assert time.monotonic() - cancelled_at < 1.0
    assert await asyncio.to_thread(searched.wait, 1.0 - (time.monotonic() - cancelled_at))  # the search stopped too


async def test_a_plan_that_waits_at_the_start_keeps_its_wait(household, controller_stage):
    # the robot must stay left of x = 1.5 for 4 s: the solver's plan begins with a wait at the start
    sink = MemorySink()
    request = PlanRequest(
        scenario="household", stl="always[0, 4] (x < 1.5) and eventually[0, 12] in(LivingRoom)", backend="solver"
    )
    outcome = await run_request(
        request, scenario=household, llm_client=None, llm_settings=None, trajectory_stage=controller_stage, sink=sink
    )
    assert outcome.status == "succeeded", outcome.reason
    # every waypoint keeps its time, the wait beside the start first (the stored timed waypoints may go
    # on with a hold to the spec's horizon when the plan ends before it)
    timed = [(p.x, p.y) for p in outcome.timed_waypoints]
    assert timed[: len(outcome.waypoints)] == [(p.x, p.y) for p in outcome.waypoints]
    wait = outcome.timed_waypoints[0]
    assert abs(wait.x - household.robot.start.x) < 0.01 and abs(wait.y - household.robot.start.y) < 0.01 and wait.t > 1
    assert [a.stage for a in sink.attempts if a.stage in ("task", "time")] == ["task", "time"]


async def test_the_task_stage_checks_the_plans_own_logical_spec(navigation):
    # The authors' bound dropping turns "charge for 3 s" into "stay at the charger for ever": no plan that
    # reaches G1 passes it. The solver must judge its paths by the plan's logical spec (here that one), so it
    # offers nothing rather than a path the cascade's logical verification will refuse.
    from app.contracts import AttemptRecorder, PlanContext
    from app.verification import logical_spec, logical_verification

    spec = navigation.spec("eventually in(G1)")
    contexts = {}
    for mode in ("relaxed", "untimed"):
        contexts[mode] = PlanContext(
            scenario=navigation, instruction=None, stl="eventually in(G1)", spec=spec, start=navigation.robot.start,
            budgets=Budgets(), sink=AttemptRecorder(MemorySink()), logical_spec=logical_spec(spec, mode),
        )
    relaxed = await SolverTaskPlanner(budget_s=5.0).plan_waypoints(contexts["relaxed"], [])
    assert relaxed.output, relaxed.parse_error
    assert not logical_verification(contexts["untimed"].logical_spec, navigation, navigation.robot.start, relaxed.output).passed
    untimed = await SolverTaskPlanner(budget_s=1.0).plan_waypoints(contexts["untimed"], [])
    assert untimed.output is None and untimed.give_up
    assert untimed.parse_error.startswith("solver: gave up")


async def test_the_time_stage_proposes_the_task_stages_times_when_they_plan_together(household):
    from app.contracts import AttemptRecorder, PlanContext
    from app.solver import solver_planners

    spec = household.spec("eventually[0,10](in(Kitchen))")
    context = PlanContext(
        scenario=household, instruction=None, stl="eventually[0,10](in(Kitchen))", spec=spec, start=household.robot.start,
        budgets=Budgets(), sink=AttemptRecorder(MemorySink()),
    )
    task_stage, time_stage = solver_planners()
    proposal = await task_stage.plan_waypoints(context, [])
    assert proposal.output, proposal.parse_error
    handed = await time_stage.plan_times(context, proposal.output, [])
    assert handed.solver_stats == {"status": "solved", "source": "task stage"} and handed.output
    assert [(p.x, p.y) for p in handed.output] == [(p.x, p.y) for p in proposal.output]
    searched = await SolverTimePlanner().plan_times(context, proposal.output, [])  # another plan's time stage
    assert "source" not in searched.solver_stats and searched.solver_stats["status"] == "solved"


@pytest.mark.parametrize(
    ("name", "stl"),
    [
        ("field", "eventually (in(Flag3) and eventually in(Meadow))"),
        pytest.param("warehouse", "eventually in(Dock)", marks=pytest.mark.slow),  # a long plan, 3 stage tries
    ],
)
async def test_a_plan_on_a_map_of_the_tests_succeeds_offline(name, stl, controller_stage):
    """A user's map (tests/solver/maps): polygon regions, the field's built-in robot limits, the
    warehouse's own (1.5 m/s, 2 rad/s)."""
    from tests.solver.test_maps import scenario_of

    scenario = scenario_of(name)
    sink = MemorySink()
    request = PlanRequest(scenario=name, stl=stl, backend="solver")
    outcome = await run_request(
        request, scenario=scenario, llm_client=None, llm_settings=None, trajectory_stage=controller_stage, sink=sink
    )
    assert outcome.status == "succeeded", outcome.reason
    assert outcome.rho >= 0 and outcome.llm_calls == 0
    assert [(a.stage, a.verdict) for a in sink.attempts][:2] == [("task", "pass"), ("time", "pass")]


async def test_a_give_up_reaches_the_report_in_the_solvers_own_words(household, controller_stage):
    """run_plan's reason carries what the solver tried and its effort; the evaluation report keeps a
    numbers-only account even when it leaves the row's text out."""
    from app.evaluation import PlanRecord
    from app.evaluation._metrics import plan_rows

    sink = MemorySink()
    request = PlanRequest(scenario="household", stl=SEAM, backend="solver", budgets=Budgets(solver_effort=400))
    outcome = await run_request(
        request, scenario=household, llm_client=None, llm_settings=None, trajectory_stage=controller_stage, sink=sink
    )
    assert outcome.status == "failed"
    assert "gave up at the effort budget of 400 units" in outcome.reason and "plans evaluated" in outcome.reason
    assert "best plan found has robustness" in outcome.reason
    record = PlanRecord(
        row_id="seam", scenario="household", difficulty="hard", plan_id="p", status=outcome.status,
        reason=outcome.reason, attempts=sink.attempts,
    )
    [row] = plan_rows([record], with_reasons=False)
    assert row.reason is None and row.failure_cause == "task: planner gave up"
    stats = sink.attempts[-1].solver_stats
    assert row.solver == (
        f"task: gave up at the effort budget, {stats['effort_used']} of 400 effort units, "
        f"{stats['evaluations']} plans evaluated, best rho {stats['best_rho']:g}"
    )
