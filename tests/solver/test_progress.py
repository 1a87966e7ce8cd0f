"""The solver's progress: the search reports its effort at every step, the stage adapters relay it (and the
tracking checks) from the solver's thread to the plan's sink."""

import pytest

from app.contracts import MemorySink
from app.domain import Budgets, PlanRequest
from app.solver import solve
from tests.utils.planning import SEAM, run_request

# a household spec the solver needs several search steps for
SEARCHED = (
    "eventually[0,4] (always[0,3] in(LivingRoom) and eventually[0,10] (in(ExerciseRoom) and "
    "eventually[0,4] in(MasterBedroom))) and always not in(RestRoom)"
)

pytestmark = pytest.mark.anyio


@pytest.fixture
def anyio_backend() -> str:
    return "asyncio"


class ProgressKeepingSink(MemorySink):
    def __init__(self) -> None:
        super().__init__()
        self.reports: list[tuple[str, dict]] = []

    async def progress(self, stage, data) -> None:
        self.reports.append((stage, data))


@pytest.fixture(scope="module")
def controller_stage(tmp_path_factory):
    from app.controller import ControllerStage, FileControllerCache

    return ControllerStage(FileControllerCache(tmp_path_factory.mktemp("controllers")))


async def test_the_search_reports_its_effort_at_every_step_also_on_a_plateau(household):
    reports = []
    result = solve(household.spec(SEAM), household, effort=3000, progress=reports.append)
    assert result.status == "gave_up"
    assert len(reports) >= result.stats["steps"] > 10
    used = [report["effort_used"] for report in reports]
    rhos = [report["best_rho"] for report in reports]
    assert used == sorted(used) and len(set(used)) == len(used) and used[-1] <= 3000
    assert rhos == sorted(rhos) and {report["effort_budget"] for report in reports} == {3000}


async def test_a_solver_plan_relays_search_and_tracking_progress_to_its_sink(household, controller_stage):
    sink = ProgressKeepingSink()
    request = PlanRequest(scenario="household", stl=SEARCHED, backend="solver", budgets=Budgets(solver_effort=20_000))
    outcome = await run_request(request, scenario=household, trajectory_stage=controller_stage, sink=sink)
    assert outcome.status == "succeeded", outcome.reason
    assert {stage for stage, _ in sink.reports} == {"task"}  # the time stage reuses the task stage's times
    phases = [data["phase"] for _, data in sink.reports]
    # a report the loop had not sent yet when a newer one came is skipped, but never the newest: a search
    # that ends between two turns of the loop may show no `search` report (the API test streams those)
    assert set(phases) <= {"search", "tracking"} and phases[-1] == "tracking"  # the accepted plan was tracked last
    assert all(data["effort_budget"] == 20_000 for _, data in sink.reports)
    used = [data["effort_used"] for _, data in sink.reports]
    assert used == sorted(used)
    assert sink.attempts[0].solver_stats["effort_used"] >= used[-1]
