"""`t3 worker` as `t3 serve` starts it: stopping when its standard input closes."""

import os
import re
import subprocess
import sys

from app.core.paths import REPO_ROOT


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
