"""Attempt sinks: where every stage try goes the moment it is verified."""

from __future__ import annotations

from collections import Counter
from typing import Any

from app.domain import Attempt, AttemptSink, Stage


class MemorySink:
    """Keeps a plan's attempts in a list, in the order they arrived (tests, the CLI, benchmarks)."""

    def __init__(self) -> None:
        self.attempts: list[Attempt] = []
        self.stages: list[Stage] = []

    async def record(self, attempt: Attempt) -> None:
        self.attempts.append(attempt)

    async def stage_started(self, stage: Stage) -> None:
        self.stages.append(stage)

    async def progress(self, stage: Stage, data: dict[str, Any]) -> None:
        """Not kept: the attempts say how each stage ended."""


class AttemptRecorder:
    """The sink a plan's stages write to: numbers attempts 0, 1, 2, ... and counts their LLM calls.

    It forwards each attempt to the caller's sink before returning, so a worker persists the history as
    it happens. The best attempt (furthest stage, then highest rho) is kept for a failure's report,
    the latest one for a success's.
    """

    _STAGE_DEPTH = {"translation": 0, "task": 1, "time": 2, "controller": 3, "trajectory": 4}

    def __init__(self, sink: AttemptSink) -> None:
        self._sink = sink
        self.count = 0
        self.llm_calls = 0
        self.prompt_tokens = 0
        self.completion_tokens = 0
        self.best: Attempt | None = None
        self.latest: Attempt | None = None
        self._per_stage: Counter[Stage] = Counter()

    async def record(self, attempt: Attempt) -> None:
        attempt = attempt.model_copy(update={"index": self.count})
        self.count += 1
        self._per_stage[attempt.stage] += 1
        self.llm_calls += attempt.llm_calls
        self.prompt_tokens += attempt.prompt_tokens
        self.completion_tokens += attempt.completion_tokens
        if self._better(attempt):
            self.best = attempt
        self.latest = attempt
        await self._sink.record(attempt)

    async def stage_started(self, stage: Stage) -> None:
        await self._sink.stage_started(stage)

    async def progress(self, stage: Stage, data: dict[str, Any]) -> None:
        await self._sink.progress(stage, data)

    def attempts_of(self, stage: Stage) -> int:
        """How many attempts of `stage` this plan has recorded (the next one is try `attempts_of(stage) + 1`)."""
        return self._per_stage[stage]

    def _better(self, attempt: Attempt) -> bool:
        if attempt.verdict == "error" and self.best is not None:
            return False
        if self.best is None:
            return True
        depth, best_depth = self._STAGE_DEPTH[attempt.stage], self._STAGE_DEPTH[self.best.stage]
        if depth != best_depth:
            return depth > best_depth
        if self.best.rho is None:
            return attempt.rho is not None
        return attempt.rho is not None and attempt.rho > self.best.rho
