"""Rows the solver proved unsatisfiable and rows whose STL does not parse are counted apart from the misses,
with the success rate on the satisfiable rows beside the raw one (report.json, report.md, `t3 eval`)."""

from __future__ import annotations

import json
import re
from datetime import datetime, timezone

import pytest

from app.domain import Attempt
from app.evaluation import (
    PlanRecord,
    build_report,
    failure_cause,
    load_paper_rows,
    load_report,
    render_markdown,
    write_report,
)
from app.evaluation._metrics import is_proved_unsatisfiable, is_unparseable
from tests.utils.eval_runs import t3

PROOF = "solver: unsatisfiable: the spec requires in(Kitchen) at some time and forbids it always"
GAVE_UP = ("solver: gave up: no plan met the spec within the 10 s budget (...); the spec may be unsatisfiable, "
           "e.g. through what it requires at the end of the plan")


def solver_attempt(stage, verdict, status=None, parse_error=None, rho=None):
    return Attempt(
        stage=stage, index=0, backend="solver", verdict=verdict, rho=rho, parse_error=parse_error,
        solver_stats=None if status is None else {"status": status},
    )


def record(row_id, difficulty, status, attempts, reason=None):
    return PlanRecord(row_id=row_id, scenario="household", difficulty=difficulty, plan_id=f"plan-{row_id}",
                      status=status, reason=reason, rho=0.3 if status == "succeeded" else None, attempts=attempts,
                      wall_s=1.0)


SUCCEEDED = record("a-ok", "simple", "succeeded", [
    solver_attempt("task", "pass", "solved"), solver_attempt("time", "pass", "solved"),
    solver_attempt("trajectory", "pass", rho=0.3),
])
PROVED = record("b-unsat", "simple", "failed", [solver_attempt("task", "error", "unsatisfiable", PROOF)],
                reason=f"task planner (solver): {PROOF}")
UNPARSEABLE = record("c-bad", "advanced", "failed", [],
                     reason="the STL formula does not parse:\nexpected ')' at column 22")
MISSED = record("d-miss", "advanced", "failed", [solver_attempt("task", "error", "gave_up", GAVE_UP)],
                reason=f"task planner (solver): {GAVE_UP}")
RECORDS = [SUCCEEDED, PROVED, UNPARSEABLE, MISSED]


def make_report(records=RECORDS):
    return build_report(
        records, run="unit", dataset="d.jsonl", dataset_sha256="0" * 64, scenario="household", backend="solver",
        model=None, concurrency=1, created_at=datetime(2026, 1, 1, tzinfo=timezone.utc), eval_wall_s=2.0,
        difficulty_source="given", difficulty_note=None, rows_in_dataset=len(records),
    )


def test_counts_and_both_rates_overall_and_by_difficulty():
    report = make_report()
    overall = report.overall
    assert (overall.rows, overall.succeeded, overall.proved_unsatisfiable, overall.unparseable) == (4, 1, 1, 1)
    assert overall.success_rate == pytest.approx(1 / 4)
    assert overall.success_rate_satisfiable == pytest.approx(1 / 2)  # 1 of the 2 rows left: a-ok and d-miss

    simple, advanced = report.by_difficulty["simple"], report.by_difficulty["advanced"]
    assert (simple.rows, simple.proved_unsatisfiable, simple.unparseable) == (2, 1, 0)
    assert simple.success_rate == 0.5 and simple.success_rate_satisfiable == 1.0
    assert (advanced.rows, advanced.proved_unsatisfiable, advanced.unparseable) == (2, 0, 1)
    assert advanced.success_rate == 0.0 and advanced.success_rate_satisfiable == 0.0
    assert report.by_scenario["household"] == overall

    assert report.failure_causes == {
        "STL does not parse": 1, "task: planner gave up": 1, "task: shown unsatisfiable": 1,
    }


