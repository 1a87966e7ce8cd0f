"""A controller cut off at the token limit is refused as cut off (naming the limit), not verified as code
that happens to end mid-line (a SyntaxError that would send the model looking for a bug it did not write)."""

import pytest

from app.llm import LlmClient
from app.llm.testing import ScriptedLlmServer, ScriptedReply
from app.robot import reference_code
from tests.controller.test_stage import WAYPOINTS, attempts, context, fenced, stage

pytestmark = pytest.mark.anyio


@pytest.fixture
def anyio_backend() -> str:
    return "asyncio"


async def test_a_controller_cut_off_inside_its_code_block_is_refused_as_cut_off(tmp_path):
    whole = fenced(reference_code())
    half = whole[: whole.index("class ") + 300]  # the fence opened, the class half written
    script = [ScriptedReply(content=half, finish_reason="length"), fenced(reference_code())]
    with ScriptedLlmServer(script) as server:
        async with LlmClient() as client:
            ctx, memory = context(client, server)
            result = await stage(tmp_path).run(ctx, WAYPOINTS, asks_llm_for_controller=True)
        feedback = server.requests[1]["messages"][-1]["content"]
    assert result.passed
    assert attempts(memory)[:2] == [("controller", "llm", "error"), ("controller", "llm", "pass")]
    refusal = memory.attempts[0].parse_error
    assert refusal == (
        "the reply was cut off at the token limit (max_tokens = 8192, finish_reason 'length') before its code block "
        "was complete: reason more briefly and give the whole code block"
    )
    assert "SyntaxError" not in feedback and "cut off at the token limit" in feedback
