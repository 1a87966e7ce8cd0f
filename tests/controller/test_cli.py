"""`t3 controller verify`: through the real `t3` entry point (a subprocess) and typer's runner."""

import json
import re
import subprocess
import sys
from pathlib import Path

import yaml
from typer.testing import CliRunner

from app.controller import BUNDLED_CASES_FOLDER
from app.controller.cli import controller_cli

from .conftest import WAREHOUSE

CONTROLLERS = Path(__file__).parent / "controllers"
runner = CliRunner()


def test_t3_controller_verify_reference_passes_every_case_and_exits_0():
    done = subprocess.run(
        [sys.executable, "-m", "app", "controller", "verify", "--reference", "--json"],
        capture_output=True, text=True, timeout=120,
    )
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert report["verdict"] == "pass"
    assert len(report["cases"]) >= 12
    assert {case["verdict"] for case in report["cases"]} == {"pass"}


def test_verify_a_wrong_controller_prints_each_case_and_exits_1():
    result = runner.invoke(controller_cli, ["verify", str(CONTROLLERS / "ignores_deadlines.py"), "--robot", "chip"], env={"COLUMNS": "250"})
    assert result.exit_code == 1, result.output
    assert "cases generated for unicycle(dt=0.1 s, v_max=3 m/s, w_max=5 rad/s) on the map of scenario 'chip'" in result.output
    assert "dwell_at_point" in result.output and "map_obstacle_pass" in result.output
    assert "fails" in result.output
    assert re.search(r"fail: \d+/18 cases passed", result.output)


def test_verify_with_pinned_cases_uses_the_matching_file():
    result = runner.invoke(
        controller_cli,
        ["verify", str(CONTROLLERS / "ignores_deadlines.py"), "--robot", "chip", "--cases", str(BUNDLED_CASES_FOLDER)],
        env={"COLUMNS": "250"},
    )
    assert result.exit_code == 1, result.output
    assert "pinned cases from unicycle.yaml" in result.output
    assert "always[1.5, 4] (x > 3.75 and x < 4.25 and y > 0.75 and y < 1.25) fails" in result.output
    assert "fail: 7/20 cases passed" in result.output  # it passes neither corner case either


def test_verify_for_a_user_scenario_file_with_another_robot(tmp_path):
    """A map and robot no built-in scenario has: the cases are generated for them (no case file exists)."""
    path = tmp_path / "warehouse_test.yaml"
    path.write_text(yaml.safe_dump(WAREHOUSE))
    done = subprocess.run(
        [sys.executable, "-m", "app", "controller", "verify", "--reference", "--scenario-file", str(path), "--json"],
        capture_output=True, text=True, timeout=120,
    )
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert report["verdict"] == "pass"
    assert report["robot"] == {"kind": "unicycle", "dt": 0.1, "v_max": 1.5, "w_max": 2.0}
    assert report["library"] == (
        "cases generated for unicycle(dt=0.1 s, v_max=1.5 m/s, w_max=2 rad/s) on the map of scenario 'warehouse_test'"
    )
    assert {"map_obstacle_pass", "map_obstacle_corner"} <= {case["case"] for case in report["cases"]}


def test_verify_json_reports_the_syntax_error_line():
    result = runner.invoke(controller_cli, ["verify", str(CONTROLLERS / "syntax_error.py"), "--json"])
    assert result.exit_code == 1
    report = json.loads(result.output)
    assert report["verdict"] == "error"
    assert report["syntax_issues"] == ["line 13, column 25: SyntaxError: expected ':' in `if not waypoints`"]


def test_verify_needs_exactly_one_of_file_and_reference():
    result = runner.invoke(controller_cli, ["verify"])
    assert result.exit_code == 2
    assert "give a controller FILE or --reference" in result.output


def test_verify_an_unknown_robot_scenario_says_so():
    result = runner.invoke(controller_cli, ["verify", "--reference", "--robot", "houshold"])
    assert result.exit_code == 2
    assert "unknown scenario 'houshold'" in result.output
    assert "household" in result.output


def test_verify_for_a_robot_past_the_library_bounds_says_which_bound(tmp_path):
    path = tmp_path / "fine_steps.yaml"
    path.write_text(yaml.safe_dump({**WAREHOUSE, "name": "fine_steps", "robot": {**WAREHOUSE["robot"], "dt": 0.0005}}))
    result = runner.invoke(controller_cli, ["verify", "--reference", "--scenario-file", str(path)])
    assert result.exit_code == 2
    assert "error: the generated cases for unicycle(dt=0.0005 s, v_max=1.5 m/s, w_max=2 rad/s) would take" in result.output
    assert "more than the 50,000 a case library may" in result.output
