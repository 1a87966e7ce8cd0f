"""A plan request's `model` configures the controller stage as it does the others: with only an endpoint set,
the LLM backend's controller stage asks that model (admission already accepts such a plan)."""

import pytest

from app.contracts import AttemptRecorder, MemorySink, PlanContext
from app.controller import ControllerStage, FileControllerCache, SandboxSettings
from app.domain import Budgets, Pose, TimedWaypoint
from app.llm import LlmClient, LlmSettings
from app.llm.testing import ScriptedLlmServer
from app.robot import reference_code
from app.scenarios import load_scenario

pytestmark = pytest.mark.anyio

STL = "eventually[0, 6] in(Kitchen)"
WAYPOINTS = [TimedWaypoint(x=0.5, y=1.0, t=5.0)]


@pytest.fixture
def anyio_backend() -> str:
    return "asyncio"


@pytest.mark.parametrize("model", ["distilled-4b", None])
async def test_the_requests_model_lets_the_controller_stage_ask_the_llm(tmp_path, model):
    scenario = load_scenario("household")
    with ScriptedLlmServer([f"```python\n{reference_code()}```"]) as server:
        async with LlmClient() as client:
            memory = MemorySink()
            context = PlanContext(
                scenario=scenario, instruction=None, stl=STL, spec=scenario.spec(STL), start=Pose(x=1, y=3, theta=1.0),
                budgets=Budgets(), sink=AttemptRecorder(memory), llm_client=client, model=model,
                llm_settings=LlmSettings(base_url=server.base_url, model=None, max_retries=0),
            )
            stage = ControllerStage(FileControllerCache(tmp_path / "controllers"), SandboxSettings(wall_s=10))
            result = await stage.run(context, WAYPOINTS, asks_llm_for_controller=True)
    assert result.passed, result.explanation or result.reason
    if model is None:  # no model anywhere: the stage is not configured and the verified reference drives
        assert server.requests == [] and result.controller_source == "reference"
    else:
        assert [request["model"] for request in server.requests] == [model]
        assert result.controller_source == "llm"
