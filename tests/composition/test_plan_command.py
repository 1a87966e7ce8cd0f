"""`t3 plan` is built by the composition root like a worker: the same settings, the same refusals."""

import json
import os
import pty
import re
import subprocess
import sys
import threading

import pytest

from tests.utils.paths import REPO_ROOT
from tests.utils.planning import SEAM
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


# a household spec the solver needs a few seconds of search for


@pytest.mark.timeout(180)
def test_t3_plan_on_a_terminal_shows_the_solver_progress_on_stderr_and_keeps_stdout_json(tmp_path):
    # SEAM makes the search run to its effort budget: a fixed length of search on any machine, fast or slow
    terminal, stderr = pty.openpty()
    env = {key: value for key, value in os.environ.items() if not key.startswith(("T3_", "DATABASE_URL"))}
    process = subprocess.Popen(
        [sys.executable, "-m", "app", "plan", "--scenario", "household", "--stl", SEAM, "--backend", "solver",
         "--solver-effort", "3000", "--json"],
        cwd=REPO_ROOT, env={**env, "T3_DATA_DIR": str(tmp_path), "TERM": "xterm"}, stdout=subprocess.PIPE, stderr=stderr,
    )
    os.close(stderr)
    shown: list[bytes] = []

    def read_terminal() -> None:
        while True:
            try:
                chunk = os.read(terminal, 65536)
            except OSError:  # the process closed its end
                return
            if not chunk:
                return
            shown.append(chunk)

    reader = threading.Thread(target=read_terminal)
    reader.start()
    try:
        stdout, _ = process.communicate(timeout=150)
    finally:
        reader.join(10)
        os.close(terminal)
    assert process.returncode == 1, b"".join(shown).decode(errors="replace")  # a plan that ran and failed
    assert json.loads(stdout)["status"] == "failed"
    lines = set(re.findall(r"planning: [^\r\n\x1b]+", b"".join(shown).decode(errors="replace")))
    efforts = [line for line in lines if re.fullmatch(r"planning: task: solver search, effort [\d,]+ of 3,000, best rho \S+ *", line)]
    assert len(efforts) >= 2, sorted(lines)
