"""Streamed replies over real HTTP: assembly, the idle timeout, progress, endpoints that do not stream,
answers sent as tool calls, bytes that are not UTF-8, and bounds on what a server may send."""

import asyncio
import time

import pytest
from pydantic import BaseModel

from app.llm import LlmClient, LlmUnavailable, ReplyProgress
from app.llm.testing import ENGINES, ScriptedLlmServer, ScriptedReply
from tests.utils.scripted_llm import fast_settings

pytestmark = pytest.mark.anyio

MESSAGES = [{"role": "user", "content": "Go to A."}]
GOOD = '{"waypoints": [[1.0, 2.0], [3.5, 4.0]]}'


class TaskPlan(BaseModel):
    waypoints: list[tuple[float, float]]


async def test_streamed_reply_is_assembled_with_reasoning_and_usage():
    script = [ScriptedReply(content=GOOD, reasoning="A is north.", prompt_tokens=50, completion_tokens=20)]
    async with ScriptedLlmServer(script) as server, LlmClient() as llm:
        reply = await llm.request(MESSAGES, fast_settings(server), TaskPlan)
    body = server.requests[0]
    assert (body["stream"], body["stream_options"]) == (True, {"include_usage": True})
    assert reply.content == GOOD and reply.reasoning == "A is north." and reply.parsed is not None
    assert (reply.prompt_tokens, reply.completion_tokens, reply.finish_reason) == (50, 20, "stop")


async def test_long_generation_at_a_steady_pace_outlasts_the_first_byte_timeout():
    # 40 chunks 50 ms apart: 2 s in all, four times timeout_s, each gap well inside idle_timeout_s.
    script = [ScriptedReply(content="x" * 160, chunk_chars=4, chunk_delay_s=0.05)]
    async with ScriptedLlmServer(script) as server, LlmClient() as llm:
        started = time.perf_counter()
        reply = await llm.request(MESSAGES, fast_settings(server, timeout_s=0.5, idle_timeout_s=0.5))
    assert reply.content == "x" * 160 and len(reply.calls) == 1
    assert time.perf_counter() - started >= 1.9


async def test_a_stalled_stream_is_retried_once_then_fails_naming_the_timeouts():
    stalled = ScriptedReply(content="x" * 40, chunk_chars=4, chunk_delay_s=3.0)
    async with ScriptedLlmServer([stalled, stalled, GOOD]) as server, LlmClient() as llm:
        with pytest.raises(LlmUnavailable) as raised:
            await llm.request(MESSAGES, fast_settings(server, stage="task", idle_timeout_s=0.2, max_retries=5))
    assert len(server.requests) == 2, "the identical request is retried once, not five times"
    assert raised.value.message.endswith(
        "timed out twice on the same request; last: timed out: the reply stalled, no data for 0.2 s. "
        "Raise T3_LLM_TASK_TIMEOUT_S (the wait for the reply to begin) or T3_LLM_TASK_IDLE_TIMEOUT_S (the wait "
        "between streamed chunks), or use a faster model"
    )


async def test_progress_counts_the_tokens_streamed_so_far():
    script = [ScriptedReply(content="y" * 80, chunk_chars=2, chunk_delay_s=0.02)]
    progress = ReplyProgress()
    seen: list[int] = []
    async with ScriptedLlmServer(script) as server, LlmClient() as llm:
        request = asyncio.ensure_future(llm.request(MESSAGES, fast_settings(server), progress=progress))
        while not request.done():
            seen.append(progress.tokens)
            await asyncio.sleep(0.1)
        reply = await request
    assert reply.content == "y" * 80
    middle = [count for count in seen if 0 < count < 40]
    assert middle and middle == sorted(middle), f"no token counts while streaming: {seen}"
    assert progress.tokens == reply.completion_tokens == 21  # the server's usage, once it came


async def test_endpoint_that_answers_a_stream_request_with_json_still_works():
    async with ScriptedLlmServer([GOOD], engine=ENGINES["no-streaming"]) as server, LlmClient() as llm:
        reply = await llm.request(MESSAGES, fast_settings(server), TaskPlan)
    assert server.requests[0]["stream"] is True and reply.parsed is not None and len(reply.calls) == 1


