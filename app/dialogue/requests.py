"""The one budgeted LLM request path of every stage (translation, task, time, controller).

The plan's LLM call budget is checked before a request, bounds the request's HTTP calls (retries and
structured-output fallbacks included), and a provider failure becomes the same attempt fields
everywhere, with the failed calls kept so the plan's call count stays exact. While the model is asked,
the plan's sink hears every `WAITING_REPORT_S` that the stage is still waiting (a `waiting` progress
report, with the tokens the reply has streamed so far), so a slow model is not silence.
"""

from __future__ import annotations

import asyncio
from collections.abc import Awaitable
from dataclasses import dataclass, field
from typing import Any

from pydantic import BaseModel

from app.contracts import BudgetExhausted, PlanContext, PlanRefused
from app.domain import LlmCallRecord, Stage
from app.llm import LlmError, LlmReply, LlmStage, ReplyProgress

WAITING_REPORT_S = 2.0


@dataclass
class StageReply:
    """One budgeted request: `reply`, or `error` (the provider could not be used) with the calls it made."""

    model: str
    messages: list[dict[str, str]]
    reply: LlmReply | None = None
    error: str | None = None
    calls: list[LlmCallRecord] = field(default_factory=list)
    latency_s: float = 0.0

    def attempt_fields(self) -> dict[str, Any]:
        """The `Attempt` fields this request fills (verdict, parsed and explanation are the stage's)."""
        reply = self.reply
        return dict(
            backend="llm", model=reply.model if reply else self.model,
            messages=(reply.messages or self.messages) if reply else self.messages,
            raw_reply=reply.content if reply else None, reasoning=reply.reasoning if reply else None,
            calls=list(reply.calls) if reply else list(self.calls),
            prompt_tokens=reply.prompt_tokens if reply else 0,
            completion_tokens=reply.completion_tokens if reply else 0,
            latency_s=reply.latency_s if reply else self.latency_s,
        )


async def request_within_budget(
    context: PlanContext, stage: LlmStage, messages: list[dict[str, str]], output_type: type[BaseModel] | None = None
) -> StageReply:
    """Ask the stage's model within the plan's LLM call budget; raises `BudgetExhausted` when none is left."""
    calls_left = context.llm_calls_left()
    if calls_left <= 0:
        raise BudgetExhausted(f"the plan's LLM call budget ({context.budgets.max_llm_calls} calls) is spent")
    client, llm_settings = context.llm_client, context.llm_settings
    if client is None or llm_settings is None:
        # The composition root gives a stage that asks an LLM only to a process with one configured.
        raise PlanRefused(
            f"the {stage} stage asks an LLM, but none is configured", status=409, code="llm-not-configured", stage=stage
        )
    settings = llm_settings.for_stage(stage, context.model)
    progress = ReplyProgress()
    try:
        reply = await _reporting_the_wait(
            context, stage, progress,
            client.request(messages, settings, output_type, max_calls=calls_left, progress=progress),
        )
    except LlmError as exc:
        calls = list(getattr(exc, "calls", []))
        return StageReply(
            model=settings.model, messages=messages, error=f"the LLM could not be used: {exc.message}", calls=calls,
            latency_s=sum(call.latency_s for call in calls),
        )
    return StageReply(model=reply.model, messages=messages, reply=reply)


async def _reporting_the_wait(
    context: PlanContext, stage: Stage, progress: ReplyProgress, request: Awaitable[LlmReply]
) -> LlmReply:
    """`await request`, telling the plan's sink every `WAITING_REPORT_S` that the stage still waits for it
    and how many tokens of the reply have come (`progress`, which the request updates)."""
    pending = asyncio.ensure_future(request)
    loop = asyncio.get_running_loop()
    started = loop.time()
    attempt = context.sink.attempts_of(stage) + 1
    try:
        while not (await asyncio.wait({pending}, timeout=WAITING_REPORT_S))[0]:
            waited = round(loop.time() - started, 1)
            report = {"phase": "waiting", "try": attempt, "waiting_s": waited, "tokens": progress.tokens}
            await context.sink.progress(stage, report)
        return pending.result()
    finally:
        if not pending.done():  # the stage was cancelled (or its report failed): the request goes too
            pending.cancel()
            await asyncio.wait({pending})
