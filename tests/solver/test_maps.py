"""The solver on maps unlike the three built-ins (tests/solver/maps, held out from tuning): a warehouse
with aisles of shelves and a robot with other limits, an office with polygonal rooms behind narrow
doorways and a badge door, and an open field with many small rocks. Every plan is checked with the
project's verifiers: logical verification of its path, temporal verification of its timed path and
the reference controller's trajectory on it, each rho >= 0."""

import json
from functools import cache
from pathlib import Path

import numpy as np
import pytest
import shapely

from app.scenarios import load_scenario_file
from app.scenarios._predicates import signed_distance
from app.solver import solve, stage_acceptance
from app.solver._geometry import PathPlanner, deep_point
from app.solver._ir import Box, Poly
from app.solver._solve import spec_view
from app.verification import logical_spec, logical_verification, temporal_verification

from tests.utils.solver_checks import independent_check

MAPS = Path(__file__).parent / "maps"
MAP_NAMES = ("warehouse", "office", "field")
# a few specs per map that run in the fast suite: polygon targets, narrow doors, the badge door, the
# charge-before-dock rule on the slower robot, rocks
FAST = {
    "warehouse": ("warehouse-02", "warehouse-04", "warehouse-16"),
    "office": ("office-00", "office-02", "office-03"),
    "field": ("field-00", "field-05", "field-13"),
}


@cache
def scenario_of(name: str):
    return load_scenario_file(MAPS / f"{name}.yaml")


def rows_of(name: str) -> list[dict]:
    return [json.loads(line) for line in (MAPS / f"{name}.jsonl").read_text().splitlines() if line.strip()]


def _cases(fast: bool):
    for name in MAP_NAMES:
        for row in rows_of(name):
            if (row["id"] in FAST[name]) == fast:
                yield pytest.param(name, row["stl"], id=row["id"])


def plan_and_verify(name: str, stl: str) -> None:
    scenario = scenario_of(name)
    spec = scenario.spec(stl)
    start = scenario.robot.start
    result = solve(spec, scenario, budget_s=120, accept=stage_acceptance(spec, scenario, start))
    assert result.status == "solved", result.reason
    logical = logical_verification(logical_spec(spec), scenario, start, result.waypoints)
    assert logical.passed and logical.rho >= 0, logical.explanation
    temporal = temporal_verification(spec, scenario, start, result.timed_waypoints)
    assert temporal.passed and temporal.rho >= 0, temporal.explanation
    rho, tracked = independent_check(spec, scenario, result.timed_waypoints)
    assert rho >= 0 and tracked >= 0


def test_every_map_has_twenty_specs_and_differs_from_the_builtins():
    for name in MAP_NAMES:
        scenario = scenario_of(name)
        assert len(rows_of(name)) >= 20
        assert scenario.name not in ("household", "chip", "navigation")
        polygons = [r for r in scenario.regions if r.polygon is not None]
        assert polygons and len(polygons) < len(scenario.regions)  # polygons and boxes
    robot = scenario_of("warehouse").robot
    assert (robot.v_max, robot.w_max) == (1.5, 2.0)  # not the built-in robot's 3 m/s, 5 rad/s


@pytest.mark.parametrize(("name", "stl"), list(_cases(fast=True)))
def test_fast_specs_are_planned_and_verified(name, stl):
    plan_and_verify(name, stl)


@pytest.mark.slow
@pytest.mark.parametrize(("name", "stl"), list(_cases(fast=False)))
def test_every_spec_is_planned_and_verified(name, stl):
    plan_and_verify(name, stl)


def test_polygon_depth_is_the_region_predicate():
    geometry = shapely.Polygon([(0, 0), (4, 0), (4, 3), (2, 1.2), (0, 3)])  # not convex
    rng = np.random.default_rng(3)
    x, y = rng.uniform(-1, 5, 4000), rng.uniform(-1, 4, 4000)
    expected = signed_distance(geometry)({"x": x, "y": y})
    assert np.allclose(Poly("V", geometry).depth_many(x, y), expected, atol=1e-12)


