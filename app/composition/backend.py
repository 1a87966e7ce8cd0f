"""Which backend runs a plan request, decided in one function, and the planners each backend names."""

from __future__ import annotations

import functools
import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from app.cascade import LlmTaskPlanner, LlmTimePlanner, LlmTranslator
from app.contracts import Planners, PlanRefused
from app.domain import FALLBACKS, Backend, PlanRequest
from app.llm import LlmConfigError, LlmSettings, LlmStage
from app.scenarios import GUIDE, Scenario, ScenarioError, example_formulas, load_scenario
from app.solver import solver_planners

@dataclass(frozen=True)
class Wording:
    """How a refusal names the ways on: the HTTP API's request members, or `t3 plan`'s options."""

    send_stl: Callable[[str], str]  # scenario name -> how to plan from a formula instead
    choose: Callable[[str], str]  # backend name -> how to ask for it
    leave_backend_out: str


def example_stl(scenario: Scenario) -> str | None:
    """A formula over `scenario`'s own regions that plans as written (its first example formula); None for
    a map without a region to go to."""
    examples = example_formulas(scenario)
    return examples[0].stl if examples else None


def _api_send_stl(scenario: str, folder: Path | None = None) -> str:
    try:
        stl = example_stl(load_scenario(scenario, folder))
    except ScenarioError:  # an unknown scenario is refused on its own; the advice needs no example then
        stl = None
    example = "" if stl is None else f', for example {{"scenario": {json.dumps(scenario)}, "stl": {json.dumps(stl)}}}'
    return (
        f"send `stl` instead, a formula over the scenario's regions (`GET /scenarios/{scenario}` lists them, with "
        f"examples; the language: {GUIDE}){example}; with `backend` left out it runs on the LLM-free solver backend"
    )


def api_wording(scenarios_folder: Path | None = None) -> Wording:
    """The HTTP API's wording; its examples come from the scenarios in `scenarios_folder` (None: the default)."""
    return Wording(
        functools.partial(_api_send_stl, folder=scenarios_folder), lambda backend: f"backend '{backend}'",
        "leave `backend` out",
    )


API_WORDING = api_wording()


def choose_backend(request: PlanRequest, llm: LlmSettings, wording: Wording = API_WORDING) -> Backend:
    """The backend that runs `request`, or a `PlanRefused` saying what to configure or send instead
    (in `wording`: the API's by default).

    No backend asked for: `llm` when an LLM is configured, else the LLM-free `solver` (which needs an
    LLM only to translate an instruction given without `stl`). A plan needing an LLM stage that `llm`
    cannot serve is refused with 409 naming the variables to set.
    """
    has_stl = bool((request.stl or "").strip())
    backend = request.backend
    if backend is None:
        backend = Backend.LLM if llm.configured else (Backend.SOLVER if has_stl else Backend.TRANSLATE_SOLVER)
    if backend == Backend.SOLVER and not has_stl:
        raise PlanRefused(stl_required_detail(request.scenario, llm, wording), status=422, code="stl-required")
    for stage in llm_stages(backend, translate=not has_stl):
        try:
            llm.for_stage(stage, model_override=request.model)
        except LlmConfigError as exc:
            raise PlanRefused(
                llm_missing_detail(stage, backend, request.scenario, exc, llm, wording), status=409,
                code="llm-not-configured", stage=stage,
            ) from None
    return backend


_CONFIGURE = "set T3_LLM_BASE_URL and T3_LLM_MODEL (any OpenAI-compatible endpoint; see `t3 llm show`)"


def stl_required_detail(scenario: str, llm_settings: LlmSettings, wording: Wording = API_WORDING) -> str:
    """Why the solver backend refuses an instruction without `stl`, and the two ways on."""
    either = f"{wording.choose(Backend.TRANSLATE_SOLVER)} or {wording.choose(Backend.LLM)}"
    translate = (
        f"choose {either} to have the configured LLM translate the instruction"
        if llm_settings.stage_configured("translation")
        else f"an instruction needs an LLM to translate it: {_CONFIGURE}, then choose {either}"
    )
    return (
        "The solver backend plans from an STL formula and cannot read an instruction: "
        f"{wording.send_stl(scenario)}; or {translate}."
    )


def llm_missing_detail(
    stage: str, backend: Backend, scenario: str, problem: Exception, llm_settings: LlmSettings,
    wording: Wording = API_WORDING,
) -> str:
    """Why a plan needing an LLM stage cannot be queued, and what to change (configure one, or send STL)."""
    if llm_settings.stage_configured(stage):  # configured but invalid: the settings' own words say what
        return f"This plan needs an LLM for its {stage} stage and its settings are unusable: {problem}."
    if stage == "translation":
        return (
            f"An instruction needs an LLM to translate it to STL, and none is configured: {_CONFIGURE}; "
            f"or {wording.send_stl(scenario)}."
        )
    return (
        f"Backend '{backend}' asks an LLM for the {stage} stage, and none is configured for it: {_CONFIGURE} "
        f"(or T3_LLM_{stage.upper()}_BASE_URL and T3_LLM_{stage.upper()}_MODEL); or {wording.leave_backend_out} "
        "to plan the STL on the LLM-free solver backend."
    )


def llm_stages(backend: Backend, *, translate: bool) -> list[LlmStage]:
    """The LLM stages a plan on `backend` calls (a fallback's are optional)."""
    stages: list[LlmStage] = ["translation"] if translate else []
    if backend == Backend.LLM:
        stages += ["task", "time", "controller"]
    return stages


def make_planners(backend: str, fallback: str | None = None) -> Planners:
    """The planners of one plan on a backend name; `fallback="solver"` adds the solver behind the LLM planners.

    Made per plan: the solver's task stage hands its times to its time stage through state of the plan.
    """
    try:
        chosen = Backend(backend)
    except ValueError:
        raise PlanRefused(
            f"unknown backend {backend!r}; the backends are {', '.join(Backend)}", code="unknown-backend"
        ) from None
    if fallback is not None and fallback not in FALLBACKS:
        raise PlanRefused(f"unknown fallback {fallback!r}; the fallbacks are {', '.join(FALLBACKS)}", code="unknown-fallback")
    # Only the LLM backend asks an LLM for a controller; the solver's (a fallback included) drive a cached or
    # the reference controller, so a solver plan never depends on an LLM beyond its translation.
    if chosen == Backend.LLM:
        behind = make_planners(Backend.SOLVER) if fallback == Backend.SOLVER else None
        return Planners(
            chosen, LlmTranslator(), LlmTaskPlanner(), LlmTimePlanner(), behind, asks_llm_for_controller=True
        )
    if chosen == Backend.SOLVER:
        return Planners(chosen, None, *solver_planners(), asks_llm_for_controller=False)
    return Planners(chosen, LlmTranslator(), *solver_planners(), asks_llm_for_controller=False)


def planners_for(request: PlanRequest, llm: LlmSettings, wording: Wording = API_WORDING) -> Planners:
    """The planners that run `request` (`choose_backend`, then `make_planners`); raises `PlanRefused`."""
    return make_planners(choose_backend(request, llm, wording), request.fallback)
