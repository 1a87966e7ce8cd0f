"""The replay page on maps nobody tuned it for (tests/viewer/maps: a 120 m campus with polygons and 18
trees, a 2 m table top), holds at the goal, and plans the solver gave up on (the real cascade)."""

import numpy as np
import pytest

from app.scenarios import load_scenario
from app.viewer import DatabasePlanSource, ViewerServer
from app.viewer.replay import PATH_RAMP
from app.scenarios import SOLID_KINDS
from app.viewer.scene import MAX_SOLID_LABELS, marker_scale, scale_length, span_of
from tests.utils.viewer_tab import ProtocolTab
from tests.utils.waiting import wait_for
from tests.viewer.plans import MAPS, simulate, store_solver_plan, store_trajectory_plan

# name: (stl, timed waypoints of the stored trajectory, scale bar, grid text)
ROUTES = {
    "campus": ("eventually in(Fountain)", [[14, 40, 20], [62, 72, 60]], "20 m", "Grid: 10 m squares, bold lines every 20 m"),
    "tabletop": ("eventually in(Tray)", [[1.8, 0.75, 6]], "0.2 m", "Grid: 0.1 m squares, bold lines every 0.2 m"),
}


def _stored(db, name, hold_to=None):
    scenario = load_scenario(name, MAPS)
    stl, timed, *_ = ROUTES[name]
    robot, start = scenario.robot, scenario.robot.start
    trajectory = simulate(timed, (start.x, start.y, start.theta), dt=robot.dt, v_max=robot.v_max,
                          w_max=robot.w_max, horizon=120, hold_to=hold_to)
    return scenario, store_trajectory_plan(db, scenario, stl, trajectory), trajectory


@pytest.fixture
def map_viewer(db):
    with ViewerServer(DatabasePlanSource(db), port=0, poll_seconds=0.2, scenarios_folder=MAPS) as viewer:
        yield viewer


@pytest.mark.parametrize("name", sorted(ROUTES))
def test_any_map_is_drawn_with_its_polygons_labels_and_a_scale_of_its_size(db, map_viewer, name):
    scenario, plan_id, trajectory = _stored(db, name)
    with ProtocolTab(map_viewer.port, plan=plan_id):
        session = map_viewer.wait_for_session()
        wait_for(lambda: session.shown.plan_id == plan_id, what=f"the {name} plan shown")
        scene = session.scene
        solids = [r for r in scenario.regions if r.kind in SOLID_KINDS]
        for region in scenario.regions:
            handle = scene.get_handle_by_name(f"/map/regions/{region.name}")
            assert handle is not None, region.name
            if region.polygon is not None:  # a mesh covering exactly the polygon's extent
                vertices = np.asarray(handle.vertices)[:, :2]
                x0, y0, x1, y1 = region.geometry.bounds
                assert np.allclose(vertices.min(axis=0), (x0, y0)) and np.allclose(vertices.max(axis=0), (x1, y1))
            else:
                assert np.allclose(handle.position[:2], region.box.centre)
            label = scene.get_handle_by_name(f"/map/labels/{region.name}")
            if region.name.startswith("Tree"):  # 18 trees of 1.2 m on 120 m: no names burying the campus
                assert len(solids) > MAX_SOLID_LABELS and label is None, region.name
            else:
                assert label is not None and label.text == region.name, region.name

        span = span_of(scenario)
        _, _, bar_text, grid_text = ROUTES[name]
        assert scene.get_handle_by_name("/map/scale/label").text == bar_text
        bar = np.asarray(scene.get_handle_by_name("/map/scale/bar").points)
        assert np.isclose(bar[0, 1, 0] - bar[0, 0, 0], scale_length(span))
        assert grid_text in session.legend.content
        grid = scene.get_handle_by_name("/map/grid")
        assert np.isclose(grid.section_size, scale_length(span)) and np.isclose(grid.cell_size, scale_length(span) / 2)
        assert np.isclose(scene.get_handle_by_name("/robot/body").radius, 0.3 * marker_scale(scenario))
        assert 0.02 * span < 2 * scene.get_handle_by_name("/robot/body").radius < 0.1 * span  # visible, not a blot

        line = scene.get_handle_by_name("/path/line")
        assert line.points.shape == (len(trajectory) - 1, 2, 3)
        assert np.isclose(line.thickness, 0.13 * marker_scale(scenario))  # metres: as wide on screen on any map
        # above every block, and low enough for the top-down camera's parallax to stay small on any map
        tops = [np.asarray(scene.get_handle_by_name(f"/map/regions/{r.name}").vertices)[:, 2].max()
                for r in solids if r.polygon is not None]
        assert max(tops) < line.points[0, 0, 2] < 0.06 * span
        first, last = trajectory[0], trajectory[-1]
        assert np.allclose(scene.get_handle_by_name("/path/start").position[:2], (first.x, first.y))
        assert np.allclose(scene.get_handle_by_name("/path/end").position[:2], (last.x, last.y))
        assert scene.get_handle_by_name("/path/labels/start").text == "start"
        assert scene.get_handle_by_name("/path/labels/end").text == f"end, t = {last.t:.2f} s"


