"""`t3 dataset build` end to end on real scenarios: every example written is re-rendered with the cascade's
own prompt functions and re-verified by its stage's verifier here; the split keeps families apart; a
resumed run adds only what is missing; a refused answer is counted, never written."""

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from app.cascade._prompts import task_messages, time_messages
from app.cli import cli
from app.contracts import Feedback
from app.dataset import DatasetError, ScenarioSource, SpecGenerator, build_dataset, build_examples, plan_context, held_out_families
from app.dataset._build import ALPACA_FILE, OPENAI_FILE, SHAREGPT_FILE
from app.domain import TimedWaypoint, Waypoint
from app.verification import logical_verification, temporal_verification

GREENHOUSE = Path(__file__).with_name("greenhouse.yaml")
EFFORT = 10_000


def _lines(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines() if line.strip()]


def _build(source: ScenarioSource, specs: int, folder: Path, **kw):
    return build_dataset(source, specs, folder, effort=EFFORT, **kw)


def assert_every_example_verifies(folder: Path, source: ScenarioSource) -> list[dict]:
    scenario = source.load()
    records = _lines(folder / "examples.jsonl")
    assert records, f"{folder}: no example written"
    waypoints_of: dict[str, list[Waypoint]] = {}
    for record in records:
        meta = record["t3"]
        assert meta["scenario"] == scenario.name and len(meta["scenario_sha256"]) == 64
        assert meta["family"] and meta["solver_effort"] == EFFORT and meta["rho"] >= 0
        context = plan_context(scenario, meta["stl"])
        answer = json.loads(record["answer"])
        assert list(answer)[0] == "reasoning" and answer["reasoning"].strip()
        feedback = []
        if meta["stage"].startswith("task"):
            if meta["stage"] == "task-retry":  # the wrong first answer must be one the verifier refuses
                wrong_reply = record["history"][0][1]
                wrong = json.loads(wrong_reply)["waypoints"]
                refused = logical_verification(context.logical_spec, scenario, context.start,
                                               [Waypoint(x=x, y=y) for x, y in wrong])
                assert not refused.passed and meta["mistake"]
                feedback = [Feedback("task", wrong, refused.explanation, refused.rho, reply=wrong_reply)]
            points = [Waypoint(x=x, y=y) for x, y in answer["waypoints"]]
            assert answer["waypoints"] == meta["answer"]
            messages = task_messages(context, feedback)
            verdict = logical_verification(context.logical_spec, scenario, context.start, points)
            waypoints_of[meta["spec_id"]] = points
        else:
            points = waypoints_of[meta["spec_id"]]  # a time example follows its spec's task example
            if meta["stage"] == "time-retry":
                wrong_reply = record["history"][0][1]
                wrong = [TimedWaypoint(x=p.x, y=p.y, t=t) for p, t in zip(points, json.loads(wrong_reply)["times"])]
                refused = temporal_verification(context.spec, scenario, context.start, wrong)
                assert not refused.passed and meta["mistake"]
                feedback = [Feedback("time", [[p.x, p.y, p.t] for p in wrong], refused.explanation, refused.rho,
                                     reply=wrong_reply)]
            assert answer["times"] == meta["answer"] and len(answer["times"]) == len(points)
            messages = time_messages(context, points, feedback)
            timed = [TimedWaypoint(x=p.x, y=p.y, t=t) for p, t in zip(points, answer["times"])]
            verdict = temporal_verification(context.spec, scenario, context.start, timed)
        turns = [record["system"]] + [text for pair in record.get("history", []) for text in pair] + [record["prompt"]]
        assert turns == [m["content"] for m in messages]
        assert verdict.passed, (meta["stl"], meta["stage"], verdict.explanation)
    return records


def assert_split_by_family(folder: Path, seed: int = 0) -> None:
    held_out = set(held_out_families(seed))
    families = {}
    for split in ("train", "test"):
        rows = _lines(folder / split / ALPACA_FILE)
        assert len(rows) == len(_lines(folder / split / SHAREGPT_FILE)) == len(_lines(folder / split / OPENAI_FILE))
        families[split] = {row["t3"]["family"] for row in rows}
        assert all(messages["messages"][-1]["role"] == "assistant" for messages in _lines(folder / split / OPENAI_FILE))
    assert not families["train"] & families["test"]
    assert families["test"] <= held_out and not families["train"] & held_out
    info = json.loads((folder / "dataset_info.json").read_text())
    assert {entry["file_name"] for entry in info.values()} == {
        f"{split}/{name}" for split in ("train", "test") for name in (ALPACA_FILE, SHAREGPT_FILE)}


@pytest.mark.parametrize("name, specs", [("household", 10), ("navigation", 8)])
def test_a_built_in_scenario_yields_verified_examples(tmp_path, name, specs):
    source = ScenarioSource(name=name)
    summary = _build(source, specs, tmp_path)
    records = assert_every_example_verifies(tmp_path, source)
    assert summary.by_stage["task"] == sum(r["t3"]["stage"] == "task" for r in records) > 0
    assert_split_by_family(tmp_path)
    card = (tmp_path / "README.md").read_text()
    assert f"Specs drawn: {specs}" in card and "| task |" in card


