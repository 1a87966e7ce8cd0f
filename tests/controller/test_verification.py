"""Motional verification of whole controllers against the hand-written case file (pinned), whose cases
record the bugs they were written for; the generated library is tested in test_generated_cases.py."""

import math

import pytest

from app.robot import RobotKinematics, reference_code
from app.controller import drive_plan, list_case_libraries, motional_verification
from app.domain import Pose, TimedWaypoint
from app.stl import parse


@pytest.mark.parametrize("library", list_case_libraries(), ids=lambda lib: lib.path.name)
def test_reference_controller_passes_every_case(library, sandbox_settings):
    report = motional_verification(reference_code(), library, sandbox_settings)
    failures = {case.case: case.explanation for case in report.cases if case.verdict != "pass"}
    assert failures == {}
    assert report.verdict == "pass"
    assert len(report.cases) == len(library.cases)
    assert report.rho > 0
    assert "seccomp" in report.isolation


def test_sign_error_in_w_fails_and_names_case_and_clause(file_library, controller_code, sandbox_settings):
    report = motional_verification(controller_code("sign_error_w"), file_library, sandbox_settings)
    assert report.verdict == "fail"
    verdicts = {case.case: case for case in report.cases}
    assert verdicts["facing_away_start"].verdict == "fail"
    assert verdicts["facing_away_start"].rho < -1
    feedback = report.feedback()
    assert feedback.startswith("Motional verification failed on ")
    assert "Case facing_away_start (starts facing the opposite way" in feedback
    assert "eventually[0, 1.9] (x > 7.75 and x < 8.25 and y > 4.75 and y < 5.25) fails" in feedback
    assert "robot at (" in feedback


def test_ignoring_deadlines_fails_the_dwell_and_deadline_cases(file_library, controller_code, sandbox_settings):
    report = motional_verification(controller_code("ignores_deadlines"), file_library, sandbox_settings)
    verdicts = {case.case: case for case in report.cases}
    assert report.verdict == "fail"
    for name in ("dwell_at_point", "wait_at_start", "tight_deadline_straight", "long_leg_full_speed"):
        assert verdicts[name].verdict == "fail", name
    assert "always[1.5, 4] (x > 3.75 and x < 4.25 and y > 0.75 and y < 1.25) fails" in verdicts["dwell_at_point"].explanation
    assert verdicts["right_angle_turn"].verdict == "pass"  # a loose schedule it meets anyway


def test_the_basic_controller_without_pre_turning_misses_tight_deadlines(file_library, controller_code, sandbox_settings):
    report = motional_verification(controller_code("naive"), file_library, sandbox_settings)
    failed = {case.case for case in report.cases if case.verdict != "pass"}
    assert failed == {"tight_deadline_after_turn", "reversal_shuttle"}


def _longest_full_turn_near(trajectory, point, w_max, radius=0.15):
    """Longest stretch (s) the robot turns at w_max while moving within `radius` of `point`."""
    longest = run = 0.0
    for a, b in zip(trajectory, trajectory[1:]):
        near = math.hypot(a.x - point[0], a.y - point[1]) <= radius
        run = run + (b.t - a.t) if near and abs(a.w) >= w_max - 1e-9 and a.v > 0 else 0.0
        longest = max(longest, run)
    return longest


def test_circling_a_corner_waypoint_fails_the_corner_cases(file_library, controller_code, sandbox_settings):
    """The reference controller before its corner fix orbited a waypoint it reached at an angle."""
    circling = motional_verification(controller_code("circles_at_corners"), file_library, sandbox_settings)
    failed = {case.case for case in circling.cases if case.verdict != "pass"}
    assert failed == {"corner_120_at_speed", "chip_door_corner"}  # no other case catches it
    verdicts = {case.case: case for case in circling.cases}
    corner = verdicts["corner_120_at_speed"]
    assert corner.rho < -1
    assert "eventually[1.7, 3] (x > 1.75 and x < 2.25 and y > 1.45 and y < 1.95) fails everywhere" in corner.explanation
    assert "eventually[1.2, 2.6] (x > 1.25 and x < 1.75 and y > 2.75 and y < 3.25) fails" in verdicts["chip_door_corner"].explanation
    w_max = file_library.robot.w_max
    assert _longest_full_turn_near(corner.trajectory, (4.4, 1.7), w_max) >= 0.5  # the orbit itself
    assert _longest_full_turn_near(verdicts["chip_door_corner"].trajectory, (2.8, 0.5), w_max) >= 0.5

    reference = motional_verification(reference_code(), file_library, sandbox_settings)
    fixed = {case.case: case for case in reference.cases}
    for name, corner_point in (("corner_120_at_speed", (4.4, 1.7)), ("chip_door_corner", (2.8, 0.5))):
        assert fixed[name].verdict == "pass", fixed[name].explanation
        assert _longest_full_turn_near(fixed[name].trajectory, corner_point, w_max) <= 0.2, name


def test_division_by_zero_is_an_error_with_the_line_and_time(file_library, controller_code, sandbox_settings):
    report = motional_verification(controller_code("divides_by_zero"), file_library, sandbox_settings)
    assert report.verdict == "error"
    verdicts = {case.case: case for case in report.cases}
    wait = verdicts["wait_at_start"]
    assert wait.verdict == "error"
    assert wait.reason == (
        "the controller raised ZeroDivisionError at line 17 "
        "(`heading = math.atan2(dy / distance, dx / distance)`) at t = 0 s: float division by zero"
    )
    feedback = report.feedback()
    assert feedback.count("ZeroDivisionError at line 17") == 1  # named once, with the other cases it hit
    assert "    The same error in 12 more cases: long_diagonal_full_speed, right_angle_turn," in feedback


