"""An LLM stage handed a context without an LLM refuses the plan by name (the composition root never does
this; a caller that builds its own context learns why instead of meeting an AttributeError)."""

from __future__ import annotations

import pytest

from app.cascade import LlmTaskPlanner
from app.contracts import AttemptRecorder, MemorySink, PlanContext, PlanRefused
from app.domain import Budgets, Pose

pytestmark = pytest.mark.anyio


async def test_the_task_planner_without_an_llm_refuses_the_plan(household):
    stl = "eventually in(Kitchen)"
    context = PlanContext(
        scenario=household, instruction=None, stl=stl, spec=household.spec(stl), start=Pose(x=1, y=3, theta=0.0),
        budgets=Budgets(), sink=AttemptRecorder(MemorySink()),
    )
    with pytest.raises(PlanRefused) as refused:
        await LlmTaskPlanner().plan_waypoints(context, [])
    assert (refused.value.code, refused.value.stage, refused.value.status) == ("llm-not-configured", "task", 409)
    assert "the task stage asks an LLM, but none is configured" in refused.value.message
