"""`t3 plan` on bad input: exit code 2, one clear message, no attempts table (as `t3 verify`)."""

import subprocess
import sys

from tests.utils.paths import REPO_ROOT


def t3_plan(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "app", "plan", "--scenario", "household", *args],
                          cwd=REPO_ROOT, capture_output=True, text=True, timeout=120)


def test_a_formula_that_does_not_parse_exits_2_with_the_caret_and_no_table():
    done = t3_plan("--stl", "eventualy[0,5](in(Kitchen))", "--backend", "solver")
    assert done.returncode == 2
    assert "--stl does not parse" in done.stderr and "Did you mean 'eventually'?" in done.stderr and "^" in done.stderr
    assert "Attempts" not in done.stdout + done.stderr


def test_an_unknown_backend_names_the_backends_without_a_pydantic_link():
    done = t3_plan("--stl", "eventually[0,5](in(Kitchen))", "--backend", "gpt")
    assert done.returncode == 2
    assert done.stderr.strip() == "error: --backend must be one of llm, solver, translate+solver, not 'gpt'"
