"""The generated case library: every robot the schema admits and any map get the typical cases, feasible,
fair, deterministic and bounded; the reference controller passes them and wrong controllers do not."""

import math
import re

import pytest
import shapely

from app.controller import (
    BUNDLED_CASES_FOLDER,
    COVERAGE,
    MAX_LIBRARY_STEPS,
    CaseLibraryError,
    CaseMap,
    case_formula,
    generate_case_library,
    load_case_library,
    motional_verification,
    robot_model_key,
)
from app.robot import RobotKinematics, reference_code
from app.scenarios import load_scenario
from app.stl import Signal, robustness

from .conftest import HOUSEHOLD_ROBOT

INVENTED_ROBOTS = [
    RobotKinematics(dt=0.1, v_max=0.5, w_max=1.0),
    RobotKinematics(dt=0.1, v_max=1.5, w_max=2.0),
    RobotKinematics(dt=0.1, v_max=4.0, w_max=6.0),
    RobotKinematics(dt=0.05, v_max=3.0, w_max=5.0),
    RobotKinematics(dt=0.2, v_max=3.0, w_max=5.0),
]
ROBOTS = [HOUSEHOLD_ROBOT, *INVENTED_ROBOTS]
# Limits the generator was not tuned on (slow, coarse, fast and slow-turning, fast-turning).
MORE_ROBOTS = [
    RobotKinematics(dt=0.02, v_max=0.2, w_max=0.5),
    RobotKinematics(dt=0.5, v_max=10.0, w_max=3.0),
    RobotKinematics(dt=1.0, v_max=2.0, w_max=20.0),
    RobotKinematics(dt=0.1, v_max=25.0, w_max=1.0),
]


def _robot_id(robot):
    return f"dt{robot.dt:g}-v{robot.v_max:g}-w{robot.w_max:g}"


def _maps(warehouse):
    return [None, CaseMap.of(warehouse), CaseMap.of(load_scenario("chip")), CaseMap.of(load_scenario("navigation"))]


@pytest.mark.parametrize("robot", ROBOTS + MORE_ROBOTS, ids=_robot_id)
def test_the_reference_controller_passes_the_generated_cases_map_free_and_on_a_warehouse(robot, warehouse, sandbox_settings):
    for case_map in (None, CaseMap.of(warehouse)):
        library = generate_case_library(robot, case_map)
        report = motional_verification(reference_code(), library, sandbox_settings)
        failures = {case.case: case.explanation for case in report.cases if case.verdict != "pass"}
        assert failures == {}, (robot.describe(), case_map and case_map.name)
        assert len(report.cases) == len(library.cases)


def test_the_reference_controller_passes_the_built_in_robot_on_each_built_in_map(sandbox_settings):
    for name in ("household", "chip", "navigation"):
        scenario = load_scenario(name)
        report = motional_verification(reference_code(), load_case_library(scenario.robot, scenario=scenario), sandbox_settings)
        assert report.verdict == "pass", (name, report.feedback())


@pytest.mark.parametrize("robot", ROBOTS + MORE_ROBOTS, ids=_robot_id)
def test_every_generated_library_covers_every_situation_within_its_bounds(robot, warehouse):
    for case_map in _maps(warehouse):
        library = generate_case_library(robot, case_map)
        covered = {tag for case in library.cases for tag in case.covers}
        assert covered == set(COVERAGE)
        assert 16 <= len(library.cases) <= 18
        assert sum(math.ceil(case.duration / robot.dt) for case in library.cases) <= MAX_LIBRARY_STEPS
        assert library.robot == robot.kinematics()


def _legs(case):
    points = [(case.start[0], case.start[1], 0.0), *case.waypoints]
    heading = case.start[2]
    for (x0, y0, t0), (x1, y1, t1) in zip(points, points[1:]):
        distance = math.hypot(x1 - x0, y1 - y0)
        turn = 0.0
        if distance > 0:
            direction = math.atan2(y1 - y0, x1 - x0)
            turn = abs((direction - heading + math.pi) % (2 * math.pi) - math.pi)
            heading = direction
        yield distance, turn, t1 - t0


