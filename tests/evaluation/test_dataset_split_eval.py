"""`t3 eval DIR`: a folder `t3 dataset build` wrote, its test split run on the LLM backend against a model
served at `--llm-url`, the success rate printed beside the paper's Table II rows.

The model is the scripted OpenAI-compatible server over real HTTP playing a distilled model
(tests/utils/distilled.py): it answers each prompt with the dataset's own answer to it, word for word, but
one spec's first task answer is off the map and another's times are always too fast. The controller prompt
gets the bundled reference controller, which is then cached, so only the first plan to reach it asks.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from app.cli import cli
from app.dataset import ScenarioSource, build_dataset, held_out_families
from app.dataset._build import ALPACA_FILE
from app.llm.testing import ScriptedLlmServer
from tests.utils.distilled import DistilledModel, examples
from tests.utils.eval_runs import API_KEY, t3
from tests.utils.user_maps import as_yaml, office

pytestmark = pytest.mark.slow  # a dataset build and a scripted LLM evaluation

SEED, SPECS, EFFORT = 0, 24, 10_000
MODEL = "t3-distilled-test"
# (task tries, time tries) per role, on the final run; every task try of "too-fast" passes
CALLS = {"good": (1, 1), "wrong-first": (2, 1), "too-fast": (3, 9)}


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("dataset") / "household"
    build_dataset(ScenarioSource(name="household"), SPECS, folder, seed=SEED, effort=EFFORT)
    return folder


@pytest.fixture(scope="module")
def test_specs(built) -> list[str]:
    """The test split's spec ids, in the order the dataset drew them."""
    ids = {record["t3"]["spec_id"] for record in examples(built / "test" / ALPACA_FILE)}
    assert len(ids) >= 4, "the build must hold test specs enough for every role"
    return sorted(ids)


@pytest.fixture(scope="module")
def distilled_eval(tmp_path_factory, built, test_specs):
    roles = {test_specs[1]: "wrong-first", test_specs[2]: "too-fast"}
    model = DistilledModel(built, roles)
    base = tmp_path_factory.mktemp("distilled_eval")
    with ScriptedLlmServer(responder=model) as server:
        # No T3_LLM_BASE_URL: the endpoint is the one --llm-url names; no --backend: --llm-url means llm.
        env = {"T3_LLM_API_KEY": API_KEY, "T3_LLM_TIMEOUT_S": "10", "T3_LLM_MAX_RETRIES": "0"}
        process = t3(["eval", str(built), "--llm-url", server.base_url, "--model", MODEL, "--concurrency", "1",
                      "--data-dir", str(base / "data"), "--out", str(base / "report"), "--no-progress"], env)
        output, _ = process.communicate(timeout=600)
        requests = list(server.requests)
    assert process.returncode == 0, output
    report = json.loads((base / "report" / "report.json").read_text())
    return report, (base / "report" / "report.md").read_text(), model, roles, requests, server.base_url


def test_the_test_split_runs_on_the_served_model_with_the_datasets_own_prompts(distilled_eval, test_specs):
    report, _, model, roles, requests, _ = distilled_eval
    assert model.unmatched == []  # every task and time prompt was, word for word, one of the dataset's
    assert requests and all(request["model"] == MODEL for request in requests)
    assert report["backend"] == "llm" and report["model"] == MODEL and report["dataset_split"] == "test"
    plans = {plan["row_id"]: plan for plan in report["plans"]}
    assert sorted(plans) == test_specs
    expected = {spec: "failed" if roles.get(spec) == "too-fast" else "succeeded" for spec in test_specs}
    assert {spec: plan["status"] for spec, plan in plans.items()} == expected
    assert report["overall"]["success_rate"] == pytest.approx((len(test_specs) - 1) / len(test_specs))
    for spec in test_specs:
        task, time = CALLS[roles.get(spec, "good")]
        assert (model.calls[(spec, "task")], model.calls.get((spec, "time"), 0)) == (task, time), spec
    assert report["stages"]["controller"]["llm_calls"] == 1  # the first plan to reach it; cached after
    assert report["failure_causes"] == {"time: verification failed": 1}


