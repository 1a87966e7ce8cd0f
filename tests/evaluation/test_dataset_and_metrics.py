"""Datasets (ours and the authors'), the metrics on hand-built records, the Markdown, plots and compare."""

from __future__ import annotations

import inspect
import json
from datetime import datetime, timezone

import pytest

import app.evaluation as evaluation
from tests.utils.paths import REPO_ROOT
from app.domain import Attempt, LlmCallRecord
from app.evaluation import (
    DatasetError,
    PlanRecord,
    build_report,
    compare_reports,
    default_run_name,
    derived_difficulty,
    derived_difficulty_note,
    failure_cause,
    load_dataset,
    load_paper_rows,
    load_report,
    render_markdown,
    write_report,
)
from app.evaluation import EvalError, idempotency_key


def write_jsonl(path, rows) -> None:
    path.write_text("".join((row if isinstance(row, str) else json.dumps(row)) + "\n" for row in rows))


def test_public_names_are_exactly_all():
    public = {name for name, value in vars(evaluation).items() if not name.startswith("_") and not inspect.ismodule(value)}
    assert public == set(evaluation.__all__)
    assert evaluation.__all__ == sorted(evaluation.__all__, key=lambda name: (not name.isupper(), name))


def test_our_instruction_sets_and_the_authors_format_load(tmp_path):
    ours = load_dataset(REPO_ROOT / "scenarios" / "instructions" / "chip.jsonl")
    assert ours.difficulty_source == "given" and len(ours.rows) > 50
    assert {row.difficulty for row in ours.rows} == {"simple", "intermediate", "advanced"}

    authors = tmp_path / "dev.jsonl"
    write_jsonl(authors, [
        {"id": "a", "instruction": "go", "STL": "eventually[0,5](x > 2 and x < 5)", "TASK_STL": "eventually(x > 2)"},
        {"id": "b", "instruction": "go", "STL": "eventually(A) and eventually(B) and always(not C) and (not D until E)"},
        {"id": "c", "instruction": "go", "STL": " and ".join(["eventually(A)"] * 5)},
    ])
    loaded = load_dataset(authors)
    assert [(r.id, r.stl is not None, r.difficulty) for r in loaded.rows] == [
        ("a", True, "simple"), ("b", True, "intermediate"), ("c", True, "advanced"),
    ]
    assert loaded.difficulty_source == "derived" and len(loaded.sha256) == 64
    assert derived_difficulty(None) == "unknown"


@pytest.mark.shared_data
def test_the_authors_dev_set_loads_and_is_graded(household_dev_rows):
    from tests.utils.paths import SHARED_DIR

    loaded = load_dataset(SHARED_DIR / "data" / "household_dev.jsonl")
    assert len(loaded.rows) == len(household_dev_rows) == 150
    counts = {d: sum(r.difficulty == d for r in loaded.rows) for d in ("simple", "intermediate", "advanced")}
    assert all(count > 20 for count in counts.values()), counts


@pytest.mark.parametrize(
    ("lines", "message"),
    [
        (["{not json"], "line 2: not valid JSON"),
        ([{"id": "x"}], "line 2: the row has neither 'instruction' nor 'stl' / 'STL'"),
        ([{"id": "a", "stl": "eventually in(A)"}], "line 2: duplicate id 'a'"),
        ([{"id": "y", "stl": "F", "difficulty": "hard"}], "line 2: field 'difficulty' is 'hard'"),
        ([{"stl": "eventually in(A)"}], "line 2: field 'id' is missing"),
    ],
)
def test_bad_rows_are_named_with_file_and_line(tmp_path, lines, message):
    path = tmp_path / "bad.jsonl"
    write_jsonl(path, [{"id": "a", "stl": "eventually in(A)"}, *lines])
    with pytest.raises(DatasetError, match=message) as raised:
        load_dataset(path)
    assert str(path) in str(raised.value)


