import pytest

from app.controller import COVERAGE, CaseLibraryError, case_formula, list_case_libraries, load_case_file, load_case_library
from app.robot import RobotKinematics
from app.scenarios import list_scenarios
from app.stl import Signal, robustness


def test_every_case_library_has_at_least_12_cases_covering_every_situation():
    libraries = list_case_libraries()
    assert libraries
    for library in libraries:
        assert len(library.cases) >= 12, library.path
        covered = {tag for case in library.cases for tag in case.covers}
        assert covered == set(COVERAGE), f"{library.path.name} lacks {set(COVERAGE) - covered}"


def test_every_case_is_satisfied_by_its_own_timed_waypoint_path(library):
    """The straight-line timed path (what the time planner verifies) meets each case's spec: cases are fair."""
    for case in library.cases:
        path = [(0.0, case.start[0], case.start[1]), *((t, x, y) for x, y, t in case.waypoints)]
        signal = Signal.from_timed_waypoints(path, period=library.robot.dt)
        assert robustness(case_formula(case), signal) >= 0, case.name


def test_every_shipped_scenario_robot_has_a_case_library():
    for scenario in list_scenarios():
        assert load_case_library(scenario.robot).robot.matches(scenario.robot.kinematics())


def test_a_robot_without_a_library_gets_an_error_naming_the_libraries():
    with pytest.raises(CaseLibraryError) as raised:
        load_case_library(RobotKinematics(dt=0.1, v_max=1.0, w_max=2.0))
    assert "no controller case library for unicycle(dt=0.1 s, v_max=1 m/s, w_max=2 rad/s)" in str(raised.value)
    assert "unicycle.yaml" in str(raised.value)


def test_an_invalid_case_file_names_the_case_and_the_field(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text(
        "robot: {kind: unicycle, dt: 0.1, v_max: 3, w_max: 5}\n"
        "cases:\n"
        "  - {name: ok, start: [0, 0, 0], waypoints: [[1, 0, 1]], duration: 2, spec: 'x > 0'}\n"
        "  - {name: late, start: [0, 0, 0], waypoints: [[1, 0, 5]], duration: 2, spec: 'x > 0'}\n"
    )
    with pytest.raises(CaseLibraryError) as raised:
        load_case_file(path)
    assert str(raised.value) == (
        f"{path}: cases.case 'late': Value error, the duration 2 s ends before the last waypoint (t = 5 s)"
    )
