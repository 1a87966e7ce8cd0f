"""The model double shipped with the seam, imported explicitly (`from app.llm.testing import ...`).

`ScriptedLlmServer`: a real OpenAI-compatible HTTP server on loopback.

Like httpx's `MockTransport`, but over real HTTP: uvicorn serves a small Starlette app on 127.0.0.1
(port 0) in a background thread. Replies come from an ordered script of `ScriptedReply` items, then from
an optional responder `(request_body) -> ScriptedReply | str`; with neither left, a 500 says so.
A request with `stream: true` is answered with server-sent events, one chunk per few characters (unless
the `Engine` does not stream). Delays are async sleeps, so hundreds of concurrent requests cost no threads.

An `Engine` makes the server refuse requests the way a real engine does, word for word, before any
script item is used (`ENGINES`: OpenAI's reasoning models, DeepSeek, vLLM, llama.cpp, TGI, Ollama with
its default 4k context, a FastAPI server that forbids unknown fields, one that does not stream):

    with ScriptedLlmServer([ScriptedReply(content='{"waypoints": [[1, 2]]}')], engine=ENGINES["deepseek"]) as server:
        settings = ModelSettings(base_url=server.base_url, model="scripted")
        ...
        assert "rho" in server.requests[1]["messages"][-1]["content"]
"""

import asyncio
import json
import socket
import threading
import time
from collections import deque
from collections.abc import AsyncIterator, Callable, Collection, Iterable
from typing import Any, Literal

import uvicorn
from pydantic import BaseModel, ConfigDict, Field
from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import JSONResponse, Response, StreamingResponse
from starlette.routing import Route

ReasoningShape = Literal["reasoning_content", "reasoning", "think", "think_no_open"]
ContextWording = Literal["vllm", "vllm_before_0.6", "openai", "llama.cpp", "tgi", "ollama"]
_INVALID_BYTE_MARK = "\ue000"  # stands for the invalid byte until the reply is encoded


