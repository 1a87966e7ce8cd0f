"""Run a plan request through the cascade on the planners the composition root chooses for it."""

from typing import Any

from app.cascade import run_plan
from app.composition import planners_for
from app.domain import PlanOutcome, PlanRequest
from app.llm import LlmSettings

NO_LLM = LlmSettings(base_url=None, model=None, api_key=None)

# A household ping-pong between the Bedroom and the RestRoom2, which touch along y = 2: it could only end
# exactly on that seam (rho = 0), so no proof applies and the solver searches until its effort is spent
# (an effort budget makes the length of that search the same on any machine).
SEAM = (
    "eventually[0, 6] in(Bedroom) and always (in(Bedroom) implies eventually[0, 12] in(RestRoom2)) "
    "and always (in(RestRoom2) implies eventually[0, 20] in(Bedroom))"
)


async def run_request(request: PlanRequest, *, llm_settings: Any = None, **kwargs: Any) -> PlanOutcome:
    """`run_plan` with the planners `planners_for(request, llm_settings)` names (no LLM when None)."""
    planners = planners_for(request, llm_settings if llm_settings is not None else NO_LLM)
    return await run_plan(request, planners=planners, llm_settings=llm_settings, **kwargs)
