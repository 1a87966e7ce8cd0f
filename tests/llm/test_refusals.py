"""Refusals read from the engines' own words (copied from their sources and from users' reports)."""

import pytest

from app.llm._refusals import Refusal, classify, error_fields

WITH_FORMAT = {"model": "m", "messages": [], "max_tokens": 8000, "response_format": {"type": "json_schema"}}


def _openai(message, param=None, code="invalid_request_error"):
    return {"error": {"message": message, "type": "invalid_request_error", "param": param, "code": code}}


CASES = {
    "openai max_tokens": (_openai(
        "Unsupported parameter: 'max_tokens' is not supported with this model. Use 'max_completion_tokens' instead.",
        "max_tokens", "unsupported_parameter"), Refusal("token_parameter", parameter="max_tokens")),
    "openai temperature": (_openai(
        "Unsupported value: 'temperature' does not support 0.2 with this model. Only the default (1) value is supported.",
        "temperature", "unsupported_value"), Refusal("parameter", parameter="temperature")),
    "openai o3-mini temperature": (_openai(
        "Unsupported parameter: 'temperature' is not supported with this model.", "temperature",
        "unsupported_parameter"), Refusal("parameter", parameter="temperature")),
    "openai top_p": (_openai("Unsupported parameter: 'top_p' is not supported with this model.", "top_p",
                             "unsupported_parameter"), Refusal("parameter", parameter="top_p")),
    "openai o1 stream": (_openai(
        "Unsupported value: 'stream' does not support true with this model. Only the default (false) value is supported.",
        "stream", "unsupported_value"), Refusal("stream")),
    "openai too large": (_openai(
        "max_tokens is too large: 100000. This model supports at most 16384 completion tokens, whereas you provided "
        "100000.", "max_tokens", "invalid_value"), Refusal("max_tokens_range", limit=16384)),
    "openai context": (_openai(
        "This model's maximum context length is 128000 tokens. However, your messages resulted in 130000 tokens. "
        "Please reduce the length of the messages.", "messages", "context_length_exceeded"),
        Refusal("prompt_too_long", context_tokens=128000, prompt_tokens=130000)),
    "deepseek range": (_openai("Invalid max_tokens value, the valid range of max_tokens is [1, 8192]"),
                       Refusal("max_tokens_range", limit=8192)),
    "deepseek format": (_openai("This response_format type is unavailable now"), Refusal("format")),
    "deepseek 2025 format (422)": ({"error": {
        "message": "Failed to deserialize the JSON body into the target type: response_format: response_format.type "
        "`json_schema` is unavailable now at line 1 column 12440", "type": "invalid_request_error"}}, Refusal("format")),
    "vllm context": ({"error": {
        "message": "'max_tokens' or 'max_completion_tokens' is too large: 8000. This model's maximum context length is "
        "4096 tokens and your request has 2778 input tokens (8000 > 4096 - 2778).", "type": "BadRequestError",
        "param": "max_tokens", "code": 400}}, Refusal("context", limit=1318, context_tokens=4096, prompt_tokens=2778)),
    "vllm before 0.6 context": ({
        "object": "error", "message": "This model's maximum context length is 4096 tokens. However, you requested 5000 "
        "tokens (1000 in the messages, 4000 in the completion). Please reduce the length of the messages or completion.",
        "type": "BadRequestError", "param": None, "code": 400},
        Refusal("context", limit=3096, context_tokens=4096, prompt_tokens=1000)),
    "vllm prompt too long": ({"error": {
        "message": "This model's maximum context length is 4096 tokens. However, your request has 4176 input tokens. "
        "Please reduce the length of the input messages.", "type": "BadRequestError", "param": "input_tokens",
        "code": 400}}, Refusal("prompt_too_long", context_tokens=4096, prompt_tokens=4176)),
    "llama.cpp context": ({"error": {
        "code": 400, "message": "request (69716 tokens) exceeds the available context size (65536 tokens), try "
        "increasing it", "type": "exceed_context_size_error", "n_prompt_tokens": 69716, "n_ctx": 65536}},
        Refusal("prompt_too_long", context_tokens=65536, prompt_tokens=69716)),
    "llama.cpp before 2025 context": ({"error": {
        "code": 400, "message": "the request exceeds the available context size, try increasing it",
        "type": "exceed_context_size_error"}}, Refusal("prompt_too_long")),
    "tgi context (422)": ({
        "error": "Input validation error: `inputs` tokens + `max_new_tokens` must be <= 4096. Given: 1000 `inputs` "
        "tokens and 4000 `max_new_tokens`", "error_type": "validation"},
        Refusal("context", limit=3096, context_tokens=4096, prompt_tokens=1000)),
    "tgi max_new_tokens (422)": ({
        "error": "Input validation error: `max_new_tokens` must be <= 2048. Given: 4096", "error_type": "validation"},
        Refusal("max_tokens_range", limit=2048)),
    "tgi inputs (422)": ({
        "error": "Input validation error: `inputs` must have less than 2048 tokens. Given: 2222",
        "error_type": "validation"}, Refusal("prompt_too_long", context_tokens=2048, prompt_tokens=2222)),
    "fastapi extra field (422)": ({"detail": [{
        "type": "extra_forbidden", "loc": ["body", "stream_options"], "msg": "Extra inputs are not permitted",
        "input": {"include_usage": True}}]}, Refusal("stream_options")),
    "fastapi format literal (422)": ({"detail": [{
        "type": "literal_error", "loc": ["body", "response_format", "type"], "msg": "Input should be 'text' or "
        "'json_object'", "input": "json_schema"}]}, Refusal("format")),
    "unrelated": (_openai("Invalid 'messages[1].role': 'robot'.", "messages"), Refusal("other")),
}


@pytest.mark.parametrize("case", CASES, ids=list(CASES))
def test_classify_reads_each_engines_refusal(case):
    data, expected = CASES[case]
    message, param = error_fields(data)
    assert classify(message, param, data, WITH_FORMAT) == expected


def test_a_format_word_without_a_response_format_in_the_request_is_no_format_refusal():
    data = _openai("This response_format type is unavailable now")
    message, param = error_fields(data)
    assert classify(message, param, data, {"model": "m", "messages": []}) == Refusal("other")
