"""Fixtures for the controller stage: the unicycle case library, controller files, sandbox settings."""

from pathlib import Path

import pytest

from app.robot import RobotKinematics
from app.controller import SandboxSettings, load_case_library

CONTROLLERS = Path(__file__).parent / "controllers"
HOUSEHOLD_ROBOT = RobotKinematics(dt=0.1, v_max=3.0, w_max=5.0)


@pytest.fixture(scope="session")
def library():
    return load_case_library(HOUSEHOLD_ROBOT)


@pytest.fixture
def controller_code():
    def read(name: str) -> str:
        return (CONTROLLERS / f"{name}.py").read_text()

    return read


@pytest.fixture
def sandbox_settings():
    return SandboxSettings(wall_s=10.0)
