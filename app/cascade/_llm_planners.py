"""The LLM planners: translation, task and time stages asking an OpenAI-compatible model.

Each try is one budgeted request (`request_within_budget`) whose messages are the stage's conversation
so far, with a pydantic answer type whose first property is the model's reasoning; in json_object and
text mode the client asks for the reasoning first (in the object, or as text before a final JSON block).
The reasoning goes to the attempt with whatever the endpoint sent as reasoning. A provider that stays
down ends the stage (`give_up`), with the failed calls kept on the attempt so the call count stays exact.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from pydantic import BaseModel, Field, FiniteFloat

from app.cascade import _prompts
from app.contracts import Feedback, PlanContext, Proposal
from app.contracts.requests import request_within_budget
from app.domain import TimedWaypoint, Waypoint
from app.llm import locate_answer

_MAX_POINTS = 200
_MAX_REASONING_CHARS = 40_000
_REASONING = Field(
    "", max_length=_MAX_REASONING_CHARS,
    description="Step by step: what each clause of the specification demands, and the check of the answer against it",
)


class StlAnswer(BaseModel):
    """The translation stage's reply."""

    reasoning: str = _REASONING
    stl: str = Field(min_length=1, max_length=8000)


class WaypointsAnswer(BaseModel):
    """The task planner's reply: subgoals after the start, in visiting order."""

    reasoning: str = _REASONING
    waypoints: list[tuple[FiniteFloat, FiniteFloat]] = Field(min_length=1, max_length=_MAX_POINTS)


class TimesAnswer(BaseModel):
    """The time planner's reply: one time (s from the start) per waypoint."""

    reasoning: str = _REASONING
    times: list[FiniteFloat] = Field(min_length=1, max_length=_MAX_POINTS)


async def _ask(
    context: PlanContext, stage: str, messages: list[dict[str, str]], output_type: type[BaseModel]
) -> tuple[Proposal[Any], Any]:
    """(proposal with everything but the output, the parsed answer or None)."""
    asked = await request_within_budget(context, stage, messages, output_type)
    fields = asked.attempt_fields()
    proposal: Proposal[Any] = Proposal(
        output=None, backend="llm", model=fields["model"], messages=fields["messages"],
        raw_reply=fields["raw_reply"], reasoning=fields["reasoning"], calls=fields["calls"],
        latency_s=fields["latency_s"], prompt_tokens=fields["prompt_tokens"],
        completion_tokens=fields["completion_tokens"],
    )
    reply = asked.reply
    if reply is None:
        proposal.parse_error, proposal.give_up = asked.error, True
        return proposal, None
    proposal.parse_error = reply.parse_error
    parsed = reply.parsed
    proposal.reasoning = _reasoning(reply.reasoning, reply.content, parsed)
    return proposal, parsed


def _reasoning(sent: str | None, content: str, parsed: Any) -> str | None:
    """The endpoint's reasoning, the answer's `reasoning` field and any prose around the JSON answer."""
    parts = [sent or ""]
    if parsed is not None and getattr(parsed, "reasoning", ""):
        parts.append(parsed.reasoning)
    answer = locate_answer(content)
    parts.append(answer.prose(content) if answer is not None else content if parsed is None else "")
    text = "\n\n".join(dict.fromkeys(part.strip() for part in parts if part and part.strip()))
    return text or None


class LlmTranslator:
    """Instruction -> STL text; the cascade parses it and sends a parse error back with its caret."""

    async def translate(self, context: PlanContext, feedback: Sequence[Feedback]) -> Proposal[str]:
        proposal, parsed = await _ask(
            context, "translation", _prompts.translation_messages(context, feedback), StlAnswer
        )
        if parsed is not None:
            proposal.output, proposal.parse_error = parsed.stl.strip(), None
        return proposal


class LlmTaskPlanner:
    """Instruction + spec -> subgoal waypoints."""

    async def plan_waypoints(self, context: PlanContext, feedback: Sequence[Feedback]) -> Proposal[list[Waypoint]]:
        proposal, parsed = await _ask(context, "task", _prompts.task_messages(context, feedback), WaypointsAnswer)
        if parsed is not None:
            proposal.output = [Waypoint(x=x, y=y) for x, y in parsed.waypoints]
            proposal.parse_error = None
        return proposal


class LlmTimePlanner:
    """Waypoints + spec -> one time per waypoint."""

    async def plan_times(
        self, context: PlanContext, waypoints: Sequence[Waypoint], feedback: Sequence[Feedback]
    ) -> Proposal[list[TimedWaypoint]]:
        proposal, parsed = await _ask(
            context, "time", _prompts.time_messages(context, waypoints, feedback), TimesAnswer
        )
        times = list(parsed.times) if parsed is not None else _times_of_triples(proposal.raw_reply)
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


def _times_of_triples(content: str | None) -> list[float] | None:
    """A model that answers [[x, y, t], ...] (or {"waypoints": [[x, y, t], ...]}) still told us the times."""
    answer = locate_answer(content or "")
    value = answer.value if answer is not None else None
    if isinstance(value, dict) and len(value) == 1:
        value = next(iter(value.values()))
    if (
        isinstance(value, list) and value
        and all(isinstance(p, list) and len(p) == 3 and all(_is_number(n) for n in p) for p in value)
    ):
        return [float(p[2]) for p in value]
    return None


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)
