"""`t3 eval --scenario-file`: rows evaluated on a user's map (office: polygonal rooms, a pillar, a glass door
that opens with a badge), its plans pinned to the version stored for it, the report naming it; bad files
refused with the words of `t3 scenarios validate`; `t3 verify --scenario-file` re-checks what it planned."""

from __future__ import annotations

import copy
import json
import re

import pytest
from sqlalchemy import select
from typer.testing import CliRunner

from app.cli import cli
from app.storage import Database, Plan
from app.storage.scenarios import plan_scenario
from tests.utils.eval_runs import t3
from tests.utils.user_maps import as_yaml, office

pytestmark = pytest.mark.slow  # several `t3 eval` processes on the solver backend

ROWS = [
    {"id": "kitchenette", "stl": "eventually[0,30](in(Kitchenette))", "difficulty": "simple"},
    {"id": "meeting", "stl": "eventually[0,40](in(MeetingRoom))", "difficulty": "simple"},
    {"id": "badge-then-dwell", "stl": "eventually[0,20](in(Badge)) and eventually[10,40](always[0,2](in(Kitchenette)))",
     "difficulty": "intermediate"},
    {"id": "inside-the-pillar", "stl": "always[0,5](in(Pillar))", "difficulty": "simple"},  # the start is outside it
    {"id": "a-household-room", "stl": "eventually[0,30](in(Kitchen))", "difficulty": "simple"},  # not on this map
]


def _validate(path) -> tuple[int, str]:
    result = CliRunner().invoke(cli, ["scenarios", "validate", str(path)])
    return result.exit_code, result.output


def _eval(*args: str) -> tuple[int, str]:
    process = t3(["eval", *args, "--no-progress"], {})
    output, _ = process.communicate(timeout=300)
    return process.returncode, output


@pytest.fixture(scope="module")
def office_eval(tmp_path_factory):
    base = tmp_path_factory.mktemp("office_eval")
    scenario, specs = base / "office.yaml", base / "office_specs.jsonl"
    scenario.write_bytes(as_yaml(office()))
    specs.write_text("".join(json.dumps(row) + "\n" for row in ROWS))
    code, output = _eval(str(specs), "--scenario-file", str(scenario), "--backend", "solver", "--run", "office",
                         "--data-dir", str(base / "data"), "--out", str(base / "report"), "--no-redact")
    assert code == 0, output
    return base, scenario, specs, json.loads((base / "report" / "report.json").read_text())


def test_the_rows_run_on_the_file_and_the_report_names_it(office_eval):
    base, scenario, _, report = office_eval
    code, validated = _validate(scenario)
    assert code == 0
    digest = re.search(r"content hash ([0-9a-f]{64})", validated).group(1)
    assert report["scenario"] == "office" and report["scenario_hash"] == digest
    assert report["scenario_file"] == str(scenario) and report["scenario_version"] == 1
    statuses = {plan["row_id"]: plan["status"] for plan in report["plans"]}
    assert statuses == {"kitchenette": "succeeded", "meeting": "succeeded", "badge-then-dwell": "succeeded",
                        "inside-the-pillar": "failed", "a-household-room": "failed"}
    causes = {plan["row_id"]: plan["failure_cause"] for plan in report["plans"]}
    assert causes["a-household-room"] == "STL does not parse"  # the office has no Kitchen: the file's map ran
    assert report["overall"]["unparseable"] == 1 and report["overall"]["proved_unsatisfiable"] == 1

    markdown = (base / "report" / "report.md").read_text()
    assert f"a user's map from `{scenario}`, version 1 in the evaluation database, content sha256 `{digest}`" in markdown
    assert f"| **T3 (ours, solver)** | – | office (user map, sha256 `{digest[:12]}`) |" in markdown
    assert "The paper has no row for `office`, a user's map" in markdown and "| T3 Planner (paper) |" in markdown
    assert f"--scenario-file {scenario}" in report["command"]


