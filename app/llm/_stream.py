"""Reading a chat completion off the wire: server-sent events assembled into one reply, bounded.

`ReplyAssembler` takes the `data:` events of a streamed chat completion (`stream: true`) and builds the
body a non-streamed request would have returned: content, reasoning (`reasoning_content` or `reasoning`
deltas), tool calls (their `arguments` deltas joined per index), finish_reason, usage and model. Model
output is untrusted: the text it keeps and the events it reads are capped (`ReplyTooLong`), and bytes
that are not UTF-8 are replaced (U+FFFD) and counted rather than failing the reply.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

MAX_TOOL_CALLS = 8
# A token is rarely more than a dozen characters; anything far beyond is a server that ignores max_tokens.
_CHARS_PER_TOKEN_CAP = 32
_MIN_TEXT_CAP = 65_536
_EXTRA_EVENTS = 1024


class ReplyTooLong(Exception):
    """The reply went past the bound its max_tokens allows."""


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
        function = call.get("function") if isinstance(call.get("function"), dict) else {}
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
