"""LlmClient against the scripted OpenAI-compatible server over real HTTP on loopback."""

import email.utils
import time

import pytest
from pydantic import BaseModel

from app.llm import LlmClient, LlmRequestError, LlmUnavailable
from app.llm._structured import wire_schema
from app.llm.testing import ScriptedLlmServer, ScriptedReply
from tests.utils.scripted_llm import fast_settings

pytestmark = pytest.mark.anyio

MESSAGES = [{"role": "system", "content": "You plan robot paths."}, {"role": "user", "content": "Go to A."}]
GOOD = '{"waypoints": [[1.0, 2.0], [3.5, 4.0]]}'


class TaskPlan(BaseModel):
    waypoints: list[tuple[float, float]]


async def test_request_json_schema_accepted_sends_schema_and_sampling():
    async with ScriptedLlmServer([GOOD]) as server, LlmClient() as llm:
        reply = await llm.request(MESSAGES, fast_settings(server, temperature=0.3, top_p=0.9), TaskPlan)

    assert reply.parsed == TaskPlan(waypoints=[(1.0, 2.0), (3.5, 4.0)])
    assert reply.parse_error is None
    assert reply.mode == "json_schema"
    assert reply.model_dump(mode="json")["parsed"] == {"waypoints": [[1.0, 2.0], [3.5, 4.0]]}
    body = server.requests[0]
    assert body["response_format"]["type"] == "json_schema"
    assert body["response_format"]["json_schema"]["schema"] == wire_schema(TaskPlan)
    assert (body["temperature"], body["top_p"], body["model"]) == (0.3, 0.9, "scripted-model")
    assert body["messages"] == MESSAGES
    assert len(reply.calls) == 1


async def test_request_json_schema_rejected_falls_back_to_json_object_once_and_remembers():
    script = [ScriptedReply(content=GOOD, reject_response_format=True), ScriptedReply(content=GOOD)]
    async with ScriptedLlmServer(script) as server, LlmClient() as llm:
        first = await llm.request(MESSAGES, fast_settings(server), TaskPlan)
        second = await llm.request(MESSAGES, fast_settings(server), TaskPlan)

    assert [call.status_code for call in first.calls] == [400, 200]
    assert "json_schema" in first.calls[0].error
    assert first.mode == "json_object" and first.parsed is not None
    formats = [body["response_format"]["type"] for body in server.requests]
    assert formats == ["json_schema", "json_object", "json_object"]
    # Without the schema in response_format, it travels in the system message (and says "JSON").
    system = server.requests[1]["messages"][0]["content"]
    assert system.startswith("You plan robot paths.") and "JSON Schema" in system and '"waypoints"' in system
    assert first.messages == server.requests[1]["messages"]
    assert len(second.calls) == 1 and second.mode == "json_object"


async def test_request_endpoint_taking_no_response_format_falls_back_to_text():
    async with ScriptedLlmServer([GOOD], accepted_formats={"text"}) as server, LlmClient() as llm:
        reply = await llm.request(MESSAGES, fast_settings(server), TaskPlan)

    assert [call.status_code for call in reply.calls] == [400, 400, 200]
    assert "response_format" not in server.requests[2]
    assert reply.mode == "text" and reply.parsed is not None


async def test_request_400_in_text_mode_raises_request_error_without_retry():
    script = [ScriptedReply(status=400, content="maximum context length is 8192 tokens")]
    async with ScriptedLlmServer(script) as server, LlmClient() as llm:
        with pytest.raises(LlmRequestError) as caught:
            await llm.request(MESSAGES, fast_settings(server))

    assert caught.value.status_code == 400
    assert "maximum context length is 8192 tokens" in str(caught.value)
    assert len(server.requests) == 1 and len(caught.value.calls) == 1


async def test_request_401_raises_request_error_without_retry():
    async with ScriptedLlmServer([ScriptedReply(status=401, content="invalid token")]) as server, LlmClient() as llm:
        with pytest.raises(LlmRequestError, match="HTTP 401: invalid token"):
            await llm.request(MESSAGES, fast_settings(server), TaskPlan)
    assert len(server.requests) == 1


async def test_request_malformed_json_returns_parse_error_not_exception():
    broken = '{"waypoints": [[1.0, 2.0], [3.5 4.0]]}'
    async with ScriptedLlmServer([broken]) as server, LlmClient() as llm:
        reply = await llm.request(MESSAGES, fast_settings(server), TaskPlan)

    assert reply.parsed is None
    assert reply.content == broken
    assert reply.parse_error == (
        "the JSON answer is not valid JSON: Expecting ',' delimiter (line 1, column 33, char 32): "
        '"{\\"waypoints\\": [[1.0, 2.0], [3.5 <<HERE>>4.0]]}"; expected one JSON value matching the TaskPlan schema'
    )


