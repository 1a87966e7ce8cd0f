"""What a client learns about one endpoint and model, and the request body it sends there.

`EndpointState` is kept per (base URL, model) by one `LlmClient` (so by every plan of a worker process):
the structured-output mode it accepted, the name it wants for the token limit, the sampling parameters
it refuses, whether it streams, the most max_tokens it takes, its context size, and its characters per
prompt token (from the `usage.prompt_tokens` it reports). Each is learned from one refusal or reply and
saves every later request the refused call.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from app.llm._refusals import SAMPLING_PARAMETERS
from app.llm._settings import ModelSettings, StructuredOutputMode

# About three characters a token for the English, JSON and code of our prompts (Qwen's tokenizer: 2.6-3.4).
DEFAULT_CHARS_PER_TOKEN = 3.0
_MIN_CHARS_PER_TOKEN = 1.0
# The answer needs room: a clamp that leaves less than this fails at once instead.
MIN_ANSWER_TOKENS = 256
# A prompt estimate may be this much short of the server's count (chat template tokens, an unusual text):
# less once the endpoint's own ratio is known.
_PROMPT_MARGIN = 1.1
_LEARNED_PROMPT_MARGIN = 1.03
# No tokenizer gets this many characters a token out of our prompts (Qwen's: 2.6-3.4): a server counting fewer
# tokens than that kept only part of the prompt.
MAX_PLAUSIBLE_CHARS_PER_TOKEN = 4.5


@dataclass
class EndpointState:
    mode: StructuredOutputMode | None = None
    token_parameter: str = "max_tokens"
    omitted: set[str] = field(default_factory=set)
    stream: bool = True
    stream_options: bool = True
    max_tokens_cap: int | None = None
    context_tokens: int | None = None
    chars_per_token: float | None = None

    def learn_usage(self, prompt_chars: int, prompt_tokens: int) -> bool:
        """The server counted `prompt_tokens` for a prompt of `prompt_chars` characters: learn the ratio.

        False when the count is too low for the text (more than `MAX_PLAUSIBLE_CHARS_PER_TOKEN`): the server
        kept only part of the prompt, as Ollama does beyond its context, silently.
        """
        if prompt_tokens <= 0 or prompt_chars < 200:  # a tiny prompt is mostly template tokens
            return True
        if prompt_chars / prompt_tokens > MAX_PLAUSIBLE_CHARS_PER_TOKEN:
            return False
        self.chars_per_token = max(_MIN_CHARS_PER_TOKEN, prompt_chars / prompt_tokens)
        return True

    def estimate_tokens(self, chars: int) -> int:
        return int(chars / (self.chars_per_token or DEFAULT_CHARS_PER_TOKEN)) + 1

    def max_tokens(self, settings: ModelSettings, prompt_chars: int) -> tuple[int, str | None]:
        """The max_tokens to send, and why it is below the setting (None when it is not)."""
        wanted = settings.max_tokens
        if self.max_tokens_cap is not None and self.max_tokens_cap < wanted:
            return self.max_tokens_cap, f"max_tokens {wanted} lowered to {self.max_tokens_cap}, the most the endpoint takes"
        if self.context_tokens is not None:
            margin = _LEARNED_PROMPT_MARGIN if self.chars_per_token else _PROMPT_MARGIN
            room = self.context_tokens - int(self.estimate_tokens(prompt_chars) * margin)
            if MIN_ANSWER_TOKENS <= room < wanted:
                return room, (
                    f"max_tokens {wanted} lowered to {room}: the endpoint's context is {self.context_tokens} tokens "
                    "and the prompt takes the rest"
                )
        return wanted, None

    def describe(self, settings: ModelSettings) -> dict[str, Any]:
        """The parameters a request with `settings` sends here now (for `t3 llm check`)."""
        return {
            "token_limit_parameter": self.token_limit_parameter(settings),
            "max_tokens": min(settings.max_tokens, self.max_tokens_cap or settings.max_tokens),
            "sampling": [name for name in SAMPLING_PARAMETERS if self.sends(settings, name)],
            "stream": settings.stream and self.stream,
            "context_tokens": self.context_tokens,
            "chars_per_token": round(self.chars_per_token, 2) if self.chars_per_token else None,
        }

    def token_limit_parameter(self, settings: ModelSettings) -> str:
        return self.token_parameter if settings.token_limit_parameter == "auto" else settings.token_limit_parameter

    def sends(self, settings: ModelSettings, name: str) -> bool:
        if settings.sampling_parameters == "omit":
            return False
        return settings.sampling_parameters == "send" or name not in self.omitted

    def body(self, settings: ModelSettings, messages: list[dict[str, str]], max_tokens: int) -> dict[str, Any]:
        """The request body without its response_format."""
        body: dict[str, Any] = {"model": settings.model, "messages": messages}
        for name in SAMPLING_PARAMETERS:
            if self.sends(settings, name):
                body[name] = getattr(settings, name)
        body[self.token_limit_parameter(settings)] = max_tokens
        body["stream"] = settings.stream and self.stream
        if body["stream"] and self.stream_options:
            body["stream_options"] = {"include_usage": True}
        return body


def prompt_chars(messages: list[dict[str, Any]]) -> int:
    return sum(len(str(message.get("content") or "")) for message in messages)
