"""A small evaluation against the scripted LLM over real HTTP, through the database and a real worker.

The dataset is seven household rows from our instruction set. The scripted LLM answers each stage's
prompt from the row's witness (the row is found by the prompt's `Instruction:` line), right or wrong
by the row's role:
    good     right waypoints, right times
    retime   right waypoints; too-fast times first, right times once the verifier refused them
    badtask  waypoints in the wrong room, every time (fails logical verification 3 times)
    badtime  right waypoints, always too-fast times (3 task tries x 3 time tries, then fails)
    slow     a good row whose time answer takes 1.2 s: the interrupt test stops the evaluation while
             such a plan is in flight, after its task attempt was stored
    twin     a good row with the same instruction and STL as another (duplicate SFT examples)
The controller prompt is first answered with code that does not parse, then (after the refusal)
with the bundled reference controller; the verified controller is then cached in the database, so
only the first plan that reaches the trajectory stage asks for one.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

from tests.utils.paths import REPO_ROOT
from app.llm.testing import ScriptedLlmServer, ScriptedReply
from app.scenarios import load_instructions

API_KEY = "sk-evaltest-5f1e2d3c4b5a69788796a5b4c3d2e1f0"
PROMPT_TOKENS, COMPLETION_TOKENS = 100, 20
REASONING = "The instruction names the target; I place each waypoint well inside its region."


# (row id in scenarios/instructions/household.jsonl, role)
ROWS = [
    ("household-000", "good"),
    ("household-003", "retime"),
    ("household-012", "slow"),
    ("household-006", "badtask"),
    ("household-021", "badtime"),
    ("household-024", "slow"),
    ("household-000", "twin"),
]


EXPECTED = {
    # role: (status, task calls, time calls) for the final run; controller calls come on top (first plan)
    "good": ("succeeded", 1, 1),
    "slow": ("succeeded", 1, 1),
    "twin": ("succeeded", 1, 1),
    "retime": ("succeeded", 1, 2),
    "badtask": ("failed", 3, 0),
    "badtime": ("failed", 3, 9),
}


WRONG_ROOM_POINT = (5.0, 9.0)  # the ExerciseRoom: never what these rows ask for


@dataclass(frozen=True)
class Row:
    id: str
    role: str
    instruction: str
    stl: str
    difficulty: str
    witness: list[tuple[float, float, float]]


def rows() -> list[Row]:
    ours = {row.id: row for row in load_instructions("household")}
    rows = []
    for index, (source, role) in enumerate(ROWS):
        row = ours[source]
        rows.append(Row(f"r{index}-{role}", role, row.instruction, row.stl, row.difficulty, list(row.witness)))
    return rows


def _last_line(text: str, prefix: str) -> str | None:
    found = None
    for line in text.splitlines():
        if line.startswith(prefix):
            found = line[len(prefix):].strip()
    return found


class EvalResponder:
    """Answers the cascade's prompts per row role (see the module docstring); thread-safe enough for
    one server thread."""

    def __init__(self, rows: list[Row]) -> None:
        # twins share an instruction: the first row with it decides the answers
        self.by_instruction: dict[str, Row] = {}
        for row in rows:
            self.by_instruction.setdefault(row.instruction, row)
        self.stage_calls: dict[str, int] = {}

    def __call__(self, body: dict) -> ScriptedReply:
        messages = body["messages"]
        system = messages[0]["content"] if messages[0]["role"] == "system" else ""
        first = next(message["content"] for message in messages if message["role"] == "user")
        user = messages[-1]["content"]
        text = system + "\n" + first
        if "write a Python feedback controller" in text:
            return self._reply("controller", self._controller(user))
        row = self.by_instruction[_last_line(first, "Instruction: ")]
        refused = len(messages) > 2  # a retry: the conversation goes on after the first prompt
        if "You are the task planner" in text:
            points = [[x, y] for x, y, _ in row.witness[1:]]
            if row.role == "badtask":
                points = [list(WRONG_ROOM_POINT)]
            return self._reply("task", json.dumps({"waypoints": points}), reasoning=REASONING)
        if "You are the time planner" in text:
            times = [t for _, _, t in row.witness[1:]]
            if row.role == "badtime" or (row.role == "retime" and not refused):
                times = [round(t / 10, 3) for t in times]
            return self._reply("time", json.dumps({"times": times}), delay_s=1.2 if row.role == "slow" else 0.0)
        raise AssertionError(f"a prompt of no known stage: {text[:300]!r}")

    def _controller(self, user: str) -> str:
        from app.robot import reference_code

        if "Your previous controller was refused" in user:
            return f"```python\n{reference_code()}\n```"
        return "```python\nclass Controller:\n    def control(self, state, t, waypoints:\n        return 0.0, 0.0\n```"

    def _reply(self, stage: str, content: str, *, reasoning: str | None = None, delay_s: float = 0.0) -> ScriptedReply:
        self.stage_calls[stage] = self.stage_calls.get(stage, 0) + 1
        return ScriptedReply(content=content, reasoning=reasoning, delay_s=delay_s, prompt_tokens=PROMPT_TOKENS,
                             completion_tokens=COMPLETION_TOKENS)


def llm_environment(server: ScriptedLlmServer) -> dict[str, str]:
    return {
        "T3_LLM_BASE_URL": server.base_url,
        "T3_LLM_MODEL": "scripted-model",
        "T3_LLM_API_KEY": API_KEY,
        "T3_LLM_TIMEOUT_S": "10",
        "T3_LLM_MAX_RETRIES": "0",
        "T3_LLM_BACKOFF_S": "0.001",
    }


def t3(args: list[str], env: dict[str, str], **kwargs) -> subprocess.Popen:
    """`python -m app ARGS` in a subprocess, from the repository root, with `env` added."""
    environment = {key: value for key, value in os.environ.items() if not key.startswith("T3_")}
    environment.update(env)
    return subprocess.Popen(
        [sys.executable, "-m", "app", *args], cwd=REPO_ROOT, env=environment,
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, **kwargs,
    )


@dataclass(frozen=True)
class FinishedEval:
    data_dir: Path
    out: Path
    report: dict
    output: str
