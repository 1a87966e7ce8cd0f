"""Fixtures for the controller stage: case libraries (generated and the bundled file), controller files,
sandbox settings, and a map none of the built-in scenarios resembles."""

from pathlib import Path

import pytest
import yaml

from app.controller import BUNDLED_CASES_FOLDER, SandboxSettings, load_case_file, load_case_library
from app.robot import RobotKinematics
from app.scenarios import load_scenario_file

CONTROLLERS = Path(__file__).parent / "controllers"
HOUSEHOLD_ROBOT = RobotKinematics(dt=0.1, v_max=3.0, w_max=5.0)

# A 14 m x 9 m warehouse: a polygonal pallet stack, racks as walls, a narrow aisle; a slower robot.
WAREHOUSE = {
    "name": "warehouse_test",
    "title": "Warehouse (controller tests)",
    "bounds": [0, 14, 0, 9],
    "robot": {"kind": "unicycle", "dt": 0.1, "v_max": 1.5, "w_max": 2.0, "start": {"x": 1, "y": 1, "theta": 0}},
    "regions": [
        {"name": "Pallets", "kind": "obstacle", "colour": "brown", "polygon": [[5, 3], [8, 2.5], [8.5, 5], [6, 5.5]]},
        {"name": "RackA", "kind": "wall", "colour": "gray", "box": [2, 12, 7, 7.4]},
        {"name": "RackB", "kind": "wall", "colour": "gray", "box": [10, 10.4, 0, 5]},
        {"name": "Dock", "kind": "goal", "colour": "green", "box": [12, 13.5, 1, 2.5]},
    ],
}


@pytest.fixture(scope="session")
def library():
    """The generated library of the built-in robot (map-free)."""
    return load_case_library(HOUSEHOLD_ROBOT)


@pytest.fixture(scope="session")
def file_library():
    """The hand-written cases for the built-in robot, as an operator pins them."""
    return load_case_file(BUNDLED_CASES_FOLDER / "unicycle.yaml")


@pytest.fixture(scope="session")
def warehouse(tmp_path_factory):
    path = tmp_path_factory.mktemp("scenarios") / "warehouse_test.yaml"
    path.write_text(yaml.safe_dump(WAREHOUSE))
    return load_scenario_file(path)


@pytest.fixture
def controller_code():
    def read(name: str) -> str:
        return (CONTROLLERS / f"{name}.py").read_text()

    return read


@pytest.fixture
def sandbox_settings():
    return SandboxSettings(wall_s=10.0)
