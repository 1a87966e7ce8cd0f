"""`t3 eval` counts a success as a reference fallback only where the plan asked an LLM for a controller and
none passed: real `t3 eval` runs (a worker, the SQLite evaluation database), the LLM scripted over HTTP."""

from __future__ import annotations

import json

import pytest
from sqlalchemy import select

from app.evaluation import load_report
from app.llm.testing import ScriptedLlmServer
from app.robot import reference_code
from app.storage import Database, Plan
from tests.utils.eval_runs import EvalResponder, Row, llm_environment, t3

pytestmark = pytest.mark.slow  # each test runs a whole `t3 eval` in a subprocess

BAD_CONTROLLERS = 3  # the plan's controller_tries: the first plan to ask gets only these, then falls back


class ThreeBadControllers(EvalResponder):
    """The first three controller prompts get code that does not parse; every later one the reference's code."""

    def __init__(self, rows: list[Row]) -> None:
        super().__init__(rows)
        self.controller_prompts = 0

    def _controller(self, user: str) -> str:
        self.controller_prompts += 1
        if self.controller_prompts <= BAD_CONTROLLERS:
            return "```python\nclass Controller:\n    def control(self, state, t, waypoints:\n        return 0.0, 0.0\n```"
        return f"```python\n{reference_code()}\n```"


def good_rows(eval_rows: list[Row], count: int) -> list[Row]:
    return [row for row in eval_rows if row.role == "good" or row.role == "slow"][:count]


def write_dataset(path, rows: list[Row]) -> None:
    path.write_text("".join(
        json.dumps({"id": r.id, "instruction": r.instruction, "stl": r.stl, "difficulty": r.difficulty}) + "\n"
        for r in rows
    ))


def evaluate(tmp_path, rows: list[Row], backend: str, env: dict[str, str]):
    dataset, out = tmp_path / "rows.jsonl", tmp_path / "report"
    write_dataset(dataset, rows)
    process = t3(["eval", str(dataset), "--scenario", "household", "--backend", backend, "--concurrency", "1",
                  "--data-dir", str(tmp_path / "data"), "--out", str(out), "--no-progress"], env)
    output, _ = process.communicate(timeout=240)
    assert process.returncode == 0, output
    return load_report(out / "report.json"), (out / "report.md").read_text()


def controller_sources(tmp_path, report) -> dict[str, str | None]:
    """Row id -> the `controller_source` of the plan's stored outcome."""
    db = Database.from_url(f"sqlite:///{tmp_path / 'data' / 'eval' / 't3.sqlite'}")
    try:
        with db.read() as session:
            outcomes = dict(session.execute(select(Plan.id, Plan.outcome)).all())
    finally:
        db.dispose()
    return {plan.row_id: outcomes[plan.plan_id]["controller_source"] for plan in report.plans}


def test_a_solver_run_asks_no_llm_for_a_controller_and_reports_no_fallback(tmp_path, eval_rows):
    report, markdown = evaluate(tmp_path, good_rows(eval_rows, 2), "solver", {})
    overall = report.overall
    assert overall.succeeded == 2 and set(controller_sources(tmp_path, report).values()) == {"reference"}
    assert (overall.reference_successes, overall.llm_controller_plans, overall.reference_fallbacks) == (2, 0, 0)
    assert overall.success_rate_without_fallbacks is None
    assert "fallbacks counted as failures" not in markdown and "success rate without them" not in markdown
    assert "No LLM controller was asked, so no plan fell back: the bundled reference controller drove 2 of 2 " \
           "successes." in markdown


def test_an_llm_run_counts_the_plan_whose_three_controllers_failed_as_the_one_fallback(tmp_path, eval_rows):
    rows = good_rows(eval_rows, 3)
    responder = ThreeBadControllers(rows)
    with ScriptedLlmServer(responder=responder) as server:
        report, markdown = evaluate(tmp_path, rows, "llm", llm_environment(server))
    # The first plan's three controllers fail: the reference drives it. The second plan asks again (the
    # reference is never cached) and gets a controller that passes; the third plan takes it from the cache.
    assert responder.controller_prompts == BAD_CONTROLLERS + 1
    assert controller_sources(tmp_path, report) == {rows[0].id: "reference", rows[1].id: "llm", rows[2].id: "cache"}
    overall = report.overall
    assert overall.succeeded == 3 and overall.success_rate == 1.0
    assert (overall.reference_successes, overall.llm_controller_plans, overall.reference_fallbacks) == (1, 2, 1)
    assert overall.success_rate_without_fallbacks == pytest.approx(2 / 3)
    assert "| T3 (ours, llm), reference fallbacks counted as failures | scripted-model | household |" in markdown
    assert ("Plans that asked an LLM for a controller: 2. Reference fallbacks (no LLM controller passed motional "
            "verification, the bundled reference controller drove the plan): 1 of 3 successes; success rate "
            "without them 66.7 %.") in markdown