def test_syntax_error_stops_before_the_sandbox(file_library, controller_code, sandbox_settings):
    report = motional_verification(controller_code("syntax_error"), file_library, sandbox_settings)
    assert report.verdict == "error"
    assert report.cases == []
    assert report.isolation == ""
    assert report.feedback() == "Syntax verification failed:\n- line 13, column 25: SyntaxError: expected ':' in `if not waypoints`"


def test_a_controller_that_fails_to_load_reports_the_line(file_library, sandbox_settings):
    code = "import math\nLIMIT = math.sqrt(-1)\nclass Controller:\n    def __init__(self, v_max, w_max, dt): pass\n    def control(self, state, t, waypoints): return 0, 0\n"
    report = motional_verification(code, file_library, sandbox_settings)
    assert report.verdict == "error"
    assert report.feedback() == (
        "The controller module failed to load: ValueError at line 2 (`LIMIT = math.sqrt(-1)`): math domain error"
    )


def test_final_trajectory_checks_the_plan_spec_on_our_simulation(sandbox_settings):
    robot = RobotKinematics(dt=0.1, v_max=3.0, w_max=5.0)
    waypoints = [TimedWaypoint(x=4, y=3, t=1.5), TimedWaypoint(x=4, y=3, t=3.0), TimedWaypoint(x=4, y=6, t=4.5)]
    spec = parse("always[1.5, 3] (x > 3.8 and x < 4.2 and y > 2.8 and y < 3.2) and eventually[4, 5] (y > 5.8)")
    check = drive_plan(reference_code(), robot, Pose(x=1, y=3, theta=0), waypoints, spec, sandbox_settings)
    assert check.verdict == "pass"
    assert check.rho > 0
    assert check.trajectory[0].t == 0 and check.trajectory[-1].t == pytest.approx(5.5)
    assert not check.flags.any

    too_early = parse("eventually[0, 1] (x > 3.8 and x < 4.2 and y > 2.8 and y < 3.2)")
    check = drive_plan(reference_code(), robot, Pose(x=1, y=3, theta=0), waypoints, too_early, sandbox_settings)
    assert check.verdict == "fail"
    assert check.rho < 0
    assert check.explanation.startswith("violated")
    assert "eventually[0, 1]" in check.explanation


def test_a_controller_that_hangs_is_killed_and_reported_on_the_case_it_hung(file_library):
    from app.controller import SandboxSettings

    code = (
        "class Controller:\n"
        "    def __init__(self, v_max, w_max, dt):\n        self.calls = 0\n"
        "    def control(self, state, t, waypoints):\n"
        "        if waypoints[-1][2] > 5.9:\n            while True:\n                pass\n"
        "        return 0.0, 0.0\n"
    )
    report = motional_verification(code, file_library, SandboxSettings(wall_s=1.0))
    assert report.verdict == "error"
    verdicts = {case.case: case for case in report.cases}
    assert verdicts["long_leg_full_speed"].verdict == "fail"  # ran, stood still
    assert verdicts["zigzag"].reason == "timed out: the controller did not finish within the 1 s wall-clock limit (killed)"
    after = [case for case in report.cases[[c.case for c in report.cases].index("zigzag") + 1:]]
    assert after and {case.reason for case in after} == {"not run (the sandbox had stopped)"}


def test_the_reference_lands_on_a_corner_it_reaches_askew_without_circling_it(sandbox_settings):
    # A chip door corner: the robot comes in fast at (5, 1) with a heading error, early, and must hold there.
    robot = RobotKinematics(dt=0.1, v_max=3.0, w_max=5.0)
    waypoints = [TimedWaypoint(x=5, y=1, t=0.975), TimedWaypoint(x=5, y=1, t=2.6), TimedWaypoint(x=3, y=3, t=5.075)]
    at_corner = parse("eventually[0, 0.8] (x > 4.98 and x < 5.02 and y > 0.98 and y < 1.02)")
    check = drive_plan(
        reference_code(), robot, Pose(x=4.5, y=2, theta=0), waypoints, at_corner, sandbox_settings, tail_s=0.0
    )
    assert check.verdict == "pass", check.explanation
    # While close to the corner and not on it, the robot turns little (circling it turned ~3 rad).
    turned = sum(
        abs(s.w) * robot.dt for s in check.trajectory if s.v > 0 and 0.02 < math.hypot(s.x - 5, s.y - 1) < 0.3
    )
    assert turned < 0.6


def test_the_reference_does_not_chase_back_a_due_waypoint_it_has_just_passed(sandbox_settings):
    robot = RobotKinematics(dt=0.1, v_max=3.0, w_max=5.0)
    waypoints = [TimedWaypoint(x=0, y=0, t=0.0), TimedWaypoint(x=3, y=0, t=1.2)]  # the first is 5 cm behind
    there_in_time = parse("eventually[0, 1.2] (x > 2.9 and x < 3.1 and y > -0.1 and y < 0.1)")
    check = drive_plan(
        reference_code(), robot, Pose(x=0.05, y=0, theta=0), waypoints, there_in_time, sandbox_settings
    )
    assert check.verdict == "pass", check.explanation
    assert min(s.x for s in check.trajectory) == pytest.approx(0.05)  # it never went back
