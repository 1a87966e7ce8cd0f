"""A stage's retries as a real conversation, for every LLM stage (the cascade's planners and the controller).

The first prompt, then per refused answer the model's own reply as the assistant turn and the
verifier's feedback as the user turn. A long reply is quoted by its head and its tail (where the answer
is), saying how much was left out. The history is bounded by an estimate of its tokens: the latest turns
are kept whole, older ones are summarised (one line each, `prompts/summary.txt`) in the first prompt,
never dropped.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from app.core.prompts import prompt_template

# History beyond this estimate is summarised: small local models have short contexts.
HISTORY_TOKENS = 6000
# Characters per token where the endpoint's own count is not known. Four undercounted Qwen's tokens on our
# prompts by 15-47 % (English, JSON, numbers and code); three is close or a little over, the safe side.
CHARS_PER_TOKEN = 3.0
REPLY_HEAD_CHARS = 1500
REPLY_TAIL_CHARS = 1000
_SUMMARY_LINE_CHARS = 240


@dataclass(frozen=True)
class Turn:
    """One refused answer: the model's `reply` (None when none came back, e.g. from a solver), the
    `feedback` turn that answers it, and the `summary` line that stands for both once they are old."""

    reply: str | None
    feedback: str
    summary: str


def estimate_tokens(text: str, chars_per_token: float | None = None) -> int:
    """An estimate of `text`'s tokens: `chars_per_token` (an endpoint's own ratio, `LlmClient.chars_per_token`,
    once its usage is known), else `CHARS_PER_TOKEN`."""
    return int(len(text) / (chars_per_token or CHARS_PER_TOKEN)) + 1


def quoted_reply(reply: str, head_chars: int = REPLY_HEAD_CHARS, tail_chars: int = REPLY_TAIL_CHARS) -> str:
    """The model's reply as it goes back into the conversation: whole, or its first `head_chars` and last
    `tail_chars` (the answer) with how many characters are left out between them."""
    if len(reply) <= head_chars + tail_chars:
        return reply
    left_out = len(reply) - head_chars - tail_chars
    return f"{reply[:head_chars]}\n[... {left_out} characters left out ...]\n{reply[-tail_chars:]}"


def first_line(text: str) -> str:
    """The first line of `text`, for a summary (a long one ends in "...")."""
    line = text.strip().splitlines()[0] if text.strip() else ""
    return line if len(line) <= _SUMMARY_LINE_CHARS else line[: _SUMMARY_LINE_CHARS - 3] + "..."


def conversation(
    system: str,
    first_user: str,
    turns: Sequence[Turn],
    history_tokens: int = HISTORY_TOKENS,
    reply_head_chars: int = REPLY_HEAD_CHARS,
    reply_tail_chars: int = REPLY_TAIL_CHARS,
    chars_per_token: float | None = None,
) -> list[dict[str, str]]:
    """System, first prompt, then per turn the model's reply (assistant) and its feedback (user).

    A turn without a reply adds its feedback to the user turn before it (which then quotes the answer).
    History is counted in tokens by `estimate_tokens(text, chars_per_token)`.
    """
    quoted: list[tuple[str | None, str]] = []
    for turn in turns:
        reply = turn.reply.strip() if turn.reply else ""
        quoted.append((quoted_reply(reply, reply_head_chars, reply_tail_chars) if reply else None, turn.feedback))
    kept, used = 0, 0
    for assistant, user in reversed(quoted):
        cost = estimate_tokens(user, chars_per_token) + (estimate_tokens(assistant, chars_per_token) if assistant else 0)
        if kept and used + cost > history_tokens:
            break
        kept, used = kept + 1, used + cost
    older = turns[: len(turns) - kept]
    if older:
        first_user += "\n\n" + prompt_template("summary").substitute(
            count=len(older), refusals="\n".join(turn.summary.rstrip() for turn in older)
        )
    messages = [{"role": "system", "content": system}, {"role": "user", "content": first_user}]
    for assistant, user in quoted[len(quoted) - kept :]:
        if assistant is not None:
            messages.append({"role": "assistant", "content": assistant})
            messages.append({"role": "user", "content": user})
        else:
            messages[-1] = {"role": "user", "content": f"{messages[-1]['content']}\n\n{user}"}
    return messages
