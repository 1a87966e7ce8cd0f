"""`LlmClient`: the one I/O seam to any OpenAI-compatible chat-completions endpoint.

`request(messages, settings, output_type)` sends one chat completion and returns an `LlmReply`. It
streams the reply (server-sent events, assembled by `app.llm._stream`), retries what a retry can help,
and answers each refusal (`app.llm._refusals`) the way it calls for: a refused parameter is renamed or
left out, a token limit is clamped once to the number the server states, a refused structured-output
format falls back to a weaker one; what it learned about the endpoint is kept for later requests
(`app.llm._endpoints`). Every HTTP request becomes an `LlmCallRecord`; every httpx2 exception is mapped
to an `LlmError` here and nowhere else.
"""

import asyncio
import contextlib
import email.utils
import json
import logging
import random
import time
from typing import Any

import httpx2
from pydantic import BaseModel, ConfigDict, Field, SerializeAsAny

from app.domain import LlmCallRecord
from app.llm._endpoints import MIN_ANSWER_TOKENS, EndpointState, prompt_chars
from app.llm._errors import LlmConfigError, LlmError, LlmRequestError, LlmUnavailable, redact
from app.llm._pools import ConnectionPools
from app.llm._refusals import Refusal, classify, error_fields
from app.llm._settings import DEFAULT_MAX_CONNECTIONS, LlmSettings, ModelSettings, StructuredOutputMode
from app.llm._stream import ReplyIncomplete, ReplyProgress, ReplyTimeout, StreamError, read_reply
from app.llm._structured import (
    FALLBACK_ORDER,
    parse_structured,
    response_format,
    split_reasoning,
    with_schema_instruction,
)

logger = logging.getLogger("app.llm")

_RETRY_STATUSES = frozenset({408, 409, 429})
_REFUSAL_STATUSES = frozenset({400, 422})
# Everything httpx2 raises (HTTPError covers RequestError and HTTPStatusError; the rest stand alone).
HTTPX_ERRORS = (httpx2.HTTPError, httpx2.InvalidURL, httpx2.StreamError, httpx2.CookieConflict)
_ERROR_BODY_CHARS = 300
# Adjustments one request may make (renamed or dropped parameters, a clamp, format fallbacks): each is
# learned once per endpoint, so a request needing more is talking to something that refuses everything.
_MAX_ADJUSTMENTS = 8
_CONTEXT_ADVICE = (
    "raise the server's context (Ollama: OLLAMA_CONTEXT_LENGTH or num_ctx in a Modelfile; vLLM: --max-model-len; "
    "llama.cpp: -c/--ctx-size) or use a model with a longer one"
)