@pytest.mark.slow
def test_the_chip_map_yields_verified_examples(tmp_path):
    source = ScenarioSource(name="chip")
    _build(source, 5, tmp_path, concurrency=2)
    assert_every_example_verifies(tmp_path, source)
    assert_split_by_family(tmp_path)


def test_an_invented_map_yields_a_dataset_and_a_resumed_run_writes_no_duplicate(tmp_path):
    source = ScenarioSource(file=str(GREENHOUSE))
    _build(source, 8, tmp_path, seed=3)
    state = {name: (tmp_path / name).read_bytes() for name in ("specs.jsonl", "examples.jsonl")}
    again = _build(source, 8, tmp_path, seed=3)
    assert (again.specs_new, again.examples_new) == (0, 0)
    assert {name: (tmp_path / name).read_bytes() for name in state} == state
    more = _build(source, 12, tmp_path, seed=3)
    assert more.specs_new == 4
    assert (tmp_path / "examples.jsonl").read_bytes().startswith(state["examples.jsonl"])
    specs = _lines(tmp_path / "specs.jsonl")
    assert sorted(line["index"] for line in specs) == list(range(12))
    records = assert_every_example_verifies(tmp_path, source)
    assert len({r["key"] for r in records}) == len(records)
    assert len({(r["t3"]["spec_id"], r["t3"]["stage"]) for r in records}) == len(records)
    assert_split_by_family(tmp_path, seed=3)
    exported = sum(len(_lines(tmp_path / split / ALPACA_FILE)) for split in ("train", "test"))
    assert exported == len(records)


def test_a_folder_built_with_another_seed_is_not_mixed(tmp_path):
    source = ScenarioSource(file=str(GREENHOUSE))
    _build(source, 2, tmp_path, seed=1)
    with pytest.raises(DatasetError, match="seed 1, not 2"):
        _build(source, 2, tmp_path, seed=2)


def test_an_answer_the_verifier_refuses_is_counted_and_not_written():
    scenario = ScenarioSource(file=str(GREENHOUSE)).load()
    draft = next(d for d in map(SpecGenerator(scenario).draft, range(200)) if d.family == "sequence")
    first, second = draft.params["regions"][:2]
    wrong_order = [TimedWaypoint(x=x, y=y, t=4.0 * (i + 1))
                   for i, (x, y) in enumerate([scenario.region(second).centre, scenario.region(first).centre])]
    examples, rejected = build_examples(scenario, draft, wrong_order)
    assert examples == [] and [r.stage for r in rejected] == ["task"]
    assert rejected[0].why.startswith("logical verification")


def test_the_draws_use_region_kinds_not_names():
    scenario = ScenarioSource(file=str(GREENHOUSE)).load()
    drafts = [SpecGenerator(scenario, seed=5).draft(i) for i in range(60)]
    named = {name for d in drafts for clause in d.clauses for name in clause.regions}
    assert named <= {"BedA", "BedB", "Shed", "Tap"}  # never the pond (an obstacle) as a target
    assert len({d.family for d in drafts}) >= 10
    assert [d.stl for d in drafts[:5]] == [SpecGenerator(scenario, seed=5).draft(i).stl for i in range(5)]
    for draft in drafts:
        scenario.spec(draft.stl)  # parses


def test_the_cli_builds_a_dataset_and_names_bad_input(tmp_path):
    runner = CliRunner()
    result = runner.invoke(cli, ["dataset", "build", "--scenario-file", str(GREENHOUSE), "--specs", "3",
                                 "--out", str(tmp_path), "--concurrency", "1", "--effort", str(EFFORT)])
    assert result.exit_code == 0, result.output
    assert "new spec(s) of 3" in result.output and (tmp_path / "README.md").exists()
    both = runner.invoke(cli, ["dataset", "build", "--scenario", "chip", "--scenario-file", str(GREENHOUSE),
                               "--specs", "3", "--out", str(tmp_path)])
    assert both.exit_code == 2 and "exactly one of --scenario" in both.output
    unknown = runner.invoke(cli, ["dataset", "build", "--scenario", "nowhere", "--specs", "3", "--out", str(tmp_path)])
    assert unknown.exit_code == 2 and "nowhere" in unknown.output
    none = runner.invoke(cli, ["dataset", "build", "--scenario", "chip", "--specs", "0", "--out", str(tmp_path / "x")])
    assert none.exit_code == 2 and "--specs must be between 1" in none.output and not (tmp_path / "x").exists()


def test_retry_examples_hold_a_refused_first_answer_its_real_feedback_and_the_fix(tmp_path):
    source = ScenarioSource(file=str(GREENHOUSE))
    summary = _build(source, 12, tmp_path, retries=True)
    assert summary.by_stage["task-retry"] > 0 and summary.by_stage["time-retry"] > 0
    records = assert_every_example_verifies(tmp_path, source)
    retries = [r for r in records if r["t3"]["stage"].endswith("retry")]
    assert all(json.loads(r["answer"])["reasoning"].startswith("The first answer was refused") for r in retries)
    sharegpt = [row for split in ("train", "test") for row in _lines(tmp_path / split / SHAREGPT_FILE)]
    assert max(len(row["conversations"]) for row in sharegpt) == 4  # prompt, wrong answer, feedback, fix
    with pytest.raises(DatasetError, match="retries"):
        _build(source, 12, tmp_path, retries=False)
