"""Model doubles shipped with the seam, imported explicitly (`from app.llm.testing import ...`).

`ModelDouble`: an in-process model, a function that answers the messages, behind an httpx2
`MockTransport` (no server, no thread) for fast unit tests:

    double = ModelDouble(lambda messages: '{"waypoints": [[1, 2]]}')
    async with LlmClient(http_client=double.http_client()) as llm: ...

`ScriptedLlmServer`: a real OpenAI-compatible HTTP server on loopback.

Like httpx's `MockTransport`, but over real HTTP: uvicorn serves a small Starlette app on 127.0.0.1
(port 0) in a background thread. Replies come from an ordered script of `ScriptedReply` items, then from
an optional responder `(request_body) -> ScriptedReply | str`; with neither left, a 500 says so.
Delays are async sleeps, so hundreds of concurrent requests cost no threads.

    with ScriptedLlmServer([ScriptedReply(content='{"waypoints": [[1, 2]]}')]) as server:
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
from collections.abc import Callable, Collection, Iterable
from typing import Any, Literal

import httpx2
import uvicorn
from pydantic import BaseModel, ConfigDict, Field
from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import JSONResponse, Response
from starlette.routing import Route

ReasoningShape = Literal["reasoning_content", "reasoning", "think", "think_no_open"]


class ScriptedReply(BaseModel):
    """One scripted answer.

    `status` other than 200 sends an OpenAI-style error body whose message is `content`. `raw_body`
    replaces the whole body (to send something that is not JSON). `reject_response_format` answers a
    request that asks for json_schema with a 400 *without* using up this item, the way an endpoint that
    lacks json_schema refuses it, so the client's fallback request gets this item's content.
    Token counts default to a rough characters/4 estimate.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    content: str = ""
    reasoning: str | None = None
    reasoning_shape: ReasoningShape = "reasoning_content"
    status: int = 200
    headers: dict[str, str] = Field(default_factory=dict)
    delay_s: float = Field(0.0, ge=0)
    prompt_tokens: int | None = None
    completion_tokens: int | None = None
    finish_reason: str = "stop"
    model: str | None = None
    raw_body: str | None = None
    reject_response_format: bool = False


class _ScriptExhausted(Exception):
    pass


Responder = Callable[[dict[str, Any]], "ScriptedReply | str"]


def _message(reply: ScriptedReply) -> dict[str, Any]:
    message: dict[str, Any] = {"role": "assistant", "content": reply.content}
    if reply.reasoning is not None:
        if reply.reasoning_shape in ("reasoning_content", "reasoning"):
            message[reply.reasoning_shape] = reply.reasoning
        elif reply.reasoning_shape == "think":
            message["content"] = f"<think>{reply.reasoning}</think>\n{reply.content}"
        else:
            message["content"] = f"{reply.reasoning}</think>\n{reply.content}"
    return message


class ScriptedLlmServer:
    """A scripted OpenAI-compatible `/chat/completions` endpoint on 127.0.0.1, for tests and benchmarks.

    `base_url` ends in `/v1`. `requests`, `headers` and `peers` list what arrived, in order (bodies,
    headers, and the client's (host, port): one port per connection, so keep-alive reuse shows).
    `accepted_formats` are the `response_format` types it takes (others get a 400, as DeepSeek answers
    json_schema). `port` 0 (the default) picks a free port. Use as a context manager (`with` or `async with`)
    or call `start()` / `stop()`.
    """

    def __init__(
        self,
        script: Iterable[ScriptedReply | str] = (),
        responder: Responder | None = None,
        *,
        accepted_formats: Collection[str] = ("json_schema", "json_object", "text"),
        port: int = 0,
    ) -> None:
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
        wanted = (body.get("response_format") or {}).get("type", "text")
        if wanted not in self._accepted_formats:
            return _error(400, f"response_format type {wanted!r} is not supported by this endpoint")
        try:
            reply = self._next_reply(body, rejects_schema=wanted == "json_schema")
        except _ScriptExhausted as exc:
            return _error(500, str(exc))
        except Exception as exc:  # a broken responder is the test's bug: say so in the reply
            return _error(500, f"the scripted responder raised {type(exc).__name__}: {exc}")
        if reply is None:
            return _error(400, "response_format json_schema is not supported (scripted rejection)")
        if reply.delay_s:
            assert self._stopping is not None  # set before the server accepts connections
            try:
                await asyncio.wait_for(self._stopping.wait(), timeout=reply.delay_s)
                return _error(503, "the scripted LLM server is stopping")
            except TimeoutError:
                pass
        if reply.raw_body is not None:
            return Response(reply.raw_body, status_code=reply.status, headers=reply.headers, media_type="text/plain")
        if reply.status != 200:
            return _error(reply.status, reply.content or f"scripted HTTP {reply.status}", reply.headers)
        return JSONResponse(self._completion(body, reply), headers=reply.headers)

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
        return completion_body(body, reply, len(self.requests))


class ModelDouble:
    """An in-process model: `answer(messages) -> ScriptedReply | str` answers every chat completion request.

    `requests` keeps each request body. Errors, delays and refused response formats are the scripted
    server's business; the double always answers 200.
    """

    def __init__(self, answer: Callable[[list[dict[str, Any]]], ScriptedReply | str]) -> None:
        self.answer = answer
        self.requests: list[dict[str, Any]] = []

    def http_client(self) -> httpx2.AsyncClient:
        """An HTTP client whose every request this double answers (pass it to `LlmClient(http_client=...)`)."""
        return httpx2.AsyncClient(transport=httpx2.MockTransport(self._handle))

    def _handle(self, request: httpx2.Request) -> httpx2.Response:
        body = json.loads(request.content)
        self.requests.append(body)
        reply = _as_reply(self.answer(body.get("messages", [])))
        return httpx2.Response(200, json=completion_body(body, reply, len(self.requests)))


def completion_body(body: dict[str, Any], reply: ScriptedReply, number: int) -> dict[str, Any]:
    """The OpenAI chat completion answering request `body` with `reply` (the `number`th request)."""
    prompt_chars = sum(len(str(message.get("content", ""))) for message in body.get("messages", []))
    prompt_tokens = reply.prompt_tokens if reply.prompt_tokens is not None else prompt_chars // 4 + 1
    completion_tokens = (
        reply.completion_tokens
        if reply.completion_tokens is not None
        else (len(reply.content) + len(reply.reasoning or "")) // 4 + 1
    )
    return {
        "id": f"chatcmpl-scripted-{number}",
        "object": "chat.completion",
        "created": int(time.time()),
        "model": reply.model or body.get("model", "scripted"),
        "choices": [{"index": 0, "message": _message(reply), "finish_reason": reply.finish_reason}],
        "usage": {
            "prompt_tokens": prompt_tokens,
            "completion_tokens": completion_tokens,
            "total_tokens": prompt_tokens + completion_tokens,
        },
    }


def _as_reply(item: ScriptedReply | str) -> ScriptedReply:
    return item if isinstance(item, ScriptedReply) else ScriptedReply(content=item)


def _error(status: int, message: str, headers: dict[str, str] | None = None) -> JSONResponse:
    return JSONResponse(
        {"error": {"message": message, "type": "scripted_error", "code": status}}, status_code=status, headers=headers
    )
