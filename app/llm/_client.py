"""`LlmClient`: the one I/O seam to any OpenAI-compatible chat-completions endpoint.

`request(messages, settings, output_type)` sends one chat completion (retrying, falling back to weaker
structured-output modes) and returns an `LlmReply`. Every HTTP request becomes an `LlmCallRecord`;
every httpx2 exception is mapped to an `LlmError` here and nowhere else.
"""

import asyncio
import email.utils
import logging
import random
import time
from typing import Any

import httpx2
from pydantic import BaseModel, ConfigDict, Field, SerializeAsAny

from app.domain import LlmCallRecord
from app.llm._errors import LlmConfigError, LlmError, LlmRequestError, LlmUnavailable, redact
from app.llm._pools import ConnectionPools
from app.llm._settings import DEFAULT_MAX_CONNECTIONS, LlmSettings, ModelSettings, StructuredOutputMode
from app.llm._structured import (
    FALLBACK_ORDER,
    parse_structured,
    response_format,
    split_reasoning,
    with_schema_instruction,
)

logger = logging.getLogger("app.llm")

_RETRY_STATUSES = frozenset({408, 409, 429})
# Everything httpx2 raises (HTTPError covers RequestError and HTTPStatusError; the rest stand alone).
HTTPX_ERRORS = (httpx2.HTTPError, httpx2.InvalidURL, httpx2.StreamError, httpx2.CookieConflict)
_ERROR_BODY_CHARS = 300


class LlmReply(BaseModel):
    """What one `LlmClient.request` returns.

    `content` has the reasoning removed; `parsed` is the validated `output_type` instance, or None with
    `parse_error` saying why (short enough to send back to the model). Tokens sum over `calls` (one
    record per HTTP request, retries and fallbacks included); `latency_s` is the wall time of the whole
    request, backoff included. `messages` are the messages actually sent by the last call.
    """

    model_config = ConfigDict(frozen=True)

    content: str
    reasoning: str | None = None
    parsed: SerializeAsAny[BaseModel] | None = None
    parse_error: str | None = None
    prompt_tokens: int = 0
    completion_tokens: int = 0
    latency_s: float = 0.0
    model: str
    finish_reason: str | None = None
    mode: StructuredOutputMode = "text"
    messages: list[dict[str, str]] = Field(default_factory=list)
    calls: list[LlmCallRecord] = Field(default_factory=list)


class _FormatRefused(Exception):
    """A 400 while asking for a structured-output mode: the caller falls back to a weaker one."""


