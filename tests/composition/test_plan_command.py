"""`t3 plan` is built by the composition root like a worker: the same settings, the same refusals."""

import json
import subprocess
import sys

import pytest

from app.core.paths import REPO_ROOT
from tests.utils.workers import KITCHEN, run_worker_without_bubblewrap, without_bubblewrap


@pytest.mark.timeout(180)
def test_t3_plan_honours_bubblewrap_required_with_the_workers_refusal(tmp_path):
    worker_plan = run_worker_without_bubblewrap(tmp_path / "worker")
    done = subprocess.run(
        [sys.executable, "-m", "app", "plan", "--scenario", "household", "--stl", KITCHEN, "--backend", "solver", "--json"],
        cwd=REPO_ROOT, env=without_bubblewrap(tmp_path / "plan"), capture_output=True, text=True, timeout=120,
    )
    assert done.returncode == 1, done.stderr
    plan = json.loads(done.stdout)
    assert plan["status"] == "failed"
    assert "bubblewrap is required" in plan["reason"] and "not installed" in plan["reason"]
    assert plan["reason"] == worker_plan.reason
