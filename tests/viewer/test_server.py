"""The viewer server: the page is served, and each tab's scene holds the map, the path and the robot.

A `ProtocolTab` (a websocket client speaking viser's protocol) stands in for a browser here; the
scene is checked through the server-side handles of that tab's session.
"""

import asyncio
import re
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from app.domain import PlanRequest
from app.scenarios import load_scenario
from app.storage import DatabaseSink, claim_next
from app.viewer import DatabasePlanSource, ViewerServer
from app.scenarios import SOLID_KINDS
from tests.utils.waiting import wait_for
from tests.utils.viewer_tab import ProtocolTab
from tests.viewer.plans import HOUSEHOLD_STL, MAPS, REFUSED_TASK, household_attempts, queue_plan


def _get(url: str) -> tuple[int, str]:
    with urllib.request.urlopen(url, timeout=10) as response:
        return response.status, response.read().decode()


def test_page_is_served_self_contained_on_a_read_back_port(viewer):
    assert viewer.port > 0 and viewer.url == f"http://127.0.0.1:{viewer.port}/"
    assert viewer.plan_url("abc") == f"http://127.0.0.1:{viewer.port}/?plan=abc"
    status, html = _get(viewer.url)
    assert status == 200 and "<html" in html.lower() and "viser" in html.lower()
    # offline: no script, stylesheet or font from another host
    external = re.findall(r"""(?:src|href)\s*=\s*["'](?:https?:)?//[^"']+""", html) + re.findall(
        r"url\(\s*['\"]?https?://", html)
    assert external == []


def test_a_taken_port_moves_and_is_read_back(db):
    with ViewerServer(DatabasePlanSource(db), port=0) as first:
        with ViewerServer(DatabasePlanSource(db), port=first.port) as second:
            assert second.port != first.port
            assert _get(second.url)[0] == 200


def test_newest_plan_is_shown_with_regions_path_and_robot(viewer, stored, tab):
    session = viewer.wait_for_session()
    wait_for(lambda: session.shown.plan_id == stored["household"], what="the newest plan shown")
    scene = session.scene
    for region in load_scenario("household").regions:
        box = scene.get_handle_by_name(f"/map/regions/{region.name}")
        assert box is not None, region.name
        assert np.allclose(box.position[:2], region.box.centre)
        assert scene.get_handle_by_name(f"/map/labels/{region.name}").text == region.name
    for name in ("/map/grid", "/map/bounds", "/map/ground"):
        assert scene.get_handle_by_name(name) is not None, name

    # the newest drawable attempt: the simulated trajectory (#5), coloured by time
    assert session.shown.attempt_seq == 5 and session.shown.track.kind == "trajectory"
    samples = household_attempts()[5].parsed
    line = scene.get_handle_by_name("/path/line")
    assert line.points.shape == (len(samples) - 1, 2, 3)
    assert np.allclose(line.points[0, 0, :2], (samples[0]["x"], samples[0]["y"]))
    assert np.allclose(line.points[-1, 1, :2], (samples[-1]["x"], samples[-1]["y"]))
    colours = np.asarray(line.colors)
    assert not np.array_equal(colours[0], colours[-1])  # early and late segments differ

    robot = scene.get_handle_by_name("/robot")
    assert robot.visible and np.allclose(robot.position[:2], (samples[0]["x"], samples[0]["y"]))
    theta = samples[0]["theta"]
    assert np.allclose(robot.wxyz, (np.cos(theta / 2), 0, 0, np.sin(theta / 2)))
    assert scene.get_handle_by_name("/robot/nose") is not None
    assert "#5 trajectory · PASS · rho 0.3" in session.attempt_dropdown.options
    assert len(session.attempt_dropdown.options) == 6
    assert "Go to the kitchen" in session.details.content and "1600 prompt" in session.details.content


