"""A scripted stand-in for a model distilled on a `t3 dataset build` folder, for the scripted LLM server.

It answers each task and time prompt with the dataset's own answer to that prompt, found by the prompt's
exact text (system and first user message), so a prompt rendered otherwise than the dataset's finds no
answer: it is kept in `unmatched` and answered with a 500. Specs given a role answer wrongly:
    wrong-first  the task stage's first answer is a waypoint off the map; after the verifier's feedback,
                 the dataset's answer
    too-fast     every time answer is the dataset's times divided by ten (too fast for the robot)
The controller prompt is answered with the bundled reference controller (a dataset holds no controller
examples). The folder is read at the first request, so it may be built after the server starts.
"""

from __future__ import annotations

import json
from pathlib import Path

from app.llm.testing import ScriptedReply

OFF_MAP = [[1000.0, 1000.0]]


def examples(path: Path) -> list[dict]:
    """The JSON lines of `path`."""
    return [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines() if line.strip()]


class DistilledModel:
    """Answers a prompt with the dataset's answer to it (see the module docstring)."""

    def __init__(self, folder: Path, roles: dict[str, str] | None = None) -> None:
        self.folder = folder
        self.roles = roles or {}
        self.unmatched: list[str] = []
        self.calls: dict[tuple[str, str], int] = {}  # (spec, stage) -> requests
        self._answers: dict[tuple[str, str], tuple[str, str, str]] | None = None

    @property
    def answers(self) -> dict[tuple[str, str], tuple[str, str, str]]:
        """(system, prompt) -> (spec, stage, answer), of the dataset's first-try task and time examples."""
        if self._answers is None:
            self._answers = {
                (record["system"], record["prompt"]): (record["t3"]["spec_id"], record["t3"]["stage"], record["answer"])
                for record in examples(self.folder / "examples.jsonl") if record["t3"]["stage"] in ("task", "time")
            }
        return self._answers

    def __call__(self, body: dict) -> ScriptedReply:
        from app.robot import reference_code

        messages = body["messages"]
        system, first = messages[0]["content"], messages[1]["content"]
        if "write a Python feedback controller" in system + first:
            return ScriptedReply(content=f"```python\n{reference_code()}\n```")
        found = self.answers.get((system, first))
        if found is None:
            self.unmatched.append(first[:200])
            return ScriptedReply(status=500, content="no dataset example has this prompt")
        spec, stage, answer = found
        self.calls[(spec, stage)] = self.calls.get((spec, stage), 0) + 1
        role = self.roles.get(spec, "good")
        if stage == "task" and role == "wrong-first" and len(messages) == 2:
            return ScriptedReply(content=json.dumps({"reasoning": "Straight to the target.", "waypoints": OFF_MAP}))
        if stage == "time" and role == "too-fast":
            parsed = json.loads(answer)
            return ScriptedReply(content=json.dumps({**parsed, "times": [round(t / 10, 3) for t in parsed["times"]]}))
        return ScriptedReply(content=answer)
