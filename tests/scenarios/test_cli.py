import json
import os
import subprocess
import sys

import pytest

from tests.utils.paths import REPO_ROOT
from tests.utils.scenario_files import VALID


def _t3(*args, env=None):
    return subprocess.run([sys.executable, "-m", "app", "scenarios", *args], capture_output=True, text=True,
                          timeout=60, cwd=REPO_ROOT, env={**os.environ, **(env or {})})


def test_t3_scenarios_lists_the_scenarios_as_json():
    result = _t3("--json")
    assert result.returncode == 0, result.stderr
    listed = json.loads(result.stdout)
    assert [s["name"] for s in listed] == ["chip", "household", "navigation"]
    assert listed[0]["rules"] == 6 and listed[1]["regions"] == 8


def test_t3_scenarios_shows_one_with_regions_robot_and_rules():
    result = _t3("navigation")
    assert result.returncode == 0, result.stderr
    for word in ("O7", "(7.5, 10, 8.2, 8.6)", "charger", "charge_before_goals", "v_max 3 m/s"):
        assert word in result.stdout
    shown = json.loads(_t3("chip", "--json").stdout)
    assert shown["robot"]["start"] == {"x": 4.5, "y": 2.0, "theta": 0.0}
    assert {"name": "door1", "kind": "door", "colour": "red", "box": {"x_min": 1.9, "x_max": 2.1, "y_min": 0.0, "y_max": 1.0}} in shown["regions"]


def test_t3_scenarios_unknown_name_exits_2_with_a_suggestion():
    result = _t3("naviagtion")
    assert result.returncode == 2
    assert "unknown scenario 'naviagtion'. Did you mean 'navigation'?" in result.stderr


def test_t3_scenarios_reads_the_folder_setting(scenario_folder):
    scenario_folder(VALID)
    result = _t3("--json", env={"T3_SCENARIOS_DIR": str(scenario_folder.folder)})
    assert result.returncode == 0, result.stderr
    assert [s["name"] for s in json.loads(result.stdout)] == ["lab"]


@pytest.mark.slow
def test_t3_scenarios_tables_say_the_order_of_a_box(tmp_path):
    wide = {"COLUMNS": "200"}
    listed = _t3(env=wide)
    assert listed.returncode == 0, listed.stderr
    assert "bounds (x_min, x_max, y_min, y_max)" in listed.stdout
    shown = _t3("chip", env=wide)
    assert "shape: box (x_min, x_max, y_min, y_max) or polygon [(x, y), ...]" in shown.stdout
    assert "bounds (x_min, x_max, y_min, y_max) (0, 8, 0, 8)" in shown.stdout
