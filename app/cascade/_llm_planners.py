"""The LLM planners: translation, task and time stages asking an OpenAI-compatible model.

Each try is one budgeted request (`request_within_budget`) whose messages are the stage's conversation
so far, with a pydantic answer type whose first property is the model's reasoning; in json_object and
text mode the client asks for the reasoning first (in the object, or as text before a final JSON block).
The reasoning goes to the attempt with whatever the endpoint sent as reasoning. A provider that stays
down ends the stage (`give_up`), with the failed calls kept on the attempt so the call count stays exact.

A reply is untrusted input: an answer whose waypoints lie off the map, or whose times are outside 0 to
the longest plan, is refused before anything is built from it, the refusal naming each culprit and the
limit (it goes back to the model as feedback). The endpoint is sent the answer types' wire schemas
(`app.llm` keeps them apart from these models, which hold the limits).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from pydantic import BaseModel, Field, FiniteFloat, field_validator

from app.cascade import _prompts
from app.contracts import Feedback, PlanContext, Proposal
from app.dialogue import request_within_budget
from app.domain import TimedWaypoint, Waypoint
from app.llm import LlmStage, locate_answer
from app.scenarios import Scenario
from app.verification import MAX_PLAN_S

_MAX_POINTS = 200
_MAX_REASONING_CHARS = 40_000
_MAX_ERRORS_NAMED = 3


class _Reasoned(BaseModel):
    """An answer whose first field is the model's reasoning: a longer one is cut, not refused (the answer
    after it may well be right), and the cut is said at its end, which the attempt's reasoning shows."""

    reasoning: str = Field(
        "", description="Step by step: what each clause of the specification demands, and the check of the answer against it",
    )

    @field_validator("reasoning")
    @classmethod
    def _truncated(cls, text: str) -> str:
        if len(text) <= _MAX_REASONING_CHARS:
            return text
        return f"{text[:_MAX_REASONING_CHARS]}\n[reasoning truncated: {len(text):,} characters, the first {_MAX_REASONING_CHARS:,} kept]"


class StlAnswer(_Reasoned):
    """The translation stage's reply."""

    stl: str = Field(min_length=1, max_length=8000)


class WaypointsAnswer(_Reasoned):
    """The task planner's reply: subgoals after the start, in visiting order."""

    waypoints: list[tuple[FiniteFloat, FiniteFloat]] = Field(min_length=1, max_length=_MAX_POINTS)


class TimesAnswer(_Reasoned):
    """The time planner's reply: one time (s from the start) per waypoint."""

    times: list[FiniteFloat] = Field(min_length=1, max_length=_MAX_POINTS)


def off_the_map(scenario: Scenario, points: Sequence[tuple[float, float]]) -> str | None:
    """Why waypoints the model answered cannot be planned with, naming each one off the map and the map's
    extent; None when all lie on it. Checked before any signal is built: a waypoint at 1e12 would need
    that many samples."""
    bounds = scenario.bounds
    off = [
        f"waypoint {number} [{x:g}, {y:g}]" for number, (x, y) in enumerate(points, start=1)
        if not (bounds.x_min <= x <= bounds.x_max and bounds.y_min <= y <= bounds.y_max)
    ]
    if not off:
        return None
    return (
        f"{_listed(off)} of your answer {'lies' if len(off) == 1 else 'lie'} off the map: "
        f"it spans x from {bounds.x_min:g} to {bounds.x_max:g} m and y from {bounds.y_min:g} to {bounds.y_max:g} m. "
        "Every waypoint must lie on the map."
    )


def _listed(culprits: list[str]) -> str:
    """The first `_MAX_ERRORS_NAMED` culprits by name and how many more there are."""
    more = f" and {len(culprits) - _MAX_ERRORS_NAMED} more" if len(culprits) > _MAX_ERRORS_NAMED else ""
    return ", ".join(culprits[:_MAX_ERRORS_NAMED]) + more


def times_out_of_range(times: Sequence[float]) -> str | None:
    """Why times the model answered cannot be planned with (each one not finite or outside 0 to the
    longest plan, `MAX_PLAN_S`); None when all are in range."""
    bad = [
        f"time {number} ({t:g} s)" for number, t in enumerate(times, start=1)
        if not (math.isfinite(t) and 0.0 <= t <= MAX_PLAN_S)
    ]
    if not bad:
        return None
    return (
        f"{_listed(bad)} of your answer {'is' if len(bad) == 1 else 'are'} outside "
        f"0 to {MAX_PLAN_S:g} s, the longest plan this service makes: give each waypoint's arrival time in "
        "seconds from the start."
    )


async def _ask(
    context: PlanContext, stage: LlmStage, messages: list[dict[str, str]], output_type: type[BaseModel]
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
    if parsed is not None and getattr(parsed, "reasoning", None):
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
            proposal.parse_error = off_the_map(context.scenario, parsed.waypoints)
            if proposal.parse_error is None:
                proposal.output = [Waypoint(x=x, y=y) for x, y in parsed.waypoints]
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
        if (out_of_range := times_out_of_range(times)) is not None:
            proposal.parse_error = out_of_range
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
        return [_as_float(p[2]) for p in value]
    return None


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _as_float(number: int | float) -> float:
    """A JSON number as a float; an integer too large for one is infinite (refused as out of range)."""
    try:
        return float(number)
    except OverflowError:
        return math.inf
