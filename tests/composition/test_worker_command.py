"""`t3 worker` as `t3 serve` starts it: stopping when its standard input closes, claiming at once at a line on it,
and saying how generated code is isolated."""

import os
import re
import subprocess
import sys
import time

from tests.utils.paths import REPO_ROOT


def test_worker_stop_when_stdin_closes_refuses_a_file_as_stdin(tmp_path):
    clean = {key: value for key, value in os.environ.items() if not key.startswith(("T3_", "DATABASE_URL"))}
    (tmp_path / "input").write_text("")
    with open(tmp_path / "input") as stdin:
        done = subprocess.run(
            [sys.executable, "-m", "app", "worker", "--stop-when-stdin-closes", "--data-dir", str(tmp_path / "data")],
            cwd=REPO_ROOT, env=clean, stdin=stdin, capture_output=True, text=True, timeout=60,
        )
    message = re.sub(r"[\s│]+", " ", done.stderr)
    assert done.returncode == 2, done.stderr
    assert "Invalid value for --stop-when-stdin-closes: standard input is not a pipe, socket or terminal, so its " \
        "writer's end cannot be seen: give a pipe (as `t3 serve` does) or drop the option" in message


def test_t3_worker_warns_at_start_when_generated_code_runs_without_bubblewrap(tmp_path):
    clean = {key: value for key, value in os.environ.items() if not key.startswith(("T3_", "DATABASE_URL"))}
    env = {**clean, "T3_SANDBOX_BUBBLEWRAP": "off"}
    data_dir = str(tmp_path / "data")
    subprocess.run([sys.executable, "-m", "app", "migrate", "--data-dir", data_dir], cwd=REPO_ROOT, env=env, check=True,
                   capture_output=True, timeout=60)
    logged = []
    with subprocess.Popen(
        [sys.executable, "-m", "app", "worker", "--stop-when-stdin-closes", "--data-dir", data_dir],
        cwd=REPO_ROOT, env=env, stdin=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    ) as worker:
        for line in worker.stderr:  # up to the worker's start: the isolation is logged before it
            logged.append(line)
            if re.search(r"worker \S+ started", line):
                break
        worker.stdin.close()
        logged += worker.stderr.readlines()
    assert worker.returncode == 0, "".join(logged)
    warnings = [line for line in logged if " WARNING " in line]
    assert any("runs without bubblewrap" in line and "seccomp and rlimits" in line for line in warnings), logged


def test_a_line_on_the_workers_stdin_has_it_claim_at_once_instead_of_after_its_idle_wait(tmp_path):
    """How `t3 serve` wakes its workers at each POST: an idle worker whose wait has grown to 3.2 s claims a
    plan within a second of the line (its wait, started at about 3.15 s of idling, ends at about 6.35 s)."""
    from app.storage import Database
    from tests.storage.databases import add_plans, make_request

    clean = {key: value for key, value in os.environ.items() if not key.startswith(("T3_", "DATABASE_URL"))}
    env = {**clean, "T3_IDLE_POLL_MAX_SECONDS": "30"}
    data_dir = tmp_path / "data"
    subprocess.run([sys.executable, "-m", "app", "migrate", "--data-dir", str(data_dir)], cwd=REPO_ROOT, env=env,
                   check=True, capture_output=True, timeout=60)
    db = Database.from_url(f"sqlite:///{data_dir / 't3.sqlite'}")
    with subprocess.Popen(
        [sys.executable, "-m", "app", "worker", "--stop-when-stdin-closes", "--data-dir", str(data_dir),
         "--runner", "tests.workers.runners:scripted"],
        cwd=REPO_ROOT, env=env, stdin=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    ) as worker:
        for line in worker.stderr:
            if re.search(r"worker \S+ started", line):
                break
        started = time.monotonic()
        time.sleep(4.0)
        (plan_id,) = add_plans(db, [make_request('{"attempts": 1}')])
        worker.stdin.write("\n")
        worker.stdin.flush()
        woken = time.monotonic()
        for line in worker.stderr:
            if f"plan {plan_id} claimed" in line:
                claimed = time.monotonic()
                break
        worker.stdin.close()
        worker.stderr.read()
    db.dispose()
    assert claimed - woken < 1.0 and claimed - started < 5.5, (claimed - woken, claimed - started)
