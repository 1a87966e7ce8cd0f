"""Reading a chat completion off the wire: server-sent events assembled into one reply, bounded.

`read_reply(response, ...)` reads a response body under two clocks (the first byte, then each gap
between chunks) and returns it as a chat-completion body, streamed or not. `ReplyAssembler` takes the `data:` events of a streamed chat completion (`stream: true`) and builds the
body a non-streamed request would have returned: content, reasoning (`reasoning_content` or `reasoning`
deltas), tool calls (their `arguments` deltas joined per index), finish_reason, usage and model. Model
output is untrusted: the text it keeps and the events it reads are capped (`ReplyTooLong`), and bytes
that are not UTF-8 are replaced (U+FFFD) and counted rather than failing the reply.
"""

from __future__ import annotations

import asyncio
import json
from dataclasses import dataclass, field
from typing import Any

import httpx2

MAX_TOOL_CALLS = 8
# A token is rarely more than a dozen characters; anything far beyond is a server that ignores max_tokens.
_CHARS_PER_TOKEN_CAP = 32
_MIN_TEXT_CAP = 65_536
_EXTRA_EVENTS = 1024
_MAX_ERROR_BODY_BYTES = 65_536
# A whole (non-streamed) reply: far beyond any reply of max_tokens tokens.
_MIN_BODY_BYTES = 1 << 20
_BODY_BYTES_PER_TOKEN = 64


class ReplyTooLong(Exception):
    """The reply went past the bound its max_tokens allows."""


class ReplyTimeout(Exception):
    """No data within the wait: for the first byte (`first_byte`), or between two chunks after `tokens`."""

    def __init__(self, first_byte: bool, tokens: int) -> None:
        super().__init__("first byte" if first_byte else f"stalled after {tokens} tokens")
        self.first_byte = first_byte
        self.tokens = tokens


class ReplyIncomplete(Exception):
    """The body cannot be a reply: too large, or a stream that ended before any reply came."""


class StreamError(Exception):
    """An error event inside a stream (`data: {"error": ...}` or `event: error`): the server gave up mid-reply."""

    def __init__(self, data: dict[str, Any], status: int) -> None:
        super().__init__(str(data)[:300])
        self.data = data
        self.status = status


def decode_text(raw: bytes) -> tuple[str, int]:
    """`raw` as UTF-8, with each invalid sequence replaced by U+FFFD; and how many were replaced."""
    try:
        return raw.decode("utf-8"), 0
    except UnicodeDecodeError:
        text = raw.decode("utf-8", "replace")
        return text, text.count("\ufffd") - raw.count("\ufffd".encode())


@dataclass
class _ToolCall:
    name: str = ""
    arguments: list[str] = field(default_factory=list)


@dataclass
class ReplyProgress:
    """How far the reply being generated has come, updated while it streams (read it; the client writes it).

    `tokens`: the server's completion token count when it sends one mid-stream, else one per streamed delta
    (engines send about one token per delta).
    """

    tokens: int = 0