def test_run_names_and_keys():
    assert default_run_name("chip", "chip", "solver", None) == "chip-solver"
    assert default_run_name("household_dev", "household", "llm", "qwen/qwen3:4b") == "household_dev-household-llm-qwen_qwen3_4b"
    assert idempotency_key("chip-solver", "chip-000") == "eval:chip-solver:chip-000"
    with pytest.raises(EvalError, match="run name"):
        evaluation.EvalConfig(run="bad name:with colon", scenario="chip", backend="solver")


def attempt(stage, verdict, calls=0, latency=0.1, rho=None):
    return Attempt(
        stage=stage, index=0, backend="llm" if calls else "solver", verdict=verdict, rho=rho,
        calls=[LlmCallRecord(model="m", latency_s=latency, prompt_tokens=10, completion_tokens=2)] * calls,
        prompt_tokens=10 * calls, completion_tokens=2 * calls,
    )


def record(row_id, difficulty, status, attempts, reason=None, wall=1.0):
    return PlanRecord(row_id=row_id, scenario="household", difficulty=difficulty, plan_id=row_id * 2, status=status,
                      reason=reason, rho=0.2 if status == "succeeded" else None, attempts=attempts, wall_s=wall)


RECORDS = [
    record("a", "simple", "succeeded", [attempt("task", "pass", 1, 0.2), attempt("time", "pass", 1, 0.4),
                                        attempt("trajectory", "pass", rho=0.2)]),
    record("b", "simple", "succeeded", [attempt("task", "fail", 1, 0.2), attempt("task", "pass", 1, 0.2),
                                        attempt("time", "pass", 1, 0.2), attempt("trajectory", "pass", rho=0.1)],
           wall=3.0),
    record("c", "advanced", "failed", [attempt("task", "error", 1, 1.0)] * 3, reason="task planner gave up"),
    record("d", "advanced", "failed", [attempt("task", "pass", 1, 0.2)], reason="deadline of 60 s reached"),
    record("e", "intermediate", "failed", [], reason="worker error: RuntimeError: boom"),
    record("f", "intermediate", "cancelled", []),
    record("g", "intermediate", "failed", [], reason="the STL formula does not parse:\n..."),
]


def make_report(records=RECORDS, **overrides):
    fields = dict(
        run="unit", dataset="d.jsonl", dataset_sha256="0" * 64, scenario="household", backend="llm", model="m",
        concurrency=2, created_at=datetime(2026, 1, 1, tzinfo=timezone.utc), eval_wall_s=5.0,
        difficulty_source="given", difficulty_note=None, rows_in_dataset=len(records),
    )
    return build_report(records, **{**fields, **overrides})


def test_metrics_follow_the_paper_definitions():
    report = make_report()
    overall = report.overall
    assert (overall.rows, overall.succeeded) == (7, 2)
    assert overall.success_rate == pytest.approx(2 / 7)
    assert overall.llm_calls == 2 + 3 + 3 + 1 and overall.avg_llm_calls == pytest.approx(9 / 7)
    assert overall.avg_time_per_call_s == pytest.approx((0.2 + 0.4 + 0.2 * 3 + 3 * 1.0 + 0.2) / 9)
    assert overall.clean_successes == 1
    assert overall.median_wall_s == 1.0 and overall.avg_wall_s == pytest.approx(9 / 7)
    assert list(report.by_difficulty) == ["simple", "intermediate", "advanced"]
    assert report.by_difficulty["simple"].success_rate == 1.0
    assert report.by_difficulty["advanced"].success_rate == 0.0
    task = report.stages["task"]
    assert (task.plans_reaching, task.attempts, task.passed, task.first_try_passed) == (4, 7, 3, 2)
    assert "controller" not in report.stages
    assert report.failure_causes == {
        "STL does not parse": 1, "cancelled": 1, "deadline": 1, "task: no usable answer": 1, "worker error": 1,
    }
    assert failure_cause(RECORDS[0]) is None


