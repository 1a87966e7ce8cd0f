"""`t3 eval` end to end: scripted LLM over real HTTP, plans in SQLite, the real worker and cascade."""

from __future__ import annotations

import json
import signal
import time

import pytest
from sqlalchemy import func, select, text

from app.evaluation import EvalReport, load_report
from app.storage import Database, LlmCall, Plan
from tests.utils.eval_runs import (
    API_KEY,
    COMPLETION_TOKENS,
    EXPECTED,
    PROMPT_TOKENS,
    llm_environment,
    t3,
)

# The first plan to reach the trajectory stage asks for a controller twice (broken, then right).
pytestmark = pytest.mark.slow  # every test here runs the scripted evaluation (about 25 s to set up)


CONTROLLER_CALLS_FIRST_PLAN = 2


def expected_calls(rows) -> dict[str, int]:
    calls = {}
    controller_asked = False
    for row in rows:
        status, task, time_calls = EXPECTED[row.role]
        calls[row.id] = task + time_calls
        if status == "succeeded" and not controller_asked:
            calls[row.id] += CONTROLLER_CALLS_FIRST_PLAN
            controller_asked = True
    return calls


def test_eval_counts_match_the_script(finished_eval, eval_rows, scripted_llm):
    report = finished_eval.report
    plans = {plan["row_id"]: plan for plan in report["plans"]}
    assert report["rows_evaluated"] == len(eval_rows) and report["unfinished_rows"] == []
    assert {row_id: plan["status"] for row_id, plan in plans.items()} == {
        row.id: EXPECTED[row.role][0] for row in eval_rows
    }
    calls = expected_calls(eval_rows)
    assert {row_id: plan["llm_calls"] for row_id, plan in plans.items()} == calls
    total = sum(calls.values())
    overall = report["overall"]
    assert overall["succeeded"] == 5 and overall["success_rate"] == pytest.approx(5 / 7)
    assert overall["llm_calls"] == total and overall["avg_llm_calls"] == pytest.approx(total / 7)
    assert overall["prompt_tokens"] == PROMPT_TOKENS * total
    assert overall["completion_tokens"] == COMPLETION_TOKENS * total
    assert overall["avg_time_per_call_s"] > 0
    assert overall["clean_successes"] == 3  # the retimed row and the controller's first plan had refusals

    stages = report["stages"]
    assert stages["task"]["llm_calls"] == sum(EXPECTED[r.role][1] for r in eval_rows)
    assert stages["time"]["llm_calls"] == sum(EXPECTED[r.role][2] for r in eval_rows)
    assert stages["controller"]["llm_calls"] == CONTROLLER_CALLS_FIRST_PLAN
    assert stages["task"]["first_try_passed"] == 6  # all but the wrong-room row
    assert stages["time"]["plans_reaching"] == 6 and stages["time"]["first_try_passed"] == 4
    assert stages["trajectory"]["plans_reaching"] == 5 and stages["trajectory"]["passed"] == 5
    assert report["failure_causes"] == {"task: verification failed": 1, "time: verification failed": 1}
    assert report["by_difficulty"]["simple"]["rows"] == 6
    assert report["by_difficulty"]["intermediate"]["succeeded"] == 1
    assert report["model"] == "scripted-model" and report["backend"] == "llm"

    # The report is what the database holds: one plan per row under the run's idempotency keys.
    db = Database.from_url(f"sqlite:///{finished_eval.data_dir / 'eval' / 't3.sqlite'}")
    try:
        with db.read() as session:
            keys = dict(session.execute(select(Plan.idempotency_key, Plan.id)).all())
            stored_calls = session.scalar(select(func.count()).select_from(LlmCall))
            dump = "\n".join(
                str(value)
                for table in ("plans", "attempts", "llm_calls", "plan_events")
                for row in session.execute(text(f"SELECT * FROM {table}"))
                for value in row
            )
    finally:
        db.dispose()
    assert set(keys) == {f"eval:scripted:{row.id}" for row in eval_rows}
    assert {keys[f"eval:scripted:{row_id}"] for row_id in plans} == {plan["plan_id"] for plan in plans.values()}
    assert stored_calls == total
    # The key reached the endpoint, and nowhere in the database.
    assert any(headers.get("authorization") == f"Bearer {API_KEY}" for headers in scripted_llm.headers)
    assert API_KEY not in dump and API_KEY[:12] not in dump


def test_report_files_markdown_plots_and_json(finished_eval):
    out = finished_eval.out
    markdown = (out / "report.md").read_text()
    assert "## Table II: success rate and cost" in markdown
    assert "| **T3 (ours, llm)** | scripted-model | household | 66.7 % | 100.0 % | – | 71.4 % | 4.00 |" in markdown
    assert "T3 Planner (paper)" in markdown and "as published (not re-measured here)" in markdown
    assert "| task: verification failed | 1 |" in markdown
    for plot in ("success_by_difficulty.png", "calls_per_plan.png", "time_per_call.png", "wall_time_per_plan.png"):
        data = (out / plot).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000, plot
        assert f"]({plot})" in markdown
    assert isinstance(load_report(out / "report.json"), EvalReport)


def test_rerunning_a_finished_run_runs_nothing(finished_eval, dataset_file, scripted_llm):
    requests_before = len(scripted_llm.requests)
    out = finished_eval.out.parent / "rerun"
    process = t3(
        ["eval", str(dataset_file), "--scenario", "household", "--backend", "llm", "--concurrency", "3",
         "--run", "scripted", "--data-dir", str(finished_eval.data_dir), "--out", str(out), "--no-progress"],
        llm_environment(scripted_llm),
    )
    output, _ = process.communicate(timeout=60)
    assert process.returncode == 0, output
    assert len(scripted_llm.requests) == requests_before
    again = load_report(out / "report.json").deterministic()
    first = EvalReport.model_validate(finished_eval.report).deterministic()
    assert {**again, "concurrency": 1} == first


