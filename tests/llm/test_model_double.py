"""The in-process model double answers through the real client: parsing, token counts, what was sent."""

import pytest
from pydantic import BaseModel

from app.llm import LlmClient, ModelSettings
from app.llm.testing import ModelDouble, ScriptedReply

pytestmark = pytest.mark.anyio


class Answer(BaseModel):
    waypoints: list[tuple[float, float]]


def settings() -> ModelSettings:
    return ModelSettings(base_url="http://model-double.invalid/v1", model="double", max_retries=0)


async def test_model_double_answers_what_its_function_returns_for_the_messages():
    double = ModelDouble(lambda messages: '{"waypoints": [[1, 2]]}' if "Kitchen" in messages[-1]["content"] else "no")
    async with LlmClient(http_client=double.http_client()) as llm:
        reply = await llm.request([{"role": "user", "content": "Go to the Kitchen."}], settings(), output_type=Answer)
        refused = await llm.request([{"role": "user", "content": "Go nowhere."}], settings(), output_type=Answer)
    assert reply.parsed == Answer(waypoints=[(1.0, 2.0)]) and reply.prompt_tokens > 0
    assert refused.parsed is None and refused.parse_error
    assert [body["messages"][-1]["content"] for body in double.requests] == ["Go to the Kitchen.", "Go nowhere."]


async def test_model_double_passes_reasoning_as_the_endpoint_would():
    double = ModelDouble(lambda messages: ScriptedReply(content='{"waypoints": [[0, 0]]}', reasoning="Kitchen first."))
    async with LlmClient(http_client=double.http_client()) as llm:
        reply = await llm.request([{"role": "user", "content": "plan"}], settings(), output_type=Answer)
    assert reply.reasoning == "Kitchen first." and reply.parsed is not None
