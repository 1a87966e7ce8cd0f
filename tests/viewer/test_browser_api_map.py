"""A map created through the API, planned on, edited, and replayed in headless Chromium: the page draws
the polygon version the plan was planned on, not the later edit, from the plan's own viewer_url.

Everything is real: the API over HTTP (`POST /scenarios` as YAML, `POST /plans`, `PUT /scenarios/office`,
`GET /plans/{id}`), the worker on the solver backend, the replay server and the browser.
"""

import time

import pytest
from shapely import Point, Polygon

from app.composition import Configuration, cascade_runner
from app.core.config import SQLITE_FILE_NAME, Settings
from app.storage import FINAL_STATUSES, Database
from app.storage.plans import create_api_key
from app.viewer import DatabasePlanSource, ViewerServer
from tests.utils.api_server import live_server, make_settings
from tests.utils.migrated import migrated_sqlite_copy
from tests.utils.planning import NO_LLM
from tests.utils.user_maps import as_yaml, office
from tests.utils.workers import FAST, finished_plans, run_worker
from tests.viewer.browser import HEIGHT, WIDTH, Browser, find_chromium, map_point_on_screen, open_tab, rendered
from workers import Worker

CHROMIUM = find_chromium()
pytestmark = pytest.mark.skipif(
    CHROMIUM is None, reason="Chromium is not installed (apt-get install chromium, or set T3_CHROMIUM)"
)
SECRET = "viewer-secret-for-the-api-map-test"
YAML = {"content-type": "application/yaml"}
# The meeting room of version 1, a pentagon with its top-left corner cut off, and where version 2 moves it.
MEETING_ROOM_V1 = [[7, 5], [11, 5], [11, 7.5], [8, 7.5], [7, 6.5]]
MEETING_ROOM_V2 = [[7, 0.5], [8.5, 0.5], [8.5, 2], [7, 2]]


def _is_blue(pixel) -> bool:
    r, g, b = (int(c) for c in pixel[:3])
    return b - r > 40 and b - g > 15


def _blue_at(shot, session, x: float, y: float) -> bool:
    return _is_blue(shot.getpixel(map_point_on_screen(session, x, y)))


def test_a_polygon_map_created_through_the_api_replays_in_the_version_it_was_planned_on(tmp_path):
    unlinked = make_settings(tmp_path, viewer_token_secret=SECRET)
    unlinked.data_dir.mkdir(parents=True)
    migrated_sqlite_copy(unlinked.data_dir / SQLITE_FILE_NAME)
    replay_db = Database.from_settings(unlinked)
    viewer = ViewerServer(DatabasePlanSource(replay_db), port=0, poll_seconds=0.3, token_secret=SECRET).start()
    settings = unlinked.model_copy(update={"viewer_url": viewer.url})
    first = office()
    moved = office(title="Office floor, meeting room moved")
    moved["regions"][1]["polygon"] = MEETING_ROOM_V2
    assert first["regions"][1]["polygon"] == MEETING_ROOM_V1

    try:
        with live_server(settings, migrate=False) as api:
            with api.database.write() as session:
                key = {"Authorization": f"Bearer {create_api_key(session, 'alice').raw_key}"}
            with api.client(headers=key) as http:
                created = http.post("/scenarios", content=as_yaml(first), headers=YAML)
                assert created.status_code == 201, created.text
                submitted = http.post("/plans", json={
                    "scenario": "office", "stl": "eventually[0,30](in(MeetingRoom))", "backend": "solver",
                })
                assert submitted.status_code == 202, submitted.text
                plan_id = submitted.json()["id"]

                worker_settings = Settings(database_url=settings.sqlalchemy_url, **{**FAST, "lease_seconds": 30.0})
                worker = Worker(api.database, worker_settings, cascade_runner(Configuration.of(worker_settings, NO_LLM), api.database))
                run_worker(worker, lambda: finished_plans(api.database)[plan_id].status in FINAL_STATUSES, timeout=90)

                edited = http.put("/scenarios/office", content=as_yaml(moved), headers=YAML)
                assert edited.status_code == 200, edited.text
                assert edited.json()["version"] == 2
                plan = http.get(f"/plans/{plan_id}").json()
            assert plan["status"] == "succeeded", plan["reason"]
            assert plan["scenario_version"] == 1
            end = plan["trajectory"][-1]
            assert Polygon(MEETING_ROOM_V1).contains(Point(end["x"], end["y"])), "the plan ends in version 1's room"

            browser = Browser(CHROMIUM, WIDTH, HEIGHT)
            try:
                session = open_tab(browser, viewer, plan["viewer_url"], plan_id)
                room = session.scene.get_handle_by_name("/map/regions/MeetingRoom")
                assert room.vertices is not None, "the meeting room is drawn as a box, not its polygon"
                shot = rendered(browser)
                deadline = time.monotonic() + 20
                while not _blue_at(shot, session, 10, 6) and time.monotonic() < deadline:
                    time.sleep(0.3)
                    shot = browser.screenshot()
                assert _blue_at(shot, session, 10, 6), "version 1's meeting room is not drawn"
                assert not _blue_at(shot, session, 7.25, 7.25), "the cut-off corner of the pentagon is coloured"
                assert not _blue_at(shot, session, 7.75, 1.25), "version 2's meeting room is drawn"
                assert "MeetingRoom" in browser.evaluate("document.body.innerText")
            finally:
                browser.close()
    finally:
        viewer.stop()
        replay_db.dispose()