@pytest.mark.parametrize("engine", ["streaming", "no-streaming"])
async def test_answer_sent_as_a_tool_call_is_read_from_its_arguments(engine):
    async with ScriptedLlmServer([ScriptedReply(content=GOOD, tool_call="submit_plan")], engine=ENGINES.get(engine)) as server:
        async with LlmClient() as llm:
            reply = await llm.request(MESSAGES, fast_settings(server), TaskPlan)
    assert reply.parsed == TaskPlan(waypoints=[(1.0, 2.0), (3.5, 4.0)])
    assert reply.notes == ["the answer came as a call of the tool 'submit_plan'; its arguments were read as the reply"]


@pytest.mark.parametrize("engine", ["streaming", "no-streaming"])
async def test_one_invalid_utf8_byte_does_not_discard_a_good_reply(engine):
    text = '{"waypoints": [[1.0, 2.0], [3.5, 4.0]], "note": "caf"}'
    script = [ScriptedReply(content=text, invalid_utf8_at=text.index('"}'))]
    async with ScriptedLlmServer(script, engine=ENGINES.get(engine)) as server, LlmClient() as llm:
        reply = await llm.request(MESSAGES, fast_settings(server), TaskPlan)
    assert reply.parsed == TaskPlan(waypoints=[(1.0, 2.0), (3.5, 4.0)]) and len(reply.calls) == 1
    assert '"caf\ufffd"' in reply.content
    assert reply.notes == ["the reply held 1 invalid UTF-8 sequence(s), replaced with U+FFFD"]


async def test_error_event_inside_a_stream_is_handled_as_that_status():
    class ErrorMidStream(ScriptedLlmServer):
        async def _events(self, body, reply, completion):
            if len(self.requests) > 1:
                async for event in super()._events(body, reply, completion):
                    yield event
                return
            yield b'data: {"choices": [{"index": 0, "delta": {"content": "{\\"way"}}]}\n\n'
            yield b'data: {"error": {"message": "upstream overloaded", "type": "server_error", "code": 503}}\n\n'

    async with ErrorMidStream(["first", GOOD]) as server, LlmClient() as llm:
        reply = await llm.request(MESSAGES, fast_settings(server), TaskPlan)
    assert [(call.status_code, call.error) for call in reply.calls][0] == (503, "HTTP 503: upstream overloaded")
    assert reply.calls[1].status_code == 200


async def test_a_server_ignoring_max_tokens_is_cut_and_the_reply_says_so():
    script = [ScriptedReply(content="z" * 3000, chunk_chars=1)]
    async with ScriptedLlmServer(script) as server, LlmClient() as llm:
        reply = await llm.request(MESSAGES, fast_settings(server, max_tokens=10))
    assert reply.finish_reason == "length" and len(reply.content) < 1100
    assert reply.notes == ["the reply was cut after more than 1044 events: the endpoint ignored max_tokens = 10"]


async def test_a_stage_waiting_on_a_streamed_reply_reports_its_tokens_so_far(monkeypatch):
    import app.dialogue.requests as requests
    from app.contracts import AttemptRecorder, MemorySink, PlanContext
    from app.domain import Budgets, Pose
    from app.llm import LlmSettings
    from app.scenarios import load_scenario

    class ProgressSink(MemorySink):
        def __init__(self):
            super().__init__()
            self.reports = []

        async def progress(self, stage, data):
            self.reports.append((stage, data))

    monkeypatch.setattr(requests, "WAITING_REPORT_S", 0.1)
    script = [ScriptedReply(content="w" * 120, chunk_chars=2, chunk_delay_s=0.02)]
    sink = ProgressSink()
    scenario = load_scenario("household")
    async with ScriptedLlmServer(script) as server, LlmClient() as llm:
        context = PlanContext(
            scenario=scenario, instruction="go", stl=None, spec=None, start=Pose(x=1, y=1, theta=0), budgets=Budgets(),
            sink=AttemptRecorder(sink), llm_client=llm, llm_settings=LlmSettings(base_url=server.base_url, model="m"),
        )
        asked = await requests.request_within_budget(context, "task", MESSAGES)
    assert asked.reply is not None and asked.reply.content == "w" * 120
    tokens = [data["tokens"] for stage, data in sink.reports if stage == "task" and data["phase"] == "waiting"]
    assert len(tokens) >= 5 and tokens == sorted(tokens) and 0 < tokens[-1] <= 60, tokens
