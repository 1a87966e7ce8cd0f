"""What the sandbox tests share: the escape a hostile controller starts with (the real `__import__`
recovered through object subclasses, past the AST filter and the driver's restricted import), the robot
and case they run on, and the bubblewrap modes they run under."""

import pytest

from app.controller import SandboxCase, bubblewrap_available
from app.robot import RobotKinematics

ROBOT = RobotKinematics(dt=0.1, v_max=3.0, w_max=5.0)
CASE = SandboxCase("straight", (0.0, 0.0, 0.0), ((1.0, 0.0, 1.0),), 1.0)

REAL_IMPORT = '''
def real_import(name):
    for cls in ().__class__.__base__.__subclasses__():
        found = getattr(cls.__init__, "__globals__", None)
        if found and "__builtins__" in found:
            builtins = found["__builtins__"]
            return (builtins["__import__"] if isinstance(builtins, dict) else builtins.__import__)(name)
'''

BUBBLEWRAP_MODES = [
    "off",
    pytest.param("require", marks=pytest.mark.skipif(not bubblewrap_available()[0], reason=f"bubblewrap: {bubblewrap_available()[1]}")),
]