def test_a_hold_at_the_goal_is_shown_apart_and_the_movement_spans_the_colours(db, map_viewer):
    scenario, plan_id, trajectory = _stored(db, "tabletop", hold_to=25.0)
    arrived = next(s.t for s in trajectory if s.t > 0 and (s.x, s.y) == (trajectory[-1].x, trajectory[-1].y))
    assert 3 < arrived < 10 and trajectory[-1].t == pytest.approx(25.0)
    with ProtocolTab(map_viewer.port, plan=plan_id):
        session = map_viewer.wait_for_session()
        wait_for(lambda: session.shown.plan_id == plan_id, what="the tabletop plan shown")
        track = session.shown.track
        assert track.settled_at() == pytest.approx(arrived, abs=0.11)
        end = session.scene.get_handle_by_name("/path/labels/end").text
        assert end == f"end at t = {track.settled_at():.2f} s, holds to 25.00 s"
        colours = np.asarray(session.scene.get_handle_by_name("/path/line").colors)[:, 0, :].astype(int)
        moving = int(np.searchsorted(track.t, track.settled_at())) - 1  # the last segment that moves
        # the whole ramp along the movement (by time, 6 s of 25 s would end a quarter of the way along it)
        assert np.abs(colours[0] - PATH_RAMP[0]).max() <= 12
        assert np.abs(colours[moving] - PATH_RAMP[-1]).max() <= 12
        assert "Path colour = progress" in session.legend.content
        assert "holds to 25.00 s" in session.details.content


@pytest.mark.parametrize("stl, tag, words", [
    ("always[45,inf](in(Kitchen)) and always(in(Kitchen) implies eventually in(DiningRoom))", "GAVE UP", "gave up"),
    ("always in(Kitchen) and eventually in(Bedroom)", "UNSATISFIABLE", "unsatisfiable"),
    ("always eventually in(Kitchen) and always eventually in(ExerciseRoom)", "UNSATISFIABLE", "unsatisfiable"),
])
def test_a_solver_give_up_is_tagged_as_such_with_its_reason_and_the_robot_waits_at_its_start(db, viewer, stl, tag, words):
    household = load_scenario("household")
    plan_id = store_solver_plan(db, household, stl)
    with ProtocolTab(viewer.port, plan=plan_id):
        session = viewer.wait_for_session()
        wait_for(lambda: session.shown.plan_id == plan_id, what="the failed plan shown")
        options = session.attempt_dropdown.options
        assert options == (f"#0 task · {tag} · rho n/a",), options
        details = session.details.content
        assert f"**{tag}**" in details and "ERROR" not in details
        assert words in details and "solver" in details  # the reason, in the solver's words
        assert "the solver proposed none" in details
        start = household.robot.start
        robot = session.scene.get_handle_by_name("/robot")
        assert robot.visible and np.allclose(robot.position[:2], (start.x, start.y))
        assert "the robot is at its start" in session.time_text.content


def test_a_failed_plan_opens_on_its_best_attempt(db, viewer):
    import asyncio

    from app.domain import PlanOutcome, PlanRequest
    from app.storage import DatabaseSink, claim_next, finish_plan
    from tests.viewer.plans import ACCEPTED_TASK, HOUSEHOLD_STL, REFUSED_TASK, household_attempts, queue_plan

    plan_id = queue_plan(db, PlanRequest(scenario="household", stl=HOUSEHOLD_STL))
    lease = claim_next(db, "worker", lease_seconds=60).lease
    refused, _, late, *_ = household_attempts()
    worse = refused.model_copy(update={"parsed": ACCEPTED_TASK[::-1], "rho": -2.0, "index": 2})
    sink = DatabaseSink(db, lease)
    for index, attempt in enumerate([refused, late.model_copy(update={"parsed": None, "verdict": "error"}), worse]):
        asyncio.run(sink.record(attempt.model_copy(update={"index": index})))
    finish_plan(db, lease, PlanOutcome(status="failed", reason="no path (best attempt: #0, task, rho -0.5)",
                                       stl=HOUSEHOLD_STL, best_attempt=0, rho=-0.5))
    with ProtocolTab(viewer.port, plan=plan_id):
        session = viewer.wait_for_session()
        wait_for(lambda: session.shown.plan_id == plan_id, what="the failed plan shown")
        assert session.shown.attempt_seq == 0  # the best, not the newest path (#2)
        assert np.allclose(session.shown.track.corners[1:], REFUSED_TASK)
        assert session.scene.get_handle_by_name("/robot").visible
