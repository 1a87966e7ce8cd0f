"""The controller prompt (prompts/controller.txt) and the code extraction from the LLM's reply."""

from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path
from string import Template

from app.controller.cases import CaseLibrary
from app.core.paths import PROMPTS_DIR

_SYSTEM = (
    "You are one stage of T3, a planner that turns instructions into robot trajectories verified against "
    "Signal Temporal Logic. You write Python controllers. Reason step by step about the cases first, then "
    "answer with one Python code block."
)
_PYTHON = ("", "python", "py", "python3")
_CODE_IN_FEEDBACK_CHARS = 6000


@lru_cache(maxsize=None)
def _template(name: str, folder: Path = PROMPTS_DIR) -> Template:
    return Template((folder / f"{name}.txt").read_text())


def controller_messages(library: CaseLibrary, refused: tuple[str, str] | None = None) -> list[dict[str, str]]:
    """Fresh messages for one try; `refused` is (the last refused code, why) when there was one."""
    robot = library.robot
    case_list = "\n".join(f"- {case.name}: {case.description}" for case in library.cases)
    feedback = ""
    if refused is not None:
        code, explanation = refused
        feedback = _template("controller_feedback").substitute(
            code=code.strip()[:_CODE_IN_FEEDBACK_CHARS], explanation=explanation.strip()
        )
    user = _template("controller").substitute(
        kind=robot.kind, dt=f"{robot.dt:g}", v_max=f"{robot.v_max:g}", w_max=f"{robot.w_max:g}",
        case_count=len(library.cases), case_list=case_list, feedback=feedback,
    )
    return [{"role": "system", "content": _SYSTEM}, {"role": "user", "content": user}]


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
    blocks, language, body = [], None, []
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