async def test_request_wrong_shape_returns_validation_message_for_the_model():
    async with ScriptedLlmServer(['{"waypoints": [[1.0, 2.0, 3.0]]}']) as server, LlmClient() as llm:
        reply = await llm.request(MESSAGES, fast_settings(server), TaskPlan)

    assert reply.parsed is None
    assert reply.parse_error == (
        "the JSON does not match TaskPlan: waypoints.0: Tuple should have at most 2 items after validation, "
        "not 3 (got [1.0, 2.0, 3.0])"
    )


async def test_request_fenced_json_in_free_text_is_parsed_locally():
    text = f"Sure! Here is the plan:\n```json\n{GOOD}\n```\nIt visits A last."
    async with ScriptedLlmServer([text], accepted_formats={"text"}) as server, LlmClient() as llm:
        reply = await llm.request(MESSAGES, fast_settings(server, structured_output="text"), TaskPlan)

    assert reply.parsed == TaskPlan(waypoints=[(1.0, 2.0), (3.5, 4.0)])
    assert len(server.requests) == 1 and len(reply.calls) == 1


async def test_request_429_waits_for_retry_after_seconds():
    script = [ScriptedReply(status=429, headers={"Retry-After": "0.5"}), ScriptedReply(content=GOOD)]
    async with ScriptedLlmServer(script) as server, LlmClient() as llm:
        started = time.perf_counter()
        reply = await llm.request(MESSAGES, fast_settings(server), TaskPlan)
        waited = time.perf_counter() - started

    assert 0.5 <= waited < 1.5
    assert [call.status_code for call in reply.calls] == [429, 200]
    assert reply.parsed is not None


async def test_request_429_retry_after_http_date_is_honoured_and_capped():
    in_30_s = email.utils.formatdate(time.time() + 30, usegmt=True)
    script = [ScriptedReply(status=429, headers={"Retry-After": in_30_s}), ScriptedReply(content=GOOD)]
    async with ScriptedLlmServer(script) as server, LlmClient() as llm:
        started = time.perf_counter()
        reply = await llm.request(MESSAGES, fast_settings(server, retry_after_max_s=0.4), TaskPlan)
        waited = time.perf_counter() - started

    assert 0.4 <= waited < 1.4
    assert reply.parsed is not None


@pytest.mark.parametrize(
    ("headers", "at_least", "below"),
    [({"retry-after-ms": "300"}, 0.3, 1.0), ({"Retry-After": "soon"}, 0.0, 0.3), ({}, 0.0, 0.3)],
    ids=["retry-after-ms", "unreadable-header-uses-backoff", "no-header-uses-backoff"],
)
async def test_request_503_retry_after_variants(headers, at_least, below):
    script = [ScriptedReply(status=503, headers=headers), ScriptedReply(content="ok")]
    async with ScriptedLlmServer(script) as server, LlmClient() as llm:
        started = time.perf_counter()
        reply = await llm.request(MESSAGES, fast_settings(server))
        waited = time.perf_counter() - started - sum(call.latency_s for call in reply.calls)
    assert at_least <= waited < below
    assert [call.status_code for call in reply.calls] == [503, 200]


async def test_request_500_then_success():
    script = [ScriptedReply(status=500, content="upstream overloaded"), ScriptedReply(content=GOOD)]
    async with ScriptedLlmServer(script) as server, LlmClient() as llm:
        reply = await llm.request(MESSAGES, fast_settings(server), TaskPlan)

    assert [(call.status_code, call.error) for call in reply.calls] == [
        (500, "HTTP 500: upstream overloaded"), (200, None)
    ]
    assert reply.parsed is not None and len(server.requests) == 2


async def test_request_backs_off_exponentially_up_to_the_cap():
    script = [ScriptedReply(status=502)] * 3 + [ScriptedReply(content="ok")]
    async with ScriptedLlmServer(script) as server, LlmClient() as llm:
        settings = fast_settings(server, max_retries=3, backoff_s=0.08, backoff_max_s=0.1)
        started = time.perf_counter()
        reply = await llm.request(MESSAGES, settings)
        elapsed = time.perf_counter() - started

    # Waits of 0.08, 0.1 (capped), 0.1 (capped), each jittered into [half, full].
    assert 0.14 <= elapsed - sum(call.latency_s for call in reply.calls) <= 0.28 + 0.1
    assert [call.status_code for call in reply.calls] == [502, 502, 502, 200]


async def test_request_timeout_then_success():
    script = [ScriptedReply(content=GOOD, delay_s=2.0), ScriptedReply(content=GOOD)]
    async with ScriptedLlmServer(script) as server, LlmClient() as llm:
        reply = await llm.request(MESSAGES, fast_settings(server, timeout_s=0.3), TaskPlan)

    assert reply.parsed is not None
    assert reply.calls[0].status_code is None
    assert reply.calls[0].error == "timed out after 0.3 s waiting for the reply to begin"
    assert 0.3 <= reply.calls[0].latency_s < 1.5
    assert reply.calls[1].status_code == 200