def test_each_plan_is_pinned_to_the_stored_version_and_verify_rechecks_it(office_eval, tmp_path):
    base, scenario, _, report = office_eval
    db = Database.from_url(f"sqlite:///{base / 'data' / 'eval' / 't3.sqlite'}")
    try:
        with db.read() as session:
            plans = {plan.id: plan for plan in session.scalars(select(Plan))}
            resolved = {plan_id: plan_scenario(session, plan) for plan_id, plan in plans.items()}
    finally:
        db.dispose()
    assert len(plans) == len(ROWS)
    for plan_id, plan in plans.items():
        assert (plan.scenario, plan.scenario_version, plan.scenario_hash) == ("office", 1, report["scenario_hash"])
        assert resolved[plan_id].version == 1 and resolved[plan_id].scenario.name == "office"
    stl = {row["id"]: row["stl"] for row in ROWS}
    for row in report["plans"]:
        if row["status"] != "succeeded":
            continue
        trajectory = tmp_path / f"{row['row_id']}.json"
        samples = plans[row["plan_id"]].outcome["trajectory"]
        trajectory.write_text(json.dumps([[sample["x"], sample["y"], sample["t"]] for sample in samples]))
        checked = CliRunner().invoke(cli, ["verify", "--stl", stl[row["row_id"]], "--trajectory", str(trajectory),
                                           "--scenario-file", str(scenario), "--json"])
        assert checked.exit_code == 0, checked.output
        assert json.loads(checked.output)["rho"] == pytest.approx(row["rho"], abs=1e-6)


def test_an_edited_map_is_a_new_version_and_refused_under_the_old_run(office_eval):
    base, scenario, specs, report = office_eval
    edited = base / "edited" / "office.yaml"
    edited.parent.mkdir()
    moved = office()
    moved["regions"][2] = {**moved["regions"][2], "polygon": [[9, 0.5], [11.5, 0.5], [11.5, 3]]}  # the Kitchenette
    edited.write_bytes(as_yaml(moved))
    common = ["--scenario-file", str(edited), "--backend", "solver", "--data-dir", str(base / "data"), "--limit", "1"]

    code, output = _eval(str(specs), *common, "--run", "office")
    assert code == 2
    assert "run 'office' planned row 'kitchenette' on another version of scenario 'office'" in output
    assert "choose another --run name" in output

    code, output = _eval(str(specs), *common, "--run", "office-moved", "--out", str(base / "moved"))
    assert code == 0, output
    moved_report = json.loads((base / "moved" / "report.json").read_text())
    assert moved_report["scenario_version"] == 2 and moved_report["scenario_hash"] != report["scenario_hash"]
    db = Database.from_url(f"sqlite:///{base / 'data' / 'eval' / 't3.sqlite'}")
    try:
        with db.read() as session:
            first = session.scalars(select(Plan).where(Plan.idempotency_key == "eval:office:kitchenette")).one()
            kitchenette = {r.name: r for r in plan_scenario(session, first).scenario.regions}["Kitchenette"]
    finally:
        db.dispose()
    assert first.scenario_version == 1  # the first run's plans keep the map they ran on
    assert kitchenette.shape.to_text() == "[(9, 1), (11.5, 1), (11.5, 3.5)]"


@pytest.mark.parametrize("broken, words", [
    (lambda doc: doc["regions"][3].update(polygon=[[5, 2], [7, 3], [7, 2], [5, 3]]), "polygon is not simple"),
    (lambda doc: doc.update(name="household"), "household"),
    (lambda doc: doc["regions"].append(copy.deepcopy(doc["regions"][0])), "regions[7].name: duplicate region name"),
])
def test_a_bad_scenario_file_is_refused_with_the_words_of_validate(tmp_path, broken, words):
    document = office()
    broken(document)
    path = tmp_path / "office.yaml"
    path.write_bytes(as_yaml(document))
    code, validated = _validate(path)
    assert code == 2 and words in validated
    specs = tmp_path / "specs.jsonl"
    specs.write_text(json.dumps(ROWS[0]) + "\n")
    result = CliRunner().invoke(cli, ["eval", str(specs), "--scenario-file", str(path), "--backend", "solver",
                                      "--data-dir", str(tmp_path / "data")])
    assert result.exit_code == 2 and result.output == validated
    assert not (tmp_path / "data").exists()


def test_a_scenario_name_and_a_file_together_are_refused(tmp_path):
    specs = tmp_path / "specs.jsonl"
    specs.write_text(json.dumps(ROWS[0]) + "\n")
    result = CliRunner().invoke(cli, ["eval", str(specs), "--scenario", "household", "--scenario-file",
                                      str(tmp_path / "office.yaml"), "--data-dir", str(tmp_path / "data")])
    assert result.exit_code == 2 and "give --scenario NAME or --scenario-file FILE, not both" in result.output