@pytest.mark.parametrize("robot", ROBOTS + MORE_ROBOTS, ids=_robot_id)
def test_generated_timings_are_feasible_with_the_stated_margin(robot, warehouse):
    """No leg asks for more than full speed plus a step; the whole chain gives at least the time to turn in place
    and drive at full speed plus 2 dt; the description states the margin."""
    for case_map in _maps(warehouse):
        for case in generate_case_library(robot, case_map).cases:
            chain = 0.0
            for distance, turn, seconds in _legs(case):
                assert distance == 0 or seconds >= distance / robot.v_max + robot.dt - 1e-9, case.name
                chain += turn / robot.w_max + distance / robot.v_max
            assert case.waypoints[-1][2] >= chain + 2 * robot.dt - 1e-6, case.name
            assert "s to spare on each leg)" in case.description


@pytest.mark.parametrize("robot", ROBOTS + MORE_ROBOTS, ids=_robot_id)
def test_every_generated_case_is_met_by_its_own_timed_waypoint_path(robot, warehouse):
    """The straight-line timed path (what the time planner verifies) meets each spec: the cases are fair."""
    for case_map in _maps(warehouse):
        for case in generate_case_library(robot, case_map).cases:
            path = [(0.0, case.start[0], case.start[1]), *((t, x, y) for x, y, t in case.waypoints)]
            signal = Signal.from_timed_waypoints(path, period=robot.dt)
            assert robustness(case_formula(case), signal) > 0, (robot.describe(), case.name)


def test_map_cases_run_in_the_maps_free_space_beside_its_obstacles(warehouse):
    library = load_case_library(warehouse.robot, scenario=warehouse)
    blocked = {region.name: region.geometry for region in warehouse.regions if region.kind in ("obstacle", "wall")}
    bounds = shapely.box(0, 0, 14, 9)
    for name in ("map_obstacle_pass", "map_obstacle_corner"):
        case = library.case(name)
        path = shapely.LineString([case.start[:2], *((x, y) for x, y, _ in case.waypoints)])
        assert bounds.contains(path)
        clearances = {region: path.distance(geometry) for region, geometry in blocked.items()}
        assert min(clearances.values()) > 0.05, (name, clearances)
        named = {region.name for region in case.regions}
        assert min(clearances, key=clearances.get) in named
        assert all(f"in({region})" in case.spec for region in named)
    assert {region.name for region in library.case("map_obstacle_corner").regions} >= {"Pallets"} or {
        region.name for region in library.case("map_obstacle_pass").regions} >= {"Pallets"}


def test_a_map_without_obstacles_gets_the_synthetic_obstacle_cases_only():
    library = load_case_library(HOUSEHOLD_ROBOT, scenario=load_scenario("household"))
    obstacle_cases = [case.name for case in library.cases if "obstacle" in case.covers]
    assert obstacle_cases == ["obstacle_corridor", "obstacle_inside_corner"]
    assert "in(" not in " ".join(case.spec for case in library.cases)


CORNER_CUTTER = """
import math


class Controller:
    def __init__(self, v_max, w_max, dt):
        self.v_max, self.w_max, self.dt = v_max, w_max, dt

    def control(self, state, t, waypoints):
        x, y, theta = state
        tx, ty, tt = waypoints[-1]
        distance = math.hypot(tx - x, ty - y)
        error = math.atan2(math.sin(math.atan2(ty - y, tx - x) - theta), math.cos(math.atan2(ty - y, tx - x) - theta))
        w = max(-self.w_max, min(self.w_max, error / self.dt))
        return min(self.v_max, distance / self.dt) * max(0.0, math.cos(error)), w
"""