class ScriptedReply(BaseModel):
    """One scripted answer.

    `status` other than 200 sends an OpenAI-style error body whose message is `content`, or `error_body`
    as it stands (an engine's own error JSON). `raw_body` replaces the whole body (to send something that
    is not JSON). `reject_response_format` answers a request that asks for json_schema with a 400
    *without* using up this item, the way an endpoint that lacks json_schema refuses it, so the client's
    fallback request gets this item's content. `tool_call` sends the content as the arguments of a call
    of that tool instead. `invalid_utf8_at` puts one byte that is not UTF-8 (0xFF) before that character
    of the content. Streamed, `delay_s` passes before the first byte and `chunk_delay_s` between chunks.
    Token counts default to a rough characters/4 estimate (a reply cut off with finish_reason "length"
    counts the whole max_tokens).
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    content: str = ""
    reasoning: str | None = None
    reasoning_shape: ReasoningShape = "reasoning_content"
    status: int = 200
    error_body: dict[str, Any] | None = None
    headers: dict[str, str] = Field(default_factory=dict)
    delay_s: float = Field(0.0, ge=0)
    chunk_delay_s: float = Field(0.0, ge=0)
    chunk_chars: int = Field(4, ge=1)
    prompt_tokens: int | None = None
    completion_tokens: int | None = None
    finish_reason: str = "stop"
    model: str | None = None
    raw_body: str | None = None
    reject_response_format: bool = False
    tool_call: str | None = None
    invalid_utf8_at: int | None = None


class Engine(BaseModel):
    """How a real engine refuses requests, applied to each request before the script answers it.

    Every refusal is the engine's own status and body, word for word. The prompt's tokens are counted
    as its characters / `chars_per_token`. `context_tokens` with `context_wording` refuses prompt +
    max_tokens above the context as vLLM, OpenAI and TGI do; llama.cpp refuses only a prompt that does
    not fit and otherwise stops the reply with finish_reason "length" where the context is full; Ollama
    refuses nothing: it keeps the last `context_tokens` of a longer prompt, silently (its usage says so).
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str = "scripted"
    refuse_max_tokens: bool = False  # OpenAI's reasoning models: "Use 'max_completion_tokens' instead."
    only_default_temperature: bool = False
    refuse_top_p: bool = False
    max_tokens_range: int | None = None  # DeepSeek: "the valid range of max_tokens is [1, N]"
    context_tokens: int | None = None
    context_wording: ContextWording = "vllm"
    chars_per_token: float = Field(4.0, gt=0)
    streams: bool = True
    forbid_fields: frozenset[str] = frozenset()  # a FastAPI server's 422 extra_forbidden for these fields
    format_refusal: dict[str, Any] | None = None  # the body a refused response_format gets
    format_refusal_status: int = 400

    def prompt_tokens(self, body: dict[str, Any]) -> int:
        chars = sum(len(str(message.get("content") or "")) for message in body.get("messages", []))
        return int(chars / self.chars_per_token) + 1

    def refusal(self, body: dict[str, Any]) -> tuple[int, dict[str, Any]] | None:
        """(status, body) of this engine's refusal of `body`, or None when it takes the request."""
        for name in sorted(self.forbid_fields & body.keys()):
            return 422, {"detail": [{
                "type": "extra_forbidden", "loc": ["body", name], "msg": "Extra inputs are not permitted",
                "input": body[name],
            }]}
        if self.refuse_max_tokens and "max_tokens" in body:
            return 400, _openai_error(
                "Unsupported parameter: 'max_tokens' is not supported with this model. Use 'max_completion_tokens' "
                "instead.", "max_tokens", "unsupported_parameter",
            )
        if self.only_default_temperature and body.get("temperature", 1) != 1:
            return 400, _openai_error(
                f"Unsupported value: 'temperature' does not support {body['temperature']} with this model. Only the "
                "default (1) value is supported.", "temperature", "unsupported_value",
            )
        if self.refuse_top_p and "top_p" in body:
            return 400, _openai_error(
                "Unsupported parameter: 'top_p' is not supported with this model.", "top_p", "unsupported_parameter"
            )
        max_tokens = body.get("max_tokens", body.get("max_completion_tokens"))
        if self.max_tokens_range is not None and isinstance(max_tokens, int) and not 1 <= max_tokens <= self.max_tokens_range:
            return 400, _openai_error(
                f"Invalid max_tokens value, the valid range of max_tokens is [1, {self.max_tokens_range}]", None,
                "invalid_request_error",
            )
        if self.context_tokens is not None:
            return self._context_refusal(self.prompt_tokens(body), max_tokens if isinstance(max_tokens, int) else 0)
        return None

    def _context_refusal(self, prompt: int, max_tokens: int) -> tuple[int, dict[str, Any]] | None:
        context = self.context_tokens
        assert context is not None
        wording = self.context_wording
        if wording == "ollama":
            return None
        if wording == "llama.cpp":
            if prompt < context:
                return None
            return 400, {"error": {
                "code": 400, "type": "exceed_context_size_error", "n_prompt_tokens": prompt, "n_ctx": context,
                "message": f"request ({prompt} tokens) exceeds the available context size ({context} tokens), try increasing it",
            }}
        if prompt + max_tokens <= context:
            return None
        if wording == "tgi":
            return 422, {
                "error": f"Input validation error: `inputs` tokens + `max_new_tokens` must be <= {context}. Given: {prompt} "
                f"`inputs` tokens and {max_tokens} `max_new_tokens`",
                "error_type": "validation",
            }
        if prompt >= context:
            message = (
                f"This model's maximum context length is {context} tokens. However, your request has {prompt} input "
                "tokens. Please reduce the length of the input messages."
            )
        elif wording == "vllm":
            message = (
                f"'max_tokens' or 'max_completion_tokens' is too large: {max_tokens}. This model's maximum context "
                f"length is {context} tokens and your request has {prompt} input tokens ({max_tokens} > {context} - {prompt})."
            )
        else:
            message = (
                f"This model's maximum context length is {context} tokens. However, you requested {prompt + max_tokens} "
                f"tokens ({prompt} in the messages, {max_tokens} in the completion). Please reduce the length of the "
                "messages or completion."
            )
        if wording == "openai":
            return 400, _openai_error(message, "messages", "context_length_exceeded")
        if wording == "vllm_before_0.6":
            return 400, {"object": "error", "message": message, "type": "BadRequestError", "param": None, "code": 400}
        return 400, {"error": {"message": message, "type": "BadRequestError", "param": "max_tokens", "code": 400}}

    def counted_prompt_tokens(self, body: dict[str, Any]) -> int:
        """The prompt tokens the usage reports: Ollama's are those it kept of a prompt longer than its context."""
        counted = self.prompt_tokens(body)
        if self.context_tokens is not None and self.context_wording == "ollama":
            return min(counted, self.context_tokens)
        return counted

    def room(self, body: dict[str, Any]) -> int | None:
        """The tokens llama.cpp generates before the context is full (None: no such limit)."""
        if self.context_tokens is None or self.context_wording != "llama.cpp":
            return None
        return self.context_tokens - self.prompt_tokens(body)


