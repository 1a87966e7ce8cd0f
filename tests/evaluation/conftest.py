"""Fixtures for the evaluation tests: one small evaluation of scripted household rows against the scripted
LLM over real HTTP, through the database and a real worker (the rows and the model: tests/utils/eval_runs.py)."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import pytest

from app.llm.testing import ScriptedLlmServer
from tests.utils.eval_runs import EvalResponder, FinishedEval, Row, llm_environment, rows, t3


@pytest.fixture(scope="package")
def eval_rows() -> list[Row]:
    return rows()


@pytest.fixture(scope="package")
def dataset_file(tmp_path_factory, eval_rows) -> Path:
    path = tmp_path_factory.mktemp("dataset") / "scripted_household.jsonl"
    path.write_text("".join(
        json.dumps({"id": r.id, "instruction": r.instruction, "stl": r.stl, "difficulty": r.difficulty}) + "\n"
        for r in eval_rows
    ))
    return path


@pytest.fixture(scope="package")
def scripted_llm(eval_rows) -> Iterator[ScriptedLlmServer]:
    with ScriptedLlmServer(responder=EvalResponder(eval_rows)) as server:
        yield server


@pytest.fixture(scope="package")
def finished_eval(tmp_path_factory, dataset_file, scripted_llm) -> FinishedEval:
    """The whole dataset evaluated in one uninterrupted `t3 eval` (llm backend, concurrency 1)."""
    base = tmp_path_factory.mktemp("eval_full")
    data_dir, out = base / "data", base / "report"
    process = t3(
        ["eval", str(dataset_file), "--scenario", "household", "--backend", "llm", "--concurrency", "1",
         "--run", "scripted", "--data-dir", str(data_dir), "--out", str(out), "--no-progress"],
        llm_environment(scripted_llm),
    )
    output, _ = process.communicate(timeout=120)
    assert process.returncode == 0, output
    return FinishedEval(data_dir, out, json.loads((out / "report.json").read_text()), output)
