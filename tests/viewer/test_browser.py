"""The replay page in a real browser: headless Chromium (SwiftShader WebGL) over the DevTools protocol.

One browser and one viewer for the module (starting Chromium is the slow part). Skipped only where
no Chromium is installed (`.ci/run` installs Debian's `chromium`; `T3_CHROMIUM` points at another).
"""

import re
import time
from collections.abc import Iterator

import numpy as np
import pytest

from app.storage import Database, upgrade
from app.viewer import DatabasePlanSource, ViewerServer
from tests.viewer.browser import (
    HEIGHT, MAP_AREA, WIDTH, Browser, coloured_fraction, difference, find_chromium, magenta_fraction,
    map_point_on_screen, open_tab, rendered, virtual_time_screenshot,
)
from tests.viewer.plans import (
    MAPS, older, scenarios_folder, simulate, store_chip_plan, store_household_plan, store_trajectory_plan,
)
from app.scenarios import load_scenario

CHROMIUM = find_chromium()
pytestmark = pytest.mark.skipif(
    CHROMIUM is None, reason="Chromium is not installed (apt-get install chromium, or set T3_CHROMIUM)"
)


@pytest.fixture(scope="module")
def page(tmp_path_factory) -> Iterator[tuple[Browser, ViewerServer, dict[str, str]]]:
    folder = tmp_path_factory.mktemp("viewer")
    url = f"sqlite:///{folder / 't3.sqlite'}"
    upgrade(url)
    db = Database.from_url(url)
    campus = load_scenario("campus", MAPS)
    start = campus.robot.start
    trajectory = simulate([[14, 40, 20], [62, 72, 60]], (start.x, start.y, start.theta), v_max=2.0, w_max=3.0,
                          horizon=120)
    plans = {
        "campus": store_trajectory_plan(db, campus, "eventually in(Fountain)", trajectory, older(180)),
        "chip": store_chip_plan(db, older(120)),
        "household": store_household_plan(db, older(60)),
    }
    viewer = ViewerServer(DatabasePlanSource(db), port=0, poll_seconds=0.3,
                          scenarios_folder=scenarios_folder(folder / "scenarios")).start()
    browser = Browser(CHROMIUM, WIDTH, HEIGHT)
    try:
        yield browser, viewer, plans
    finally:
        browser.close()
        viewer.stop()
        db.dispose()


def _shown_time(browser: Browser) -> float:
    text = browser.evaluate("document.body.innerText")
    match = re.search(r"t = ([0-9.]+) s of", text)
    assert match, "the replay time is not shown"
    return float(match.group(1))


def test_page_renders_the_map(page):
    browser, viewer, plans = page
    open_tab(browser, viewer, viewer.url, plans["household"])
    shot = rendered(browser)
    assert coloured_fraction(shot, MAP_AREA) > 0.03, "the map area is blank"
    text = browser.evaluate("document.body.innerText")
    assert "WebGL unavailable" not in text
    assert browser.evaluate("document.querySelectorAll('canvas').length") >= 1
    assert "LivingRoom" in text and "Plan" in text


def test_plan_link_opens_that_plan(page):
    browser, viewer, plans = page
    session = open_tab(browser, viewer, viewer.plan_url(plans["chip"]), plans["chip"])
    assert browser.wait_for(
        f"[...document.querySelectorAll('input')].some(e => e.value.includes('{plans['chip'][:8]}'))"
    )
    assert session.scene.get_handle_by_name("/map/regions/wall1") is not None


def test_play_advances_the_shown_time(page):
    browser, viewer, plans = page
    session = open_tab(browser, viewer, viewer.plan_url(plans["household"]), plans["household"])
    rendered(browser)
    assert _shown_time(browser) == 0.0
    browser.click_text("button", "Play")
    browser.wait_for("/t = [1-9][0-9.]* s of/.test(document.body.innerText)", timeout=10)
    assert session.time > 0.5
    browser.click_text("button", "Pause")
    paused = _shown_time(browser)
    assert 0.0 < paused <= session.shown.track.duration


def test_picking_another_attempt_redraws_the_path(page):
    browser, viewer, plans = page
    session = open_tab(browser, viewer, viewer.plan_url(plans["household"]), plans["household"])
    before_points = np.array(session.scene.get_handle_by_name("/path/line").points)
    before = rendered(browser)

    box = browser.wait_for(
        "(() => { const e = [...document.querySelectorAll('input')]"
        ".find(e => e.value.startsWith('#5 trajectory'));"
        " if (!e) return null; const r = e.getBoundingClientRect();"
        " return [r.x + r.width / 2, r.y + r.height / 2]; })()"
    )
    browser.click(*box)
    browser.click_text("[role=option]", "#0 task · FAIL · rho -0.5")
    deadline = time.monotonic() + 10
    while session.details.content.find("Attempt #0") < 0 and time.monotonic() < deadline:
        time.sleep(0.05)
    assert session.shown.attempt_seq == 0, "the pick did not reach the server"
    after_points = np.array(session.scene.get_handle_by_name("/path/line").points)
    assert after_points.shape != before_points.shape
    assert session.scene.get_handle_by_name("/violations/0/marker") is not None

    deadline = time.monotonic() + 10
    while True:
        after = browser.screenshot()
        changed = difference(before, after, MAP_AREA)
        if changed > 0.005 or time.monotonic() > deadline:
            break
        time.sleep(0.3)
    assert changed > 0.005, f"the drawn path did not change on screen ({changed:.4f} of the map area)"


def _shows_chip(shot) -> bool:
    return magenta_fraction(shot, MAP_AREA) > 0.002


def _shows_a_map(shot) -> bool:
    return coloured_fraction(shot, MAP_AREA) > 0.03