async def test_request_retries_exhausted_raises_unavailable():
    script = [ScriptedReply(status=503, content="no capacity")] * 3
    async with ScriptedLlmServer(script) as server, LlmClient() as llm:
        with pytest.raises(LlmUnavailable) as caught:
            await llm.request(MESSAGES, fast_settings(server, max_retries=2), TaskPlan)

    error = caught.value
    assert error.status_code == 503
    assert len(error.calls) == 3 and len(server.requests) == 3
    assert str(error) == (
        f"scripted-model at {server.base_url} did not answer after 3 attempts; last: HTTP 503: no capacity"
    )


async def test_request_connection_refused_raises_unavailable():
    async with ScriptedLlmServer() as server:
        base_url = server.base_url  # the port is free again once the server stops
    async with LlmClient() as llm:
        with pytest.raises(LlmUnavailable, match="transport error \\(ConnectError") as caught:
            await llm.request(MESSAGES, fast_settings(base_url, max_retries=1))
    assert len(caught.value.calls) == 2


async def test_request_200_without_json_body_is_retried():
    script = [ScriptedReply(raw_body="<html>gateway</html>"), ScriptedReply(content="ok")]
    async with ScriptedLlmServer(script) as server, LlmClient() as llm:
        reply = await llm.request(MESSAGES, fast_settings(server))

    assert reply.content == "ok"
    assert reply.calls[0].error == "HTTP 200 with a body that is not a JSON object: <html>gateway</html>"


async def test_request_exhausted_script_answers_500_with_clear_message():
    async with ScriptedLlmServer(["only one"]) as server, LlmClient() as llm:
        await llm.request(MESSAGES, fast_settings(server))
        with pytest.raises(LlmUnavailable, match="script is exhausted after 1 replies"):
            await llm.request(MESSAGES, fast_settings(server, max_retries=0))


@pytest.mark.parametrize("shape", ["reasoning_content", "reasoning", "think", "think_no_open"])
async def test_request_reads_reasoning_in_every_shape(shape):
    script = [ScriptedReply(content=GOOD, reasoning="A is north, so go up.", reasoning_shape=shape)]
    async with ScriptedLlmServer(script) as server, LlmClient() as llm:
        reply = await llm.request(MESSAGES, fast_settings(server), TaskPlan)

    assert reply.reasoning == "A is north, so go up."
    assert reply.content == GOOD
    assert reply.parsed is not None


async def test_request_records_tokens_and_latency_per_call():
    script = [
        ScriptedReply(status=500, delay_s=0.1),
        ScriptedReply(content=GOOD, prompt_tokens=120, completion_tokens=30, delay_s=0.2),
    ]
    async with ScriptedLlmServer(script) as server, LlmClient() as llm:
        reply = await llm.request(MESSAGES, fast_settings(server), TaskPlan)

    first, second = reply.calls
    assert (first.prompt_tokens, first.completion_tokens) == (0, 0)
    assert (second.prompt_tokens, second.completion_tokens) == (120, 30)
    assert (reply.prompt_tokens, reply.completion_tokens) == (120, 30)
    assert 0.1 <= first.latency_s < 1.0 and 0.2 <= second.latency_s < 1.1
    assert reply.latency_s >= first.latency_s + second.latency_s
    assert {call.model for call in reply.calls} == {"scripted-model"}


async def test_request_cut_off_reply_says_so_in_parse_error():
    script = [ScriptedReply(content='{"waypoints": [[1.0, 2.0], [3.', finish_reason="length")]
    async with ScriptedLlmServer(script) as server, LlmClient() as llm:
        reply = await llm.request(MESSAGES, fast_settings(server), TaskPlan)
    assert reply.parse_error.startswith(
        "your reply was cut off at the token limit (max_tokens = 4096, finish_reason 'length') before the answer "
        "was complete, so the JSON answer is not valid JSON: Expecting ',' delimiter"
    )
    assert reply.parse_error.endswith("Reason more briefly and end with the JSON answer")


@pytest.mark.parametrize("mode", ["json_schema", "json_object", "text"])
async def test_request_max_calls_bounds_retries_and_format_fallbacks(mode):
    """A provider that keeps failing (or refuses each response_format) gets no more than max_calls requests."""
    trouble = ScriptedReply(status=500, content="upstream broke")
    async with ScriptedLlmServer(responder=lambda body: trouble, accepted_formats=("text",)) as server:
        async with LlmClient() as llm:
            with pytest.raises(LlmUnavailable) as raised:
                await llm.request(MESSAGES, fast_settings(server, max_retries=5, structured_output=mode), TaskPlan, max_calls=2)
    assert len(server.requests) == 2 and len(raised.value.calls) == 2
