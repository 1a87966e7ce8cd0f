"""What a 400 or 422 from an endpoint is about, read from its words: `classify(...) -> Refusal`.

The client answers each kind differently (see `LlmClient.request`): a refused parameter is left out or
renamed, a token limit is clamped to the number the server states, a refused structured-output format
falls back to a weaker one, anything else fails at once. The patterns are the engines' own wording:

* OpenAI (reasoning models): "Unsupported parameter: 'max_tokens' is not supported with this model. Use
  'max_completion_tokens' instead.", "Unsupported value: 'temperature' does not support 0.2 with this model.
  Only the default (1) value is supported.", "max_tokens is too large: 100000. This model supports at most
  16384 completion tokens, whereas you provided 100000.", "This model's maximum context length is 128000
  tokens. However, your messages resulted in 130000 tokens. Please reduce the length of the messages."
* DeepSeek: "Invalid max_tokens value, the valid range of max_tokens is [1, 8192]", "This response_format
  type is unavailable now", and in 2025 a 422 "Failed to deserialize the JSON body into the target type:
  response_format: response_format.type `json_schema` is unavailable now at line 1 column 12440".
* vLLM: "'max_tokens' or 'max_completion_tokens' is too large: 8000. This model's maximum context length
  is 4096 tokens and your request has 2778 input tokens (8000 > 4096 - 2778).", before v0.6 "This model's
  maximum context length is 4096 tokens. However, you requested 5000 tokens (1000 in the messages, 4000
  in the completion). Please reduce the length of the messages or completion.", and for a prompt alone
  too long "This model's maximum context length is 4096 tokens. However, your request has 4176 input
  tokens. Please reduce the length of the input messages."
* llama.cpp: "request (5000 tokens) exceeds the available context size (4096 tokens), try increasing it"
  (older builds: "the request exceeds the available context size, try increasing it"). It refuses only a
  prompt larger than the context; a generation that fills the context stops with finish_reason "length".
* TGI (422): "Input validation error: `inputs` tokens + `max_new_tokens` must be <= 4096. Given: 1000
  `inputs` tokens and 4000 `max_new_tokens`", "Input validation error: `inputs` must have less than 4096
  tokens. Given: 5000".
* FastAPI-based servers (422): `{"detail": [{"type": "extra_forbidden", "loc": ["body", "stream_options"],
  ...}]}` for a field they do not take.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any, Literal

RefusalKind = Literal[
    "token_parameter",  # the endpoint wants the other name for the token limit (max_completion_tokens)
    "parameter",  # a sampling parameter (temperature, top_p) it does not take: leave it out
    "stream",  # it does not stream
    "stream_options",  # it streams but takes no stream_options
    "max_tokens_range",  # max_tokens above the most it allows (`limit`)
    "context",  # prompt + max_tokens above the context; `limit` is the room the prompt leaves, when stated
    "prompt_too_long",  # the prompt alone does not fit the context
    "format",  # the structured-output format (response_format) is refused
    "other",
]

SAMPLING_PARAMETERS = ("temperature", "top_p")
_TOKEN_PARAMETERS = ("max_tokens", "max_completion_tokens")


@dataclass(frozen=True)
class Refusal:
    kind: RefusalKind
    parameter: str | None = None
    limit: int | None = None  # the largest max_tokens the server states it would take
    context_tokens: int | None = None
    prompt_tokens: int | None = None


_UNSUPPORTED_PARAMETER = re.compile(r"Unsupported parameter: '(\w+)' is not supported with this model")
_UNSUPPORTED_VALUE = re.compile(r"Unsupported value: '(\w+)' does not support .{0,40} with this model")
_RANGE = re.compile(r"Invalid max_tokens value, the valid range of max_tokens is \[(\d+), (\d+)\]")
_OPENAI_TOO_LARGE = re.compile(r"(?:max_tokens|max_completion_tokens) is too large: \d+\. This model supports at most (\d+) completion tokens")
_TGI_NEW_TOKENS = re.compile(r"(?<!\+ )`max_new_tokens` must be <= (\d+)\. Given: \d+")
_VLLM_CONTEXT = re.compile(
    r"'max_tokens' or 'max_completion_tokens' is too large: \d+\. This model's maximum context length is (\d+) "
    r"tokens and your request has (\d+) input tokens"
)
_REQUESTED_CONTEXT = re.compile(
    r"maximum context length is (\d+) tokens\. However, you requested \d+ tokens \((\d+) in the messages, \d+ in the completion\)"
)
_TGI_CONTEXT = re.compile(r"`inputs` tokens \+ `max_new_tokens` must be <= (\d+)\. Given: (\d+) `inputs` tokens")
_PROMPT_TOO_LONG = (
    # (pattern, group of the context size, group of the prompt's tokens)
    (re.compile(r"maximum context length is (\d+) tokens\. However, your request has (\d+) input tokens"), 1, 2),
    (re.compile(r"maximum context length is (\d+) tokens\. However, your messages resulted in (\d+) tokens"), 1, 2),
    (re.compile(r"request \((\d+) tokens\) exceeds the available context size \((\d+) tokens\)"), 2, 1),
    (re.compile(r"`inputs` must have less than (\d+) tokens\. Given: (\d+)"), 1, 2),
)
_CONTEXT_WORDS = re.compile(
    r"exceeds the available context size|maximum context length|context length exceeded|context_length_exceeded"
    r"|exceed_context_size",
    re.IGNORECASE,
)
_FORMAT_WORDS = re.compile(
    r"response_format|json_schema|json schema|json_object|grammar|guided_json|structured output", re.IGNORECASE
)


def error_fields(data: dict[str, Any] | None) -> tuple[str | None, str | None]:
    """(message, param) of an error body in any of the shapes engines send.

    OpenAI, DeepSeek, llama.cpp and newer vLLM: `{"error": {"message", "param", ...}}`; vLLM before 0.8:
    `{"object": "error", "message", "param"}`; TGI and Ollama: `{"error": "..."}`; FastAPI: `{"detail": ...}`.
    """
    if not isinstance(data, dict):
        return None, None
    error = data.get("error")
    if isinstance(error, dict):
        message, param = error.get("message"), error.get("param")
    elif error:
        message, param = error, None
    elif data.get("message"):
        message, param = data.get("message"), data.get("param")
    else:
        message, param = data.get("detail"), None
    if message is not None and not isinstance(message, str):
        message = str(message)
    return message or None, param if isinstance(param, str) else None


def _extra_field(data: dict[str, Any] | None) -> str | None:
    """The body field a FastAPI-based server (pydantic, extra="forbid") says it does not take."""
    detail = data.get("detail") if isinstance(data, dict) else None
    if not isinstance(detail, list):
        return None
    for item in detail:
        if isinstance(item, dict) and item.get("type") == "extra_forbidden":
            location = item.get("loc")
            if isinstance(location, list) and len(location) == 2 and location[0] == "body":
                return str(location[1])
    return None


def _number(match: re.Match[str], group: int) -> int:
    return int(match.group(group))


def classify(message: str, param: str | None, data: dict[str, Any] | None, body: dict[str, Any]) -> Refusal:
    """What the refusal `message` (with `param`, from the error body `data`) of request `body` is about."""
    extra = _extra_field(data)
    if extra is not None:
        return _refused_field(extra, body)
    if match := _UNSUPPORTED_PARAMETER.search(message):
        return _refused_field(match.group(1), body)
    if match := _UNSUPPORTED_VALUE.search(message):
        return _refused_field(match.group(1), body)
    for pattern in (_VLLM_CONTEXT, _REQUESTED_CONTEXT, _TGI_CONTEXT):
        if match := pattern.search(message):
            context, prompt = _number(match, 1), _number(match, 2)
            return Refusal("context", limit=context - prompt, context_tokens=context, prompt_tokens=prompt)
    if match := _RANGE.search(message):
        return Refusal("max_tokens_range", limit=_number(match, 2))
    if (match := _OPENAI_TOO_LARGE.search(message)) or (match := _TGI_NEW_TOKENS.search(message)):
        return Refusal("max_tokens_range", limit=_number(match, 1))
    for pattern, context_group, prompt_group in _PROMPT_TOO_LONG:
        if match := pattern.search(message):
            return Refusal(
                "prompt_too_long", context_tokens=_number(match, context_group), prompt_tokens=_number(match, prompt_group)
            )
    if _CONTEXT_WORDS.search(message):
        n_ctx = data.get("error", {}).get("n_ctx") if isinstance(data, dict) and isinstance(data.get("error"), dict) else None
        return Refusal("prompt_too_long", context_tokens=n_ctx if isinstance(n_ctx, int) else None)
    if "stream_options" in message:
        return Refusal("stream_options")
    if "response_format" in body and (param == "response_format" or _FORMAT_WORDS.search(message)):
        return Refusal("format")
    return Refusal("other")


def _refused_field(name: str, body: dict[str, Any]) -> Refusal:
    if name in _TOKEN_PARAMETERS:
        return Refusal("token_parameter", parameter=name)
    if name in SAMPLING_PARAMETERS:
        return Refusal("parameter", parameter=name)
    if name in ("stream", "stream_options"):
        return Refusal(name)  # type: ignore[arg-type]
    if name == "response_format" and "response_format" in body:
        return Refusal("format")
    return Refusal("other", parameter=name)
