"""Prompt rendering: the templates in `prompts/`, the scenario's self-description, few-shot data, and
the turns of a stage's retries.

Templates use `string.Template` (`$name`), so JSON braces in them need no escaping. A retry is a real
conversation (`app.dialogue`): the first prompt, then per refused answer the model's own
reply as the assistant turn and the verifier's feedback as the user turn; older turns are summarised
by their answer and the first line of the refusal.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from functools import lru_cache
from pathlib import Path
from typing import Any

from app.cascade._timing import legs
from app.contracts import Feedback, PlanContext
from app.dialogue import HISTORY_TOKENS, Turn, first_line
from app.dialogue import conversation as bounded_conversation
from app.core.paths import PROMPTS_DIR
from app.core.prompts import prompt_template, prompt_text
from app.domain import Waypoint
from app.stl import horizon




@lru_cache(maxsize=None)
def few_shot_examples(scenario_name: str, folder: Path = PROMPTS_DIR) -> tuple[dict[str, Any], ...]:
    """The worked examples of `prompts/fewshot/<scenario>.json` (none when the file is absent)."""
    path = folder / "fewshot" / f"{scenario_name}.json"
    if not path.exists():
        return ()
    return tuple(json.loads(path.read_text())["examples"])


def _points_text(points: Any) -> str:
    return json.dumps(points, separators=(", ", ": "))


def refused_output(item: Feedback) -> str:
    """The refused answer in the form the receiving stage answers in."""
    if item.output is None:
        return "(no usable answer)"
    if item.stage in ("time", "trajectory") and item.output and all(len(point) == 3 for point in item.output):
        return json.dumps({"times": [point[2] for point in item.output]})
    if isinstance(item.output, str):
        return json.dumps({"stl": item.output})
    return json.dumps({"waypoints": item.output}, separators=(", ", ": "))


def _explanation(item: Feedback) -> str:
    return item.explanation.strip()


_CHECKS = {
    "translation": "The STL parser",
    "task": "Logical verification (the waypoint path against the untimed specification)",
    "time": "Temporal verification (the timed path against the specification and v_max)",
    "trajectory": "Motional verification (the simulated robot's trajectory against the specification)",
}


_LATER = {
    "time": "the time planner could not time these waypoints",
    "trajectory": "the final trajectory, driven by the controller, failed",
}


def _feedback_turn(item: Feedback, receiver: str, with_answer: bool) -> str:
    if item.output is None:
        headline = "Your reply could not be used."
    elif item.stage != receiver:
        headline = f"Your answer passed {_CHECKS[receiver].split(' (')[0].lower()}, but then {_LATER[item.stage]}."
    else:
        headline = f"{_CHECKS[item.stage]} refused this answer."
    answer = f"Your answer: {refused_output(item)}\n" if with_answer else ""
    return prompt_template("feedback").substitute(headline=headline, answer=answer, explanation=_explanation(item))


def _summary_line(item: Feedback) -> str:
    return prompt_template("refusal").substitute(
        stage=item.stage, output=refused_output(item), explanation=first_line(_explanation(item))
    )


def conversation(
    first_user: str, feedback: Sequence[Feedback], receiver: str, history_tokens: int = HISTORY_TOKENS
) -> list[dict[str, str]]:
    """System, first prompt, then per refusal the model's reply (assistant) and the feedback (user).

    `receiver` is the stage asked (feedback from a later stage says that this one passed).
    """
    turns = [
        Turn(
            reply=item.reply,
            feedback=_feedback_turn(item, receiver, with_answer=not (item.reply and item.reply.strip())),
            summary=_summary_line(item),
        )
        for item in feedback
    ]
    return bounded_conversation(prompt_text("system"), first_user, turns, history_tokens)


def _example_answer(example: dict[str, Any], stage: str, answer: dict[str, Any]) -> str:
    """A worked example's answer as the model should write it: its reasoning for `stage` first."""
    reasoning = example.get("reasoning", {}).get(stage)
    return json.dumps({"reasoning": reasoning, **answer} if reasoning else answer, separators=(", ", ": "))


def translation_messages(context: PlanContext, feedback: Sequence[Feedback]) -> list[dict[str, str]]:
    examples = "".join(
        f"\nExample instruction: {example['instruction']}\n"
        f"Example answer: {_example_answer(example, 'translation', {'stl': example['stl']})}\n"
        for example in few_shot_examples(context.scenario.name)
    )
    user = prompt_template("translation").substitute(
        environment=context.scenario.describe(), primer=prompt_text("stl_primer"),
        examples=examples, instruction=context.instruction or "",
    )
    return conversation(user, feedback, "translation")


def task_messages(context: PlanContext, feedback: Sequence[Feedback]) -> list[dict[str, str]]:
    examples = "".join(
        f"\nExample instruction: {example['instruction']}\nExample specification: {example['stl']}\n"
        f"Example answer: {_example_answer(example, 'task', {'waypoints': example['waypoints']})}\n"
        for example in few_shot_examples(context.scenario.name)
    )
    user = prompt_template("task").substitute(
        environment=context.scenario.describe(),
        primer=prompt_text("stl_primer"),
        start_x=f"{context.start.x:g}",
        start_y=f"{context.start.y:g}",
        examples=examples,
        instruction=context.instruction or "(none: follow the specification)",
        stl=context.stl,
    )
    return conversation(user, feedback, "task")


def time_messages(
    context: PlanContext, waypoints: Sequence[Waypoint], feedback: Sequence[Feedback]
) -> list[dict[str, str]]:
    robot = context.scenario.robot
    v_max, w_max = float(robot.v_max), float(robot.w_max)
    examples = "".join(
        f"\nExample specification: {example['stl']}\nExample waypoints: {_points_text(example['waypoints'])}\n"
        f"Example answer: {_example_answer(example, 'time', {'times': example['times']})}\n"
        for example in few_shot_examples(context.scenario.name)
    )
    rows = []
    for leg in legs(context.start, waypoints, v_max, w_max):
        if leg.distance < 1e-6:
            rows.append(f"{leg.number}. ({leg.x:g}, {leg.y:g}): same place as the one before (a wait), 0 s")
            continue
        rows.append(
            f"{leg.number}. ({leg.x:g}, {leg.y:g}): turn {leg.turn:.2f} rad ({leg.turn_s:.2f} s at w_max) and "
            f"drive {leg.distance:.2f} m ({leg.drive_s:.2f} s at v_max): at least {leg.shortest_s:.2f} s"
        )
    user = prompt_template("time").substitute(
        environment=context.scenario.describe(),
        v_max=f"{v_max:g}",
        w_max=f"{w_max:g}",
        start_x=f"{context.start.x:g}",
        start_y=f"{context.start.y:g}",
        start_theta=f"{context.start.theta:g}",
        examples=examples,
        instruction=context.instruction or "(none: follow the specification)",
        stl=context.stl,
        waypoint_table="\n".join(rows),
        count=len(waypoints),
        horizon=f"{horizon(context.require_spec(), next_step=float(robot.dt)):g}",
    )
    return conversation(user, feedback, "time")