def test_a_controller_that_cuts_corners_hits_the_maps_obstacle_and_is_told_which(warehouse, sandbox_settings):
    library = load_case_library(warehouse.robot, scenario=warehouse)
    report = motional_verification(CORNER_CUTTER, library, sandbox_settings)
    verdicts = {case.case: case for case in report.cases}
    corner = verdicts["map_obstacle_corner"]
    assert corner.verdict == "fail"
    regions = [region.name for region in library.case("map_obstacle_corner").regions]
    assert "always (not (" + " or ".join(f"in({name})" for name in regions) + ")) fails at t = " in corner.explanation
    assert "m inside Pallets" in corner.explanation
    assert verdicts["obstacle_inside_corner"].verdict == "fail"


@pytest.mark.parametrize("robot", INVENTED_ROBOTS[:2], ids=_robot_id)
def test_wrong_controllers_fail_generated_cases_with_the_case_and_clause(robot, controller_code, sandbox_settings):
    library = generate_case_library(robot)
    sign = motional_verification(controller_code("sign_error_w"), library, sandbox_settings)
    failed = {case.case: case for case in sign.cases if case.verdict == "fail"}
    assert {"facing_away_start", "right_angle_turn", "reversal"} <= set(failed)
    facing = library.case("facing_away_start")
    assert f"Case facing_away_start ({facing.description}; start " in sign.feedback()
    assert failed["facing_away_start"].rho < 0
    assert "fails" in failed["facing_away_start"].reason and "robot at (" in failed["facing_away_start"].reason

    late = motional_verification(controller_code("ignores_deadlines"), library, sandbox_settings)
    missed = {case.case: case for case in late.cases if case.verdict == "fail"}
    assert {"dwell_at_point", "wait_at_start", "long_leg_full_speed"} <= set(missed)
    dwell = re.search(r"always\[[^\]]+\] \([^)]*\)", library.case("dwell_at_point").spec)[0]  # its first always
    assert f"{dwell} fails" in missed["dwell_at_point"].reason

    crash = motional_verification(controller_code("divides_by_zero"), library, sandbox_settings)
    assert crash.verdict == "error"
    assert {case.case: case for case in crash.cases}["wait_at_start"].reason.startswith(
        "the controller raised ZeroDivisionError at line 17"
    )


@pytest.mark.parametrize("robot", [HOUSEHOLD_ROBOT, INVENTED_ROBOTS[1]], ids=_robot_id)
def test_the_basic_law_without_pre_turning_misses_the_tight_shuttle(robot, controller_code, sandbox_settings):
    """It turns onto the next leg only once a waypoint is due; a tight case gives later legs their share by distance."""
    library = generate_case_library(robot)
    report = motional_verification(controller_code("naive"), library, sandbox_settings)
    failed = {case.case: case for case in report.cases if case.verdict != "pass"}
    assert "reversal_shuttle" in failed
    assert set(failed) <= {case.name for case in library.cases if "tight_deadline" in case.covers} | {"reversal"}
    assert "fails everywhere in its window" in failed["reversal_shuttle"].reason


@pytest.mark.parametrize("robot", [HOUSEHOLD_ROBOT, INVENTED_ROBOTS[1]], ids=_robot_id)
def test_circling_a_corner_reached_at_speed_fails_the_generated_corner_case(robot, controller_code, sandbox_settings):
    """The reference before its corner fix orbited the short leg's end; the generated 120 degree corner catches it."""
    library = generate_case_library(robot)
    report = motional_verification(controller_code("circles_at_corners"), library, sandbox_settings)
    failed = {case.case: case for case in report.cases if case.verdict != "pass"}
    assert "corner_120_at_speed" in failed
    assert failed["corner_120_at_speed"].rho < -1
    assert "fails everywhere in its window" in failed["corner_120_at_speed"].reason