def test_walls_stand_apart_from_goals(viewer, stored, tab):
    session = viewer.wait_for_session()
    assert session.show_plan(stored["chip"])
    chip = load_scenario("chip")
    heights = {}
    for region in chip.regions:
        handle = session.scene.get_handle_by_name(f"/map/regions/{region.name}")
        heights.setdefault(region.kind, set()).add(round(float(handle.dimensions[2]), 3))
    solid = set().union(*(heights[k] for k in heights if k in SOLID_KINDS))
    flat = set().union(*(heights[k] for k in heights if k not in SOLID_KINDS))
    assert min(solid) > 5 * max(flat)
    outline = session.scene.get_handle_by_name("/map/outlines/goal1")
    assert np.allclose(outline.points[:, 0, :2].min(axis=0), (0.5, 6.5))  # around goal1, in map coordinates
    assert np.allclose(outline.points[:, 0, :2].max(axis=0), (1.5, 7.5))
    assert session.scene.get_handle_by_name("/map/outlines/wall1") is None
    assert "failed" in session.plan_dropdown.value and "chip" in session.plan_dropdown.value


def test_every_attempt_is_drawn_with_its_violations(viewer, stored, tab):
    session = viewer.wait_for_session()
    wait_for(lambda: session.shown.plan_id == stored["household"], what="the newest plan shown")
    scene = session.scene

    session.show_attempt(0)  # refused task path through the LivingRoom
    line = scene.get_handle_by_name("/path/line")
    assert np.allclose(line.points[:, 0, :2], [[1.0, 3.0], *REFUSED_TASK[:-1]])
    assert scene.get_handle_by_name("/path/waypoints/3") is not None
    marker = scene.get_handle_by_name("/violations/0/marker")
    living = load_scenario("household").region("LivingRoom").geometry
    from shapely import Point
    assert living.contains(Point(marker.position[0], marker.position[1]))
    assert "LivingRoom" in scene.get_handle_by_name("/violations/0/label").text
    assert "FAIL" in session.details.content and "LivingRoom" in session.details.content

    session.show_attempt(2)  # late timing: both deadlines missed, the worst (Bedroom by 12 s) first
    assert session.shown.track.kind == "timed"
    assert [round(v.time, 2) for v in session.shown.violations] == [12.0, 5.0]
    assert "t = 12.00 s" in scene.get_handle_by_name("/violations/0/label").text
    assert scene.get_handle_by_name("/violations/1/marker") is not None
    assert session.time_slider.max == pytest.approx(14.0)

    session.show_attempt(3)  # accepted timing: no violation drawn
    assert scene.get_handle_by_name("/violations/0/marker") is None

    session.show_attempt(4)  # a controller has no path of its own: the robot waits at its start
    assert scene.get_handle_by_name("/path/line") is None and scene.get_handle_by_name("/path/start") is None
    start = load_scenario("household").robot.start
    robot = scene.get_handle_by_name("/robot")
    assert robot.visible and np.allclose(robot.position[:2], (start.x, start.y))
    assert "12 cases passed" in session.details.content


def test_play_pause_speed_and_scrub(viewer, stored, tab):
    session = viewer.wait_for_session()
    wait_for(lambda: session.shown.attempt_seq == 5, what="the trajectory shown")
    robot = session.scene.get_handle_by_name("/robot")
    start = np.array(robot.position)

    began = time.monotonic()
    session.toggle_play()
    assert session.play_button.label == "Pause"
    time.sleep(0.6)
    played, wall = session.time, time.monotonic() - began
    assert wall - 0.3 < played <= wall + 0.01  # real time, give or take a late tick of the player
    assert not np.allclose(robot.position, start)

    session.toggle_play()
    paused = session.time
    time.sleep(0.3)
    assert session.time == paused and session.play_button.label == "Play"
    assert session.time_text.content.startswith(f"t = {paused:.2f} s of 6.00 s")

    session.speed_dropdown.value = "4x"
    began = time.monotonic()
    session.toggle_play()
    time.sleep(0.5)
    session.toggle_play()
    advanced, wall = session.time - paused, time.monotonic() - began
    assert 4 * wall - 1.2 < advanced <= 4 * wall + 0.01 and advanced > 2 * wall

    session.time_slider.value = 2.0  # scrub
    track = session.shown.track
    assert np.allclose(robot.position[:2], track.pose_at(track.t[0] + 2.0)[:2])

    session.speed_dropdown.value = "4x"
    session.toggle_play()
    wait_for(lambda: not session.playing, timeout=3, what="the replay reaching its end")
    assert session.time == pytest.approx(track.duration)


