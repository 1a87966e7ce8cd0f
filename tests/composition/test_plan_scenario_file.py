"""`t3 plan --scenario-file FILE`: one process plans on a map file, checked as the API checks it."""

import json
import os
import subprocess
import sys

from tests.utils.paths import REPO_ROOT
from tests.utils.user_maps import REFUSALS, as_yaml, office

# The built-in robot's limits: this test is about reading the map file, not about other robots.
ROBOT = {"kind": "unicycle", "dt": 0.1, "v_max": 3.0, "w_max": 5.0, "start": {"x": 1.0, "y": 1.0, "theta": 0.0}}


def _plan(tmp_path, *args):
    env = {key: value for key, value in os.environ.items() if not key.startswith(("T3_", "DATABASE_URL"))}
    return subprocess.run(
        [sys.executable, "-m", "app", "plan", *args], capture_output=True, text=True, timeout=170, cwd=REPO_ROOT,
        env={**env, "T3_DATA_DIR": str(tmp_path / "data")},
    )


def test_t3_plan_plans_on_a_scenario_file(tmp_path):
    path = tmp_path / "office.yaml"
    path.write_bytes(as_yaml(office(robot=ROBOT)))
    done = _plan(tmp_path, "--scenario-file", str(path), "--stl", "eventually[0,20](in(Badge))", "--backend", "solver",
                 "--json")
    assert done.returncode == 0, done.stderr
    plan = json.loads(done.stdout)
    assert (plan["scenario"], plan["status"]) == ("office", "succeeded")
    end = plan["trajectory"][-1]
    assert 2.5 < end["x"] < 3.2 and 5 < end["y"] < 5.7


def test_t3_plan_refuses_a_bad_scenario_file_or_two_scenarios(tmp_path):
    _, document, _, path_in_document, words, _ = next(case for case in REFUSALS if case[2] == "door-without-key")
    bad = tmp_path / "bad.yaml"
    bad.write_bytes(as_yaml(document))
    refused = _plan(tmp_path, "--scenario-file", str(bad), "--stl", "eventually[0,20](in(Badge))")
    assert refused.returncode == 2 and f"error: {bad}: {path_in_document}: {words}" in refused.stderr
    both = _plan(tmp_path, "--scenario", "household", "--scenario-file", str(bad), "--stl", "eventually[0,20](in(Kitchen))")
    assert both.returncode == 2 and "give --scenario NAME or --scenario-file FILE (one of them)" in both.stderr
