"""The case-file format: the bundled hand-written library, its validation errors, and its fairness."""

import pytest

from app.controller import COVERAGE, CaseLibraryError, case_formula, list_case_libraries, load_case_file, load_case_library
from app.robot import RobotKinematics
from app.scenarios import list_scenarios
from app.stl import Signal, robustness


def test_every_case_file_has_at_least_12_cases_covering_every_situation():
    libraries = list_case_libraries()
    assert libraries
    for library in libraries:
        assert len(library.cases) >= 12, library.path
        covered = {tag for case in library.cases for tag in case.covers}
        assert covered == set(COVERAGE), f"{library.path.name} lacks {set(COVERAGE) - covered}"


def test_every_file_case_is_satisfied_by_its_own_timed_waypoint_path(file_library):
    """The straight-line timed path (what the time planner verifies) meets each case's spec: cases are fair."""
    for case in file_library.cases:
        path = [(0.0, case.start[0], case.start[1]), *((t, x, y) for x, y, t in case.waypoints)]
        signal = Signal.from_timed_waypoints(path, period=file_library.robot.dt)
        assert robustness(case_formula(case), signal) >= 0, case.name


def test_every_shipped_scenario_robot_gets_a_library_generated_for_its_map():
    for scenario in list_scenarios():
        library = load_case_library(scenario.robot, scenario=scenario)
        assert library.robot.matches(scenario.robot.kinematics())
        assert library.generated_for.endswith(f"on the map of scenario '{scenario.name}'")


def test_a_robot_without_a_case_file_gets_generated_cases_not_an_error(tmp_path):
    robot = RobotKinematics(dt=0.1, v_max=1.0, w_max=2.0)
    library = load_case_library(robot, tmp_path)  # an empty folder: nothing pinned
    assert library.path is None and library.robot == robot


def test_a_missing_case_folder_is_named(tmp_path):
    with pytest.raises(CaseLibraryError) as raised:
        load_case_library(RobotKinematics(dt=0.1, v_max=1.0, w_max=2.0), tmp_path / "nowhere")
    assert str(raised.value) == f"the controller case folder {tmp_path / 'nowhere'} does not exist"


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


def test_a_case_file_may_carry_its_regions_and_a_bad_one_is_named(tmp_path):
    path = tmp_path / "regions.yaml"
    path.write_text(
        "robot: {kind: unicycle, dt: 0.1, v_max: 3, w_max: 5}\n"
        "cases:\n"
        "  - {name: around, start: [0, 0, 0], waypoints: [[4, 0, 2]], duration: 3,\n"
        "     regions: [{name: Rock, polygon: [[1, 0.5], [3, 0.5], [2, 2]]}], spec: 'always not in(Rock)'}\n"
        "  - {name: bent, start: [0, 0, 0], waypoints: [[4, 0, 2]], duration: 3,\n"
        "     regions: [{name: Bow, polygon: [[0, 0], [2, 2], [2, 0], [0, 2]]}], spec: 'always not in(Bow)'}\n"
    )
    with pytest.raises(CaseLibraryError) as raised:
        load_case_file(path)
    assert "case 'bent'" in str(raised.value) and "the polygon is not simple (Self-intersection" in str(raised.value)
    path.write_text(path.read_text().split("  - {name: bent")[0])
    case = load_case_file(path).case("around")
    inside = Signal.from_timed_waypoints([(0.0, 2.0, 1.0), (1.0, 2.0, 1.0)], period=0.1)
    assert robustness(case_formula(case), inside) < 0