class ReplyAssembler:
    """The events of one streamed reply, assembled. `feed_line` takes each line of the response body."""

    def __init__(self, max_tokens: int, progress: ReplyProgress | None = None) -> None:
        self._text_cap = max(_MIN_TEXT_CAP, max_tokens * _CHARS_PER_TOKEN_CAP)
        self._event_cap = 2 * max_tokens + _EXTRA_EVENTS
        self._progress = progress or ReplyProgress()
        self._progress.tokens = 0
        self._content: list[str] = []
        # Apart per key: some vLLM versions send the same text as both `reasoning` and `reasoning_content`.
        self._reasoning: dict[str, list[str]] = {"reasoning_content": [], "reasoning": []}
        self._tool_calls: dict[int, _ToolCall] = {}
        self._chars = 0
        self._events = 0
        self._deltas = 0
        self._event_type: str | None = None
        self._data: list[str] = []
        self.finish_reason: str | None = None
        self.usage: dict[str, Any] | None = None
        self.model: str | None = None
        self.done = False
        self.started = False  # an event with a choice or usage arrived

    def feed_line(self, line: str) -> None:
        """One line of the event stream (without its line break). A blank line ends an event."""
        if not line:
            self._dispatch()
        elif line.startswith(":"):
            return  # a comment: keep-alive
        elif line.startswith("data:"):
            self._data.append(line[5:].removeprefix(" "))
        elif line.startswith("event:"):
            self._event_type = line[6:].strip()

    def finish(self) -> None:
        """The body ended: an event without its closing blank line still counts."""
        self._dispatch()

    def _dispatch(self) -> None:
        if not self._data:
            self._event_type = None
            return
        payload, event_type = "\n".join(self._data), self._event_type
        self._data, self._event_type = [], None
        if payload.strip() == "[DONE]":
            self.done = True
            return
        self._events += 1
        if self._events > self._event_cap:
            raise ReplyTooLong(f"more than {self._event_cap} events")
        try:
            event = json.loads(payload)
        except ValueError:
            return  # a line that is not JSON (a proxy's noise): nothing in it belongs to the reply
        if not isinstance(event, dict):
            return
        if event_type == "error" or "error" in event or event.get("object") == "error":
            error = event.get("error") if isinstance(event.get("error"), dict) else event
            code = error.get("code") if isinstance(error, dict) else None
            raise StreamError(event, code if isinstance(code, int) and 400 <= code < 600 else 500)
        self._event(event)

    def _event(self, event: dict[str, Any]) -> None:
        if isinstance(event.get("model"), str):
            self.model = event["model"]
        if isinstance(event.get("usage"), dict):
            self.usage = event["usage"]
            self.started = True
            completion = self.usage.get("completion_tokens")
            if isinstance(completion, int) and completion >= 0:
                self._progress.tokens = completion  # the server's own count wins over the count of deltas
        choices = event.get("choices")
        if not isinstance(choices, list) or not choices or not isinstance(choices[0], dict):
            return
        self.started = True
        choice = choices[0]
        if choice.get("finish_reason"):
            self.finish_reason = str(choice["finish_reason"])
        delta = choice.get("delta") if isinstance(choice.get("delta"), dict) else choice.get("message")
        if not isinstance(delta, dict):
            return
        grew = self._take(self._content, delta.get("content"))
        for key, parts in self._reasoning.items():
            grew |= self._take(parts, delta.get(key))
        for call in delta.get("tool_calls") or ():
            grew |= self._tool_call(call)
        if grew:
            self._deltas += 1
            self._progress.tokens = max(self._progress.tokens, self._deltas)

    def _take(self, parts: list[str], value: Any) -> bool:
        if not isinstance(value, str) or not value:
            return False
        self._chars += len(value)
        if self._chars > self._text_cap:
            raise ReplyTooLong(f"more than {self._text_cap} characters")
        parts.append(value)
        return True

    def _tool_call(self, call: Any) -> bool:
        if not isinstance(call, dict):
            return False
        index = call.get("index", 0)
        if not isinstance(index, int) or not 0 <= index < MAX_TOOL_CALLS:
            return False
        entry = self._tool_calls.setdefault(index, _ToolCall())
        function = call.get("function")
        if not isinstance(function, dict):
            function = {}
        if isinstance(function.get("name"), str) and not entry.name:
            entry.name = function["name"][:200]
        return self._take(entry.arguments, function.get("arguments"))

    def body(self) -> dict[str, Any]:
        """The assembled reply in the shape of a non-streamed chat completion."""
        message: dict[str, Any] = {"role": "assistant", "content": "".join(self._content)}
        for key, parts in self._reasoning.items():
            if parts:
                message[key] = "".join(parts)
        if self._tool_calls:
            message["tool_calls"] = [
                {"type": "function", "function": {"name": call.name, "arguments": "".join(call.arguments)}}
                for _, call in sorted(self._tool_calls.items())
            ]
        body: dict[str, Any] = {"choices": [{"index": 0, "message": message, "finish_reason": self.finish_reason}]}
        if self.model:
            body["model"] = self.model
        if self.usage is not None:
            body["usage"] = self.usage
        return body


@dataclass
class ReadReply:
    """A response body read: `data` the chat completion (None when the body is none), `raw` the bytes of a
    body that was not streamed (for an error message), and what the reading noted."""

    data: dict[str, Any] | None
    raw: bytes = b""
    utf8_replaced: int = 0
    notes: list[str] = field(default_factory=list)


