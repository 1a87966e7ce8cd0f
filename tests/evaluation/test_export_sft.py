"""`t3 export-sft` on the database the scripted evaluation filled."""

from __future__ import annotations

import json

import pytest
from sqlalchemy import select

from app.domain import Attempt
from app.evaluation import SftFilter, export_sft
from app.evaluation._sft import example_from_attempt
from app.storage import Database, Plan, PlanAttempt
from tests.utils.eval_runs import API_KEY, REASONING, t3

# task + time answers of the 5 succeeded plans, less the twin's 2 duplicates, plus the 1 LLM controller
EXAMPLES = 9


def export(finished_eval, out, *extra: str, exit_code: int = 0) -> str:
    process = t3(["export-sft", "--data-dir", str(finished_eval.data_dir / "eval"), "--out", str(out), *extra],
                 {"T3_LLM_BASE_URL": "http://127.0.0.1:9/v1", "T3_LLM_MODEL": "m", "T3_LLM_API_KEY": API_KEY})
    output, _ = process.communicate(timeout=60)
    assert process.returncode == exit_code, output
    return output


def lines(path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()]


def stored_attempts(finished_eval) -> dict[tuple[str, int], tuple[str, str, str]]:
    """(plan id, seq) -> (attempt verdict, stage, plan status)."""
    db = Database.from_url(f"sqlite:///{finished_eval.data_dir / 'eval' / 't3.sqlite'}")
    try:
        with db.read() as session:
            rows = session.execute(
                select(PlanAttempt.plan_id, PlanAttempt.seq, PlanAttempt.verdict, PlanAttempt.stage, Plan.status)
                .join(Plan, Plan.id == PlanAttempt.plan_id)
            ).all()
    finally:
        db.dispose()
    return {(r.plan_id, r.seq): (r.verdict, r.stage, r.status) for r in rows}