class LlmReply(BaseModel):
    """What one `LlmClient.request` returns.

    `content` has the reasoning removed; `parsed` is the validated `output_type` instance, or None with
    `parse_error` saying why (short enough to send back to the model). Tokens sum over `calls` (one
    record per HTTP request, retries and fallbacks included); `latency_s` is the wall time of the whole
    request, backoff included. `messages` are the messages actually sent by the last call, `parameters`
    the rest of what it sent that matters (token limit and its name, sampling, streaming).
    `cut_off` says, for a reply that hit the token limit (finish_reason "length"), which limit it hit.
    `notes` list what the client did to get or read the reply (a clamp, a renamed parameter, a tool
    call read as the answer, bytes that were not UTF-8).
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
    cut_off: str | None = None
    mode: StructuredOutputMode = "text"
    messages: list[dict[str, str]] = Field(default_factory=list)
    parameters: dict[str, Any] = Field(default_factory=dict)
    notes: list[str] = Field(default_factory=list)
    calls: list[LlmCallRecord] = Field(default_factory=list)


class _Refused(Exception):
    """A 400 or 422 that may be answered by changing the request (see `app.llm._refusals`)."""

    def __init__(self, refusal: Refusal, message: str, status: int) -> None:
        super().__init__(message)
        self.refusal = refusal
        self.message = message
        self.status = status


class _Retryable(Exception):
    def __init__(
        self, message: str, status_code: int | None = None, retry_after: float | None = None, timeout: bool = False
    ) -> None:
        super().__init__(message)
        self.message = message
        self.status_code = status_code
        self.retry_after = retry_after
        self.timeout = timeout


def map_transport_error(exc: Exception, secrets: list[str | None], timeout_s: float) -> LlmError | _Retryable:
    """Translate an httpx2 exception: a `_Retryable` for provider trouble, else the final `LlmError`."""
    detail = redact(f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__, secrets)
    if isinstance(exc, (httpx2.UnsupportedProtocol, httpx2.InvalidURL)):
        return LlmConfigError(f"the LLM base URL cannot be used ({detail}); check T3_LLM_BASE_URL")
    if isinstance(exc, httpx2.TimeoutException):
        return _Retryable(f"timed out after {timeout_s:g} s ({detail})", timeout=True)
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


class _Request:
    """The state of one `LlmClient.request`: its calls, the adjustments made so far and the notes."""

    def __init__(self, settings: ModelSettings, max_calls: int | None, progress: ReplyProgress | None) -> None:
        self.settings = settings
        self.max_calls = max_calls
        self.progress = progress
        self.calls: list[LlmCallRecord] = []
        self.notes: list[str] = []
        self.max_tokens: int | None = None  # set by a clamp on a context refusal
        self.clamped = False
        self.renamed = False
        self.adjustments = 0
        self.utf8_replaced = 0

    def budget_left(self) -> bool:
        return self.max_calls is None or len(self.calls) < self.max_calls


class LlmClient:
    """Chat completions against OpenAI-compatible endpoints (OpenAI, DeepSeek, Gemini, vLLM, Ollama, llama.cpp).

    One instance per event loop serves many concurrent plans: up to `max_connections` requests in flight
    (512 by default; `LlmSettings.max_connections`, `T3_LLM_MAX_CONNECTIONS`), more wait for a free
    connection. It remembers per (base URL, model) what the endpoint accepted (structured-output mode,
    parameters, token limits, context size), so later calls start there. Use it as `async with
    LlmClient() as llm`, or call `aclose()`. A given `http_client` (e.g. with `httpx2.MockTransport`) is
    used as is and not closed.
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
        self._endpoints: dict[tuple[str, str], EndpointState] = {}
        self.closed = False

    @classmethod
    def from_settings(cls, settings: LlmSettings, *, rng: random.Random | None = None) -> "LlmClient":
        """A client with the connection limit of the service's settings."""
        return cls(max_connections=settings.max_connections, rng=rng)

    async def __aenter__(self) -> "LlmClient":
        return self

    async def __aexit__(self, *exc_info: object) -> None:
        await self.aclose()

    async def aclose(self) -> None:
        self.closed = True
        if self._owns_http:
            await self._http.aclose()

    def endpoint(self, settings: ModelSettings) -> EndpointState:
        """What this client has learned about the endpoint and model of `settings`."""
        return self._endpoints.setdefault((settings.base_url, settings.model), EndpointState())

    def structured_mode(self, settings: ModelSettings) -> StructuredOutputMode:
        """The mode the next structured request to this endpoint and model starts with."""
        return self.endpoint(settings).mode or settings.structured_output

    def chars_per_token(self, settings: ModelSettings) -> float | None:
        """Characters per prompt token on this endpoint, from the usage it reported (None before any)."""
        return self.endpoint(settings).chars_per_token

    async def request(
        self,
        messages: list[dict[str, str]],
        settings: ModelSettings,
        output_type: type[BaseModel] | None = None,
        *,
        max_calls: int | None = None,
        progress: ReplyProgress | None = None,
    ) -> LlmReply:
        """Send one chat completion; parse and validate the reply locally when `output_type` is given.

        `max_calls` bounds the HTTP requests this makes, retries, adjustments and structured-output
        fallbacks included (a plan's LLM call budget); it lowers `settings.max_retries` where it is
        smaller. `progress` is updated with the tokens received while the reply streams.

        Raises `LlmUnavailable` when the retry budget (or `max_calls`) is spent, `LlmRequestError` when the
        endpoint refuses the request in a way no adjustment answers (the message names the setting to
        change), `LlmConfigError` for an unusable URL. A reply that does not validate is not an error:
        see `LlmReply.parse_error`.
        """
        if max_calls is not None and max_calls < 1:
            raise ValueError(f"max_calls must be at least 1, not {max_calls}")
        started = time.perf_counter()
        endpoint = self.endpoint(settings)
        state = _Request(settings, max_calls, progress)
        mode: StructuredOutputMode = self.structured_mode(settings) if output_type else "text"
        while True:
            needs_instruction = output_type is not None and mode != "json_schema"
            sent = with_schema_instruction(messages, output_type, mode) if output_type and needs_instruction else messages
            body = self._body(sent, settings, mode, output_type, endpoint, state)
            try:
                data = await self._post_with_retries(body, settings, state, endpoint)
                break
            except _Refused as refused:
                mode = self._adjust(refused, body, mode, endpoint, state)
        if output_type is not None:
            endpoint.mode = mode
        return self._reply(data, body, settings, output_type, mode, sent, state, endpoint, time.perf_counter() - started)

    def _body(
        self,
        messages: list[dict[str, str]],
        settings: ModelSettings,
        mode: StructuredOutputMode,
        output_type: type[BaseModel] | None,
        endpoint: EndpointState,
        state: _Request,
    ) -> dict[str, Any]:
        if state.max_tokens is not None:
            max_tokens = state.max_tokens  # the room the server stated for this prompt (the clamp has its note)
        else:
            max_tokens, why = endpoint.max_tokens(settings, prompt_chars(messages))
            if why and not state.clamped and why not in state.notes:
                state.notes.append(why)
        body = endpoint.body(settings, messages, max_tokens)
        if output_type is not None and (fmt := response_format(mode, output_type)) is not None:
            body["response_format"] = fmt
        return body

    # --- refusals ----------------------------------------------------------------------------------

    def _adjust(
        self, refused: _Refused, body: dict[str, Any], mode: StructuredOutputMode, endpoint: EndpointState, state: _Request
    ) -> StructuredOutputMode:
        """Change what the next call sends so that it answers `refused`, or raise when nothing can.

        Returns the structured-output mode of the next call.
        """
        settings, refusal = state.settings, refused.refusal
        where = f"{settings.model} at {settings.base_url}"
        kind = refusal.kind
        token_parameter = endpoint.token_limit_parameter(settings)
        sent_max_tokens = body.get(token_parameter)

        def fail(advice: str) -> LlmRequestError:
            return LlmRequestError(
                f"{where} refused the request: {refused.message}; {advice}", status_code=refused.status, calls=state.calls
            )

        if state.adjustments >= _MAX_ADJUSTMENTS:
            raise fail(f"{_MAX_ADJUSTMENTS} adjustments of the request did not satisfy the endpoint")
        note: str
        if kind == "token_parameter":
            other = "max_tokens" if refusal.parameter == "max_completion_tokens" else "max_completion_tokens"
            if settings.token_limit_parameter != "auto":
                raise fail(f"set {settings.variable('token_limit_parameter')} to auto or {other}")
            if state.renamed or refusal.parameter != token_parameter:
                raise fail(f"set {settings.variable('token_limit_parameter')} to the name the endpoint takes")
            endpoint.token_parameter, state.renamed = other, True
            note = f"sent {other} instead of {refusal.parameter} (the endpoint refuses {refusal.parameter})"
        elif kind == "parameter":
            assert refusal.parameter is not None
            if settings.sampling_parameters == "send":
                raise fail(f"set {settings.variable('sampling_parameters')} to auto or omit")
            if refusal.parameter not in body:
                raise fail("the refused parameter was not sent")
            endpoint.omitted.add(refusal.parameter)
            note = f"left out {refusal.parameter} (the endpoint refuses {refusal.parameter} = {body[refusal.parameter]})"
        elif kind in ("stream", "stream_options"):
            if not body.get(kind):
                raise fail(f"set {settings.variable('stream')} to false")
            if kind == "stream":
                endpoint.stream = False
            else:
                endpoint.stream_options = False
            note = f"sent the request without {kind} (the endpoint refuses it)"
        elif kind == "max_tokens_range":
            variable = settings.variable("max_tokens")
            if state.clamped or refusal.limit is None or not isinstance(sent_max_tokens, int) or refusal.limit >= sent_max_tokens:
                raise fail(f"set {variable} to at most {refusal.limit}" if refusal.limit else f"lower {variable}")
            endpoint.max_tokens_cap, state.max_tokens, state.clamped = refusal.limit, refusal.limit, True
            note = f"max_tokens {sent_max_tokens} lowered to {refusal.limit}, the most the endpoint takes (set {variable} to stop this)"
        elif kind == "context":
            endpoint.context_tokens = refusal.context_tokens or endpoint.context_tokens
            variable = settings.variable("max_tokens")
            room = refusal.limit
            context = f"the server's context is {refusal.context_tokens} tokens and the prompt takes {refusal.prompt_tokens}"
            if state.clamped or room is None or room < MIN_ANSWER_TOKENS:
                raise fail(f"{context}, leaving {room} for the answer (max_tokens = {sent_max_tokens}): {_CONTEXT_ADVICE}, or lower {variable}")
            state.max_tokens, state.clamped = room, True
            note = f"max_tokens {sent_max_tokens} lowered to {room} to fit: {context}"
        elif kind == "prompt_too_long":
            endpoint.context_tokens = refusal.context_tokens or endpoint.context_tokens
            size = f" ({refusal.prompt_tokens} tokens)" if refusal.prompt_tokens else ""
            context = f" of {refusal.context_tokens} tokens" if refusal.context_tokens else ""
            raise fail(f"the prompt{size} does not fit the server's context{context}: {_CONTEXT_ADVICE}")
        elif kind == "format" and mode != "text":
            weaker = FALLBACK_ORDER[FALLBACK_ORDER.index(mode) + 1]
            note = f"response_format {mode} refused (HTTP {refused.status}); fell back to {weaker}"
            logger.info("%s refused response_format %s (HTTP %d); falling back to %s", where, mode, refused.status, weaker)
        else:
            hint = ""
            if "response_format" in body:
                hint = (
                    f"; if the endpoint does not take response_format {body['response_format'].get('type')}, "
                    f"set {settings.variable('structured_output')} to a weaker mode (json_object or text)"
                )
            raise LlmRequestError(
                f"{where} refused the request: {refused.message}{hint}", status_code=refused.status, calls=state.calls
            )
        if not state.budget_left():
            raise LlmUnavailable(
                f"{where} refused the request ({refused.message}) and the call budget ({state.max_calls} calls) "
                "leaves none to try again without it",
                status_code=refused.status,
                calls=state.calls,
            )
        state.adjustments += 1
        state.notes.append(note)
        logger.info("%s: %s", where, note)
        return weaker if kind == "format" else mode

    # --- HTTP --------------------------------------------------------------------------------------

    async def _post_with_retries(
        self, body: dict[str, Any], settings: ModelSettings, state: _Request, endpoint: EndpointState
    ) -> dict[str, Any]:
        # Retries are calls too: the budget bounds them (earlier calls of this request count).
        max_retries = settings.max_retries
        if state.max_calls is not None:
            max_retries = min(max_retries, state.max_calls - len(state.calls) - 1)
        secrets = [settings.api_key.get_secret_value() if settings.api_key else None]
        headers = {"Content-Type": "application/json"}
        if settings.api_key is not None:
            headers["Authorization"] = f"Bearer {settings.api_key.get_secret_value()}"
        retry = timeouts = 0
        while True:
            try:
                return await self._post_once(body, headers, settings, secrets, state, endpoint)
            except _Retryable as failure:
                timeouts += failure.timeout
                # The same request timing out twice will time out again: say which setting to change instead.
                if failure.timeout and timeouts >= 2:
                    raise LlmUnavailable(
                        f"{settings.model} at {settings.base_url} timed out twice on the same request; last: "
                        f"{failure.message}. Raise {settings.variable('timeout_s')} (the wait for the reply to "
                        f"begin) or {settings.variable('idle_timeout_s')} (the wait between streamed chunks), "
                        "or use a faster model",
                        calls=state.calls,
                    ) from failure.__cause__
                if retry >= max_retries:
                    limit = " (the call budget allows no more)" if max_retries < settings.max_retries else ""
                    raise LlmUnavailable(
                        f"{settings.model} at {settings.base_url} did not answer after {retry + 1} "
                        f"attempts{limit}; last: {failure.message}",
                        status_code=failure.status_code,
                        calls=state.calls,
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
        state: _Request,
        endpoint: EndpointState,
    ) -> dict[str, Any]:
        started = time.perf_counter()
        # httpx2's own read timeout is only the backstop: the waits for the first byte and between chunks
        # are bounded here (`timeout_s`, `idle_timeout_s`).
        timeout = httpx2.Timeout(settings.timeout_s, read=max(settings.timeout_s, settings.idle_timeout_s) + 1)
        try:
            async with contextlib.AsyncExitStack() as stack:
                try:
                    async with asyncio.timeout(settings.timeout_s):
                        response = await stack.enter_async_context(self._http.stream(
                            "POST", settings.chat_completions_url, json=body, headers=headers, timeout=timeout
                        ))
                except TimeoutError:
                    raise _Retryable(self._waited(settings), timeout=True) from None
                status = response.status_code
                max_tokens = body.get(endpoint.token_limit_parameter(settings), settings.max_tokens)
                read = await read_reply(
                    response, max_tokens, first_byte_s=settings.timeout_s - (time.perf_counter() - started),
                    idle_s=settings.idle_timeout_s, progress=state.progress,
                )
                data, raw = read.data, read.raw
                state.notes += read.notes
                state.utf8_replaced += read.utf8_replaced
        except ReplyTimeout as failure:
            message = self._waited(settings) if failure.first_byte else (
                f"timed out: the reply stalled, no data for {settings.idle_timeout_s:g} s"
                + (f" after {failure.tokens} tokens" if failure.tokens else "")
            )
            state.calls.append(LlmCallRecord(model=settings.model, latency_s=time.perf_counter() - started, error=message))
            raise _Retryable(message, timeout=True) from None
        except ReplyIncomplete as failure:
            state.calls.append(
                LlmCallRecord(model=settings.model, latency_s=time.perf_counter() - started, error=str(failure))
            )
            raise _Retryable(str(failure)) from None
        except _Retryable as failure:
            state.calls.append(
                LlmCallRecord(model=settings.model, latency_s=time.perf_counter() - started, error=redact(failure.message, secrets))
            )
            raise
        except StreamError as failure:
            # The server reported an error inside a 200 stream: as if it had answered with that status.
            status, data, raw = failure.status, failure.data, b""
        except HTTPX_ERRORS as exc:
            mapped = map_transport_error(exc, secrets, settings.timeout_s)
            latency = time.perf_counter() - started
            state.calls.append(LlmCallRecord(model=settings.model, latency_s=latency, error=mapped.message))
            if isinstance(mapped, LlmRequestError):
                mapped.calls = list(state.calls)
            raise mapped from exc
        latency = time.perf_counter() - started
        usage = (data or {}).get("usage")
        record = LlmCallRecord(
            model=settings.model,
            latency_s=latency,
            prompt_tokens=_token_count(usage, "prompt_tokens"),
            completion_tokens=_token_count(usage, "completion_tokens"),
            status_code=status,
        )
        if status == 200 and data is not None and isinstance(data.get("choices"), list) and data["choices"]:
            state.calls.append(record)
            chars = prompt_chars(body["messages"])
            if not endpoint.learn_usage(chars, record.prompt_tokens):
                note = (
                    f"the endpoint counted {record.prompt_tokens} prompt tokens for {chars} characters: it kept only "
                    f"part of the prompt, as Ollama does beyond its context: {_CONTEXT_ADVICE}"
                )
                state.notes.append(note)
                logger.warning("%s at %s: %s", settings.model, settings.base_url, note)
            return data
        error_text = self._error_text(status, data, raw, secrets)
        state.calls.append(record.model_copy(update={"error": error_text}))
        if status == 200:
            raise _Retryable(error_text, status)
        if status in _RETRY_STATUSES or status >= 500:
            raise _Retryable(error_text, status, parse_retry_after(response.headers))
        if status in _REFUSAL_STATUSES:
            refused_message, param = error_fields(data)
            refusal = classify(refused_message or error_text, param, data, body)
            raise _Refused(refusal, error_text, status)
        raise LlmRequestError(
            f"{settings.model} at {settings.base_url} refused the request: {error_text}",
            status_code=status,
            calls=state.calls,
        )

    @staticmethod
    def _waited(settings: ModelSettings) -> str:
        return f"timed out after {settings.timeout_s:g} s waiting for the reply to begin"

    @staticmethod
    def _error_text(status: int, data: dict[str, Any] | None, raw: bytes, secrets: list[str | None]) -> str:
        if status == 200:
            detail = "a body without choices" if data is not None else "a body that is not a JSON object"
            return redact(f"HTTP 200 with {detail}: {raw[:_ERROR_BODY_CHARS].decode('utf-8', 'replace')}", secrets)
        message, _ = error_fields(data)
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

    # --- the reply ---------------------------------------------------------------------------------

    @staticmethod
    def _reply(
        data: dict[str, Any],
        body: dict[str, Any],
        settings: ModelSettings,
        output_type: type[BaseModel] | None,
        mode: StructuredOutputMode,
        sent: list[dict[str, str]],
        state: _Request,
        endpoint: EndpointState,
        latency_s: float,
    ) -> LlmReply:
        choice = data["choices"][0] if isinstance(data["choices"][0], dict) else {}
        message = dict(choice.get("message") or {})
        notes = list(state.notes)
        if state.utf8_replaced:
            notes.append(f"the reply held {state.utf8_replaced} invalid UTF-8 sequence(s), replaced with U+FFFD")
        if not _text(message.get("content")) and (arguments := _tool_call_arguments(message)) is not None:
            name, message["content"] = arguments
            notes.append(f"the answer came as a call of the tool {name!r}; its arguments were read as the reply")
        content, reasoning = split_reasoning(message)
        finish_reason = choice.get("finish_reason")
        token_parameter = endpoint.token_limit_parameter(settings)
        max_tokens = body.get(token_parameter)
        last = state.calls[-1]
        cut_off = _cut_off(max_tokens, last.prompt_tokens, last.completion_tokens, endpoint) if finish_reason == "length" else None
        parsed = parse_error = None
        if output_type is not None:
            parsed, parse_error = parse_structured(content, output_type)
            if parse_error and cut_off:
                parse_error = (
                    f"your reply was {cut_off} before the answer was complete, so {parse_error}. Reason more "
                    "briefly and end with the JSON answer"
                )
        parameters = {key: value for key, value in body.items() if key not in ("messages", "model")}
        if "response_format" in parameters:
            parameters["response_format"] = parameters["response_format"].get("type")
        return LlmReply(
            content=content,
            reasoning=reasoning,
            parsed=parsed,
            parse_error=parse_error,
            prompt_tokens=sum(call.prompt_tokens for call in state.calls),
            completion_tokens=sum(call.completion_tokens for call in state.calls),
            latency_s=latency_s,
            model=str(data.get("model") or settings.model),
            finish_reason=finish_reason,
            cut_off=cut_off,
            mode=mode,
            messages=sent,
            parameters=parameters,
            notes=notes,
            calls=list(state.calls),
        )


