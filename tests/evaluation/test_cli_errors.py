"""`t3 eval` and `t3 export-sft` refuse bad input before any work, saying what to change."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from app.cli import cli
from app.evaluation import SftError, SftFilter


@pytest.fixture
def no_llm(monkeypatch):
    for name in ("T3_LLM_BASE_URL", "T3_LLM_MODEL", "T3_LLM_API_KEY", "T3_DATABASE_URL", "DATABASE_URL"):
        monkeypatch.delenv(name, raising=False)


def invoke(*args: str):
    return CliRunner().invoke(cli, list(args))


def test_llm_backend_without_an_llm_is_refused_before_any_plan(tmp_path, no_llm):
    result = invoke("eval", "household", "--backend", "llm", "--data-dir", str(tmp_path), "--no-progress")
    assert result.exit_code == 2
    assert "row 'household-000'" in result.output and "T3_LLM_BASE_URL" in result.output
    assert not (tmp_path / "eval").exists()


def test_bad_dataset_rows_and_missing_scenario_are_named(tmp_path, no_llm):
    dataset = tmp_path / "mine.jsonl"
    dataset.write_text(json.dumps({"id": "a", "stl": "eventually in(Kitchen)"}) + "\n{oops\n")
    result = invoke("eval", str(dataset), "--scenario", "household", "--backend", "solver", "--data-dir", str(tmp_path))
    assert result.exit_code == 2 and f"{dataset}, line 2: not valid JSON" in result.output

    dataset.write_text(json.dumps({"id": "a", "stl": "eventually in(Kitchen)"}) + "\n")
    result = invoke("eval", str(dataset), "--backend", "solver", "--data-dir", str(tmp_path))
    assert result.exit_code == 2 and "give --scenario NAME or --scenario-file FILE" in result.output
    result = invoke("eval", str(dataset), "--scenario", "kitchenette", "--backend", "solver", "--data-dir", str(tmp_path))
    assert result.exit_code == 2 and "kitchenette" in result.output


def test_compare_names_a_file_that_is_not_a_report(tmp_path):
    bogus = tmp_path / "bogus.json"
    bogus.write_text('{"hello": 1}')
    result = invoke("eval-compare", str(bogus), str(bogus))
    assert result.exit_code == 2 and f"{bogus}: not a t3 eval report" in result.output
    result = invoke("eval-compare", str(tmp_path / "absent.json"), str(bogus))
    assert result.exit_code == 2 and "absent.json: cannot read the report" in result.output


def test_export_without_a_database_or_with_an_unknown_stage(tmp_path, no_llm):
    result = invoke("export-sft", "--data-dir", str(tmp_path), "--out", str(tmp_path / "out"))
    assert result.exit_code == 2 and "no database" in result.output
    assert not (tmp_path / "out").exists()
    with pytest.raises(SftError, match="unknown stage 'trajectory'; the LLM stages are translation, task"):
        SftFilter(stages=["task", "trajectory"])
