"""The robot: its kinematics type, the unicycle model our simulator steps, and the bundled reference controller.

`unicycle.py` and `reference_controller.py` are standard library only: the controller sandbox loads them
by path inside an isolated interpreter; the host imports the same files, so both step the same floats.
"""

from pathlib import Path

from app.robot.kinematics import RobotKinematics
from app.robot.reference_controller import Controller
from app.robot.unicycle import advance, clip, step_count

REFERENCE_CONTROLLER = Path(__file__).resolve().parent / "reference_controller.py"
UNICYCLE_MODULE = Path(__file__).resolve().parent / "unicycle.py"


def reference_code() -> str:
    """The source of the bundled reference controller."""
    return REFERENCE_CONTROLLER.read_text()


__all__ = [
    "REFERENCE_CONTROLLER",
    "UNICYCLE_MODULE",
    "Controller",
    "RobotKinematics",
    "advance",
    "clip",
    "reference_code",
    "step_count",
]
