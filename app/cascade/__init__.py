"""The T3 method: translation, task and time planners with their verification loops, as an async library.

`run_plan(request, scenario=..., planners=..., trajectory_stage=..., sink=..., llm_client=..., llm_settings=...)`
runs one plan; every attempt goes to the sink as it happens. The stage interfaces live in
`app.contracts`; the LLM planners are here, the solver's in `app.solver`, the trajectory stage in
`app.controller`; the composition root (`app.composition`) chooses and builds them.
"""

from app.cascade._llm_planners import LlmTaskPlanner, LlmTimePlanner, LlmTranslator
from app.cascade._run import run_plan

__all__ = [
    "LlmTaskPlanner",
    "LlmTimePlanner",
    "LlmTranslator",
    "run_plan",
]