def test_generation_is_deterministic_and_cached_per_robot_and_map(warehouse):
    from app.controller.case_generator import _generated

    robot = RobotKinematics(dt=0.1, v_max=1.5, w_max=2.0)
    first = load_case_library(robot, scenario=warehouse)
    assert load_case_library(warehouse.robot, scenario=warehouse) is first  # same limits: the cached library
    _generated.cache_clear()
    again = load_case_library(robot, scenario=warehouse)
    assert again is not first and again == first
    assert load_case_library(robot).cases != first.cases  # another map, other cases


def test_a_changed_map_geometry_changes_the_cases_and_the_controller_key(warehouse):
    moved = warehouse.model_copy(update={"regions": [
        region.model_copy(update={"polygon": region.polygon.model_copy(update={"vertices": [(x + 0.5, y) for x, y in region.polygon.vertices]})})
        if region.name == "Pallets" else region for region in warehouse.regions
    ]})
    before = load_case_library(warehouse.robot, scenario=warehouse)
    after = load_case_library(warehouse.robot, scenario=moved)
    assert before.cases != after.cases
    assert robot_model_key(warehouse.robot, before) != robot_model_key(warehouse.robot, after)


def test_robots_whose_cases_would_not_fit_the_bounds_get_a_clear_error():
    with pytest.raises(CaseLibraryError) as raised:
        generate_case_library(RobotKinematics(dt=0.0005, v_max=3.0, w_max=5.0))
    assert "simulated steps, more than the 50,000 a case library may" in str(raised.value)
    with pytest.raises(CaseLibraryError) as raised:
        generate_case_library(RobotKinematics(dt=0.1, v_max=1.0, w_max=0.004))
    assert "would last" in str(raised.value) and "more than the 600 s a case may (w_max is too small" in str(raised.value)


def test_a_matching_case_file_pins_the_library_and_no_match_falls_back_to_generated():
    pinned = load_case_library(HOUSEHOLD_ROBOT, BUNDLED_CASES_FOLDER)
    assert pinned.path is not None and pinned.path.name == "unicycle.yaml"
    assert pinned.origin() == "pinned cases from unicycle.yaml"
    other = RobotKinematics(dt=0.1, v_max=1.5, w_max=2.0)
    generated = load_case_library(other, BUNDLED_CASES_FOLDER)
    assert generated.path is None
    assert generated.origin() == "cases generated for unicycle(dt=0.1 s, v_max=1.5 m/s, w_max=2 rad/s) on a map-free 10 m frame"


@pytest.mark.anyio
@pytest.mark.parametrize("anyio_backend", ["asyncio"])
async def test_the_stage_plans_for_a_robot_and_map_no_case_file_was_written_for(warehouse, tmp_path, anyio_backend):
    """The issue's failure: a scenario whose robot has other limits had no case library, so no plan."""
    from app.contracts import AttemptRecorder, MemorySink, PlanContext
    from app.controller import ControllerStage, FileControllerCache, SandboxSettings
    from app.domain import Budgets, Pose, TimedWaypoint

    stl = "eventually[0, 12] in(Dock)"
    memory = MemorySink()
    context = PlanContext(
        scenario=warehouse, instruction=None, stl=stl, spec=warehouse.spec(stl), start=Pose(x=1, y=1, theta=0),
        budgets=Budgets(), sink=AttemptRecorder(memory),
    )
    stage = ControllerStage(FileControllerCache(tmp_path / "controllers"), SandboxSettings(wall_s=10))
    waypoints = [TimedWaypoint(x=4, y=1.5, t=4), TimedWaypoint(x=12.75, y=1.75, t=11)]
    result = await stage.run(context, waypoints, asks_llm_for_controller=False)
    assert result.passed, result.reason or result.explanation
    verification = memory.attempts[0].parsed["verification"]
    assert verification["robot"] == {"kind": "unicycle", "dt": 0.1, "v_max": 1.5, "w_max": 2.0}
    assert {"map_obstacle_pass", "map_obstacle_corner"} <= {case["case"] for case in verification["cases"]}
