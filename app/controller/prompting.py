"""The controller prompt (prompts/controller.txt), its retries as a conversation, and the code extraction
from the LLM's reply.

A retry goes on with the stage's earlier tries (`app.dialogue`, as in the cascade's
stages): per refused controller the model's own reply as the assistant turn and the refusal
(prompts/controller_feedback.txt) as the user turn. A controller that was not the model's (the
cached one or the reference, after it failed on a plan) has its code quoted in the feedback instead.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass

from app.dialogue import Turn, conversation, first_line, quoted_reply
from app.controller.cases import CaseLibrary
from app.core.prompts import prompt_template, prompt_text

_PYTHON = ("", "python", "py", "python3")
# A reply's code block is its end: the tail kept of a long reply (or quoted code) holds a whole controller.
_QUOTED_HEAD_CHARS = 1500
_QUOTED_TAIL_CHARS = 6000


@dataclass(frozen=True)
class RefusedController:
    """A refused controller and why (`explanation`): `reply` is the model's reply that gave it, None for
    a controller from elsewhere, whose `code` the feedback then quotes."""

    explanation: str
    reply: str | None = None
    code: str | None = None



def controller_messages(library: CaseLibrary, refused: Sequence[RefusedController] = ()) -> list[dict[str, str]]:
    """The messages for one try: the first prompt, then the conversation of the refusals so far (oldest first)."""
    robot = library.robot
    case_list = "\n".join(f"- {case.name}: {case.description}" for case in library.cases)
    user = prompt_template("controller").substitute(
        kind=robot.kind, dt=f"{robot.dt:g}", v_max=f"{robot.v_max:g}", w_max=f"{robot.w_max:g}",
        case_count=len(library.cases), case_list=case_list,
    )
    turns = [Turn(reply=item.reply, feedback=_feedback(item), summary=_summary(item)) for item in refused]
    return conversation(
        prompt_text("controller_system"), user, turns,
        reply_head_chars=_QUOTED_HEAD_CHARS, reply_tail_chars=_QUOTED_TAIL_CHARS,
    )


def _summary(item: RefusedController) -> str:
    return prompt_template("controller_refusal").substitute(explanation=first_line(item.explanation))


def _feedback(item: RefusedController) -> str:
    code = ""
    if item.reply is None and item.code is not None:
        code = f"```python\n{quoted_reply(item.code.strip(), _QUOTED_HEAD_CHARS, _QUOTED_TAIL_CHARS)}\n```\n"
    return prompt_template("controller_feedback").substitute(code=code, explanation=item.explanation.strip())


def extract_code(reply: str) -> str | None:
    """The controller source in a reply: the last fenced block defining a class (a reply reasons, perhaps with
    drafts, before its answer), a JSON {"code": ...}, or bare code."""
    blocks = [block for language, block in _fenced_blocks(reply) if language in _PYTHON and "class " in block]
    if blocks:
        return blocks[-1].strip() + "\n"
    text = reply.strip()
    if text.startswith("{"):
        try:
            value = json.loads(text)
        except ValueError:
            value = None
        if isinstance(value, dict) and isinstance(value.get("code"), str):
            return value["code"].strip() + "\n"
    if "class Controller" in text and "```" not in text:
        return text + "\n"
    return None


def _fenced_blocks(text: str) -> list[tuple[str, str]]:
    """(language, body) of each ``` fenced block, in order; an unclosed last block counts too."""
    blocks: list[tuple[str, str]] = []
    language: str | None = None
    body: list[str] = []
    for line in text.splitlines():
        if line.lstrip().startswith("```"):
            if language is None:
                language, body = line.lstrip()[3:].strip().lower(), []
            else:
                blocks.append((language, "\n".join(body)))
                language = None
        elif language is not None:
            body.append(line)
    if language is not None:
        blocks.append((language, "\n".join(body)))
    return blocks