def test_new_attempts_and_plans_appear_live(db, viewer):
    plan_id = queue_plan(db, PlanRequest(scenario="household", instruction="live", stl=HOUSEHOLD_STL))
    lease = claim_next(db, "worker", lease_seconds=60).lease
    sink = DatabaseSink(db, lease)
    attempts = household_attempts()
    asyncio.run(sink.record(attempts[0]))

    with ProtocolTab(viewer.port):
        session = viewer.wait_for_session()
        # the scene and the picker are updated one after the other on viser's thread: wait for both
        wait_for(lambda: session.shown.plan_id == plan_id and "running" in session.plan_dropdown.value,
              what="the running plan shown and picked")
        assert session.shown.attempt_seq == 0

        asyncio.run(sink.record(attempts[1]))
        asyncio.run(sink.record(attempts[2]))
        wait_for(lambda: session.shown.attempt_seq == 2, what="the newest attempt followed")
        assert len(session.attempt_dropdown.options) == 3
        assert session.shown.track.kind == "timed"

        session.show_attempt(0)  # the user's pick sticks while more attempts arrive
        asyncio.run(sink.record(attempts[3]))
        wait_for(lambda: len(session.attempt_dropdown.options) == 4, what="the fourth attempt listed")
        assert session.shown.attempt_seq == 0 and "#0 task" in session.attempt_dropdown.value

        other = queue_plan(db, PlanRequest(scenario="navigation", instruction="new", stl="eventually in(G1)"))
        wait_for(lambda: any(other[:8] in option for option in session.plan_dropdown.options), what="the new plan listed")
        assert session.shown.plan_id == plan_id

        assert session.show_plan(other)  # queued: nothing to replay yet
        assert session.shown.track is None and session.scene.get_handle_by_name("/path/line") is None
        start = load_scenario("navigation").robot.start
        robot = session.scene.get_handle_by_name("/robot")
        assert robot.visible and np.allclose(robot.position[:2], (start.x, start.y))  # waiting at its start
        assert session.scene.get_handle_by_name("/map/regions/G1") is not None
        assert session.attempt_dropdown.options == ("(no attempts yet)",)


def test_a_plan_whose_scenario_is_gone_says_so(db, stored, viewer, tab):
    gone = queue_plan(db, PlanRequest(scenario="attic", instruction="x", stl="eventually in(Loft)"))
    session = viewer.wait_for_session()
    wait_for(lambda: session.shown.plan_id is not None, what="a plan shown")
    assert session.show_plan(gone)
    assert "Cannot draw this plan" in session.details.content and "attic" in session.details.content
    assert session.scene.get_handle_by_name("/map/regions/Kitchen") is None
    assert session.show_plan(stored["household"])  # and the next plan draws again
    assert session.scene.get_handle_by_name("/map/regions/Kitchen") is not None
    assert session.shown.attempt_seq == 5


POLYGON_SCENARIO = """\
name: yard
title: Yard
bounds: [0, 6, 0, 6]
robot: {kind: unicycle, dt: 0.1, v_max: 2.0, w_max: 4.0, start: {x: 0.5, y: 0.5, theta: 0}}
regions:
  - {name: Pond, kind: obstacle, colour: blue, polygon: [[2, 2], [4, 2], [5, 3.5], [3, 5], [1.5, 3.5]]}
  - {name: Shed, kind: goal, colour: brown, polygon: [[4.5, 4.5], [5.8, 4.5], [5.8, 5.8]]}
"""


