"""/docs and /redoc render in a real browser from assets the API serves itself (no CDN, no internet)."""

import re

import pytest

from tests.viewer.browser import Browser, find_chromium

CHROMIUM = find_chromium()
needs_chromium = pytest.mark.skipif(
    CHROMIUM is None, reason="Chromium is not installed (apt-get install chromium, or set T3_CHROMIUM)"
)
OPERATIONS = ["/plans", "/plans/{plan_id}", "/plans/{plan_id}/attempts", "/plans/{plan_id}/events",
              "/plans/{plan_id}/cancel", "/scenarios", "/scenarios/{name}", "/healthz", "/readyz"]


@pytest.mark.parametrize("page", ["/docs", "/redoc"])
def test_docs_pages_load_nothing_from_another_host(server, page):
    with server.client() as http:
        html = http.get(page).text
        assets = re.findall(r"""(?:src|href)\s*=\s*["']([^"']+)""", html)
        assert assets, html
        assert all(asset.startswith("/") for asset in assets), assets
        for asset in assets:
            assert http.get(asset).status_code == 200, asset


@needs_chromium
@pytest.mark.browser
@pytest.mark.slow
def test_swagger_ui_and_redoc_list_the_operations_in_a_browser(server):
    browser = Browser(CHROMIUM, 1280, 900)
    try:
        browser.navigate(f"{server.url}/docs")
        paths = browser.wait_for(
            "(() => { const p = [...document.querySelectorAll('.opblock-summary-path')].map(e => e.textContent.trim());"
            " return p.length >= 10 ? p : null; })()", timeout=30,
        )
        assert set(OPERATIONS) <= {path.replace("\u200b", "") for path in paths}
        hosts = browser.evaluate("[...new Set(performance.getEntriesByType('resource').map(e => new URL(e.name).host))]")
        assert hosts == [server.url.removeprefix("http://")], hosts

        browser.navigate(f"{server.url}/redoc")
        text = browser.wait_for(
            "document.body !== null && document.body.innerText.includes('/plans/{plan_id}/attempts')"
            " && document.body.innerText", timeout=30
        )
        assert "T3 planning service" in text and "/scenarios/{name}" in text
    finally:
        browser.close()