def test_a_plan_link_never_shows_another_plan_first(page):
    """Screenshots from the navigation on, as fast as they come: each shows nothing yet or the linked
    (older, chip) plan, never the newest (household) one; the last shows the linked plan."""
    browser, viewer, plans = page
    browser.navigate("about:blank")  # nothing of an earlier test's page left on screen
    browser.wait_for("document.URL === 'about:blank' && document.readyState === 'complete'")
    browser.navigate(viewer.plan_url(plans["chip"]))
    deadline = time.monotonic() + 40
    shots = 0
    while time.monotonic() < deadline:
        try:
            shot = browser.screenshot()
        except RuntimeError:  # between the two documents there is no page to capture
            time.sleep(0.05)
            continue
        shots += 1
        if _shows_chip(shot):
            break
        assert not _shows_a_map(shot), f"screenshot {shots} of the link shows another plan"
        time.sleep(0.1)
    assert _shows_chip(shot), f"the linked plan was not drawn within 40 s ({shots} screenshots)"


@pytest.mark.slow
def test_a_virtual_time_screenshot_of_a_plan_link_shows_that_plan_or_loading(page):
    """The issue's reproduction: one-off `chromium --headless=new --virtual-time-budget=N --screenshot`
    runs of the chip plan's link. Virtual time runs ahead of the page's websocket, so a shot may catch
    the page before anything is drawn (the panel says "Loading the plan"); whatever it catches must
    not be another plan, and a drawn map must be the linked one."""
    _, viewer, plans = page
    caught = []
    for budget_ms in (20_000, 60_000, 120_000):
        shot = virtual_time_screenshot(CHROMIUM, viewer.plan_url(plans["chip"]), budget_ms, WIDTH, HEIGHT)
        caught.append((budget_ms, round(coloured_fraction(shot, MAP_AREA), 4), round(magenta_fraction(shot, MAP_AREA), 4)))
        assert _shows_chip(shot) or not _shows_a_map(shot), f"a shot shows another plan than the linked one: {caught}"
        if _shows_chip(shot):
            break


def test_an_unknown_plan_link_says_so_and_draws_nothing(page):
    browser, viewer, _ = page
    browser.navigate(viewer.plan_url("doesnotexist"))
    browser.wait_for("!!document.body && document.body.innerText.includes('Plan not found')", timeout=30)
    assert "There is no plan doesnotexist" in browser.evaluate("document.body.innerText").replace("`", "")
    viewer.wait_for_polls(3)  # the page does not fall back to another plan
    assert coloured_fraction(browser.screenshot(), (320, 160, 860, HEIGHT)) < 0.01, "a map was drawn"


def _label_pixels(shot, centre: tuple[int, int], half_width: int = 40, half_height: int = 9) -> tuple[int, int]:
    """(near-white, near-black) pixel counts around a label's place: its backing and its letters."""
    x, y = centre
    pixels = np.asarray(shot.crop((x - half_width, y - half_height, x + half_width, y + half_height)), dtype=int)
    return int((pixels.min(axis=2) > 215).sum()), int((pixels.max(axis=2) < 100).sum())


def _shows_label(shot, centre) -> bool:
    white, black = _label_pixels(shot, centre)
    return white > 120 and black > 15


def test_a_polygon_map_is_drawn_and_labelled_without_a_mouse_move(page):
    """The campus (120 m, polygon rooms, lake and wall, 18 trees): labels and the scale's label show with no
    mouse event sent to the page at all, and they are labels (hiding the labels' frame takes them away);
    the L-shaped lab is drawn as its polygon, not its bounding box."""
    browser, viewer, plans = page
    browser.navigate("about:blank")
    browser.wait_for("document.URL === 'about:blank' && document.readyState === 'complete'")
    session = open_tab(browser, viewer, viewer.plan_url(plans["campus"]), plans["campus"])
    assert session.scene.get_handle_by_name("/map/regions/Lab").vertices is not None  # a mesh, not a box
    drawn = rendered(browser)
    drawn_at = time.monotonic()
    scenario = load_scenario("campus", MAPS)
    library = map_point_on_screen(session, *scenario.region("Library").centre)
    lab = map_point_on_screen(session, *scenario.region("Lab").centre)
    while not (_shows_label(shot := browser.screenshot(), library) and _shows_label(shot, lab)):
        assert time.monotonic() - drawn_at < 30, f"no room labels {time.monotonic() - drawn_at:.0f} s after the map"
        time.sleep(0.3)
    scale = session.scene.get_handle_by_name("/map/scale/label")
    assert scale.text == "20 m"
    scale_at = map_point_on_screen(session, scale.position[0] + 4, scale.position[1])  # the text starts at the position
    assert _label_pixels(shot, scale_at, 20, 9)[1] > 8, "no scale label"

    inside, notch = map_point_on_screen(session, 75, 35), map_point_on_screen(session, 100, 35)  # in the L, and in its bounding box only
    r, g, b = (int(c) for c in shot.getpixel(inside))
    assert r - g > 40 and r - b > 40, f"the lab is not drawn red at {inside}: {(r, g, b)}"
    r, g, b = (int(c) for c in shot.getpixel(notch))
    assert max(r, g, b) - min(r, g, b) < 20, f"the lab's notch is coloured at {notch}: {(r, g, b)}"

    labels = session.scene.get_handle_by_name("/map/labels")
    labels.visible = False
    try:
        deadline = time.monotonic() + 20
        while _shows_label(hidden := browser.screenshot(), library) and time.monotonic() < deadline:
            time.sleep(0.3)
        assert not _shows_label(hidden, library) and not _shows_label(hidden, lab)
    finally:
        labels.visible = True
