"""Checks a plan request passes before it is queued, and the choice of backend that will run it.

Everything that can be known at submission is checked here, so a queued plan never fails for a reason
the client could have been told at once: the scenario exists, the STL parses over its regions, there
is something to plan from, and a backend that can run it is configured.
"""

import math
from collections.abc import Callable

from app.api.catalog import ScenarioCatalog
from app.api.problems import Problem
from app.contracts import PlanRefused
from app.core.config import Settings
from app.domain import Backend, PlanRequest
from app.scenarios import UnknownScenario
from app.stl import Formula, StlSyntaxError, horizon


def check_plan_request(request: PlanRequest, scenarios: ScenarioCatalog, settings: Settings) -> None:
    """Raise a 422 `Problem` naming what is wrong with the request (scenario, STL, start, budgets,
    nothing to plan)."""

    if not (request.instruction or "").strip() and not (request.stl or "").strip():
        raise Problem(
            422,
            "nothing-to-plan",
            "Give an `instruction` (natural language), an `stl` formula, or both.",
            title="Nothing to plan",
        )
    try:
        scenario = scenarios.get(request.scenario)
    except UnknownScenario as exc:
        raise Problem(422, "unknown-scenario", exc.message, title="Unknown scenario", field="scenario") from None
    _check_budgets(request, settings)
    bounds = scenario.bounds
    start = request.start
    if start is not None and not (bounds.x_min <= start.x <= bounds.x_max and bounds.y_min <= start.y <= bounds.y_max):
        raise Problem(
            422,
            "start-outside-bounds",
            f"The start ({start.x:g}, {start.y:g}) lies outside the map bounds of scenario {scenario.name!r}: "
            f"x in [{bounds.x_min:g}, {bounds.x_max:g}], y in [{bounds.y_min:g}, {bounds.y_max:g}].",
            title="Start outside the map",
            field="start",
            bounds=bounds.as_dict(),
        )
    if request.stl is not None and request.stl.strip():
        try:
            spec = scenario.spec(request.stl)
        except StlSyntaxError as exc:
            raise Problem(
                422,
                "stl-syntax-error",
                f"The STL formula does not parse: {exc.message} (column {exc.column}).",
                title="STL syntax error",
                field="stl",
                column=exc.column,
                caret=caret_text(exc.text, exc.column),
            ) from None
        _check_horizon(spec, settings)


def _check_horizon(spec: Formula, settings: Settings) -> None:
    """A plan is judged on the robot held to the spec's horizon: one longer than the operator's cap would
    make trajectories (and plan documents) too long to verify or store."""
    looks = horizon(spec)
    if looks > settings.max_horizon_s:
        raise Problem(
            422,
            "horizon-too-long",
            f"The STL formula looks {looks:g} s ahead, more than this service plans for ({settings.max_horizon_s:g} s, "
            "set by the operator as T3_MAX_HORIZON_S): shorten its time windows.",
            title="Specification horizon too long",
            field="stl",
            horizon_s=looks if math.isfinite(looks) else None,
        )


def _check_budgets(request: PlanRequest, settings: Settings) -> None:
    budgets = request.budgets
    maxima = {
        "translation_tries": ("max_stage_tries", settings.max_stage_tries),
        "task_tries": ("max_stage_tries", settings.max_stage_tries),
        "time_tries": ("max_stage_tries", settings.max_stage_tries),
        "controller_tries": ("max_stage_tries", settings.max_stage_tries),
        "restarts": ("max_restarts", settings.max_restarts),
        "max_llm_calls": ("max_llm_calls", settings.max_llm_calls),
        "deadline_s": ("max_deadline_s", settings.max_deadline_s),
    }
    for budget, (setting, maximum) in maxima.items():
        asked = getattr(budgets, budget)
        if asked > maximum:
            raise Problem(
                422,
                "budget-over-maximum",
                f"budgets.{budget} = {asked:g} is more than this service allows ({maximum:g}, set by the "
                f"operator as T3_{setting.upper()}).",
                title="Budget over the operator's maximum",
                field=f"budgets.{budget}",
                maximum=maximum,
                setting=f"T3_{setting.upper()}",
            )


def caret_text(text: str, column: int) -> str:
    """The formula on one line and a caret under `column` (1-based)."""
    line = text.replace("\n", " ").replace("\t", " ")
    return f"{line}\n{' ' * (column - 1)}^"


def resolve_backend(request: PlanRequest, choose_backend: Callable[[PlanRequest], Backend]) -> Backend:
    """The backend the plan will run on (the composition root's rule), its refusal as a `Problem`."""
    try:
        return choose_backend(request)
    except PlanRefused as refused:
        extra = {"stage": refused.stage} if refused.stage else {}
        field = {"field": "stl"} if refused.code == "stl-required" else {}
        raise Problem(refused.status, refused.code, refused.message, title=_REFUSAL_TITLES.get(refused.code), **field, **extra) from None


_REFUSAL_TITLES = {"stl-required": "STL formula required", "llm-not-configured": "LLM not configured"}
