"""`t3 plan` admits a request with the API's checks (`app.admission`), keeps a result under the
worker's trajectory sample cap and caches controllers in the configured data folder: under one environment
it and the API refuse the same request in the same words."""

import json
import os
import re
import subprocess
import sys

import pytest

from app.composition import load_configuration
from app.contracts import CachedController
from app.controller import FileControllerCache, load_case_library, robot_model_key
from tests.utils.paths import REPO_ROOT
from app.robot import reference_code
from app.scenarios import load_scenario
from tests.utils.api_server import live_server
from tests.utils.problems import assert_problem
from tests.utils.workers import KITCHEN

HORIZON_30_S = "eventually[0,30](in(Kitchen))"


def _environment(monkeypatch, tmp_path, **settings: str) -> dict[str, str]:
    """This process's environment with only `settings` (and a fresh data folder) as T3 settings."""
    for name in os.environ:
        if name.startswith(("T3_", "DATABASE_URL")):
            monkeypatch.delenv(name)
    for name, value in {"T3_DATA_DIR": str(tmp_path / "data"), **settings}.items():
        monkeypatch.setenv(name, value)
    return dict(os.environ)


def _t3_plan(env: dict[str, str], stl: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "app", "plan", "--scenario", "household", "--stl", stl, "--backend", "solver", "--json"],
        cwd=REPO_ROOT, env=env, capture_output=True, text=True, timeout=120,
    )


@pytest.mark.parametrize(
    "settings, stl, kind",
    [
        ({"T3_MAX_HORIZON_S": "10"}, HORIZON_30_S, "horizon-too-long"),
        ({"T3_MAX_TRAJECTORY_SAMPLES": "100"}, HORIZON_30_S, "trajectory-too-long"),  # 301 samples at dt 0.1 s
        ({}, "true", "stl-independent-of-robot"),
        ({}, "always[0.02,0.08](in(Kitchen))", "stl-independent-of-robot"),
    ],
)
def test_t3_plan_and_the_api_refuse_a_request_with_the_same_reason_under_one_environment(monkeypatch, tmp_path, settings, stl, kind):
    env = _environment(monkeypatch, tmp_path, **settings)
    configuration = load_configuration()  # what `t3 serve` would read here
    with live_server(configuration.service, llm_settings=configuration.llm) as live, live.client() as http:
        refused = assert_problem(http.post("/plans", json={"scenario": "household", "stl": stl, "backend": "solver"}), 422, kind)
    done = _t3_plan(env, stl)
    assert done.returncode == 2, done.stdout
    assert done.stderr == f"error: {refused['detail']}\n"
    assert done.stdout == ""  # refused before planning: no plan document


def test_t3_plan_fails_a_plan_whose_trajectory_is_over_the_sample_cap_as_the_worker_does(monkeypatch, tmp_path):
    # an open window looks 0 s ahead: only the plan itself can tell how long the trajectory gets
    done = _t3_plan(_environment(monkeypatch, tmp_path, T3_MAX_TRAJECTORY_SAMPLES="10"), "eventually in(Kitchen)")
    assert done.returncode == 1, done.stderr
    plan = json.loads(done.stdout)
    assert (plan["status"], plan["trajectory"], plan["rho"]) == ("failed", None, None)
    cap = re.fullmatch(
        r"the trajectory has (\d+) samples, more than this service stores \(10, T3_MAX_TRAJECTORY_SAMPLES\); "
        r"shorten the formula's time bounds", plan["reason"],
    )
    assert cap is not None and int(cap[1]) > 10, plan["reason"]


def test_t3_plan_lowers_the_budgets_it_does_not_name_to_the_operators_maxima(monkeypatch, tmp_path):
    """Issue 25 item 8: a maximum below a default (600 s, 3 tries) no longer refuses a request naming no budgets."""
    env = _environment(monkeypatch, tmp_path, T3_MAX_DEADLINE_S="30", T3_MAX_STAGE_TRIES="1")
    done = _t3_plan(env, KITCHEN)
    assert done.returncode == 0, done.stderr
    assert "more than this service allows" not in done.stderr


def test_t3_plan_reuses_the_controllers_cached_in_the_configured_data_folder(monkeypatch, tmp_path):
    env = _environment(monkeypatch, tmp_path)
    robot = load_scenario("household").robot.kinematics()
    key = robot_model_key(robot, load_case_library(robot))
    FileControllerCache(tmp_path / "data" / "controllers").put(
        CachedController(key=key, code=reference_code(), robot=robot, source="reference", cases_passed=1, min_rho=0.1)
    )
    done = _t3_plan(env, KITCHEN)
    assert done.returncode == 0, done.stderr
    controllers = [attempt for attempt in json.loads(done.stdout)["data"] if attempt["stage"] == "controller"]
    assert [attempt["backend"] for attempt in controllers] == ["cache"], controllers