def test_polygon_regions_are_drawn_as_meshes(db, tmp_path):
    folder = tmp_path / "scenarios"
    folder.mkdir()
    (folder / "yard.yaml").write_text(POLYGON_SCENARIO)
    plan_id = queue_plan(db, PlanRequest(scenario="yard", instruction="reach the shed", stl="eventually in(Shed)"))
    with ViewerServer(DatabasePlanSource(db), port=0, scenarios_folder=folder) as viewer, ProtocolTab(viewer.port):
        session = viewer.wait_for_session()
        wait_for(lambda: session.shown.plan_id == plan_id, what="the yard plan shown")
        pond = session.scene.get_handle_by_name("/map/regions/Pond")
        vertices = np.asarray(pond.vertices)
        assert np.allclose(vertices[:, :2].min(axis=0), (1.5, 2)) and np.allclose(vertices[:, :2].max(axis=0), (5, 5))
        shed = session.scene.get_handle_by_name("/map/regions/Shed")
        assert vertices[:, 2].max() > 5 * np.asarray(shed.vertices)[:, 2].max()  # an obstacle stands, a goal lies flat
        # the top and bottom caps each cover exactly the polygon
        faces = np.asarray(pond.faces)
        v = vertices[faces]
        cross = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
        flat = np.abs(cross[:, 2]) > 1e-9
        area = load_scenario("yard", folder).region("Pond").geometry.area
        assert np.isclose(np.abs(cross[flat, 2]).sum() / 2, 2 * area)
        assert session.scene.get_handle_by_name("/map/outlines/Shed") is not None


def test_plans_written_by_another_process_appear(db, viewer, tab):
    session = viewer.wait_for_session()
    assert session.plan_dropdown.options == ("(no plans yet)",)
    script = (
        "import sys; from app.storage import Database; from tests.viewer.plans import store_household_plan; "
        "print(store_household_plan(Database.from_url(sys.argv[1])))"
    )
    url = db.engine.url.render_as_string(hide_password=False)
    written = subprocess.run([sys.executable, "-c", script, url], capture_output=True, text=True, timeout=60,
                             cwd=Path(__file__).resolve().parents[2])
    assert written.returncode == 0, written.stderr
    plan_id = written.stdout.split()[-1]
    wait_for(lambda: session.shown.plan_id == plan_id, timeout=10, what="the other process's plan shown")
    assert session.shown.attempt_seq == 5 and session.scene.get_handle_by_name("/path/line") is not None


class RecordingSource(DatabasePlanSource):
    """The database source, noting which plans' attempts the page loaded, in order."""

    def __init__(self, db) -> None:
        super().__init__(db)
        self.loaded: list[str] = []

    def attempts(self, plan_id):
        self.loaded.append(plan_id)
        return super().attempts(plan_id)


def test_a_plan_link_draws_that_plan_first(db, stored):
    source = RecordingSource(db)
    with ViewerServer(source, port=0, poll_seconds=0.2) as viewer, ProtocolTab(viewer.port, plan=stored["chip"]):
        session = viewer.wait_for_session()
        wait_for(lambda: session.shown.plan_id == stored["chip"], what="the linked (older) plan shown")
        viewer.wait_for_polls(2)  # nothing switches it to the newest
        assert session.shown.plan_id == stored["chip"]
        assert set(source.loaded) == {stored["chip"]}, "another plan was loaded for the tab"
        assert "chip" in session.plan_dropdown.value and stored["chip"][:8] in session.plan_dropdown.value


def test_a_tab_says_loading_until_its_plan_is_known(db, stored, viewer):
    source = RecordingSource(db)
    from app.viewer.session import ReplaySession

    class Client:  # what a session reads of a tab before `open`: nothing is drawn on its scene yet
        def __init__(self, server):
            self.scene, self.gui = server.scene, server.gui

    session = ReplaySession(Client(viewer.viser), source, viewer.scenario_for)
    assert "Loading the plan" in session.details.content
    assert session.shown.plan_id is None and source.loaded == []
    assert session.play_button.disabled and session.time_slider.disabled
    assert viewer.viser.scene.get_handle_by_name("/map/ground") is None


def test_an_unknown_plan_link_says_not_found(db, stored, viewer):
    with ProtocolTab(viewer.port, plan="doesnotexist"):
        session = viewer.wait_for_session()
        wait_for(lambda: "Plan not found" in session.details.content, what="the not-found notice")
        assert "doesnotexist" in session.details.content
        viewer.wait_for_polls(2)
        store_household = stored["household"]
        assert session.shown.plan_id is None and session.scene.get_handle_by_name("/map/ground") is None
        assert session.plan_dropdown.value == "(choose a plan)"
        assert any(store_household[:8] in option for option in session.plan_dropdown.options)
        assert session.play_button.disabled


