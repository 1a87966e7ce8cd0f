"""The reports committed under bench/results/: readable, reproducible from the root, and free of the
authors' dev set (which must never be copied into the repository)."""

from __future__ import annotations

import hashlib
import re
import shlex

import pytest

from tests.utils.paths import REPO_ROOT
from app.evaluation import load_report

RESULTS = REPO_ROOT / "bench" / "results"
REPORTS = sorted(RESULTS.glob("eval_*/report.json"))
OUR_SETS = {"eval_household_solver": "household", "eval_chip_solver": "chip", "eval_navigation_solver": "navigation"}


def test_the_four_solver_reports_are_committed():
    assert {path.parent.name for path in REPORTS} >= {*OUR_SETS, "eval_household_dev_solver"}


@pytest.mark.parametrize("path", REPORTS, ids=lambda path: path.parent.name)
def test_each_report_reproduces_from_the_root_and_redacts_what_lives_outside(path):
    report = load_report(path)
    command = shlex.split(report.command or "")
    assert command[:2] == ["t3", "eval"] and command[2] == report.dataset
    assert command[command.index("--out") + 1] == str(path.parent.relative_to(REPO_ROOT))
    dataset = (REPO_ROOT / report.dataset).resolve()
    if path.parent.name in OUR_SETS:
        assert report.dataset == f"scenarios/instructions/{OUR_SETS[path.parent.name]}.jsonl"
    if dataset.exists():
        assert hashlib.sha256(dataset.read_bytes()).hexdigest() == report.dataset_sha256
    markdown = (path.parent / "report.md").read_text()
    assert f"`{report.command}`" in markdown
    if dataset.is_relative_to(REPO_ROOT):
        assert not report.redacted
        return
    assert report.redacted and "**Row text left out.**" in markdown and "| Reason |" not in markdown
    assert all(plan.reason is None for plan in report.plans)
    if report.difficulty_source != "given":
        assert "> **Difficulty is derived, not given**" in markdown and "*(derived)*" in markdown


def _squeezed(text: str) -> str:
    return re.sub(r"\s+", "", text)


@pytest.mark.shared_data
def test_no_text_of_the_dev_set_is_under_bench_results(household_dev_rows):
    """No 32-character run of any dev instruction or STL (spaces ignored) in any text file of bench/results."""
    committed = []
    for path in sorted(RESULTS.rglob("*")):
        if path.is_file():
            try:
                committed.append((path, _squeezed(path.read_text(encoding="utf-8"))))
            except UnicodeDecodeError:  # the plots: their text is the metrics' titles
                continue
    assert len(committed) >= 8
    size = 32
    for row in household_dev_rows:
        for field in ("instruction", "STL", "TASK_STL"):
            text = _squeezed(row.get(field) or "")
            for start in range(0, max(1, len(text) - size + 1), 8):
                fragment = text[start:start + size]
                for path, content in committed:
                    assert fragment not in content, f"{path.relative_to(REPO_ROOT)} quotes {row['id']} {field}"
