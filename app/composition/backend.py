"""Which backend runs a plan request, decided in one function, and the planners each backend names."""

from __future__ import annotations

from app.cascade import LlmTaskPlanner, LlmTimePlanner, LlmTranslator
from app.contracts import Planners, PlanRefused
from app.domain import Backend, PlanRequest
from app.llm import LlmConfigError, LlmSettings, LlmStage
from app.solver import SolverTaskPlanner, SolverTimePlanner

BACKENDS: tuple[Backend, ...] = ("llm", "solver", "translate+solver")
FALLBACKS = ("solver",)


def choose_backend(request: PlanRequest, llm: LlmSettings) -> Backend:
    """The backend that runs `request`, or a `PlanRefused` saying what to configure or send instead.

    No backend asked for: `llm` when an LLM is configured, else the LLM-free `solver` (which needs an
    LLM only to translate an instruction given without `stl`). A plan needing an LLM stage that `llm`
    cannot serve is refused with 409 naming the variables to set.
    """
    has_stl = bool((request.stl or "").strip())
    backend = request.backend
    if backend is None:
        backend = "llm" if llm.configured else ("solver" if has_stl else "translate+solver")
    if backend == "solver" and not has_stl:
        raise PlanRefused(
            "The solver backend plans from an STL formula: give `stl`, or choose backend 'translate+solver' "
            "or 'llm' to have an LLM translate the instruction.",
            status=422, code="stl-required",
        )
    for stage in llm_stages(backend, translate=not has_stl):
        try:
            llm.for_stage(stage, model_override=request.model)
        except LlmConfigError as exc:
            raise PlanRefused(
                f"This plan needs an LLM for its {stage} stage: {exc}.", status=409, code="llm-not-configured",
                stage=stage,
            ) from None
    return backend


def llm_stages(backend: Backend, *, translate: bool) -> list[LlmStage]:
    """The LLM stages a plan on `backend` calls (a fallback's are optional)."""
    stages: list[LlmStage] = ["translation"] if translate else []
    if backend == "llm":
        stages += ["task", "time", "controller"]
    return stages


def make_planners(backend: Backend, fallback: str | None = None) -> Planners:
    """The planners for a backend name; `fallback="solver"` adds the solver behind the LLM planners."""
    if backend not in BACKENDS:
        raise PlanRefused(f"unknown backend {backend!r}; the backends are {', '.join(BACKENDS)}", code="unknown-backend")
    if fallback is not None and fallback not in FALLBACKS:
        raise PlanRefused(f"unknown fallback {fallback!r}; the fallbacks are {', '.join(FALLBACKS)}", code="unknown-fallback")
    if backend == "llm":
        behind = make_planners("solver") if fallback == "solver" else None
        return Planners("llm", LlmTranslator(), LlmTaskPlanner(), LlmTimePlanner(), behind)
    if backend == "solver":
        return Planners("solver", None, SolverTaskPlanner(), SolverTimePlanner())
    return Planners("translate+solver", LlmTranslator(), SolverTaskPlanner(), SolverTimePlanner())


def planners_for(request: PlanRequest, llm: LlmSettings) -> Planners:
    """The planners that run `request` (`choose_backend`, then `make_planners`); raises `PlanRefused`."""
    return make_planners(choose_backend(request, llm), request.fallback)
