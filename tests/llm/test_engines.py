"""Each engine family's typical refusal, played word for word by the scripted server over real HTTP, and
what the client does about it: rename or leave out a parameter, clamp max_tokens once to what the
server states, fall back from a refused format, or fail at once naming the setting to change."""

import pytest
from pydantic import BaseModel

from app.llm import LlmClient, LlmRequestError, LlmUnavailable
from app.llm.testing import ENGINES, Engine, ScriptedLlmServer, ScriptedReply
from tests.utils.scripted_llm import fast_settings

pytestmark = pytest.mark.anyio

GOOD = '{"waypoints": [[1.0, 2.0], [3.5, 4.0]]}'


class TaskPlan(BaseModel):
    waypoints: list[tuple[float, float]]


def messages(chars: int = 40) -> list[dict[str, str]]:
    return [{"role": "system", "content": "You plan robot paths."}, {"role": "user", "content": "Go to A. " + "x" * chars}]


async def test_openai_reasoning_model_gets_max_completion_tokens_and_no_sampling_then_remembers():
    async with ScriptedLlmServer([GOOD, GOOD], engine=ENGINES["openai-reasoning"]) as server, LlmClient() as llm:
        first = await llm.request(messages(), fast_settings(server, stage="task", max_tokens=8192), TaskPlan)
        second = await llm.request(messages(), fast_settings(server, stage="task", max_tokens=8192), TaskPlan)

    assert first.parsed is not None and second.parsed is not None
    assert [call.status_code for call in first.calls] == [400, 400, 400, 200]
    assert first.calls[0].error == (
        "HTTP 400: Unsupported parameter: 'max_tokens' is not supported with this model. Use 'max_completion_tokens' instead."
    )
    assert first.calls[1].error == (
        "HTTP 400: Unsupported value: 'temperature' does not support 0.2 with this model. Only the default (1) value "
        "is supported."
    )
    sent = server.requests[3]
    assert sent["max_completion_tokens"] == 8192 and "max_tokens" not in sent
    assert "temperature" not in sent and "top_p" not in sent
    assert first.notes == [
        "sent max_completion_tokens instead of max_tokens (the endpoint refuses max_tokens)",
        "left out temperature (the endpoint refuses temperature = 0.2)",
        "left out top_p (the endpoint refuses top_p = 1.0)",
    ]
    assert len(second.calls) == 1 and second.notes == []  # learned: the second plan pays nothing
    assert second.parameters["max_completion_tokens"] == 8192 and second.parameters["stream"] is True


async def test_forced_token_limit_parameter_fails_at_once_naming_the_setting():
    async with ScriptedLlmServer([GOOD], engine=ENGINES["openai-reasoning"]) as server, LlmClient() as llm:
        with pytest.raises(LlmRequestError) as raised:
            await llm.request(messages(), fast_settings(server, stage="controller", token_limit_parameter="max_tokens"))
    assert len(server.requests) == 1
    assert raised.value.message.endswith("; set T3_LLM_CONTROLLER_TOKEN_LIMIT_PARAMETER to auto or max_completion_tokens")


async def test_sampling_parameters_omit_sends_neither_and_send_refuses_to_drop_them():
    engine = ENGINES["openai-reasoning"]
    async with ScriptedLlmServer([GOOD], engine=engine) as server, LlmClient() as llm:
        reply = await llm.request(messages(), fast_settings(server, sampling_parameters="omit"))
        assert "temperature" not in server.requests[-1] and "top_p" not in server.requests[-1]
        assert [call.status_code for call in reply.calls] == [400, 200]  # only max_tokens was refused
        with pytest.raises(LlmRequestError, match="set T3_LLM_SAMPLING_PARAMETERS to auto or omit$"):
            await llm.request(messages(), fast_settings(server, model="other", sampling_parameters="send"))


async def test_deepseek_max_tokens_above_its_range_is_clamped_once_and_remembered():
    script = [GOOD, GOOD]
    async with ScriptedLlmServer(script, engine=ENGINES["deepseek"]) as server, LlmClient() as llm:
        first = await llm.request(messages(), fast_settings(server, stage="task", max_tokens=16384), TaskPlan)
        second = await llm.request(messages(), fast_settings(server, stage="task", max_tokens=16384), TaskPlan)

    assert [call.status_code for call in first.calls] == [400, 200]
    assert first.calls[0].error == "HTTP 400: Invalid max_tokens value, the valid range of max_tokens is [1, 8192]"
    assert [body["max_tokens"] for body in server.requests] == [16384, 8192, 8192]
    assert first.notes == [
        "max_tokens 16384 lowered to 8192, the most the endpoint takes (set T3_LLM_TASK_MAX_TOKENS to stop this)"
    ]
    assert second.notes == ["max_tokens 16384 lowered to 8192, the most the endpoint takes"]
    assert len(second.calls) == 1