def test_markdown_shows_our_row_beside_the_paper_table_ii_rows(tmp_path):
    report = make_report()
    paper = load_paper_rows()
    assert paper.filled and len(paper.rows) == 15  # AutoTAMP and four T3 models, three scenarios
    markdown = render_markdown(report, paper, ["success_by_difficulty.png"])
    assert "| **T3 (ours, llm)** | m | household | 100.0 % | 0.0 % | 0.0 % | 28.6 % | 1.29 |" in markdown
    assert "| T3 Planner (paper) | gpt-4o | household | – | – | – | 91.65 % | – | – |" in markdown
    assert "| AutoTAMP (paper) | gpt-4o | household | – | – | – | 56.67 % | – | – |" in markdown
    assert "| T3 Planner (paper) | DeepSeek-reasoner | household | – | – | – | 95.12 % |" in markdown
    assert "**not filled in**" not in markdown and "as published (not re-measured here)" in markdown
    assert "| worker error | 1 |" in markdown
    assert "![success by difficulty](success_by_difficulty.png)" in markdown

    chip = render_markdown(make_report(scenario="chip"), paper)
    assert "| T3 Planner (paper) | Gemini-2.5-Pro | chip | – | – | – | 98.12 % |" in chip
    assert "(paper) | gpt-4o | household |" not in chip

    files = write_report(report, RECORDS, tmp_path / "out")
    assert all(path.exists() and path.stat().st_size > 0 for path in files)
    assert json.loads((tmp_path / "out" / "report.json").read_text())["overall"]["succeeded"] == 2


def on_the_reference(row_id, controller_attempts):
    """A success whose final trajectory the bundled reference controller drove."""
    done = record(row_id, "simple", "succeeded", [
        attempt("task", "pass", 1, 0.2), attempt("time", "pass", 1, 0.2), *controller_attempts,
        attempt("trajectory", "pass", rho=0.2),
    ])
    done.attempts[-1] = done.attempts[-1].model_copy(update={"backend": "reference"})
    return done


def test_a_success_on_the_reference_after_the_llm_controllers_failed_is_a_fallback():
    fallback = on_the_reference("r", [*[attempt("controller", "fail", 1, 0.3)] * 3, attempt("controller", "pass")])
    fallback.attempts[-2] = fallback.attempts[-2].model_copy(update={"backend": "reference"})
    report = make_report([*RECORDS, fallback])
    overall = report.overall
    assert (overall.succeeded, overall.reference_successes, overall.reference_fallbacks) == (3, 1, 1)
    assert overall.llm_controller_plans == 1
    assert overall.success_rate == 3 / 8 and overall.success_rate_without_fallbacks == 2 / 8
    assert report.by_difficulty["advanced"].success_rate_without_fallbacks is None  # no plan there asked
    markdown = render_markdown(report, load_paper_rows())
    assert "| T3 (ours, llm), reference fallbacks counted as failures | m | household | 66.7 % |" in markdown
    assert "| 25.0 % | – | – |" in markdown
    assert ("Plans that asked an LLM for a controller: 1. Reference fallbacks (no LLM controller passed motional "
            "verification, the bundled reference controller drove the plan): 1 of 3 successes; success rate "
            "without them 25.0 %.") in markdown


def test_a_success_on_the_reference_where_no_llm_was_asked_for_a_controller_is_no_fallback():
    by_design = on_the_reference("r", [attempt("controller", "pass").model_copy(update={"backend": "reference"})])
    report = make_report([*RECORDS, by_design], backend="solver")
    overall = report.overall
    assert (overall.succeeded, overall.reference_successes, overall.reference_fallbacks) == (3, 1, 0)
    assert overall.llm_controller_plans == 0 and overall.success_rate_without_fallbacks is None
    markdown = render_markdown(report, load_paper_rows())
    assert "fallbacks counted as failures" not in markdown and "success rate without them" not in markdown
    assert ("No LLM controller was asked, so no plan fell back: the bundled reference controller drove 1 of 3 "
            "successes and a cached controller the other 2.") in markdown


