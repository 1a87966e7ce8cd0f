"""The cascade as the worker's `PlanRunner`, and the trajectory stage every entry point runs with.

Scenarios are the version each plan was admitted on (`app.storage.scenarios.plan_scenario`: a user's from
the database, a built-in from `T3_SCENARIOS_DIR`), LLM endpoints from `T3_LLM_*`, the controller sandbox's
bubblewrap mode from `T3_SANDBOX_BUBBLEWRAP`: all through one `Configuration`. Every plan a runner runs on
one event loop shares one `LlmClient` (its connections and what it learned about each endpoint). Verified controllers are
cached in the database when there is one (so every worker process reuses them), else in files under
`T3_DATA_DIR` (`file_controller_cache`).
"""

from __future__ import annotations

import asyncio
import importlib
from collections.abc import Callable

from app.cascade import run_plan
from app.composition.backend import planners_for
from app.composition.configuration import Configuration
from app.contracts import ControllerCache, PlanRefused
from app.controller import ControllerStage, FileControllerCache
from app.domain import AttemptSink, PlanOutcome
from app.llm import LlmClient
from app.scenarios import Scenario, ScenarioError
from app.storage import ClaimedPlan, Database, DatabaseControllerCache
from app.storage.scenarios import plan_scenario
from workers import PlanRunner


def trajectory_stage(configuration: Configuration, cache: ControllerCache) -> ControllerStage:
    """The trajectory stage with the configured sandbox, reusing the controllers in `cache`."""
    return ControllerStage(cache=cache, sandbox=configuration.sandbox)


def file_controller_cache(configuration: Configuration) -> FileControllerCache:
    """The controllers a process without a database (`t3 plan`) keeps: files in the configured data folder."""
    return FileControllerCache(configuration.service.data_dir / "controllers")


class CascadeRunner:
    """Runs a claimed plan through the cascade on the planners its request's backend names.

    Its plans share one LLM client per event loop (a worker process has one), made at the first plan:
    the structured-output mode, parameters and token limits learned on an endpoint serve every later
    plan, and its connections stay open between them. The worker closes it (`aclose`) when it stops.
    """

    def __init__(self, configuration: Configuration, db: Database) -> None:
        self._configuration = configuration
        self._db = db
        self._trajectory_stage = trajectory_stage(configuration, DatabaseControllerCache(db))
        self._llm_client: LlmClient | None = None
        self._llm_loop: asyncio.AbstractEventLoop | None = None

    def llm_client(self) -> LlmClient:
        """The LLM client of the running event loop's plans (a new one on another loop, or once closed)."""
        loop = asyncio.get_running_loop()
        if self._llm_client is None or self._llm_loop is not loop or self._llm_client.closed:
            self._llm_client, self._llm_loop = LlmClient.from_settings(self._configuration.llm), loop
        return self._llm_client

    async def aclose(self) -> None:
        """Close the LLM client's connections (the worker calls this when it stops)."""
        if self._llm_client is not None and self._llm_loop is asyncio.get_running_loop():
            await self._llm_client.aclose()
        self._llm_client = self._llm_loop = None

    def _scenario_of(self, plan: ClaimedPlan) -> Scenario:
        """The scenario version the plan was admitted on: a user's from the database, a built-in from the folder."""
        with self._db.read() as session:
            resolved = plan_scenario(session, plan.lease.plan_id, folder=self._configuration.service.scenarios_dir)
        assert resolved is not None  # claimed, so it exists
        return resolved.scenario

    async def __call__(self, plan: ClaimedPlan, *, sink: AttemptSink, cancel_event: asyncio.Event) -> PlanOutcome:
        request = plan.request
        llm = self._configuration.llm
        try:
            scenario = await asyncio.to_thread(self._scenario_of, plan)
            planners = planners_for(request, llm)
        except (ScenarioError, PlanRefused) as exc:
            return PlanOutcome(status="failed", reason=str(exc))
        return await run_plan(
            request, scenario=scenario, planners=planners, trajectory_stage=self._trajectory_stage, sink=sink,
            llm_client=self.llm_client(), llm_settings=llm, cancel_event=cancel_event,
        )


def cascade_runner(configuration: Configuration, db: Database) -> CascadeRunner:
    """The runner `t3 worker`, `t3 serve` and `t3 eval` use unless `--runner` names another factory."""
    return CascadeRunner(configuration, db)


RunnerFactory = Callable[[Configuration, Database], PlanRunner]

DEFAULT_RUNNER = "app.composition.runner:cascade_runner"


class RunnerNotFound(ValueError):
    """`--runner` names nothing importable."""


def load_runner_factory(spec: str) -> RunnerFactory:
    """The factory `spec` ("package.module:name") names: `factory(configuration, db) -> PlanRunner`."""
    module_name, _, attribute = spec.partition(":")
    if not module_name or not attribute:
        raise RunnerNotFound(f"runner {spec!r}: expected 'package.module:factory'")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise RunnerNotFound(f"runner {spec!r}: cannot import {module_name}: {exc}") from exc
    try:
        return getattr(module, attribute)
    except AttributeError:
        raise RunnerNotFound(f"runner {spec!r}: {module_name} has no {attribute!r}") from None