def test_a_deep_point_lies_inside_a_non_convex_polygon():
    geometry = shapely.Polygon([(0, 0), (6, 0), (6, 1), (1, 1), (1, 6), (0, 6)])  # an L, centroid outside
    point, clearance = deep_point(Poly("L", geometry), Box(-1, 10, -1, 10), [])
    assert geometry.contains(shapely.Point(point)) and clearance > 0.3


def test_paths_keep_clear_of_polygon_obstacles():
    rock = Poly("Rock", shapely.Polygon([(3, 1), (6, 2), (5, 6), (3.5, 5)]))
    planner = PathPlanner(Box(0, 10, 0, 8), [rock.inflate(0.3)], 0.3)
    path = planner.path((1, 3.5), (8, 3.5))
    assert path is not None and len(path) > 2  # it bends around the rock
    assert shapely.LineString(path).distance(rock.geometry) >= 0.3 - 1e-6
    walled = PathPlanner(Box(0, 10, 0, 8), [Poly("Wall", shapely.box(4, -1, 5, 9)).inflate(0.3)], 0.3)
    assert walled.path((1, 3.5), (8, 3.5)) is None


def test_a_doorway_narrower_than_the_clearance_is_found_and_kept_clear_of():
    scenario = scenario_of("office")
    spec = scenario.spec("eventually in(Kitchen) and always not in(LabDoor)")  # in by the 0.35 m doorway
    info = spec_view(spec, scenario, (11.2, 6.0))
    from app.solver._score import Objective
    from app.solver._search import Planner

    planner = Planner(info, Objective(spec), 2.0, 0.1, lambda points: None)
    kitchen = next(t for t in info.targets if t.name == "Kitchen")
    leg = planner.leg((11.2, 6.0), kitchen.point, frozenset())
    assert leg is not None
    clearance = planner.leg_clearance((11.2, 6.0), kitchen.point, frozenset())
    assert clearance < 0.35 / 2  # none of the comfortable clearances fits through
    walls = shapely.union_all([r.geometry for r in scenario.regions if r.kind == "wall"])
    assert shapely.LineString(leg).distance(walls) >= clearance - 1e-6


CUP_MAP = """
name: cup
title: A room inside a cup-shaped wall, its opening closed by a lid
bounds: [0, 10, 0, 10]
robot: {kind: unicycle, dt: 0.1, v_max: 2.0, w_max: 4.0, start: {x: 1, y: 1, theta: 0}}
regions:
  - {name: Cup, kind: wall, colour: gray, polygon: [[3, 3], [7, 3], [7, 7], [5.5, 7], [5.5, 6.5], [6.5, 6.5],
      [6.5, 3.5], [3.5, 3.5], [3.5, 6.5], [4.5, 6.5], [4.5, 7], [3, 7]]}
  - {name: Lid, kind: door, colour: red, polygon: [[4.5, 6.5], [5.5, 6.5], [5.5, 7], [4.5, 7]]}
  - {name: Room, kind: room, colour: blue, polygon: [[4, 4], [6, 4], [6.2, 5], [6, 6], [4, 6]]}
"""


def test_a_polygon_room_sealed_by_polygon_obstacles_is_proved_unreachable(tmp_path):
    (tmp_path / "cup.yaml").write_text(CUP_MAP)
    scenario = load_scenario_file(tmp_path / "cup.yaml")
    open_cup = scenario.spec("eventually in(Room) and always not in(Cup)")
    result = solve(open_cup, scenario, budget_s=30)
    assert result.status == "solved", result.reason  # in through the lid's opening
    rho, tracked = independent_check(open_cup, scenario, result.timed_waypoints)
    assert rho >= 0 and tracked >= 0
    sealed = solve(scenario.spec("eventually in(Room) and always not (in(Cup) or in(Lid))"), scenario, budget_s=30)
    assert sealed.status == "unsatisfiable"
    assert "cut off" in sealed.reason and "Room" in sealed.reason