def test_a_report_that_counted_every_reference_success_as_a_fallback_loads_without_that_rate(tmp_path):
    data = json.loads(make_report().model_dump_json())
    for group in [data["overall"], *data["by_difficulty"].values(), *data["by_scenario"].values()]:
        for key in ("llm_controller_plans", "reference_fallbacks", "success_rate_without_fallbacks"):
            del group[key]
        group["success_rate_without_reference"] = 0.0
    (tmp_path / "old.json").write_text(json.dumps(data))
    old = load_report(tmp_path / "old.json")
    assert (old.overall.reference_fallbacks, old.overall.success_rate_without_fallbacks) == (0, None)
    assert "success_rate_without_reference" not in old.overall.model_dump()


def test_a_search_that_gave_up_is_not_counted_as_a_proof():
    """The solver's give-up message says the spec *may* be unsatisfiable; only a proof is "shown"."""
    def refused(parse_error):
        return record("x", "simple", "failed", [attempt("task", "error").model_copy(update={"parse_error": parse_error})])

    gave_up = refused("solver: gave up: no plan met the spec within the 10 s budget (...); the spec may be "
                      "unsatisfiable, e.g. through what it requires at the end of the plan")
    proved = refused("solver: unsatisfiable: at t = 0 the spec needs the robot to be in Kitchen")
    assert failure_cause(gave_up) == "task: planner gave up"
    assert failure_cause(proved) == "task: shown unsatisfiable"


def test_derived_difficulty_is_flagged_in_table_ii_and_measured_against_our_grades():
    from app.scenarios import load_instructions

    note = derived_difficulty_note("household")
    household = load_instructions("household")
    agree = sum(derived_difficulty(row.stl) == row.difficulty for row in household)
    assert f"on our graded household set for {agree} of {len(household)} rows ({100 * agree / len(household):.0f} %)" in note
    every = [row for name in ("household", "chip", "navigation") for row in load_instructions(name)]
    agree_all = sum(derived_difficulty(row.stl) == row.difficulty for row in every)
    assert f"on all 3 of our graded sets for only {agree_all} of {len(every)} rows" in note

    derived = render_markdown(make_report(difficulty_source="derived", difficulty_note=note), load_paper_rows())
    assert "> **Difficulty is derived, not given**: rows without a difficulty" in derived
    assert derived.index("Difficulty is derived") < derived.index("## Table II")
    assert ("| **T3 (ours, llm)** | m | household | 100.0 % *(derived)* | 0.0 % *(derived)* | 0.0 % *(derived)* | "
            "28.6 % |") in derived
    assert "| Difficulty (derived) | Rows |" in derived
    given = render_markdown(make_report(), load_paper_rows())
    assert "(derived)" not in given and "| Difficulty | Rows |" in given


def test_compare_reports_lists_metric_and_row_changes():
    before = make_report()
    fixed = [record("c", "advanced", "succeeded", [attempt("task", "pass", 1, 0.5)])]
    after = make_report([*RECORDS[:2], *fixed, *RECORDS[3:]])
    comparison = compare_reports(before, after)
    changes = {change.name: change for change in comparison.metrics}
    assert changes["success rate"].delta == pytest.approx(1 / 7)
    assert changes["success rate (advanced)"].delta == pytest.approx(0.5)
    assert changes["failures: task: no usable answer"].after == 0
    assert [(r.row_id, r.before, r.after) for r in comparison.rows] == [("c", "failed", "succeeded")]
    assert comparison.same_dataset


def test_a_run_without_llm_calls_has_no_llm_call_plots(tmp_path):
    solver_records = [record("s", "simple", "succeeded", [attempt("task", "pass"), attempt("trajectory", "pass")])]
    report = make_report(solver_records, backend="solver", model=None)
    files = write_report(report, solver_records, tmp_path / "out")
    names = sorted(path.name for path in files if path.suffix == ".png")
    assert names == ["success_by_difficulty.png", "wall_time_per_plan.png"]
    assert not (tmp_path / "out" / "calls_per_plan.png").exists()
    markdown = (tmp_path / "out" / "report.md").read_text()
    assert "calls_per_plan.png" not in markdown and "time_per_call.png" not in markdown
    with_calls = write_report(make_report(), RECORDS, tmp_path / "llm")
    assert {"calls_per_plan.png", "time_per_call.png"} <= {path.name for path in with_calls}
