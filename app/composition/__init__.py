"""The composition root: reads the configuration once per process, decides each request's backend in one
function, and builds the runner, planners and trajectory stage that `t3 serve`, `t3 worker`, `t3 plan`
and `t3 eval` run with.

    configuration = load_configuration()
    planners = planners_for(request, configuration.llm)       # or PlanRefused: what to configure or send
    runner = cascade_runner(configuration, database)           # a worker's PlanRunner
    app = api_app(configuration, database)                     # the API, with the same backend rule
"""

from app.composition.backend import choose_backend, llm_stages, make_planners, planners_for
from app.composition.configuration import Configuration, load_configuration
from app.composition.runner import (
    DEFAULT_RUNNER,
    CascadeRunner,
    RunnerFactory,
    RunnerNotFound,
    cascade_runner,
    load_runner_factory,
    trajectory_stage,
)
from app.composition.web import api_app

__all__ = [
    "DEFAULT_RUNNER",
    "CascadeRunner",
    "Configuration",
    "RunnerFactory",
    "RunnerNotFound",
    "api_app",
    "cascade_runner",
    "choose_backend",
    "llm_stages",
    "load_configuration",
    "load_runner_factory",
    "make_planners",
    "planners_for",
    "trajectory_stage",
]
