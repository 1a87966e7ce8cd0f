"""The scripted OpenAI-compatible server itself: script, responder, errors, concurrency."""

import asyncio
import time

import httpx2
import pytest

from app.llm import LlmClient, LlmUnavailable
from app.llm.testing import ScriptedLlmServer, ScriptedReply
from tests.utils.scripted_llm import fast_settings

BODY = {"model": "m", "messages": [{"role": "user", "content": "hi"}]}


def test_scripted_server_sync_context_answers_in_order_then_500():
    with ScriptedLlmServer(["first", ScriptedReply(content="second", model="other")]) as server:
        assert server.base_url.startswith("http://127.0.0.1:") and server.base_url.endswith("/v1")
        with httpx2.Client(base_url=server.base_url) as http:
            replies = [http.post("/chat/completions", json=BODY) for _ in range(3)]

    first, second, exhausted = replies
    assert first.json()["choices"][0]["message"] == {"role": "assistant", "content": "first"}
    assert (second.json()["model"], first.json()["model"]) == ("other", "m")
    assert exhausted.status_code == 500
    assert exhausted.json()["error"]["message"] == (
        "the scripted LLM server's script is exhausted after 2 replies and it has no responder; "
        "add more ScriptedReply items"
    )
    assert server.requests == [BODY, BODY, BODY]


def test_scripted_server_reports_a_broken_responder_and_a_non_json_request():
    def responder(body):
        raise KeyError("stage")

    with ScriptedLlmServer(responder=responder) as server, httpx2.Client(base_url=server.base_url) as http:
        broken = http.post("/chat/completions", json=BODY)
        not_json = http.post("/chat/completions", content=b"{nope")

    assert (broken.status_code, broken.json()["error"]["message"]) == (
        500, "the scripted responder raised KeyError: 'stage'"
    )
    assert not_json.status_code == 400
    assert not_json.json()["error"]["message"].startswith("the request body is not JSON")


@pytest.mark.anyio
async def test_scripted_server_responder_answers_by_content_after_the_script():
    def responder(body):
        prompt = body["messages"][-1]["content"]
        return ScriptedReply(content=f"echo {prompt}", completion_tokens=7)

    async with ScriptedLlmServer(["scripted first"], responder=responder) as server, LlmClient() as llm:
        settings = fast_settings(server)
        first = await llm.request([{"role": "user", "content": "a"}], settings)
        second = await llm.request([{"role": "user", "content": "b"}], settings)
        server.add("added later")
        third = await llm.request([{"role": "user", "content": "c"}], settings)

    assert [first.content, second.content, third.content] == ["scripted first", "echo b", "added later"]
    assert second.completion_tokens == 7
    assert server.remaining == 0


def test_scripted_server_accepted_formats_refuse_json_schema_like_deepseek():
    with ScriptedLlmServer(["{}"], accepted_formats={"json_object", "text"}) as server:
        with httpx2.Client(base_url=server.base_url) as http:
            refused = http.post("/chat/completions", json={**BODY, "response_format": {"type": "json_schema"}})
            accepted = http.post("/chat/completions", json={**BODY, "response_format": {"type": "json_object"}})
    assert refused.status_code == 400
    assert refused.json()["error"]["message"] == "response_format type 'json_schema' is not supported by this endpoint"
    assert accepted.status_code == 200


@pytest.mark.anyio
async def test_scripted_server_serves_200_concurrent_delayed_requests_together():
    async with ScriptedLlmServer(responder=lambda body: ScriptedReply(content="ok", delay_s=1.0)) as server:
        async with LlmClient() as llm:
            settings = fast_settings(server)
            started = time.perf_counter()
            replies = await asyncio.gather(
                *(llm.request([{"role": "user", "content": str(i)}], settings) for i in range(200))
            )
            elapsed = time.perf_counter() - started

    assert [reply.content for reply in replies] == ["ok"] * 200
    assert all(len(reply.calls) == 1 for reply in replies)  # no timeouts, no retries
    assert 1.0 <= elapsed < 5.0  # sequential would take 200 s


@pytest.mark.anyio
async def test_scripted_server_stop_answers_sleeping_requests_at_once():
    server = await ScriptedLlmServer([ScriptedReply(content="late", delay_s=30)]).__aenter__()
    async with LlmClient() as llm:
        request = llm.request([{"role": "user", "content": "x"}], fast_settings(server, max_retries=0))
        pending = asyncio.create_task(request)
        while not server.requests:
            await asyncio.sleep(0.01)
        started = time.perf_counter()
        await server.__aexit__(None, None, None)
        stopped_in = time.perf_counter() - started
        with pytest.raises(LlmUnavailable, match="HTTP 503: the scripted LLM server is stopping"):
            await pending
    assert stopped_in < 2.0