@pytest.mark.slow
def test_export_writes_both_formats_with_only_verified_answers(finished_eval, tmp_path):
    out = tmp_path / "sft"
    output = export(finished_eval, out)
    assert f"{EXAMPLES} examples" in output and "2 duplicates dropped" in output
    alpaca, sharegpt = lines(out / "t3_sft_alpaca.jsonl"), lines(out / "t3_sft_sharegpt.jsonl")
    assert len(alpaca) == len(sharegpt) == EXAMPLES
    assert sorted(e["t3"]["stage"] for e in alpaca) == ["controller"] + ["task"] * 4 + ["time"] * 4

    attempts = stored_attempts(finished_eval)
    for example in alpaca:
        verdict, stage, plan_status = attempts[(example["t3"]["plan_id"], example["t3"]["attempt_seq"])]
        assert (verdict, plan_status, stage) == ("pass", "succeeded", example["t3"]["stage"])
        assert set(example) == {"instruction", "input", "output", "system", "history", "t3"}
        assert example["system"] and example["instruction"]
        # a retry is a conversation: its earlier reply and the verifier's feedback are the history
        assert all(len(turn) == 2 and turn[0] and turn[1] for turn in example["history"])
        if stage == "task":
            assert example["output"].startswith(f"<think>\n{REASONING}\n</think>\n\n{{\"waypoints\"")
            assert "Instruction: " in example["instruction"] and "Answer with your reasoning, then the waypoints" in example["instruction"]
        if stage == "time":
            assert json.loads(example["output"])["times"]
        if stage == "controller":
            assert "class Controller" in example["output"] and "refused" in example["instruction"]
    for example in sharegpt:
        turns = [turn["from"] for turn in example["conversations"]]
        assert turns == ["human", "gpt"] * (len(turns) // 2) and turns
        assert example["system"]
    assert {(e["instruction"], e["output"]) for e in alpaca} == {
        (e["conversations"][-2]["value"], e["conversations"][-1]["value"]) for e in sharegpt
    }
    assert any(e["history"] for e in alpaca)  # the re-timed row's passing answer came after a refusal
    assert len({(e["instruction"], e["output"]) for e in alpaca}) == len(alpaca)  # deduplicated

    info = json.loads((out / "dataset_info.json").read_text())
    assert info["t3_sft_alpaca"]["file_name"] == "t3_sft_alpaca.jsonl"
    assert info["t3_sft_alpaca"]["columns"]["response"] == "output"
    assert info["t3_sft_sharegpt"]["formatting"] == "sharegpt"
    assert info["t3_sft_sharegpt"]["tags"]["assistant_tag"] == "gpt"
    everything = "".join(path.read_text() for path in out.iterdir())
    assert API_KEY not in everything and API_KEY[:12] not in everything


@pytest.mark.slow
def test_export_filters_by_stage_scenario_model_and_plan_status(finished_eval, tmp_path):
    export(finished_eval, tmp_path / "task", "--stage", "task", "--format", "alpaca")
    assert {e["t3"]["stage"] for e in lines(tmp_path / "task" / "t3_sft_alpaca.jsonl")} == {"task"}
    assert not (tmp_path / "task" / "t3_sft_sharegpt.jsonl").exists()
    assert list(json.loads((tmp_path / "task" / "dataset_info.json").read_text())) == ["t3_sft_alpaca"]

    # nothing selected: no empty dataset files, a reason and exit 1
    output = export(finished_eval, tmp_path / "chip", "--scenario", "chip", exit_code=1)
    assert "nothing to export: no verified attempt of an LLM stage in the database's succeeded plans (scenario chip)" in output
    assert not (tmp_path / "chip" / "t3_sft_alpaca.jsonl").exists()
    assert not (tmp_path / "chip" / "dataset_info.json").exists()
    output = export(finished_eval, tmp_path / "other", "--model", "another-model", exit_code=1)
    assert "was left out (another model: " in output and "(model another-model)" in output
    assert not (tmp_path / "other" / "t3_sft_sharegpt.jsonl").exists()
    output = export(finished_eval, tmp_path / "csv", "--format", "csv", exit_code=2)
    assert "error: unknown format 'csv'; choose alpaca, sharegpt or both" in output
    assert not (tmp_path / "csv").exists()

    # --all-plans adds the verified waypoints of the row whose times never passed (3 task tries).
    export(finished_eval, tmp_path / "all", "--all-plans", "--stage", "task")
    every = lines(tmp_path / "all" / "t3_sft_alpaca.jsonl")
    attempts = stored_attempts(finished_eval)
    statuses = [attempts[(e["t3"]["plan_id"], e["t3"]["attempt_seq"])] for e in every]
    assert all(verdict == "pass" for verdict, _, _ in statuses)
    assert sum(status == "failed" for _, _, status in statuses) == 3
    assert len(every) == 4 + 3


def test_export_redacts_keys_an_answer_echoed(tmp_path):
    attempt = Attempt(
        stage="task", index=0, backend="llm", model="m", verdict="pass",
        messages=[{"role": "system", "content": "sys"}, {"role": "user", "content": f"use {API_KEY} please"}],
        raw_reply=f'{{"waypoints": [[1, 2]]}} Bearer {API_KEY}', reasoning=f"my key is {API_KEY}",
    )
    example, why = example_from_attempt(attempt, plan_id="p", scenario="household", seq=0, secrets=[API_KEY])
    assert why is None
    text = json.dumps(example.alpaca()) + json.dumps(example.sharegpt())
    assert API_KEY not in text and API_KEY[:12] not in text and "[REDACTED]" in text
    refused = attempt.model_copy(update={"verdict": "fail"})
    assert example_from_attempt(refused, plan_id="p", scenario="household", seq=0) == (None, "not passed")
    reference = attempt.model_copy(update={"backend": "reference"})
    assert example_from_attempt(reference, plan_id="p", scenario="household", seq=0)[0] is None


@pytest.mark.slow
def test_export_merges_an_existing_dataset_info(finished_eval, tmp_path):
    out = tmp_path / "merged"
    out.mkdir()
    (out / "dataset_info.json").write_text(json.dumps({"mine": {"file_name": "mine.json"}}))
    db = Database.from_url(f"sqlite:///{finished_eval.data_dir / 'eval' / 't3.sqlite'}")
    try:
        export_sft(db, out, SftFilter(stages=["time"]), fmt="sharegpt", name="t3_time")
    finally:
        db.dispose()
    assert set(json.loads((out / "dataset_info.json").read_text())) == {"mine", "t3_time_sharegpt"}


def test_export_keeps_the_answers_own_reasoning_and_the_conversation_of_a_retry():
    answer = json.dumps({"reasoning": "Kitchen first, then the Bedroom.", "waypoints": [[0.5, 1.0], [7.5, 1.0]]})
    attempt = Attempt(
        stage="task", index=0, backend="llm", model="m", verdict="pass",
        messages=[
            {"role": "system", "content": "sys"}, {"role": "user", "content": "plan it"},
            {"role": "assistant", "content": '{"waypoints": [[7.5, 1.0]]}'},
            {"role": "user", "content": "Logical verification refused this answer."},
        ],
        raw_reply=answer, reasoning="The endpoint's thinking.\n\nKitchen first, then the Bedroom.",
    )
    example, why = example_from_attempt(attempt, plan_id="p", scenario="household", seq=1)
    assert why is None
    assert example.answer == f"<think>\nThe endpoint's thinking.\n</think>\n\n{answer}"  # no reasoning twice
    assert example.history == [("plan it", '{"waypoints": [[7.5, 1.0]]}')]
    assert example.prompt == "Logical verification refused this answer."


def test_export_of_solver_plans_says_they_have_no_llm_answers(tmp_path):
    from app.evaluation import NothingToExport
    from app.storage import upgrade
    from tests.viewer.plans import simulate, store_household_plan

    url = f"sqlite:///{tmp_path / 't3.sqlite'}"
    upgrade(url)
    db = Database.from_url(url)
    trajectory = [sample.model_dump() for sample in simulate([[0.5, 1.0, 2.0]])]
    solver_attempts = [
        Attempt(stage="task", index=0, backend="solver", verdict="pass", parsed=[[0.5, 1.0]]),
        Attempt(stage="time", index=0, backend="solver", verdict="pass", parsed=[[0.5, 1.0, 2.0]]),
        Attempt(stage="trajectory", index=0, backend="reference", verdict="pass", parsed=trajectory),
    ]
    try:
        store_household_plan(db, attempts=solver_attempts)
        with pytest.raises(NothingToExport) as refused:
            export_sft(db, tmp_path / "out", SftFilter())
    finally:
        db.dispose()
    assert "not an LLM answer: 2" in str(refused.value)
    assert "plans run on the solver backend have no LLM answers" in str(refused.value)
    assert sorted(path.name for path in (tmp_path / "out").iterdir()) == []
