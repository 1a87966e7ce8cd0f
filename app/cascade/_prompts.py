"""Prompt rendering: the templates in `prompts/`, the scenario's self-description, few-shot data, feedback.

Templates use `string.Template` (`$name`), so JSON braces in them need no escaping. Every attempt gets
fresh messages (a system message and one user message); refusals are folded into the user message,
never sent back as earlier turns with their reasoning.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from functools import lru_cache
from pathlib import Path
from string import Template
from typing import Any

from app.contracts import Feedback, PlanContext
from app.core.paths import PROMPTS_DIR
from app.domain import Waypoint

# Only the latest refusals go into a prompt: older ones are usually repeated by newer ones, and the
# prompt must stay short enough for small local models.
_REFUSALS_SHOWN = 3
_SYSTEM = (
    "You are one stage of T3, a planner that turns instructions into robot trajectories verified "
    "against Signal Temporal Logic. Answer with JSON only."
)


@lru_cache(maxsize=None)
def _template(name: str, folder: Path = PROMPTS_DIR) -> Template:
    return Template((folder / f"{name}.txt").read_text())


@lru_cache(maxsize=None)
def few_shot_examples(scenario_name: str, folder: Path = PROMPTS_DIR) -> tuple[dict[str, Any], ...]:
    """The worked examples of `prompts/fewshot/<scenario>.json` (none when the file is absent)."""
    path = folder / "fewshot" / f"{scenario_name}.json"
    if not path.exists():
        return ()
    return tuple(json.loads(path.read_text())["examples"])


_ENVIRONMENTS: dict[int, tuple[Any, str]] = {}
_ENVIRONMENTS_KEPT = 64


def _environment(scenario: Any) -> str:
    """`scenario.describe()`, once per scenario object (plans usually share a loaded scenario)."""
    cached = _ENVIRONMENTS.get(id(scenario))
    if cached is None or cached[0] is not scenario:
        if len(_ENVIRONMENTS) >= _ENVIRONMENTS_KEPT:
            _ENVIRONMENTS.clear()
        cached = _ENVIRONMENTS[id(scenario)] = (scenario, scenario.describe())
    return cached[1]


def _messages(user: str) -> list[dict[str, str]]:
    return [{"role": "system", "content": _SYSTEM}, {"role": "user", "content": user}]


def _points_text(points: Any) -> str:
    return json.dumps(points, separators=(", ", ": "))


def _refused_output(item: Feedback) -> str:
    if item.output is None:
        return "(no usable answer)"
    if item.stage == "time" and item.output and all(len(point) == 3 for point in item.output):
        return json.dumps({"times": [point[2] for point in item.output]})  # in the form the time planner answers
    if isinstance(item.output, str):
        return item.output
    return _points_text(item.output)


def _feedback_block(feedback: Sequence[Feedback]) -> str:
    if not feedback:
        return ""
    refusal = _template("refusal")
    refusals = "".join(
        refusal.substitute(
            stage=item.stage,
            output=_refused_output(item),
            explanation=item.explanation.strip().replace("\n", "\n    "),
        )
        for item in feedback[-_REFUSALS_SHOWN:]
    )
    return _template("feedback").substitute(refusals=refusals.rstrip("\n"))


def translation_messages(context: PlanContext, feedback: Sequence[Feedback]) -> list[dict[str, str]]:
    examples = "".join(
        f"\nExample instruction: {example['instruction']}\nExample answer: {json.dumps({'stl': example['stl']})}\n"
        for example in few_shot_examples(context.scenario.name)
    )
    user = _template("translation").substitute(
        environment=_environment(context.scenario), examples=examples, instruction=context.instruction or ""
    )
    return _messages(user + _feedback_block(feedback))


def task_messages(context: PlanContext, feedback: Sequence[Feedback]) -> list[dict[str, str]]:
    examples = "".join(
        f"\nExample instruction: {example['instruction']}\nExample specification: {example['stl']}\n"
        f"Example answer: {json.dumps({'waypoints': example['waypoints']})}\n"
        for example in few_shot_examples(context.scenario.name)
    )
    user = _template("task").substitute(
        environment=_environment(context.scenario),
        start_x=f"{context.start.x:g}",
        start_y=f"{context.start.y:g}",
        examples=examples,
        instruction=context.instruction or "(none: follow the specification)",
        stl=context.stl,
    )
    return _messages(user + _feedback_block(feedback))


def time_messages(
    context: PlanContext, waypoints: Sequence[Waypoint], feedback: Sequence[Feedback]
) -> list[dict[str, str]]:
    v_max = float(context.scenario.robot.v_max)
    examples = "".join(
        f"\nExample specification: {example['stl']}\nExample waypoints: {_points_text(example['waypoints'])}\n"
        f"Example answer: {json.dumps({'times': example['times']})}\n"
        for example in few_shot_examples(context.scenario.name)
    )
    rows, previous = [], (context.start.x, context.start.y)
    for number, point in enumerate(waypoints, start=1):
        distance = math.hypot(point.x - previous[0], point.y - previous[1])
        rows.append(f"{number}. ({point.x:g}, {point.y:g}): leg of {distance:.2f} m, at least {distance / v_max:.2f} s")
        previous = (point.x, point.y)
    user = _template("time").substitute(
        environment=_environment(context.scenario),
        v_max=f"{v_max:g}",
        start_x=f"{context.start.x:g}",
        start_y=f"{context.start.y:g}",
        examples=examples,
        instruction=context.instruction or "(none: follow the specification)",
        stl=context.stl,
        waypoint_table="\n".join(rows),
        count=len(waypoints),
    )
    return _messages(user + _feedback_block(feedback))