def _openai_error(message: str, param: str | None, code: str) -> dict[str, Any]:
    return {"error": {"message": message, "type": "invalid_request_error", "param": param, "code": code}}


_DEEPSEEK_FORMAT = _openai_error("This response_format type is unavailable now", None, "invalid_request_error")

ENGINES: dict[str, Engine] = {
    "openai-reasoning": Engine(name="openai-reasoning", refuse_max_tokens=True, only_default_temperature=True, refuse_top_p=True),
    "deepseek": Engine(
        name="deepseek", max_tokens_range=8192, format_refusal=_DEEPSEEK_FORMAT, chars_per_token=3.5,
    ),
    "vllm": Engine(name="vllm", context_tokens=4096, context_wording="vllm", chars_per_token=3.0),
    "vllm-0.5": Engine(name="vllm-0.5", context_tokens=4096, context_wording="vllm_before_0.6", chars_per_token=3.0),
    "llama.cpp": Engine(name="llama.cpp", context_tokens=4096, context_wording="llama.cpp", chars_per_token=3.0),
    "tgi": Engine(name="tgi", context_tokens=4096, context_wording="tgi", chars_per_token=3.0),
    "fastapi-strict": Engine(name="fastapi-strict", forbid_fields=frozenset({"stream_options", "max_completion_tokens"})),
    "no-streaming": Engine(name="no-streaming", streams=False),
    "ollama-4k": Engine(name="ollama-4k", context_tokens=4096, context_wording="ollama", chars_per_token=3.0),
}


class _ScriptExhausted(Exception):
    pass


Responder = Callable[[dict[str, Any]], "ScriptedReply | str"]


def _message(reply: ScriptedReply) -> dict[str, Any]:
    message: dict[str, Any] = {"role": "assistant", "content": _content(reply)}
    if reply.reasoning is not None and reply.reasoning_shape in ("reasoning_content", "reasoning"):
        message[reply.reasoning_shape] = reply.reasoning
    if reply.tool_call is not None:
        message["content"] = None
        message["tool_calls"] = [{
            "id": "call_scripted", "type": "function", "function": {"name": reply.tool_call, "arguments": _marked(reply)},
        }]
    return message


def _marked(reply: ScriptedReply) -> str:
    """The content with the invalid byte's mark in its place."""
    if reply.invalid_utf8_at is None:
        return reply.content
    at = reply.invalid_utf8_at
    return reply.content[:at] + _INVALID_BYTE_MARK + reply.content[at:]


def _content(reply: ScriptedReply) -> str:
    content = _marked(reply)
    if reply.reasoning is not None and reply.reasoning_shape == "think":
        return f"<think>{reply.reasoning}</think>\n{content}"
    if reply.reasoning is not None and reply.reasoning_shape == "think_no_open":
        return f"{reply.reasoning}</think>\n{content}"
    return content