def test_a_goal_covered_by_an_avoided_polygon_is_proved_unsatisfiable():
    scenario = scenario_of("office")
    result = solve(scenario.spec("eventually in(Coffee) and always not in(Kitchen)"), scenario, budget_s=30)
    assert result.status == "unsatisfiable"
    assert "Kitchen" in result.reason and "Coffee" in result.reason


HANGAR_MAP = """
name: hangar
title: A 120 m hangar whose hall covers most of the floor
bounds: [0, 120, 0, 100]
robot: {kind: unicycle, dt: 0.1, v_max: 3.0, w_max: 5.0, start: {x: 5, y: 5, theta: 0}}
regions:
  - {name: Hall, kind: room, colour: blue, polygon: [[20, 10], [115, 10], [115, 95], [20, 95], [12, 50]]}
  - {name: Crate, kind: obstacle, colour: brown, polygon: [[8, 8], [14, 7], [13, 14], [9, 13]]}
  - {name: Office, kind: room, colour: green, box: [2, 10, 80, 95]}
"""


def test_a_room_covering_most_of_a_large_map_is_reached(tmp_path):
    (tmp_path / "hangar.yaml").write_text(HANGAR_MAP)
    scenario = load_scenario_file(tmp_path / "hangar.yaml")
    for stl in ("eventually in(Hall) and always not in(Crate)", "eventually[0, 60] in(Office) and always not in(Hall)"):
        spec = scenario.spec(stl)
        result = solve(spec, scenario, budget_s=60)
        assert result.status == "solved", (stl, result.reason)
        rho, tracked = independent_check(spec, scenario, result.timed_waypoints)
        assert rho >= 0 and tracked >= 0


YARD_MAP = """
name: yard
title: An L-shaped yard the robot must never leave
bounds: [0, 12, 0, 12]
robot: {kind: unicycle, dt: 0.1, v_max: 2.0, w_max: 4.0, start: {x: 1.5, y: 10, theta: 0}}
regions:
  - {name: Yard, kind: room, colour: green, polygon: [[0.5, 0.5], [11, 0.5], [11, 3], [3, 3], [3, 11.5], [0.5, 11.5]]}
  - {name: Shed, kind: goal, colour: blue, box: [9, 10.5, 1, 2.5]}
"""


def test_a_robot_told_to_stay_in_a_non_convex_polygon_goes_round_its_corner(tmp_path):
    (tmp_path / "yard.yaml").write_text(YARD_MAP)
    scenario = load_scenario_file(tmp_path / "yard.yaml")
    spec = scenario.spec("always in(Yard) and eventually[0, 20] in(Shed)")
    info = spec_view(spec, scenario, (1.5, 10.0))
    assert len(info.hard) == 1 and info.hard[0].contains(6, 6)  # the yard's outside is an obstacle
    result = solve(spec, scenario, budget_s=60, accept=stage_acceptance(spec, scenario, scenario.robot.start))
    assert result.status == "solved", result.reason
    rho, tracked = independent_check(spec, scenario, result.timed_waypoints)
    assert rho >= 0 and tracked >= 0
    assert result.stats["evaluations"] < 50  # planned round the corner, not found by chance


def test_a_deadline_out_of_reach_around_a_polygon_wall_is_proved_and_one_within_reach_is_met(tmp_path):
    (tmp_path / "cup.yaml").write_text(CUP_MAP)
    scenario = load_scenario_file(tmp_path / "cup.yaml")
    # straight to the room is 4.2 m (2.1 s at 2 m/s); round the cup and in through the lid's opening
    # it is about 8.5 m (4.3 s)
    late = solve(scenario.spec("eventually[0, 3.5] in(Room) and always not in(Cup)"), scenario, budget_s=30)
    assert late.status == "unsatisfiable" and "by t = 3.5 s" in late.reason, late.reason
    spec = scenario.spec("eventually[0, 7] in(Room) and always not in(Cup)")
    result = solve(spec, scenario, budget_s=60)
    assert result.status == "solved", result.reason
    rho, tracked = independent_check(spec, scenario, result.timed_waypoints)
    assert rho >= 0 and tracked >= 0