def test_no_satisfiable_row_left_gives_no_rate():
    metrics = make_report([PROVED, UNPARSEABLE]).overall
    assert (metrics.proved_unsatisfiable, metrics.unparseable, metrics.success_rate) == (1, 1, 0.0)
    assert metrics.success_rate_satisfiable is None
    plain = make_report([SUCCEEDED, MISSED]).overall  # nothing set aside: both rates agree
    assert (plain.proved_unsatisfiable, plain.unparseable) == (0, 0)
    assert plain.success_rate_satisfiable == plain.success_rate == 0.5


def test_the_solver_status_decides_over_the_reason_text():
    reworded = record("x", "simple", "failed", [solver_attempt("task", "error", "unsatisfiable", "no plan exists")])
    assert is_proved_unsatisfiable(reworded) and failure_cause(reworded) == "task: shown unsatisfiable"
    # a search that gave up, even one whose text says "unsatisfiable" without "gave up", proves nothing
    unsure = record("y", "simple", "failed", [solver_attempt("task", "error", "gave_up", "spec unsatisfiable?")])
    assert not is_proved_unsatisfiable(unsure) and failure_cause(unsure) == "task: planner gave up"
    assert not is_proved_unsatisfiable(MISSED)
    # an attempt stored without solver stats falls back on the solver backend's text for a proof
    textual = record("z", "simple", "failed", [solver_attempt("task", "error", parse_error=PROOF)])
    assert is_proved_unsatisfiable(textual)
    # a plan that succeeded is never set aside, nor is one whose LLM only said the spec looked unsatisfiable
    assert not is_proved_unsatisfiable(SUCCEEDED)
    llm = Attempt(stage="task", index=0, backend="llm", verdict="error", parse_error="unsatisfiable, I think")
    assert not is_proved_unsatisfiable(record("w", "simple", "failed", [llm]))


def test_unparseable_is_only_a_formula_that_failed_to_parse_before_any_attempt():
    assert is_unparseable(UNPARSEABLE)
    assert not any(map(is_unparseable, (SUCCEEDED, PROVED, MISSED)))
    translated = record("t", "simple", "failed", [], reason="translation: no usable formula in 3 tries")
    worker = record("u", "simple", "failed", [], reason="worker error: RuntimeError: boom")
    cancelled = record("v", "simple", "cancelled", [])
    assert not any(map(is_unparseable, (translated, worker, cancelled)))


def test_report_json_and_markdown_show_them(tmp_path):
    report = make_report()
    write_report(report, RECORDS, tmp_path / "out")
    data = json.loads((tmp_path / "out" / "report.json").read_text())
    assert data["schema_version"] == "t3-eval/1"
    assert {key: data["overall"][key] for key in
            ("success_rate", "proved_unsatisfiable", "unparseable", "success_rate_satisfiable")} == {
        "success_rate": 0.25, "proved_unsatisfiable": 1, "unparseable": 1, "success_rate_satisfiable": 0.5,
    }
    assert data["by_difficulty"]["advanced"]["unparseable"] == 1
    assert load_report(tmp_path / "out" / "report.json") == report

    markdown = render_markdown(report, load_paper_rows())
    assert ("| T3 (ours, solver), on the satisfiable rows (proved unsatisfiable and unparseable rows set aside) "
            "| – | household | 100.0 % | – | 0.0 % | 50.0 % | – | – |") in markdown
    assert ("| Difficulty | Rows | Succeeded | Success rate | Proved unsatisfiable | Unparseable | "
            "Success rate (satisfiable) |") in markdown
    assert "| simple | 2 | 1 | 50.0 % | 1 | 0 | 100.0 % |" in markdown
    assert "| advanced | 2 | 0 | 0.0 % | 0 | 1 | 0.0 % |" in markdown
    assert ("Rows the solver proved unsatisfiable: 1; rows whose STL does not parse: 1 (both counted apart from "
            "the misses); success rate on the satisfiable rows (2 of 4) 50.0 % (raw: 25.0 %).") in markdown

    plain = render_markdown(make_report([SUCCEEDED, MISSED]), None)
    assert "on the satisfiable rows (proved unsatisfiable" not in plain  # no extra Table II row when none is set aside


