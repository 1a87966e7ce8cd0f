"""Reports of a dataset outside the repository name rows by id only; the Reproduce line runs from the root.

The rows here are written to a temporary folder (outside the repository, like ../shared) and run on the
solver backend: one STL that does not parse and one the solver proves unsatisfiable, so both failure
reasons quote the row's formula, and the instruction carries a marker that must not reach the report.
"""

from __future__ import annotations

import json
import os
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from tests.utils.paths import REPO_ROOT
from app.evaluation import load_dataset

MARKER = "Quokka-7731"
ROWS = [
    {"id": "p-parse", "instruction": f"Visit the {MARKER} corner of the Kitchen.",
     "stl": "eventually in(Kitchen) and cumltime(in(Bedroom)) > 3"},
    {"id": "p-unsat", "instruction": f"Start in the {MARKER} bedroom, then reach the Kitchen.",
     "stl": "in(Bedroom) and eventually[0, 40] in(Kitchen)"},
    {"id": "p-fine", "instruction": "Go to the Kitchen.", "stl": "eventually in(Kitchen)"},
]


def _t3(args: list[str], cwd, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    environment = {key: value for key, value in os.environ.items() if not key.startswith("T3_")}
    environment.update({"PYTHONPATH": str(REPO_ROOT), **(env or {})})
    process = subprocess.run([sys.executable, "-m", "app", *args], cwd=cwd, env=environment, capture_output=True,
                             text=True, timeout=120)
    assert process.returncode == 0, process.stdout + process.stderr
    return process


def _windows(text: str, size: int = 24) -> set[str]:
    return {text[start:start + size] for start in range(0, max(1, len(text) - size + 1), 4)}


@pytest.fixture(scope="module")
def outside_reports(tmp_path_factory):
    """The rows evaluated once (redacted by default), then reported again with --no-redact (resumed)."""
    base = tmp_path_factory.mktemp("outside")
    dataset = base / "authors.jsonl"
    dataset.write_text("".join(json.dumps(row) + "\n" for row in ROWS))
    common = ["eval", str(dataset), "--scenario", "household", "--backend", "solver", "--concurrency", "2",
              "--run", "privacy", "--data-dir", str(base / "data"), "--no-progress"]
    _t3([*common, "--out", str(base / "redacted")], cwd=REPO_ROOT)
    _t3([*common, "--out", str(base / "kept"), "--no-redact"], cwd=REPO_ROOT)
    return dataset, base / "redacted", base / "kept"


@pytest.mark.slow
def test_a_dataset_outside_the_repository_is_reported_by_id_only(outside_reports):
    dataset, redacted, kept = outside_reports
    assert not load_dataset(dataset).in_repository
    full = json.loads((kept / "report.json").read_text())
    reasons = {plan["row_id"]: plan["reason"] for plan in full["plans"]}
    # The unredacted report does quote the formulas: what the redacted one must leave out.
    assert full["redacted"] is False and "cumltime" in reasons["p-parse"] and "Bedroom" in reasons["p-unsat"]
    assert "| Reason |" in (kept / "report.md").read_text()
    assert full["command"].endswith("--no-redact")

    report = json.loads((redacted / "report.json").read_text())
    assert report["redacted"] is True
    assert [(p["row_id"], p["status"], p["failure_cause"], p["reason"]) for p in report["plans"]] == [
        ("p-fine", "succeeded", None, None),
        ("p-parse", "failed", "STL does not parse", None),
        ("p-unsat", "failed", "task: shown unsatisfiable", None),
    ]
    assert report["overall"] == full["overall"] and report["failure_causes"] == full["failure_causes"]
    markdown = (redacted / "report.md").read_text()
    assert "**Row text left out.**" in markdown and "| Reason |" not in markdown
    assert "| p-unsat | simple | failed | task: shown unsatisfiable |" in markdown
    for text in (markdown, (redacted / "report.json").read_text()):
        assert MARKER not in text and "cumltime" not in text
        for row in ROWS[:2]:
            for fragment in _windows(row["stl"]) | _windows(row["instruction"]) | _windows(reasons[row["id"]]):
                assert fragment not in text, fragment


@pytest.mark.slow
def test_the_reproduce_line_runs_from_the_repository_root(tmp_path):
    """Run from another folder, the report names our built-in set by its scenario (package data, found from any
    folder); typed in the repository root its command runs (resuming the finished run) and gives the same report."""
    data, out = tmp_path / "data", tmp_path / "report"
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    _t3(["eval", "household", "--backend", "solver", "--limit", "2", "--concurrency", "1", "--data-dir", str(data),
         "--out", str(out), "--no-progress"], cwd=elsewhere)
    first = json.loads((out / "report.json").read_text())
    assert first["dataset"] == "household" and first["redacted"] is False
    assert first["command"] == (f"t3 eval household --scenario household --backend solver "
                                f"--concurrency 1 --limit 2 --run household-solver --out {out}")
    assert first["overall"]["rows"] == 2

    command = shlex.split(first["command"])
    assert command[:2] == ["t3", "eval"]
    (out / "report.json").unlink()
    _t3([*command[1:], "--no-progress"], cwd=REPO_ROOT, env={"T3_DATA_DIR": str(data)})
    again = json.loads((out / "report.json").read_text())
    assert again["plans"] == first["plans"] and again["command"] == first["command"]


def test_the_authors_dev_set_is_outside_the_repository():
    from tests.utils.paths import SHARED_DIR

    from app.evaluation.cli import shown_path

    dev = SHARED_DIR / "data" / "household_dev.jsonl"
    assert not dev.resolve().is_relative_to(REPO_ROOT)
    assert shown_path(Path("../shared/data/household_dev.jsonl")) == "../shared/data/household_dev.jsonl"
    assert shown_path(dev.resolve()) == str(dev.resolve())
    assert shown_path(REPO_ROOT / "scenarios" / "instructions" / "chip.jsonl") == "scenarios/instructions/chip.jsonl"


def test_the_reproducing_command_names_the_endpoint_without_its_credentials():
    """A report gets committed: `--llm-url` is repeated without a user, password or query (keys belong in
    T3_LLM_API_KEY), and a user's map by its file."""
    from app.evaluation import Dataset, EvalConfig, EvalRow
    from app.evaluation.cli import EvalInputs, EvalOptions, reproduce_command
    from app.scenarios import load_scenario

    chip = load_scenario("chip")
    dataset = Dataset(Path("specs.jsonl"), [EvalRow("a", None, "eventually in(key1)", "simple", "derived")], "0" * 64)
    config = EvalConfig(run="r", scenario="chip", backend="llm", model="m")
    options = EvalOptions(backend="llm", model="m", llm_url="https://user:secret@models.example:8443/v1?key=sk-x")
    command = reproduce_command(EvalInputs(dataset, "specs.jsonl", chip), options, config)
    assert "--llm-url https://models.example:8443/v1 " in command
    assert "secret" not in command and "sk-x" not in command and "user" not in command
    on_file = reproduce_command(EvalInputs(dataset, "specs.jsonl", chip, scenario_file=Path("maps/chip2.yaml")),
                                options, config)
    assert "--scenario-file maps/chip2.yaml" in on_file and "--scenario " not in on_file
