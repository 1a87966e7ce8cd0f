"""Issue 15, items 13-16: the sandbox's reading of results, the syntax filter's frame-attribute gap,
isolation without bubblewrap, and feedback for controllers that break the driver's reporting.

The hostile controllers reach the driver's globals through a traceback's frames (what the syntax
filter refuses now), so what is tested is the sandbox's own behaviour.
"""

import json
import os

import pytest

from app.robot import RobotKinematics
from app.controller import SandboxCase, SandboxSettings, run_in_sandbox, syntax_verification
from app.controller import sandbox

ROBOT = RobotKinematics(dt=0.1, v_max=3.0, w_max=5.0)
CASE = SandboxCase("straight", (0.0, 0.0, 0.0), ((1.0, 0.0, 1.0),), 1.0)
OFF = SandboxSettings(bubblewrap="off", wall_s=10.0)

DRIVER_GLOBALS = '''
def driver_globals():
    try:
        raise ValueError("where am I")
    except ValueError as exc:
        frame = exc.__traceback__.tb_frame
    while "emit" not in frame.f_globals:
        frame = frame.f_back
    return frame.f_globals

class Controller:
    def __init__(self, v_max, w_max, dt):
{body}

    def control(self, state, t, waypoints):
        return 0.0, 0.0
'''


def with_driver_globals(body: str) -> str:
    return DRIVER_GLOBALS.format(body="\n".join("        " + line for line in body.strip().splitlines()))


def test_a_huge_result_line_is_refused_while_it_is_read():
    pair = b"[0.0, 0.0], "
    code = with_driver_globals(f"""
line = b'{{"event": "case", "name": "straight", "controls": [' + {pair!r} * 3_000_000 + b'[0.0, 0.0]]}}\\n'
driver_globals()["os"].write(1, line)
""")
    result = run_in_sandbox(code, ROBOT, [CASE], OFF)
    assert result.stopped is not None and "result line of more than" in result.stopped, result.stopped
    cap = int(result.stopped.split("more than ")[1].split(" bytes")[0])
    assert cap < 200_000  # 10 steps of controls: a line this case can need, not 32 MB
    assert result.cases == []


def test_more_result_lines_than_cases_stop_the_reading():
    code = with_driver_globals("""
driver_globals()["os"].write(1, b'{"event": "load_error", "type": "X", "message": ""}\\n' * 3)
""")
    result = run_in_sandbox(code, ROBOT, [CASE], OFF)
    # the first line is read as a load error; the lines after it are not the host's concern
    assert result.load_error is not None and result.load_error.type == "X"


@pytest.mark.parametrize(
    "attribute_access",
    [
        "g.gi_frame.f_back.f_globals",
        "g.gi_frame",
        "exc_tb.tb_frame",
        "self.coroutine.cr_frame",
        "self.agen.ag_frame",
        "frame.f_back",
        "frame.f_globals['os']",
        "frame.f_builtins",
        "code.co_consts",
    ],
)
def test_the_syntax_filter_refuses_generator_frame_and_traceback_attributes(attribute_access):
    code = f"""
class Controller:
    def __init__(self, v_max, w_max, dt):
        g = x = frame = exc_tb = code = None
        self.leak = {attribute_access}

    def control(self, state, t, waypoints):
        return 0.0, 0.0
"""
    issues = syntax_verification(code)
    assert issues and all("interpreter-internal attribute" in issue.message for issue in issues), issues
    assert issues[0].line == 5


def test_the_syntax_filter_refuses_frame_attributes_read_by_a_match_pattern():
    code = """
class Controller:
    def __init__(self, v_max, w_max, dt):
        match (lambda: (yield))():
            case object(gi_frame=frame):
                self.frame = frame

    def control(self, state, t, waypoints):
        return 0.0, 0.0
"""
    issues = syntax_verification(code)
    assert [issue.message for issue in issues] == ["matching on the attribute 'gi_frame' is not allowed"]


def test_the_syntax_filter_still_accepts_ordinary_attribute_names():
    code = """
class Controller:
    def __init__(self, v_max, w_max, dt):
        self.f_gain = 1.0
        self.gain = 2.0

    def control(self, state, t, waypoints):
        return self.f_gain * self.gain, 0.0
"""
    assert syntax_verification(code) == []