def test_a_report_written_before_these_fields_still_loads(tmp_path):
    data = json.loads(make_report().model_dump_json())
    for group in [data["overall"], *data["by_difficulty"].values(), *data["by_scenario"].values()]:
        for key in ("proved_unsatisfiable", "unparseable", "success_rate_satisfiable"):
            del group[key]
    (tmp_path / "old.json").write_text(json.dumps(data))
    old = load_report(tmp_path / "old.json")
    assert (old.overall.proved_unsatisfiable, old.overall.unparseable, old.overall.success_rate_satisfiable) == (
        0, 0, None
    )


@pytest.mark.slow
def test_t3_eval_prints_both_rates_and_the_counts(tmp_path):
    """A real solver run: a satisfiable row, one the solver proves unsatisfiable, one whose STL does not parse."""
    dataset = tmp_path / "rows.jsonl"
    rows = [
        {"id": "ok", "stl": "eventually in(Kitchen)", "difficulty": "simple"},
        {"id": "unsat", "stl": "eventually in(Kitchen) and always not in(Kitchen)", "difficulty": "simple"},
        {"id": "bad", "stl": "eventually in(Kitchen", "difficulty": "intermediate"},
    ]
    dataset.write_text("".join(json.dumps(row) + "\n" for row in rows))
    out = tmp_path / "report"
    process = t3(["eval", str(dataset), "--scenario", "household", "--backend", "solver", "--data-dir",
                  str(tmp_path / "data"), "--out", str(out), "--no-progress"], {"COLUMNS": "250"})
    output, _ = process.communicate(timeout=240)
    assert process.returncode == 0, output
    line = " ".join(output.split())
    assert re.search(r"1/3 succeeded \(33\.3 %; 100\.0 % of the satisfiable rows, 1 proved unsatisfiable, "
                     r"1 unparseable\)", line), output
    report = load_report(out / "report.json")
    assert (report.overall.proved_unsatisfiable, report.overall.unparseable) == (1, 1)
    assert report.by_difficulty["intermediate"].success_rate_satisfiable is None
    assert {plan.row_id: plan.failure_cause for plan in report.plans} == {
        "bad": "STL does not parse", "ok": None, "unsat": "task: shown unsatisfiable",
    }


def test_the_solver_column_keeps_the_solvers_account_in_a_redacted_report():
    searched = solver_attempt("task", "error", "gave_up", GAVE_UP)
    searched.solver_stats.update(stopped_by="deadline", effort_used=812, effort_budget=150_000, evaluations=97,
                                 deadline_s=1.5, best_rho=-0.25)
    missed = record("e-late", "simple", "failed", [searched], reason=f"task planner (solver): {GAVE_UP}")
    report = build_report(
        [missed, PROVED], run="unit", dataset="d.jsonl", dataset_sha256="0" * 64, scenario="household",
        backend="solver", model=None, concurrency=1, created_at=datetime(2026, 1, 1, tzinfo=timezone.utc),
        eval_wall_s=2.0, difficulty_source="given", difficulty_note=None, rows_in_dataset=2, redacted=True,
    )
    rows = {plan.row_id: plan for plan in report.plans}
    assert rows["e-late"].reason is None
    assert rows["e-late"].solver == (
        "task: stopped at the request's deadline, 812 of 150000 effort units, 97 plans evaluated, deadline 1.5 s, "
        "best rho -0.25"
    )
    assert rows["b-unsat"].solver == "task: proved unsatisfiable"  # its reason (which names Kitchen) is left out
    markdown = render_markdown(report, None)
    assert "| Solver |" in markdown and "812 of 150000 effort units" in markdown and "Kitchen" not in markdown