def _encoded(value: dict[str, Any]) -> bytes:
    """`value` as UTF-8 JSON, each invalid byte's mark replaced by the byte 0xFF itself."""
    return json.dumps(value, ensure_ascii=False).encode().replace(_INVALID_BYTE_MARK.encode(), b"\xff")


class ScriptedLlmServer:
    """A scripted OpenAI-compatible `/chat/completions` endpoint on 127.0.0.1, for tests and benchmarks.

    `base_url` ends in `/v1`. `requests`, `headers` and `peers` list what arrived, in order (bodies,
    headers, and the client's (host, port): one port per connection, so keep-alive reuse shows).
    `accepted_formats` are the `response_format` types it takes (others get a 400, in the `engine`'s
    words where it has them). `engine` refuses requests as that engine does (`ENGINES`). `port` 0 (the
    default) picks a free port. Use as a context manager (`with` or `async with`) or call `start()` / `stop()`.
    """

    def __init__(
        self,
        script: Iterable[ScriptedReply | str] = (),
        responder: Responder | None = None,
        *,
        accepted_formats: Collection[str] = ("json_schema", "json_object", "text"),
        engine: Engine | None = None,
        port: int = 0,
    ) -> None:
        self.engine = engine or Engine()
        self._requested_port = port
        self._script: deque[ScriptedReply] = deque(_as_reply(item) for item in script)
        self._responder = responder
        self._accepted_formats = frozenset(accepted_formats)
        self._lock = threading.Lock()
        self.requests: list[dict[str, Any]] = []
        self.headers: list[dict[str, str]] = []
        self.peers: list[tuple[str, int] | None] = []
        self._server: uvicorn.Server | None = None
        self._thread: threading.Thread | None = None
        self._port: int | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stopping: asyncio.Event | None = None  # set on the server's loop when stop() begins

    @property
    def base_url(self) -> str:
        """`http://127.0.0.1:<port>/v1`; after `stop()` it still names the (now closed) port."""
        if self._port is None:
            raise RuntimeError("the scripted LLM server is not running: use it as a context manager or call start()")
        return f"http://127.0.0.1:{self._port}/v1"

    @property
    def remaining(self) -> int:
        """Scripted replies not yet used."""
        with self._lock:
            return len(self._script)

    def add(self, *replies: ScriptedReply | str) -> None:
        """Append replies to the script (also while serving)."""
        with self._lock:
            self._script.extend(_as_reply(item) for item in replies)

    # --- lifecycle ---------------------------------------------------------------------------------

    def start(self, timeout_s: float = 10.0) -> "ScriptedLlmServer":
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        # Accepted sockets inherit this; without it every keep-alive reply waits ~40 ms for a delayed ACK.
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.bind(("127.0.0.1", self._requested_port))
        self._port = sock.getsockname()[1]
        config = uvicorn.Config(
            self._app(), log_level="warning", access_log=False, lifespan="off",
            timeout_graceful_shutdown=1, backlog=4096, log_config=None,
        )
        server = self._server = uvicorn.Server(config)
        self._thread = threading.Thread(
            target=lambda: asyncio.run(self._serve(server, sock)), name="scripted-llm", daemon=True
        )
        self._thread.start()
        deadline = time.monotonic() + timeout_s
        while not self._server.started:
            if not self._thread.is_alive() or time.monotonic() > deadline:
                raise RuntimeError("the scripted LLM server did not start")
            time.sleep(0.005)
        return self

    async def _serve(self, server: uvicorn.Server, sock: socket.socket) -> None:
        self._loop = asyncio.get_running_loop()
        self._stopping = asyncio.Event()
        await server.serve(sockets=[sock])

    def stop(self) -> None:
        if self._server is not None and self._thread is not None:
            if self._loop is not None and self._stopping is not None:
                # Requests still sleeping in a scripted delay are answered 503 at once: shutdown is quick.
                self._loop.call_soon_threadsafe(self._stopping.set)
            self._server.should_exit = True
            self._thread.join(timeout=10)
        self._server = self._thread = self._loop = self._stopping = None

    def __enter__(self) -> "ScriptedLlmServer":
        return self.start()

    def __exit__(self, *exc_info: object) -> None:
        self.stop()

    async def __aenter__(self) -> "ScriptedLlmServer":
        return await asyncio.to_thread(self.start)

    async def __aexit__(self, *exc_info: object) -> None:
        await asyncio.to_thread(self.stop)

    # --- serving -----------------------------------------------------------------------------------

    def _app(self) -> Starlette:
        return Starlette(routes=[Route("/v1/chat/completions", self._chat_completions, methods=["POST"])])

    async def _chat_completions(self, request: Request) -> Response:
        try:
            body = json.loads(await request.body())
        except json.JSONDecodeError as exc:
            return _error(400, f"the request body is not JSON: {exc}")
        self.requests.append(body)
        self.headers.append(dict(request.headers))
        self.peers.append((request.client.host, request.client.port) if request.client else None)
        if (refused := self.engine.refusal(body)) is not None:
            return JSONResponse(refused[1], status_code=refused[0])
        wanted = (body.get("response_format") or {}).get("type", "text")
        if wanted not in self._accepted_formats:
            return self._format_refusal(f"response_format type {wanted!r} is not supported by this endpoint")
        try:
            reply = self._next_reply(body, rejects_schema=wanted == "json_schema")
        except _ScriptExhausted as exc:
            return _error(500, str(exc))
        except Exception as exc:  # a broken responder is the test's bug: say so in the reply
            return _error(500, f"the scripted responder raised {type(exc).__name__}: {exc}")
        if reply is None:
            return self._format_refusal("response_format json_schema is not supported (scripted rejection)")
        if reply.delay_s and await self._stopped_within(reply.delay_s):
            return _error(503, "the scripted LLM server is stopping")
        if reply.raw_body is not None:
            return Response(reply.raw_body, status_code=reply.status, headers=reply.headers, media_type="text/plain")
        if reply.status != 200:
            if reply.error_body is not None:
                return JSONResponse(reply.error_body, status_code=reply.status, headers=reply.headers)
            return _error(reply.status, reply.content or f"scripted HTTP {reply.status}", reply.headers)
        completion = self._completion(body, reply)
        if body.get("stream") and self.engine.streams:
            return StreamingResponse(
                self._events(body, reply, completion), headers=reply.headers, media_type="text/event-stream"
            )
        return Response(_encoded(completion), headers=reply.headers, media_type="application/json")

    def _format_refusal(self, message: str) -> JSONResponse:
        if self.engine.format_refusal is not None:
            return JSONResponse(self.engine.format_refusal, status_code=self.engine.format_refusal_status)
        return _error(self.engine.format_refusal_status, message)

    async def _stopped_within(self, delay_s: float) -> bool:
        """Wait `delay_s`; True when the server began stopping meanwhile."""
        assert self._stopping is not None  # set before the server accepts connections
        try:
            await asyncio.wait_for(self._stopping.wait(), timeout=delay_s)
            return True
        except TimeoutError:
            return False

    async def _events(self, body: dict[str, Any], reply: ScriptedReply, completion: dict[str, Any]) -> AsyncIterator[bytes]:
        """The completion as server-sent events, the way OpenAI streams one."""
        base = {key: completion[key] for key in ("id", "created", "model")} | {"object": "chat.completion.chunk"}

        def event(delta: dict[str, Any], finish_reason: str | None = None) -> bytes:
            chunk = {**base, "choices": [{"index": 0, "delta": delta, "finish_reason": finish_reason}]}
            return b"data: " + _encoded(chunk) + b"\n\n"

        message = completion["choices"][0]["message"]
        pieces: list[dict[str, Any]] = [{"role": "assistant", "content": ""}]
        for key in ("reasoning_content", "reasoning"):
            pieces += [{key: part} for part in _split(message.get(key), reply.chunk_chars)]
        pieces += [{"content": part} for part in _split(message.get("content"), reply.chunk_chars)]
        for call in message.get("tool_calls") or ():
            pieces.append({"tool_calls": [{"index": 0, "id": call["id"], "type": "function",
                                           "function": {"name": call["function"]["name"], "arguments": ""}}]})
            pieces += [
                {"tool_calls": [{"index": 0, "function": {"arguments": part}}]}
                for part in _split(call["function"]["arguments"], reply.chunk_chars)
            ]
        tail = [event({}, completion["choices"][0]["finish_reason"])]
        if (body.get("stream_options") or {}).get("include_usage"):
            tail.append(b"data: " + _encoded({**base, "choices": [], "usage": completion["usage"]}) + b"\n\n")
        tail.append(b"data: [DONE]\n\n")
        if not reply.chunk_delay_s:  # all at once, as a fast server's events arrive together
            yield b"".join([*map(event, pieces), *tail])
            return
        for number, delta in enumerate(pieces):
            if number and await self._stopped_within(reply.chunk_delay_s):
                return
            yield event(delta)
        for chunk in tail:
            yield chunk

    def _next_reply(self, body: dict[str, Any], rejects_schema: bool) -> ScriptedReply | None:
        """The reply for this request; None for a scripted json_schema rejection (the item stays queued)."""
        with self._lock:
            if self._script:
                if self._script[0].reject_response_format and rejects_schema:
                    return None
                return self._script.popleft()
        if self._responder is None:
            raise _ScriptExhausted(
                f"the scripted LLM server's script is exhausted after {len(self.requests) - 1} replies "
                "and it has no responder; add more ScriptedReply items"
            )
        reply = _as_reply(self._responder(body))
        return None if reply.reject_response_format and rejects_schema else reply

    def _completion(self, body: dict[str, Any], reply: ScriptedReply) -> dict[str, Any]:
        return completion_body(body, reply, len(self.requests), self.engine)


