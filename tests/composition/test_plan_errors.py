"""`t3 plan` on bad input: exit code 2, one clear message, no attempts table (as `t3 verify`)."""

import json
import os
import re
import subprocess
import sys

import pytest

from tests.utils.paths import REPO_ROOT


def t3_plan(*args: str, scenario: str = "household") -> subprocess.CompletedProcess:
    env = {name: value for name, value in os.environ.items() if not name.startswith(("T3_LLM_", "OPENAI_"))}
    return subprocess.run([sys.executable, "-m", "app", "plan", "--scenario", scenario, *args],
                          cwd=REPO_ROOT, env=env, capture_output=True, text=True, timeout=120)


def test_a_formula_that_does_not_parse_exits_2_with_the_caret_and_no_table():
    done = t3_plan("--stl", "eventualy[0,5](in(Kitchen))", "--backend", "solver")
    assert done.returncode == 2
    assert "--stl does not parse" in done.stderr and "Did you mean 'eventually'?" in done.stderr and "^" in done.stderr
    assert "Attempts" not in done.stdout + done.stderr


def test_an_unknown_backend_names_the_backends_without_a_pydantic_link():
    done = t3_plan("--stl", "eventually[0,5](in(Kitchen))", "--backend", "gpt")
    assert done.returncode == 2
    assert done.stderr.strip() == "error: --backend must be one of llm, solver, translate+solver, not 'gpt'"


def test_an_empty_stl_says_the_formula_is_empty_not_that_an_instruction_needs_an_llm():
    """Issue 25 item 4."""
    done = t3_plan("--stl", " ")
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr == "error: --stl is empty: give a formula over the scenario's regions (`t3 scenarios household` lists them)\n"


@pytest.mark.slow  # two runs of `t3 plan`, one planning
def test_the_needs_an_llm_advice_names_the_options_and_its_example_runs_as_written(scenario="household"):
    """Issue 25 item 4: the advice named `GET /scenarios` and a JSON body, which `t3 plan` has no use for."""
    refused = t3_plan("--instruction", "go somewhere", scenario=scenario)
    assert refused.returncode == 2
    assert f"`t3 scenarios {scenario}` lists them" in refused.stderr and "--backend left out" in refused.stderr
    assert "GET /scenarios" not in refused.stderr and '"stl":' not in refused.stderr and "`backend`" not in refused.stderr
    (example,) = re.findall(r"--stl '([^']+)'", refused.stderr)
    done = t3_plan("--stl", example, "--json", scenario=scenario)
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["status"] == "succeeded"


def test_the_solver_backend_with_an_instruction_names_the_backend_options():
    done = t3_plan("--instruction", "go to the kitchen", "--backend", "solver")
    assert done.returncode == 2
    assert "choose --backend translate+solver or --backend llm" in done.stderr and "pass --stl instead" in done.stderr
