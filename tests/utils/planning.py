"""Run a plan request through the cascade on the planners the composition root chooses for it."""

from typing import Any

from app.cascade import run_plan
from app.composition import planners_for
from app.domain import PlanOutcome, PlanRequest
from app.llm import LlmSettings

NO_LLM = LlmSettings(base_url=None, model=None, api_key=None)


async def run_request(request: PlanRequest, *, llm_settings: Any = None, **kwargs: Any) -> PlanOutcome:
    """`run_plan` with the planners `planners_for(request, llm_settings)` names (no LLM when None)."""
    planners = planners_for(request, llm_settings if llm_settings is not None else NO_LLM)
    return await run_plan(request, planners=planners, llm_settings=llm_settings, **kwargs)
