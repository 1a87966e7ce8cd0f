"""Checks a plan request passes before it is queued, and the choice of backend that will run it.

Everything that can be known at submission is checked here, so a queued plan never fails for a reason
the client could have been told at once: the scenario exists, there is something to plan from, the
request passes `app.admission` (budgets, start, the STL parses over its regions, its horizon,
it depends on the robot), and a backend that can run it is configured.
"""

from collections.abc import Callable
from typing import Any

from app.api.catalog import ScenarioCatalog
from app.api.problems import Problem
from app.contracts import PlanRefused
from app.admission import Inadmissible, admit
from app.core.config import Settings
from app.domain import Backend, PlanRequest
from app.scenarios import UnknownScenario
from app.stl import StlSyntaxError
from app.storage.scenarios import ResolvedScenario


def check_plan_request(
    request: PlanRequest, scenarios: ScenarioCatalog, settings: Settings, *, owner_key_id: str | None = None
) -> ResolvedScenario:
    """The scenario the request plans on (a built-in, or the caller's own at its newest version), or a 422
    `Problem` naming what is wrong with the request (scenario, STL, start, budgets, a formula that does not
    depend on the robot, nothing to plan): `app.admission`'s checks, which `t3 plan` runs too."""

    if not (request.instruction or "").strip() and not (request.stl or "").strip():
        raise Problem(
            422,
            "nothing-to-plan",
            "Give an `instruction` (natural language), an `stl` formula, or both.",
            title="Nothing to plan",
        )
    try:
        resolved = scenarios.resolve(request.scenario, owner_key_id=owner_key_id)
    except UnknownScenario as exc:
        raise Problem(422, "unknown-scenario", exc.message, title="Unknown scenario", field="scenario") from None
    try:
        admit(request, resolved.scenario, settings)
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
    except Inadmissible as refused:
        column = refused.extensions.get("column")
        extensions: dict[str, Any] = dict(refused.extensions)
        if column is not None and request.stl:
            extensions["caret"] = caret_text(request.stl, column)
        raise Problem(
            refused.status, refused.code, refused.message, title=refused.title, field=refused.field, **extensions
        ) from None
    return resolved


def caret_text(text: str, column: int) -> str:
    """The formula on one line and a caret under `column` (1-based)."""
    line = text.replace("\n", " ").replace("\t", " ")
    return f"{line}\n{' ' * (column - 1)}^"


def resolve_backend(request: PlanRequest, choose_backend: Callable[[PlanRequest], Backend]) -> Backend:
    """The backend the plan will run on (the composition root's rule), its refusal as a `Problem`."""
    try:
        return choose_backend(request)
    except PlanRefused as refused:
        extensions: dict[str, Any] = {}
        if refused.code == "stl-required":
            extensions["field"] = "stl"
        if refused.stage:
            extensions["stage"] = refused.stage
        raise Problem(
            refused.status, refused.code, refused.message, title=_REFUSAL_TITLES.get(refused.code), **extensions
        ) from None


_REFUSAL_TITLES = {"stl-required": "STL formula required", "llm-not-configured": "LLM not configured"}
