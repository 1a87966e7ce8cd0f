"""The replay page in headless Chromium once API keys exist: a plan's viewer_url link shows that plan
and lists only its key's plans; a link without a valid token shows a notice and no plan.

One browser and one viewer for the module, as in test_browser.py.
"""

import json
import time
from collections.abc import Iterator
from dataclasses import dataclass

import pytest

from app.storage import Database, upgrade
from app.storage.plans import create_api_key
from app.core.viewer_tokens import issue_viewer_token
from app.viewer import DatabasePlanSource, ViewerServer
from app.viewer.session import NO_ACCESS
from tests.viewer.browser import HEIGHT, MAP_AREA, WIDTH, Browser, coloured_fraction, find_chromium, magenta_fraction
from tests.viewer.plans import give_to, older, store_chip_plan, store_household_plan

CHROMIUM = find_chromium()
pytestmark = pytest.mark.skipif(
    CHROMIUM is None, reason="Chromium is not installed (apt-get install chromium, or set T3_CHROMIUM)"
)
SECRET = "viewer-secret-for-browser-tests"


@dataclass(frozen=True)
class KeyedPage:
    browser: Browser
    viewer: ViewerServer
    alice: str
    unowned: str
    alice_chip: str
    alice_household: str
    bob_household: str

    def link(self, plan_id: str, token: str | None) -> str:
        return self.viewer.plan_url(plan_id) + (f"&token={token}" if token is not None else "")

    def all_plans(self) -> list[str]:
        return [self.unowned, self.alice_chip, self.alice_household, self.bob_household]


@pytest.fixture(scope="module")
def keyed_page(tmp_path_factory) -> Iterator[KeyedPage]:
    url = f"sqlite:///{tmp_path_factory.mktemp('viewer') / 't3.sqlite'}"
    upgrade(url)
    db = Database.from_url(url)
    unowned = store_household_plan(db, older(300))
    with db.write() as session:
        alice, bob = create_api_key(session, "alice").record.id, create_api_key(session, "bob").record.id
    alice_chip = give_to(db, store_chip_plan(db, older(120)), alice)
    alice_household = give_to(db, store_household_plan(db, older(60)), alice)
    bob_household = give_to(db, store_household_plan(db, older(30)), bob)
    viewer = ViewerServer(DatabasePlanSource(db), port=0, poll_seconds=0.3, token_secret=SECRET).start()
    browser = Browser(CHROMIUM, WIDTH, HEIGHT)
    try:
        yield KeyedPage(browser, viewer, alice, unowned, alice_chip, alice_household, bob_household)
    finally:
        browser.close()
        viewer.stop()
        db.dispose()


def _page_text(browser: Browser) -> str:
    return browser.evaluate("document.body ? document.body.innerText : ''")


def _picker_options(browser: Browser, current: str) -> list[str]:
    """Open the plan picker (its input shows `current`) and read its options."""
    box = browser.wait_for(
        "(() => { const e = [...document.querySelectorAll('input')]"
        f".find(e => e.value.includes({json.dumps(current)}));"
        " if (!e) return null; const r = e.getBoundingClientRect();"
        " return [r.x + r.width / 2, r.y + r.height / 2]; })()"
    )
    browser.click(*box)
    return browser.wait_for(
        "(() => { const o = [...document.querySelectorAll('[role=option]')]"
        ".filter(e => e.getClientRects().length).map(e => e.textContent.trim());"
        " return o.length ? o : null; })()"
    )


def test_a_viewer_url_link_shows_that_plan_and_the_picker_lists_only_its_keys_plans(keyed_page):
    page = keyed_page
    browser = page.browser
    token = issue_viewer_token(SECRET, page.alice_chip, page.alice, valid_s=120)
    browser.navigate(page.link(page.alice_chip, token))
    browser.wait_for(f"!!document.body && document.body.innerText.includes('Plan {page.alice_chip[:8]}')", timeout=40)
    deadline = time.monotonic() + 30
    while magenta_fraction(shot := browser.screenshot(), MAP_AREA) <= 0.002 and time.monotonic() < deadline:
        time.sleep(0.3)
    assert magenta_fraction(shot, MAP_AREA) > 0.002, "the chip map of the linked plan was not drawn"

    options = _picker_options(browser, page.alice_chip[:8])
    assert {option.rsplit(" · ", 1)[-1] for option in options} == {page.alice_chip[:8], page.alice_household[:8]}
    text = _page_text(browser)
    assert page.bob_household[:8] not in text and page.unowned[:8] not in text


@pytest.mark.parametrize(("case", "title"), [
    ("no token", "This page needs a plan link"),
    ("bad token", "This plan link is not valid"),
    ("expired token", "This plan link has expired"),
])
def test_a_link_without_a_valid_token_shows_the_notice_and_no_plan(keyed_page, case, title):
    page = keyed_page
    browser = page.browser
    valid = issue_viewer_token(SECRET, page.alice_chip, page.alice, valid_s=120)
    token = {
        "no token": None,
        "bad token": issue_viewer_token("another secret", page.alice_chip, page.alice, valid_s=120),
        "expired token": issue_viewer_token(SECRET, page.alice_chip, page.alice, valid_s=60, now=time.time() - 120),
    }[case]
    assert token != valid
    browser.navigate("about:blank")  # nothing of an earlier test's page left on screen
    browser.wait_for("document.URL === 'about:blank' && document.readyState === 'complete'")
    browser.navigate(page.link(page.alice_chip, token))
    browser.wait_for(f"!!document.body && document.body.innerText.includes({json.dumps(title)})", timeout=40)
    time.sleep(1.5)  # a few poll rounds: nothing arrives later either
    text = _page_text(browser)
    for plan_id in page.all_plans():
        assert plan_id[:8] not in text, f"{case}: the page shows plan {plan_id}"
    assert "Kitchen" not in text and "Scenario" not in text
    assert browser.evaluate(f"[...document.querySelectorAll('input')].some(e => e.value === {json.dumps(NO_ACCESS)})")
    assert coloured_fraction(browser.screenshot(), (320, 160, 860, HEIGHT)) < 0.01, f"{case}: a map was drawn"