async def test_deepseek_refused_json_schema_falls_back_while_a_range_error_does_not_touch_the_format():
    async with ScriptedLlmServer([GOOD], engine=ENGINES["deepseek"], accepted_formats={"json_object", "text"}) as server:
        async with LlmClient() as llm:
            reply = await llm.request(messages(), fast_settings(server, max_tokens=20000), TaskPlan)
    formats = [(body["response_format"]["type"], body["max_tokens"]) for body in server.requests]
    assert formats == [("json_schema", 20000), ("json_schema", 8192), ("json_object", 8192)]
    assert reply.calls[1].error == "HTTP 400: This response_format type is unavailable now"
    assert reply.mode == "json_object" and reply.parsed is not None


@pytest.mark.parametrize("engine", ["vllm", "vllm-0.5", "tgi"])
async def test_prompt_plus_max_tokens_above_the_context_is_clamped_to_the_room_the_server_states(engine):
    async with ScriptedLlmServer([GOOD, GOOD], engine=ENGINES[engine]) as server, LlmClient() as llm:
        first = await llm.request(messages(3000), fast_settings(server, max_tokens=8192), TaskPlan)
        second = await llm.request(messages(3000), fast_settings(server, max_tokens=8192), TaskPlan)

    prompt = ENGINES[engine].prompt_tokens(server.requests[0])
    assert first.calls[0].status_code == (422 if engine == "tgi" else 400)
    assert [body["max_tokens"] for body in server.requests[:2]] == [8192, 4096 - prompt]
    assert first.parsed is not None and f"the server's context is 4096 tokens and the prompt takes {prompt}" in first.notes[0]
    # The context is remembered: the next request fits at once (its prompt estimated from the usage seen).
    assert len(second.calls) == 1 and server.requests[2]["max_tokens"] <= 4096 - prompt
    assert second.notes[0].endswith("the endpoint's context is 4096 tokens and the prompt takes the rest")


async def test_context_too_small_for_an_answer_fails_at_once_naming_both_settings():
    engine = Engine(context_tokens=4096, context_wording="vllm", chars_per_token=3.0)
    async with ScriptedLlmServer([GOOD], engine=engine) as server, LlmClient() as llm:
        with pytest.raises(LlmRequestError) as raised:
            await llm.request(messages(12000), fast_settings(server, stage="time", max_tokens=4000))
    assert len(server.requests) == 1
    message = raised.value.message
    prompt = engine.prompt_tokens(server.requests[0])
    assert "'max_tokens' or 'max_completion_tokens' is too large: 4000. This model's maximum context length is 4096" in message
    assert f"leaving {4096 - prompt} for the answer (max_tokens = 4000)" in message
    assert "vLLM: --max-model-len" in message and message.endswith("or lower T3_LLM_TIME_MAX_TOKENS")


@pytest.mark.parametrize("engine", ["llama.cpp", "vllm"])
async def test_prompt_longer_than_the_context_fails_at_once_saying_how_to_raise_it(engine):
    async with ScriptedLlmServer([GOOD], engine=ENGINES[engine]) as server, LlmClient() as llm:
        with pytest.raises(LlmRequestError) as raised:
            await llm.request(messages(15000), fast_settings(server, max_tokens=1000), TaskPlan)
    prompt = ENGINES[engine].prompt_tokens(server.requests[0])
    assert len(server.requests) == 1 and raised.value.status_code == 400
    assert f"the prompt ({prompt} tokens) does not fit the server's context of 4096 tokens" in raised.value.message
    assert "Ollama: OLLAMA_CONTEXT_LENGTH or num_ctx in a Modelfile" in raised.value.message
    assert "llama.cpp: -c/--ctx-size" in raised.value.message


async def test_llama_cpp_reply_cut_where_the_context_fills_names_the_context_not_only_max_tokens():
    reply_text = '{"waypoints": [[1.0, 2.0], [3.5, 4.0]]}' + " " * 20000
    async with ScriptedLlmServer([ScriptedReply(content=reply_text)], engine=ENGINES["llama.cpp"]) as server:
        async with LlmClient() as llm:
            reply = await llm.request(messages(9000), fast_settings(server, max_tokens=8192))
    assert reply.finish_reason == "length"
    prompt = ENGINES["llama.cpp"].prompt_tokens(server.requests[0])
    assert reply.cut_off == (
        f"cut off at the token limit (max_tokens = 8192, finish_reason 'length'; the server stopped after "
        f"{4096 - prompt} tokens, below max_tokens: prompt ({prompt}) and reply filled its context, about 4096 tokens)"
    )