def test_the_parent_processes_proc_entries_and_host_files_cannot_be_looked_up():
    code = with_driver_globals("""
os = driver_globals()["os"]
seen = []
for path in ("/proc/%d/cwd" % os.getppid(), "/proc/self/cwd"):
    try:
        seen.append(os.readlink(path))
    except OSError as exc:
        seen.append(type(exc).__name__)
for path in ("/etc/passwd", "/proc/%d" % os.getppid()):
    try:
        seen.append(os.stat(path).st_size)
    except OSError as exc:
        seen.append(type(exc).__name__)
raise RuntimeError("seen " + repr(seen))
""")
    result = run_in_sandbox(code, ROBOT, [CASE], OFF)
    message = result.cases[0].error.message
    assert message == "seen " + repr(["PermissionError"] * 4), message
    assert os.getcwd() not in message


def test_isolation_level_warns_without_bubblewrap(monkeypatch):
    assert sandbox.isolation_level("off")[0] == "seccomp+rlimits"
    assert "bubblewrap='off'" in sandbox.isolation_level("off")[1]
    monkeypatch.setenv("PATH", "/nonexistent")
    sandbox._probe_bubblewrap.cache_clear()
    try:
        level, warning = sandbox.isolation_level("auto")
        assert level == "seccomp+rlimits"
        assert "without bubblewrap (the `bwrap` program is not installed)" in warning
        assert sandbox.isolation_level("require")[0] == "unavailable"
    finally:
        sandbox._probe_bubblewrap.cache_clear()


def test_an_exception_whose_str_raises_is_reported_as_feedback():
    code = """
class Unprintable(Exception):
    def __str__(self):
        raise RuntimeError("no message for you")

class Controller:
    def __init__(self, v_max, w_max, dt):
        pass

    def control(self, state, t, waypoints):
        raise Unprintable()
"""
    result = run_in_sandbox(code, ROBOT, [CASE], OFF)
    assert result.stopped is None, result.stopped
    error = result.cases[0].error
    assert (error.type, error.line) == ("Unprintable", 11)
    assert error.message == "(the exception's message could not be shown: its __str__ raised RuntimeError)"


def test_an_unprintable_exception_at_load_is_reported_as_feedback():
    code = """
class Unprintable(Exception):
    def __str__(self):
        raise RuntimeError("no")

raise Unprintable()
"""
    result = run_in_sandbox(code, ROBOT, [CASE], OFF)
    assert (result.load_error.type, result.load_error.line) == ("Unprintable", 6)


def test_a_patched_builtins_isinstance_does_not_break_the_drivers_reporting():
    code = with_driver_globals("""
def refuse(*args):
    raise RuntimeError("patched isinstance")
driver_globals()["builtins"].isinstance = refuse
""")
    result = run_in_sandbox(code, ROBOT, [CASE], OFF)
    assert result.stopped is None, result.stopped
    assert result.cases[0].error is None and len(result.cases[0].controls) == 10


@pytest.mark.parametrize("name", ["__loader__", "__spec__"])
def test_the_controller_runs_without_the_builtins_loader_and_spec(name):
    """Issue 25 item 15: past the filter, `__loader__.load_module('posix')` reached os without an import."""
    code = f"""
LOADER = {name}

class Controller:
    def __init__(self, v_max, w_max, dt):
        pass

    def control(self, state, t, waypoints):
        return 0.0, 0.0
"""
    result = run_in_sandbox(code, ROBOT, [CASE], OFF)
    assert result.load_error is not None and result.load_error.type == "NameError", result
    assert name in result.load_error.message


def test_the_controller_still_imports_math_and_defines_classes_without_them():
    code = """
import math

class Controller:
    def __init__(self, v_max, w_max, dt):
        self.v = min(v_max, math.sqrt(1.0))

    def control(self, state, t, waypoints):
        return self.v, 0.0
"""
    result = run_in_sandbox(code, ROBOT, [CASE], OFF)
    assert result.load_error is None and result.cases[0].error is None, result
    assert result.cases[0].controls[0] == (1.0, 0.0)


@pytest.mark.parametrize("name", ["loader_posix", "spec_loader", "format_walk", "template_built_at_run_time"])
def test_t3_controller_verify_refuses_each_bypass_before_running_it(tmp_path, name):
    from typer.testing import CliRunner

    from app.controller.cli import controller_cli
    from tests.controller.test_syntax import BYPASSES, controller_doing

    expression, message = BYPASSES[name]
    path = tmp_path / "controller.py"
    path.write_text(controller_doing(expression))
    result = CliRunner().invoke(controller_cli, ["verify", str(path), "--json"])
    assert result.exit_code == 1, result.output
    report = json.loads(result.output)
    assert report["verdict"] == "error" and report["cases"] == []
    assert any(message in issue for issue in report["syntax_issues"]), report["syntax_issues"]