def test_a_failed_plan_without_a_track_cannot_be_played_and_says_its_reason_once(db, viewer):
    from app.domain import Attempt, PlanOutcome
    from app.storage import finish_plan

    plan_id = queue_plan(db, PlanRequest(scenario="household", instruction="x", stl=HOUSEHOLD_STL))
    lease = claim_next(db, "worker", lease_seconds=60).lease
    why = "the formula cannot hold: in(Kitchen) and in(Bedroom) at once"
    attempt = Attempt(stage="task", index=0, backend="solver", parsed=None, verdict="error", explanation=why)
    asyncio.run(DatabaseSink(db, lease).record(attempt))
    finish_plan(db, lease, PlanOutcome(status="failed", reason=f"task planner (solver): {why} (best attempt: #0)",
                                       stl=HOUSEHOLD_STL))
    with ProtocolTab(viewer.port):
        session = viewer.wait_for_session()
        wait_for(lambda: session.shown.plan_id == plan_id, what="the failed plan shown")
        assert session.shown.track is None
        assert session.play_button.disabled and session.time_slider.disabled
        session.toggle_play()
        assert not session.playing
        assert session.details.content.count("cannot hold") == 1, session.details.content


def test_the_page_has_a_progress_legend_and_a_metre_scale(viewer, stored, tab):
    session = viewer.wait_for_session()
    wait_for(lambda: session.shown.attempt_seq == 5, what="the trajectory shown")
    legend = session.legend.content
    assert "Path colour = progress" in legend and "start" in legend
    assert f"end ({session.shown.track.length:.1f} m)" in legend
    assert "rgb(68,1,84)" in legend and "rgb(253,231,37)" in legend  # the ramp the path is drawn with
    assert "Grid: 0.5 m squares, bold lines every 1 m" in legend
    assert not session.play_button.disabled
    assert session.scene.get_handle_by_name("/map/scale/label").text == "1 m"
    bar = np.asarray(session.scene.get_handle_by_name("/map/scale/bar").points)
    assert np.isclose(bar[0, 1, 0] - bar[0, 0, 0], 1.0)  # the bar is one metre long on the map


def test_walls_along_the_map_sides_have_no_labels(viewer, stored, tab):
    session = viewer.wait_for_session()
    assert session.show_plan(stored["chip"])
    for outer in ("wall1", "wall2", "wall3", "wall4"):
        assert session.scene.get_handle_by_name(f"/map/labels/{outer}") is None, outer
        assert session.scene.get_handle_by_name(f"/map/regions/{outer}") is not None, outer
    for inner in ("wall5", "wall9", "door1", "goal1"):
        assert session.scene.get_handle_by_name(f"/map/labels/{inner}") is not None, inner


@pytest.mark.parametrize("width, height", [(1400, 800), (1280, 800), (1920, 1080), (900, 900)])
@pytest.mark.parametrize("name", ["household", "chip", "navigation", "campus", "tabletop"])
def test_the_camera_fits_the_map_into_the_window_left_of_the_panel(name, width, height):
    from app.viewer.scene import PANEL_PX, camera_for

    scenario = load_scenario(name, MAPS if (MAPS / f"{name}.yaml").exists() else None)
    fov = np.radians(50)
    (px, py, pz), (lx, ly, _) = camera_for(scenario, width_px=width, height_px=height, fov=fov)
    metres_per_px = 2 * pz * np.tan(fov / 2) / height
    b = scenario.bounds

    def screen(x, y):  # top-down: +x right, +y up, the look-at point at the canvas centre
        return width / 2 + (x - lx) / metres_per_px, height / 2 - (y - ly) / metres_per_px

    left, top = screen(b.x_min, b.y_max)
    right, bottom = screen(b.x_max, b.y_min)
    free = width - PANEL_PX
    assert 0 <= left and right <= free and 0 <= top and bottom <= height
    assert max((right - left) / free, (bottom - top) / height) > 0.8, "the map leaves most of the window empty"