def test_changed_settings_under_the_same_run_name_are_refused(finished_eval, dataset_file, scripted_llm):
    process = t3(
        ["eval", str(dataset_file), "--scenario", "household", "--backend", "llm", "--model", "other-model",
         "--run", "scripted", "--data-dir", str(finished_eval.data_dir), "--no-progress"],
        llm_environment(scripted_llm),
    )
    output, _ = process.communicate(timeout=60)
    assert process.returncode == 2
    assert "run 'scripted' already has a plan for row 'r0-good'" in output and "another --run name" in output


def _plan_state(db_path, key: str) -> tuple[str, int] | None:
    """(status, attempts stored) of the plan with this idempotency key, None while there is none."""
    if not db_path.exists():
        return None
    db = Database.from_url(f"sqlite:///{db_path}")
    try:
        with db.read() as session:
            row = session.execute(
                select(Plan.status, Plan.attempts_count).where(Plan.idempotency_key == key)
            ).first()
            return None if row is None else (row.status, row.attempts_count)
    except Exception:  # the schema is not there yet while the eval starts
        return None
    finally:
        db.dispose()


def _finished_plans(db_path) -> int:
    if not db_path.exists():
        return 0
    db = Database.from_url(f"sqlite:///{db_path}")
    try:
        with db.read() as session:
            return session.scalar(
                select(func.count()).select_from(Plan).where(Plan.status.in_(("succeeded", "failed", "cancelled")))
            ) or 0
    except Exception:  # the schema is not there yet while the eval starts
        return 0
    finally:
        db.dispose()


def _stop_while_in_flight(args, env, db_path, row_id: str, signum: int) -> tuple[int, str]:
    """Start the evaluation; send `signum` once `row_id`'s plan is running with its task attempt stored."""
    process = t3(args, env)
    deadline = time.monotonic() + 60
    while (state := _plan_state(db_path, f"eval:scripted:{row_id}")) is None or state[0] != "running" or state[1] < 1:
        assert process.poll() is None, process.communicate()[0]
        assert time.monotonic() < deadline, "the evaluation made no progress"
        time.sleep(0.05)
    process.send_signal(signum)
    output, _ = process.communicate(timeout=60)
    return process.returncode, output


def test_killed_then_interrupted_run_resumes_to_the_same_report(tmp_path, finished_eval, dataset_file, scripted_llm, eval_rows):
    data_dir, out = tmp_path / "data", tmp_path / "report"
    db_path = data_dir / "eval" / "t3.sqlite"
    args = ["eval", str(dataset_file), "--scenario", "household", "--backend", "llm", "--concurrency", "1",
            "--run", "scripted", "--data-dir", str(data_dir), "--out", str(out), "--no-progress"]
    # Short leases, so the plan the killed process held is re-queued within a second or two.
    env = {**llm_environment(scripted_llm), "T3_LEASE_SECONDS": "1.5", "T3_HEARTBEAT_SECONDS": "0.3",
           "T3_REAPER_INTERVAL_SECONDS": "0.3"}

    code, output = _stop_while_in_flight(args, env, db_path, "r2-slow", signal.SIGKILL)
    assert code == -signal.SIGKILL, output
    assert _finished_plans(db_path) == 2

    code, output = _stop_while_in_flight(args, env, db_path, "r5-slow", signal.SIGINT)
    assert code == 130, output
    assert "interrupted" in output and "resume" in output
    partial = json.loads((out / "report.json").read_text())
    assert partial["unfinished_rows"] and partial["rows_evaluated"] == len(eval_rows) - len(partial["unfinished_rows"])

    process = t3(args, env)
    output, _ = process.communicate(timeout=120)
    assert process.returncode == 0, output
    resumed = load_report(out / "report.json")
    assert resumed.unfinished_rows == []
    assert resumed.deterministic() == EvalReport.model_validate(finished_eval.report).deterministic()
    # Each row ran to its end once: no row finished twice, no extra plan.
    assert sorted(plan.row_id for plan in resumed.plans) == sorted(row.id for row in eval_rows)
    # The two slow plans were caught in flight: each ran again from the start, and the task attempt of its
    # stopped run is kept in the database but not counted.
    assert {plan.row_id for plan in resumed.plans if plan.runs > 1} == {"r2-slow", "r5-slow"}
    assert resumed.discarded_attempts == 2


def test_compare_prints_the_difference(finished_eval, dataset_file, tmp_path):
    solver_out = tmp_path / "solver"
    process = t3(
        ["eval", str(dataset_file), "--scenario", "household", "--backend", "solver", "--concurrency", "4",
         "--data-dir", str(tmp_path / "data"), "--out", str(solver_out), "--no-progress"], {},
    )
    output, _ = process.communicate(timeout=120)
    assert process.returncode == 0, output
    solver = json.loads((solver_out / "report.json").read_text())
    assert solver["run"] == "scripted_household-household-solver" and solver["overall"]["succeeded"] == 7
    assert solver["overall"]["llm_calls"] == 0 and solver["overall"]["avg_time_per_call_s"] is None

    process = t3(["eval-compare", str(finished_eval.out / "report.json"), str(solver_out / "report.json")], {})
    output, _ = process.communicate(timeout=60)
    assert process.returncode == 0, output
    assert "success rate" in output and "+28.6 pp" in output  # 71.4 % -> 100 %
    assert "2 rows changed status" in output
    assert "r3-badtask" in output and "r4-badtime" in output