def completion_body(
    body: dict[str, Any], reply: ScriptedReply, number: int, engine: Engine | None = None
) -> dict[str, Any]:
    """The OpenAI chat completion answering request `body` with `reply` (the `number`th request).

    With an `engine` whose context fills before the reply ends (llama.cpp), the reply is cut there.
    """
    counted = (engine or Engine()).counted_prompt_tokens(body)
    prompt_tokens = reply.prompt_tokens if reply.prompt_tokens is not None else counted
    completion_tokens = (
        reply.completion_tokens
        if reply.completion_tokens is not None
        else (len(reply.content) + len(reply.reasoning or "")) // 4 + 1
    )
    max_tokens = body.get("max_tokens", body.get("max_completion_tokens"))
    finish_reason = reply.finish_reason
    message = _message(reply)
    if finish_reason == "length" and reply.completion_tokens is None and isinstance(max_tokens, int):
        completion_tokens = max_tokens
    room = engine.room(body) if engine is not None else None
    if room is not None and isinstance(max_tokens, int) and room < min(max_tokens, completion_tokens):
        # llama.cpp stops where the context is full; the text it sent up to there, in characters.
        kept = max(0, int(room * engine.chars_per_token))  # type: ignore[union-attr]
        message["content"] = (message.get("content") or "")[:kept]
        completion_tokens, finish_reason = room, "length"
    return {
        "id": f"chatcmpl-scripted-{number}",
        "object": "chat.completion",
        "created": int(time.time()),
        "model": reply.model or body.get("model", "scripted"),
        "choices": [{"index": 0, "message": message, "finish_reason": finish_reason}],
        "usage": {
            "prompt_tokens": prompt_tokens,
            "completion_tokens": completion_tokens,
            "total_tokens": prompt_tokens + completion_tokens,
        },
    }


def _split(text: Any, size: int) -> list[str]:
    if not isinstance(text, str) or not text:
        return []
    return [text[index : index + size] for index in range(0, len(text), size)]


def _as_reply(item: ScriptedReply | str) -> ScriptedReply:
    return item if isinstance(item, ScriptedReply) else ScriptedReply(content=item)


def _error(status: int, message: str, headers: dict[str, str] | None = None) -> JSONResponse:
    return JSONResponse(
        {"error": {"message": message, "type": "scripted_error", "code": status}}, status_code=status, headers=headers
    )