async def read_reply(
    response: httpx2.Response, max_tokens: int, *, first_byte_s: float, idle_s: float, progress: ReplyProgress | None
) -> ReadReply:
    """Read `response`'s body: its first bytes within `first_byte_s`, each later chunk within `idle_s`.

    An event stream (by its content type, or a body that starts with `data:`) is assembled into the body
    a non-streamed request returns; any other body is decoded as JSON. Bytes that are not UTF-8 are
    replaced and counted. Raises `ReplyTimeout`, `ReplyIncomplete`, or `StreamError` for an error event.
    """
    ok = response.status_code == 200
    streamed = ok and "text/event-stream" in response.headers.get("content-type", "")
    limit = _MIN_BODY_BYTES + max_tokens * _BODY_BYTES_PER_TOKEN if ok else _MAX_ERROR_BODY_BYTES
    result = ReadReply(None)
    assembler = ReplyAssembler(max_tokens, progress) if streamed else None
    kept = bytearray()
    pending = b""
    watch = _Watch(first_byte_s, idle_s)
    try:
        async with asyncio.timeout(None) as deadline:
            watch.start(deadline)
            try:
                async for chunk in response.aiter_bytes():
                    watch.arrived()
                    if assembler is None:
                        if len(kept) + len(chunk) > limit:
                            if not ok:
                                break  # an error body: its start says enough
                            raise ReplyIncomplete(f"the reply is larger than {limit} bytes")
                        kept += chunk
                        continue
                    lines = (pending + chunk).split(b"\n")
                    pending = lines.pop()
                    for line in lines:
                        _feed(assembler, line, result)
            finally:
                watch.stop()
        if assembler is not None:
            _feed(assembler, pending, result)
            assembler.finish()
    except TimeoutError:
        raise ReplyTimeout(not watch.any, progress.tokens if progress and assembler else 0) from None
    except ReplyTooLong as exc:
        assert assembler is not None
        result.notes.append(f"the reply was cut after {exc}: the endpoint ignored max_tokens = {max_tokens}")
        assembler.finish_reason = "length"
    raw = bytes(kept)
    if assembler is None and ok and raw.lstrip().startswith(b"data:"):
        assembler = ReplyAssembler(max_tokens, progress)  # an event stream without its content type
        for line in raw.split(b"\n"):
            _feed(assembler, line, result)
        assembler.finish()
    if assembler is not None:
        if not assembler.started:
            raise ReplyIncomplete("the stream ended before any reply came")
        result.data = assembler.body()
        return result
    text, replaced = decode_text(raw)
    result.raw, result.utf8_replaced = raw, replaced if ok else 0
    try:
        data = json.loads(text) if text.strip() else None
    except ValueError:
        data = None
    result.data = data if isinstance(data, dict) else None
    return result


class _Watch:
    """The two clocks of a reply, exact at the cost of one clock read per chunk.

    One timer at a time: when it fires before the wait since the last chunk is over, it is set again for
    when that wait ends; when the wait is over, the reading's timeout expires now (asyncio cancels it).
    """

    def __init__(self, first_byte_s: float, idle_s: float) -> None:
        self._loop = asyncio.get_running_loop()
        self._first_byte_s, self._idle_s = max(first_byte_s, 0.001), idle_s
        self._last = self._loop.time()
        self._timer: asyncio.TimerHandle | None = None
        self._deadline: asyncio.Timeout | None = None
        self.any = False

    def start(self, deadline: asyncio.Timeout) -> None:
        self._deadline = deadline
        self._timer = self._loop.call_at(self._last + self._first_byte_s, self._check)

    def arrived(self) -> None:
        self._last, self.any = self._loop.time(), True

    def stop(self) -> None:
        if self._timer is not None:
            self._timer.cancel()

    def _check(self) -> None:
        due = self._last + (self._idle_s if self.any else self._first_byte_s)
        now = self._loop.time()
        if now >= due:
            assert self._deadline is not None
            self._deadline.reschedule(now)
        else:
            self._timer = self._loop.call_at(due, self._check)


def _feed(assembler: ReplyAssembler, line: bytes, result: ReadReply) -> None:
    text, replaced = decode_text(line.rstrip(b"\r"))
    result.utf8_replaced += replaced
    assembler.feed_line(text)
