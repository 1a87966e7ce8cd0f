"""`t3 plan --deadline`: the request's deadline, the only clock the solver answers to, named as such."""

import os
import subprocess
import sys

from tests.utils.paths import REPO_ROOT

# unsatisfiable but for rho = 0 exactly, and not provably so: the solver searches until a budget ends
SEAM = (
    "eventually[0, 6] in(Bedroom) and always (in(Bedroom) implies eventually[0, 12] in(RestRoom2)) "
    "and always (in(RestRoom2) implies eventually[0, 20] in(Bedroom))"
)


def t3_plan(*args: str) -> subprocess.CompletedProcess:
    env = {name: value for name, value in os.environ.items() if not name.startswith(("T3_", "OPENAI_"))}
    return subprocess.run([sys.executable, "-m", "app", "plan", "--scenario", "household", *args],
                          cwd=REPO_ROOT, env={**env, "COLUMNS": "400"}, capture_output=True, text=True, timeout=120)


def test_a_plan_stopped_by_its_deadline_says_it_was_the_requests_deadline():
    done = t3_plan("--stl", SEAM, "--deadline", "3", "--solver-effort", "2000000")
    assert done.returncode == 1
    text = " ".join((done.stdout + done.stderr).split())
    assert "stopped at the caller's deadline" in text and "the deadline was the request's deadline_s of 3 s" in text


def test_a_deadline_below_zero_is_refused_naming_the_option():
    done = t3_plan("--stl", "eventually in(Kitchen)", "--deadline", "-1")
    assert done.returncode == 2 and "--deadline must be a number of seconds above 0" in done.stderr
