"""The LLM planners: translation, task and time stages asking an OpenAI-compatible model.

Each try is one `LlmClient.request` with fresh messages and a pydantic output type; the reply is validated
locally, with the free-text point extraction of `app.llm` as the fallback. A provider that stays down
ends the stage (`give_up`), with the failed calls kept on the attempt so the call count stays exact.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from pydantic import BaseModel, Field, FiniteFloat

from app.cascade import _prompts
from app.contracts import BudgetExhausted, Feedback, PlanContext, Proposal
from app.domain import TimedWaypoint, Waypoint
from app.llm import LlmError, extract_points

_MAX_POINTS = 200


class StlAnswer(BaseModel):
    """The translation stage's reply."""

    stl: str = Field(min_length=1, max_length=8000)


class WaypointsAnswer(BaseModel):
    """The task planner's reply: subgoals after the start, in visiting order."""

    waypoints: list[tuple[FiniteFloat, FiniteFloat]] = Field(min_length=1, max_length=_MAX_POINTS)


class TimesAnswer(BaseModel):
    """The time planner's reply: one time (s from the start) per waypoint."""

    times: list[FiniteFloat] = Field(min_length=1, max_length=_MAX_POINTS)


async def _ask(context: PlanContext, stage: str, messages: list[dict[str, str]], output_type: type[BaseModel]):
    """(proposal with everything but the output, parsed instance or None, reply content)."""
    if context.llm_calls_left() <= 0:
        raise BudgetExhausted(f"the plan's LLM call budget ({context.budgets.max_llm_calls} calls) is spent")
    settings = context.llm_settings.for_stage(stage, context.model)
    calls_left = context.llm_calls_left()
    if settings.max_retries > calls_left - 1:  # retries are calls too: the budget bounds them
        settings = settings.model_copy(update={"max_retries": calls_left - 1})
    proposal: Proposal[Any] = Proposal(output=None, backend="llm", model=settings.model, messages=messages)
    try:
        reply = await context.llm_client.request(messages, settings, output_type)
    except LlmError as exc:
        proposal.calls = list(getattr(exc, "calls", []))
        proposal.parse_error = f"the LLM could not be used: {exc.message}"
        proposal.give_up = True
        proposal.latency_s = sum(call.latency_s for call in proposal.calls)
        return proposal, None, None
    proposal.messages = reply.messages or messages
    proposal.model = reply.model
    proposal.raw_reply = reply.content
    proposal.reasoning = reply.reasoning
    proposal.calls = list(reply.calls)
    proposal.latency_s = reply.latency_s
    proposal.prompt_tokens = reply.prompt_tokens
    proposal.completion_tokens = reply.completion_tokens
    proposal.parse_error = reply.parse_error
    return proposal, reply.parsed, reply.content


class LlmTranslator:
    """Instruction -> STL text; the cascade parses it and sends a parse error back with its caret."""

    async def translate(self, context: PlanContext, feedback: Sequence[Feedback]) -> Proposal[str]:
        proposal, parsed, _ = await _ask(
            context, "translation", _prompts.translation_messages(context, feedback), StlAnswer
        )
        if parsed is not None:
            proposal.output, proposal.parse_error = parsed.stl.strip(), None
        return proposal


class LlmTaskPlanner:
    """Instruction + spec -> subgoal waypoints."""

    async def plan_waypoints(self, context: PlanContext, feedback: Sequence[Feedback]) -> Proposal[list[Waypoint]]:
        proposal, parsed, content = await _ask(
            context, "task", _prompts.task_messages(context, feedback), WaypointsAnswer
        )
        points = [list(point) for point in parsed.waypoints] if parsed is not None else None
        if points is None and content:
            points = extract_points(content, 2)
        if points:
            proposal.output = [Waypoint(x=x, y=y) for x, y in points[:_MAX_POINTS]]
            proposal.parse_error = None
        return proposal


class LlmTimePlanner:
    """Waypoints + spec -> one time per waypoint."""

    async def plan_times(
        self, context: PlanContext, waypoints: Sequence[Waypoint], feedback: Sequence[Feedback]
    ) -> Proposal[list[TimedWaypoint]]:
        proposal, parsed, content = await _ask(
            context, "time", _prompts.time_messages(context, waypoints, feedback), TimesAnswer
        )
        times = list(parsed.times) if parsed is not None else None
        if times is None and content:
            # A model that answers [[x, y, t], ...] despite the instructions still told us the times.
            triples = extract_points(content, 3)
            times = [t for _, _, t in triples] if triples else None
        if times is None:
            return proposal
        if len(times) != len(waypoints):
            proposal.parse_error = (
                f"expected {len(waypoints)} times, one per waypoint, but the answer has {len(times)}"
            )
            return proposal
        proposal.output = [TimedWaypoint(x=p.x, y=p.y, t=t) for p, t in zip(waypoints, times)]
        proposal.parse_error = None
        return proposal
