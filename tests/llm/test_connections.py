"""LlmClient's connections: the limit (a setting), the split into small pools, keep-alive across bursts."""

import asyncio
import time

import pytest
from pydantic import ValidationError

from app.llm import LlmClient, LlmConfigError, LlmSettings
from app.llm.testing import ScriptedLlmServer, ScriptedReply
from app.llm._pools import POOL_CONNECTIONS, ConnectionPools
from tests.utils.scripted_llm import fast_settings

MESSAGES = [{"role": "user", "content": "Go to A."}]


def stamping(delay_s: float, stamps: list[float]):
    """A responder that notes when each request arrived and answers "ok" after `delay_s`."""

    def respond(body):
        stamps.append(time.monotonic())
        return ScriptedReply(content="ok", delay_s=delay_s)

    return respond


@pytest.mark.parametrize(
    ("limit", "sizes"),
    [(512, (POOL_CONNECTIONS,) * 16), (1, (1,)), (32, (32,)), (40, (20, 20)), (100, (25, 25, 25, 25))],
)
def test_pools_split_the_limit_evenly_into_pools_of_at_most_32(limit, sizes):
    assert ConnectionPools(limit).sizes == sizes


def test_connection_limit_is_a_setting_read_from_the_environment(monkeypatch):
    monkeypatch.delenv("T3_LLM_MAX_CONNECTIONS", raising=False)
    assert LlmSettings().max_connections == 512
    monkeypatch.setenv("T3_LLM_MAX_CONNECTIONS", "48")
    settings = LlmSettings()
    assert settings.max_connections == 48
    assert LlmClient.from_settings(settings)._http.sizes == (24, 24)
    monkeypatch.setenv("T3_LLM_MAX_CONNECTIONS", "0")
    with pytest.raises(ValidationError, match="max_connections"):
        LlmSettings()
    with pytest.raises(LlmConfigError, match="must be at least 1, not 0"):
        LlmClient(max_connections=0)


@pytest.mark.anyio
async def test_requests_beyond_the_connection_limit_wait_for_a_free_connection():
    stamps: list[float] = []
    async with ScriptedLlmServer(responder=stamping(0.3, stamps)) as server, LlmClient(max_connections=3) as llm:
        replies = await asyncio.gather(*(llm.request(MESSAGES, fast_settings(server)) for _ in range(6)))

    assert [reply.content for reply in replies] == ["ok"] * 6
    stamps.sort()
    # The fourth request can only be sent once one of the first three has had its 0.3 s answer.
    assert stamps[3] - stamps[0] >= 0.29
    assert len(set(server.peers)) == 3


@pytest.mark.anyio
async def test_a_burst_of_requests_is_sent_at_once_and_the_next_burst_reuses_every_connection():
    stamps: list[float] = []
    async with ScriptedLlmServer(responder=stamping(1.0, stamps)) as server, LlmClient() as llm:
        for _ in range(2):
            await asyncio.gather(*(llm.request(MESSAGES, fast_settings(server)) for _ in range(100)))

    first, second = sorted(stamps[:100]), sorted(stamps[100:])
    assert first[-1] - first[0] < 1.0  # all 100 in flight together, across several pools
    assert second[0] - first[0] >= 0.99
    # Keep-alive holds all 100 connections between the bursts: the second opens none.
    assert set(server.peers[100:]) == set(server.peers[:100]) and len(set(server.peers)) == 100


@pytest.mark.anyio
async def test_one_request_at_a_time_keeps_to_one_connection():
    async with ScriptedLlmServer(["a", "b", "c"]) as server, LlmClient() as llm:
        for _ in range(3):
            await llm.request(MESSAGES, fast_settings(server))
    assert len(set(server.peers)) == 1

