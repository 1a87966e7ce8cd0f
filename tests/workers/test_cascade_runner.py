"""The default runner wired to the real cascade: the worker's glue (scenario folder, LLM configuration,
the sandbox setting, the database controller cache), with no LLM configured.

End-to-end runs through HTTP are the API's tests (tests/api/test_serve.py); these run the in-process
worker on both databases.
"""

import os

import pytest
from sqlalchemy import select

from app.controller import bubblewrap_available, sandbox_process
from app.core.config import Settings
from app.domain import PlanRequest
from app.storage import FINAL_STATUSES, Plan, PlanAttempt
from tests.utils.api_server import copy_scenario
from tests.storage.databases import add_plans
from workers import Worker
from app.composition import Configuration, cascade_runner
from tests.utils.planning import NO_LLM
from tests.utils.workers import FAST, KITCHEN, finished_plans, run_worker, run_worker_without_bubblewrap


@pytest.fixture(autouse=True)
def _no_llm_configured(monkeypatch):
    for name in list(os.environ):
        if name.startswith(("T3_LLM_", "T3_SANDBOX_", "T3_SCENARIOS_")):
            monkeypatch.delenv(name)


def _work(db, settings: Settings, timeout: float = 60) -> dict[str, Plan]:
    worker = Worker(db, settings, cascade_runner(Configuration.of(settings, NO_LLM), db))
    run_worker(worker, lambda: all(plan.status in FINAL_STATUSES for plan in finished_plans(db).values()), timeout=timeout)
    return finished_plans(db)


def _controller_isolation(db, plan_id: str) -> str:
    with db.read() as session:
        row = session.scalars(select(PlanAttempt).where(PlanAttempt.plan_id == plan_id, PlanAttempt.stage == "controller")).one()
    return row.data["parsed"]["verification"]["isolation"]


def test_cascade_runner_fails_plans_it_cannot_run_with_what_to_change(db, database_url):
    unknown, no_llm = add_plans(db, [
        PlanRequest(scenario="atlantis", stl="F[0,10] in(Kitchen)"),
        PlanRequest(scenario="household", instruction="go to the kitchen", backend="llm"),
    ])
    plans = _work(db, Settings(database_url=database_url, **FAST), timeout=30)
    assert plans[unknown].status == "failed" and "atlantis" in plans[unknown].reason
    assert plans[no_llm].status == "failed" and "T3_LLM_BASE_URL" in plans[no_llm].reason
    assert plans[no_llm].claims == 1


def test_cascade_runner_reads_scenarios_from_the_configured_folder(db, database_url, tmp_path):
    folder = copy_scenario(tmp_path / "scenarios", "household", "lab")
    lab, household = add_plans(db, [
        PlanRequest(scenario="lab", stl=KITCHEN, backend="solver"),
        PlanRequest(scenario="household", stl=KITCHEN, backend="solver"),
    ])
    plans = _work(db, Settings(database_url=database_url, scenarios_dir=folder, **FAST))
    assert plans[lab].status == "succeeded", plans[lab].reason
    assert plans[lab].rho >= 0 and plans[lab].llm_calls == 0
    assert plans[household].status == "failed" and "unknown scenario 'household'" in plans[household].reason


@pytest.mark.parametrize("mode", ["off", "auto"])
def test_cascade_runner_sandboxes_controllers_as_the_bubblewrap_setting_says(db, database_url, mode):
    (plan_id,) = add_plans(db, [PlanRequest(scenario="household", stl=KITCHEN, backend="solver")])
    plans = _work(db, Settings(database_url=database_url, sandbox_bubblewrap=mode, **FAST))
    assert plans[plan_id].status == "succeeded", plans[plan_id].reason
    with_bubblewrap = mode == "auto" and bubblewrap_available()[0]
    assert _controller_isolation(db, plan_id) == ("bubblewrap+" if with_bubblewrap else "") + "seccomp+rlimits"


@pytest.mark.parametrize("warm", [True, False])
def test_cascade_runner_forks_controller_runs_from_a_warm_sandbox_as_the_setting_says(db, database_url, warm):
    sandbox_process._close_servers()  # earlier tests' servers
    (plan_id,) = add_plans(db, [PlanRequest(scenario="household", stl=KITCHEN, backend="solver")])
    plans = _work(db, Settings(database_url=database_url, sandbox_bubblewrap="off", sandbox_warm=warm, **FAST))
    assert plans[plan_id].status == "succeeded", plans[plan_id].reason
    assert bool(sandbox_process.warm_server_pids()) is warm


@pytest.mark.timeout(90)
def test_t3_worker_with_bubblewrap_required_and_none_on_path_fails_the_plan_saying_so(tmp_path):
    """T3_SANDBOX_BUBBLEWRAP=require reaches the sandbox: with no `bwrap` to find, no controller runs."""
    plan = run_worker_without_bubblewrap(tmp_path)
    assert "bubblewrap is required" in plan.reason and "not installed" in plan.reason
    assert plan.claims == 1  # a configuration the plan cannot run under is an outcome, not a crash to retry


def test_sandbox_bubblewrap_setting_refuses_an_unknown_mode(monkeypatch):
    monkeypatch.setenv("T3_SANDBOX_BUBBLEWRAP", "sometimes")
    with pytest.raises(ValueError, match="sandbox_bubblewrap"):
        Settings()
    monkeypatch.setenv("T3_SANDBOX_BUBBLEWRAP", "require")
    assert Settings().sandbox_bubblewrap == "require"