def _text(value: Any) -> str:
    return value if isinstance(value, str) else "" if value is None else str(value)


def _tool_call_arguments(message: dict[str, Any]) -> tuple[str, str] | None:
    """(tool name, arguments) of the first tool call with arguments: an answer some models send as a tool call."""
    calls = message.get("tool_calls")
    for call in calls if isinstance(calls, list) else ():
        function = call.get("function") if isinstance(call, dict) else None
        if isinstance(function, dict):
            arguments = function.get("arguments")
            if isinstance(arguments, dict):  # Ollama's native shape: an object, not a string
                arguments = json.dumps(arguments)
            if isinstance(arguments, str) and arguments.strip():
                return str(function.get("name") or "?"), arguments
    return None


def _cut_off(max_tokens: Any, prompt_tokens: int, completion_tokens: int, endpoint: EndpointState) -> str:
    """Which limit a reply with finish_reason "length" hit: max_tokens, or the server's context."""
    limit = f"max_tokens = {max_tokens}, finish_reason 'length'"
    if isinstance(max_tokens, int) and 0 < completion_tokens < max_tokens:
        total = prompt_tokens + completion_tokens
        context = f"its context of {endpoint.context_tokens} tokens" if endpoint.context_tokens else (
            f"its context, about {total} tokens"
        )
        limit += (
            f"; the server stopped after {completion_tokens} tokens, below max_tokens: prompt ({prompt_tokens}) and "
            f"reply filled {context}"
        )
    return f"cut off at the token limit ({limit})"