async def test_an_unrelated_400_with_a_format_fails_at_once_instead_of_walking_the_formats():
    refusal = ScriptedReply(status=400, error_body={"error": {"message": "Invalid 'messages[1].role': 'robot'.",
                                                              "type": "invalid_request_error", "param": "messages"}})
    async with ScriptedLlmServer([refusal]) as server, LlmClient() as llm:
        with pytest.raises(LlmRequestError) as raised:
            await llm.request(messages(), fast_settings(server, stage="task"), TaskPlan)
    assert len(server.requests) == 1
    assert raised.value.message.endswith(
        "refused the request: HTTP 400: Invalid 'messages[1].role': 'robot'.; if the endpoint does not take "
        "response_format json_schema, set T3_LLM_TASK_STRUCTURED_OUTPUT to a weaker mode (json_object or text)"
    )


async def test_a_422_about_the_format_falls_back_like_a_400():
    deepseek_2025 = Engine(
        format_refusal={"error": {"message": "Failed to deserialize the JSON body into the target type: response_format: "
                                  "response_format.type `json_schema` is unavailable now at line 1 column 12440",
                                  "type": "invalid_request_error"}},
        format_refusal_status=422,
    )
    async with ScriptedLlmServer([GOOD], engine=deepseek_2025, accepted_formats={"json_object"}) as server:
        async with LlmClient() as llm:
            reply = await llm.request(messages(), fast_settings(server), TaskPlan)
    assert [call.status_code for call in reply.calls] == [422, 200]
    assert reply.mode == "json_object" and reply.parsed is not None


async def test_fastapi_server_forbidding_stream_options_is_answered_by_leaving_them_out():
    async with ScriptedLlmServer([GOOD], engine=ENGINES["fastapi-strict"]) as server, LlmClient() as llm:
        reply = await llm.request(messages(), fast_settings(server), TaskPlan)
    assert [call.status_code for call in reply.calls] == [422, 200]
    assert "stream_options" in server.requests[0] and "stream_options" not in server.requests[1]
    assert server.requests[1]["stream"] is True and reply.parsed is not None


async def test_every_adjustment_counts_against_the_call_budget():
    async with ScriptedLlmServer([GOOD], engine=ENGINES["openai-reasoning"]) as server, LlmClient() as llm:
        with pytest.raises(LlmUnavailable, match=r"the call budget \(2 calls\) leaves none to try again"):
            await llm.request(messages(), fast_settings(server), TaskPlan, max_calls=2)
    assert len(server.requests) == 2


async def test_the_client_learns_an_endpoints_characters_per_token_for_history_bounds():
    from app.dialogue import estimate_tokens

    prompt = messages(2970)  # 3000 characters in all
    async with ScriptedLlmServer([ScriptedReply(content="ok", prompt_tokens=1200)]) as server, LlmClient() as llm:
        settings = fast_settings(server)
        assert llm.chars_per_token(settings) is None
        await llm.request(prompt, settings)
        learned = llm.chars_per_token(settings)
    assert learned == pytest.approx(3000 / 1200)
    assert estimate_tokens("x" * 3000) == 1001  # about three characters a token until the endpoint says
    assert estimate_tokens("x" * 3000, learned) == 1201


async def test_a_prompt_ollama_truncated_silently_is_noted_and_teaches_no_token_ratio():
    async with ScriptedLlmServer([GOOD], engine=ENGINES["ollama-4k"]) as server, LlmClient() as llm:
        settings = fast_settings(server)
        reply = await llm.request(messages(20000), settings, TaskPlan)
        assert llm.chars_per_token(settings) is None
    assert reply.parsed is not None and reply.calls[0].prompt_tokens == 4096
    assert reply.notes == [
        "the endpoint counted 4096 prompt tokens for 20030 characters: it kept only part of the prompt, as Ollama "
        "does beyond its context: raise the server's context (Ollama: OLLAMA_CONTEXT_LENGTH or num_ctx in a "
        "Modelfile; vLLM: --max-model-len; llama.cpp: -c/--ctx-size) or use a model with a longer one"
    ]