class _Retryable(Exception):
    def __init__(self, message: str, status_code: int | None = None, retry_after: float | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.status_code = status_code
        self.retry_after = retry_after


def map_transport_error(exc: Exception, secrets: list[str | None], timeout_s: float) -> LlmError | _Retryable:
    """Translate an httpx2 exception: a `_Retryable` for provider trouble, else the final `LlmError`."""
    detail = redact(f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__, secrets)
    if isinstance(exc, (httpx2.UnsupportedProtocol, httpx2.InvalidURL)):
        return LlmConfigError(f"the LLM base URL cannot be used ({detail}); check T3_LLM_BASE_URL")
    if isinstance(exc, httpx2.TimeoutException):
        return _Retryable(f"timed out after {timeout_s:g} s ({detail})")
    if isinstance(exc, (httpx2.TransportError, httpx2.DecodingError)):
        return _Retryable(f"transport error ({detail})")
    return LlmRequestError(f"the HTTP request to the LLM endpoint failed ({detail})")


def _token_count(usage: Any, key: str) -> int:
    """A usage count, 0 when the provider sends none (or something that is not a count)."""
    value = usage.get(key) if isinstance(usage, dict) else None
    return value if isinstance(value, int) and value >= 0 else 0


def parse_retry_after(headers: httpx2.Headers, now: float | None = None) -> float | None:
    """Seconds to wait from `retry-after-ms`, or `Retry-After` as seconds or an HTTP date; None if absent."""
    if (milliseconds := headers.get("retry-after-ms")) is not None:
        try:
            return max(0.0, float(milliseconds) / 1000)
        except ValueError:
            pass
    value = headers.get("retry-after")
    if value is None:
        return None
    try:
        return max(0.0, float(value))
    except ValueError:
        pass
    try:
        moment = email.utils.parsedate_to_datetime(value)
    except (TypeError, ValueError):
        return None
    return max(0.0, moment.timestamp() - (time.time() if now is None else now))


class LlmClient:
    """Chat completions against OpenAI-compatible endpoints (OpenAI, DeepSeek, Gemini, vLLM, Ollama, llama.cpp).

    One instance per event loop serves many concurrent plans: up to `max_connections` requests in flight
    (512 by default; `LlmSettings.max_connections`, `T3_LLM_MAX_CONNECTIONS`), more wait for a free
    connection. It remembers per (base URL, model) which structured-output mode the endpoint accepted, so
    later calls start there. Use it as `async with LlmClient() as llm`, or call `aclose()`. A given
    `http_client` (e.g. with `httpx2.MockTransport`) is used as is and not closed.
    """

    def __init__(
        self,
        http_client: httpx2.AsyncClient | None = None,
        *,
        max_connections: int = DEFAULT_MAX_CONNECTIONS,
        rng: random.Random | None = None,
    ) -> None:
        self._owns_http = http_client is None
        self._http: httpx2.AsyncClient | ConnectionPools = http_client or ConnectionPools(max_connections)
        self._rng = rng or random.Random()
        self._modes: dict[tuple[str, str], StructuredOutputMode] = {}

    @classmethod
    def from_settings(cls, settings: LlmSettings, *, rng: random.Random | None = None) -> "LlmClient":
        """A client with the connection limit of the service's settings."""
        return cls(max_connections=settings.max_connections, rng=rng)

    async def __aenter__(self) -> "LlmClient":
        return self

    async def __aexit__(self, *exc_info: object) -> None:
        await self.aclose()

    async def aclose(self) -> None:
        if self._owns_http:
            await self._http.aclose()

    def structured_mode(self, settings: ModelSettings) -> StructuredOutputMode:
        """The mode the next structured request to this endpoint and model starts with."""
        return self._modes.get((settings.base_url, settings.model), settings.structured_output)

    async def request(
        self,
        messages: list[dict[str, str]],
        settings: ModelSettings,
        output_type: type[BaseModel] | None = None,
        *,
        max_calls: int | None = None,
    ) -> LlmReply:
        """Send one chat completion; parse and validate the reply locally when `output_type` is given.

        `max_calls` bounds the HTTP requests this makes, retries and structured-output fallbacks included
        (a plan's LLM call budget); it lowers `settings.max_retries` where it is smaller.

        Raises `LlmUnavailable` when the retry budget (or `max_calls`) is spent, `LlmRequestError` when the
        endpoint refuses the request, `LlmConfigError` for an unusable URL. A reply that does not validate
        is not an error: see `LlmReply.parse_error`.
        """
        if max_calls is not None and max_calls < 1:
            raise ValueError(f"max_calls must be at least 1, not {max_calls}")
        started = time.perf_counter()
        calls: list[LlmCallRecord] = []
        mode: StructuredOutputMode = self.structured_mode(settings) if output_type else "text"
        while True:
            needs_instruction = output_type is not None and mode != "json_schema"
            sent = with_schema_instruction(messages, output_type, mode) if needs_instruction else messages
            body = self._body(sent, settings, mode, output_type)
            try:
                data = await self._post_with_retries(body, settings, calls, max_calls)
                break
            except _FormatRefused as refused:
                if max_calls is not None and len(calls) >= max_calls:
                    raise LlmUnavailable(
                        f"{settings.model} at {settings.base_url} refused response_format {mode} and the call "
                        f"budget ({max_calls} calls) leaves none to try a weaker mode: {refused}",
                        status_code=400,
                        calls=calls,
                    ) from None
                # Only requests with a response_format are refused this way, so a weaker mode exists.
                weaker = FALLBACK_ORDER[FALLBACK_ORDER.index(mode) + 1]
                logger.info(
                    "%s at %s refused response_format %s (HTTP 400); falling back to %s",
                    settings.model, settings.base_url, mode, weaker,
                )
                mode = weaker
        if output_type is not None:
            self._modes[(settings.base_url, settings.model)] = mode
        return self._reply(data, settings, output_type, mode, sent, calls, time.perf_counter() - started)

    def _body(
        self,
        messages: list[dict[str, str]],
        settings: ModelSettings,
        mode: StructuredOutputMode,
        output_type: type[BaseModel] | None,
    ) -> dict[str, Any]:
        body: dict[str, Any] = {
            "model": settings.model,
            "messages": messages,
            "temperature": settings.temperature,
            "top_p": settings.top_p,
            "max_tokens": settings.max_tokens,
            "stream": False,
        }
        if output_type is not None and (fmt := response_format(mode, output_type)) is not None:
            body["response_format"] = fmt
        return body

    async def _post_with_retries(
        self, body: dict[str, Any], settings: ModelSettings, calls: list[LlmCallRecord], max_calls: int | None
    ) -> dict[str, Any]:
        # Retries are calls too: the budget bounds them (earlier calls of this request count).
        max_retries = settings.max_retries
        if max_calls is not None:
            max_retries = min(max_retries, max_calls - len(calls) - 1)
        secrets = [settings.api_key.get_secret_value() if settings.api_key else None]
        headers = {"Content-Type": "application/json"}
        if settings.api_key is not None:
            headers["Authorization"] = f"Bearer {settings.api_key.get_secret_value()}"
        retry = 0
        while True:
            try:
                return await self._post_once(body, headers, settings, secrets, calls)
            except _Retryable as failure:
                if retry >= max_retries:
                    limit = " (the call budget allows no more)" if max_retries < settings.max_retries else ""
                    raise LlmUnavailable(
                        f"{settings.model} at {settings.base_url} did not answer after {retry + 1} "
                        f"attempts{limit}; last: {failure.message}",
                        status_code=failure.status_code,
                        calls=calls,
                    ) from failure.__cause__
                delay = self._delay(retry, failure.retry_after, settings)
                retry += 1
                logger.warning(
                    "LLM call to %s failed (%s); retry %d of %d in %.2f s",
                    settings.model, failure.message, retry, max_retries, delay,
                )
                await asyncio.sleep(delay)

    async def _post_once(
        self,
        body: dict[str, Any],
        headers: dict[str, str],
        settings: ModelSettings,
        secrets: list[str | None],
        calls: list[LlmCallRecord],
    ) -> dict[str, Any]:
        started = time.perf_counter()
        try:
            response = await self._http.post(
                settings.chat_completions_url, json=body, headers=headers, timeout=settings.timeout_s
            )
            raw = response.content
        except HTTPX_ERRORS as exc:
            mapped = map_transport_error(exc, secrets, settings.timeout_s)
            latency = time.perf_counter() - started
            calls.append(LlmCallRecord(model=settings.model, latency_s=latency, error=mapped.message))
            if isinstance(mapped, LlmRequestError):
                mapped.calls = list(calls)
            raise mapped from exc
        latency = time.perf_counter() - started
        status = response.status_code
        data: dict[str, Any] | None = None
        try:
            parsed_body = response.json() if raw else None
            data = parsed_body if isinstance(parsed_body, dict) else None
        except ValueError:
            data = None
        usage = (data or {}).get("usage")
        record = LlmCallRecord(
            model=settings.model,
            latency_s=latency,
            prompt_tokens=_token_count(usage, "prompt_tokens"),
            completion_tokens=_token_count(usage, "completion_tokens"),
            status_code=status,
        )
        if status == 200 and data is not None and data.get("choices"):
            calls.append(record)
            return data
        error_text = self._error_text(status, data, raw, secrets)
        calls.append(record.model_copy(update={"error": error_text}))
        if status == 200:
            raise _Retryable(error_text, status)
        if status in _RETRY_STATUSES or status >= 500:
            raise _Retryable(error_text, status, parse_retry_after(response.headers))
        if status == 400 and "response_format" in body:
            raise _FormatRefused(error_text)
        raise LlmRequestError(
            f"{settings.model} at {settings.base_url} refused the request: {error_text}",
            status_code=status,
            calls=calls,
        )

    @staticmethod
    def _error_text(status: int, data: dict[str, Any] | None, raw: bytes, secrets: list[str | None]) -> str:
        if status == 200:
            detail = "a body without choices" if data is not None else "a body that is not a JSON object"
            return redact(f"HTTP 200 with {detail}: {raw[:_ERROR_BODY_CHARS].decode('utf-8', 'replace')}", secrets)
        message: Any = None
        if data is not None:
            error = data.get("error")
            message = error.get("message") if isinstance(error, dict) else error or data.get("detail")
        if not message:
            message = raw[:_ERROR_BODY_CHARS].decode("utf-8", "replace")
        return redact(f"HTTP {status}: {str(message)[:_ERROR_BODY_CHARS]}", secrets)

    def _delay(self, retry: int, retry_after: float | None, settings: ModelSettings) -> float:
        """Exponential backoff with jitter; at least the server's Retry-After (itself capped)."""
        backoff = min(settings.backoff_max_s, settings.backoff_s * 2**retry)
        jittered = backoff * (0.5 + self._rng.random() / 2)
        if retry_after is None:
            return jittered
        return max(min(retry_after, settings.retry_after_max_s), jittered)

    @staticmethod
    def _reply(
        data: dict[str, Any],
        settings: ModelSettings,
        output_type: type[BaseModel] | None,
        mode: StructuredOutputMode,
        sent: list[dict[str, str]],
        calls: list[LlmCallRecord],
        latency_s: float,
    ) -> LlmReply:
        choice = data["choices"][0] if isinstance(data["choices"], list) else {}
        message = choice.get("message") or {}
        content, reasoning = split_reasoning(message)
        finish_reason = choice.get("finish_reason")
        parsed = parse_error = None
        if output_type is not None:
            parsed, parse_error = parse_structured(content, output_type)
            if parse_error and finish_reason == "length":
                parse_error = (
                    f"your reply was cut off at the token limit (max_tokens = {settings.max_tokens}, finish_reason "
                    f"'length') before the answer was complete, so {parse_error}. Reason more briefly and end "
                    "with the JSON answer"
                )
        return LlmReply(
            content=content,
            reasoning=reasoning,
            parsed=parsed,
            parse_error=parse_error,
            prompt_tokens=sum(call.prompt_tokens for call in calls),
            completion_tokens=sum(call.completion_tokens for call in calls),
            latency_s=latency_s,
            model=str(data.get("model") or settings.model),
            finish_reason=finish_reason,
            mode=mode,
            messages=sent,
            calls=list(calls),
        )
