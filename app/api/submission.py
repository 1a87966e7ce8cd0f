"""Checks a plan request passes before it is queued, and the choice of backend that will run it.

Everything that can be known at submission is checked here, so a queued plan never fails for a reason
the client could have been told at once: the scenario exists, the STL parses over its regions, there
is something to plan from, and a backend that can run it is configured.
"""

from app.api.catalog import ScenarioCatalog
from app.api.problems import Problem
from app.domain import Backend, PlanRequest
from app.llm import LlmConfigError, LlmSettings, LlmStage
from app.scenarios import UnknownScenario
from app.stl import StlSyntaxError


def check_plan_request(request: PlanRequest, scenarios: ScenarioCatalog) -> None:
    """Raise a 422 `Problem` naming what is wrong with the request (scenario, STL, nothing to plan)."""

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
    if request.stl is not None and request.stl.strip():
        try:
            scenario.parse(request.stl)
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


def caret_text(text: str, column: int) -> str:
    """The formula on one line and a caret under `column` (1-based)."""
    line = text.replace("\n", " ").replace("\t", " ")
    return f"{line}\n{' ' * (column - 1)}^"


def resolve_backend(request: PlanRequest, *, llm_settings: LlmSettings) -> Backend:
    """The backend the plan will run on, or a `Problem` saying what to configure or change.

    No backend asked for: `llm` when an LLM is configured, else the LLM-free `solver` (which needs an
    LLM only to translate an instruction given without `stl`). A plan needing an LLM stage that the
    settings cannot serve is a 409 naming the variables to set (T3_LLM_BASE_URL, T3_LLM_MODEL).
    """
    has_stl = bool((request.stl or "").strip())
    backend = request.backend
    if backend is None:
        backend = "llm" if llm_settings.configured else ("solver" if has_stl else "translate+solver")
    if backend == "solver" and not has_stl:
        raise Problem(
            422,
            "stl-required",
            stl_required_detail(request.scenario, llm_settings),
            title="STL formula required",
            field="stl",
        )
    stages: list[LlmStage] = [] if has_stl else ["translation"]
    if backend == "llm":
        stages += ["task", "time", "controller"]
    for stage in stages:
        try:
            llm_settings.for_stage(stage, model_override=request.model)
        except LlmConfigError as exc:
            raise Problem(
                409,
                "llm-not-configured",
                llm_missing_detail(stage, backend, request.scenario, exc, llm_settings),
                title="LLM not configured",
                stage=stage,
            ) from None
    return backend


_CONFIGURE = "set T3_LLM_BASE_URL and T3_LLM_MODEL (any OpenAI-compatible endpoint; see `t3 llm show`)"


def _send_stl(scenario: str) -> str:
    return (
        f"send `stl` instead, a formula over the scenario's regions (`GET /scenarios/{scenario}` lists them), "
        'for example {"scenario": "' + scenario + '", "stl": "eventually[0,20](in(<Region>))"}; '
        "with `backend` left out it runs on the LLM-free solver backend"
    )


def stl_required_detail(scenario: str, llm_settings: LlmSettings) -> str:
    """Why the solver backend refuses an instruction without `stl`, and the two ways on."""
    translate = (
        "choose backend 'translate+solver' or 'llm' to have the configured LLM translate the instruction"
        if llm_settings.stage_configured("translation")
        else f"an instruction needs an LLM to translate it: {_CONFIGURE}, then choose backend 'translate+solver' or 'llm'"
    )
    return f"The solver backend plans from an STL formula and cannot read an instruction: {_send_stl(scenario)}; or {translate}."


def llm_missing_detail(stage: str, backend: str, scenario: str, problem: Exception, llm_settings: LlmSettings) -> str:
    """Why a plan needing an LLM stage cannot be queued, and what to change (configure one, or send STL)."""
    if llm_settings.stage_configured(stage):  # configured but invalid: the settings' own words say what
        return f"This plan needs an LLM for its {stage} stage and its settings are unusable: {problem}."
    if stage == "translation":
        return (
            f"An instruction needs an LLM to translate it to STL, and none is configured: {_CONFIGURE}; "
            f"or {_send_stl(scenario)}."
        )
    return (
        f"Backend {backend!r} asks an LLM for the {stage} stage, and none is configured for it: {_CONFIGURE} "
        f"(or T3_LLM_{stage.upper()}_BASE_URL and T3_LLM_{stage.upper()}_MODEL); or leave `backend` out to plan "
        "the STL on the LLM-free solver backend."
    )