def test_the_families_are_the_held_out_ones_and_the_scenario_is_named(distilled_eval, built):
    report, markdown, *_ = distilled_eval
    assert set(report["by_family"]) <= set(held_out_families(SEED)) and report["by_family"]
    assert sum(group["rows"] for group in report["by_family"].values()) == report["rows_evaluated"]
    build = json.loads((built / "build.json").read_text())
    assert report["scenario"] == "household" and report["scenario_hash"] == build["scenario_content_hash"]
    assert report["scenario_file"] is None and report["scenario_version"] is None
    assert "## By spec family" in markdown and "Rows: the specs of the **test split**" in markdown


def test_the_rate_is_printed_beside_the_papers_table_ii(distilled_eval):
    report, markdown, *_, url = distilled_eval
    rate = f"{100 * report['overall']['success_rate']:.1f} %"
    ours = next(line for line in markdown.splitlines() if line.startswith("| **T3 (ours, llm)**"))
    assert f"| {MODEL} | household |" in ours and f"| {rate} |" in ours
    assert "| T3 Planner (paper) | distilled Qwen3-4B | household | – | – | – | 92.52 % |" in markdown
    assert "Paper rows: Li & Zhao 2025" in markdown
    assert report["command"].startswith(f"t3 eval {report['dataset']} --split test --scenario household --backend llm")
    assert f"--llm-url {url}" in report["command"]


def test_a_dataset_on_a_user_map_finds_its_file_and_refuses_an_edited_one(tmp_path):
    scenario = tmp_path / "office.yaml"
    scenario.write_bytes(as_yaml(office()))
    folder = tmp_path / "office-data"
    build_dataset(ScenarioSource(file=str(scenario)), 12, folder, seed=SEED, effort=EFFORT)
    data = ["--backend", "solver", "--data-dir", str(tmp_path / "data")]

    result = CliRunner().invoke(cli, ["eval", str(folder), "--split", "train", "--limit", "1", *data,
                                      "--out", str(tmp_path / "report"), "--no-progress"])
    assert result.exit_code == 0, result.output
    report = json.loads((tmp_path / "report" / "report.json").read_text())
    train = {record["t3"]["spec_id"] for record in examples(folder / "train" / ALPACA_FILE)}
    assert report["dataset_split"] == "train" and {plan["row_id"] for plan in report["plans"]} <= train
    assert report["scenario_file"] == str(scenario) and report["scenario_version"] == 1

    moved = office()
    moved["regions"][2]["polygon"] = [[9, 0.5], [11.5, 0.5], [11.5, 3]]
    scenario.write_bytes(as_yaml(moved))
    result = CliRunner().invoke(cli, ["eval", str(folder), *data])
    assert result.exit_code == 2
    assert f"{folder} was built on scenario 'office' with content hash" in result.output
    assert "the specs were drawn for the map as it was" in result.output

    scenario.unlink()
    result = CliRunner().invoke(cli, ["eval", str(folder), *data])
    assert result.exit_code == 2 and f"built on the scenario file {scenario}, which is not there" in result.output
    assert "--scenario-file FILE" in result.output


def test_a_folder_that_is_not_a_build_or_a_bad_split_is_named(tmp_path, built):
    result = CliRunner().invoke(cli, ["eval", str(built), "--split", "validation", "--backend", "solver",
                                      "--data-dir", str(tmp_path)])
    assert result.exit_code == 2 and "--split must be test or train, not 'validation'" in result.output
    result = CliRunner().invoke(cli, ["eval", str(built), "--scenario", "chip", "--data-dir", str(tmp_path)])
    assert result.exit_code == 2 and "was built on scenario 'household', not 'chip'" in result.output
    specs = tmp_path / "specs.jsonl"
    specs.write_text(json.dumps({"id": "a", "stl": "eventually in(Kitchen)"}) + "\n")
    result = CliRunner().invoke(cli, ["eval", str(specs), "--scenario", "household", "--split", "test",
                                      "--data-dir", str(tmp_path)])
    assert result.exit_code == 2 and "--split applies to a folder `t3 dataset build` wrote" in result.output
    assert not (tmp_path / "eval").exists()
