"""Take the README's replay screenshot: `python -m tests.viewer.screenshot docs/replay.png`.

A household plan (stored as a worker stores it) replayed half-way in headless Chromium.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

from app.storage import Database, upgrade
from app.viewer import DatabasePlanSource, ViewerServer
from tests.viewer.browser import Browser, coloured_fraction, find_chromium
from tests.viewer.plans import older, store_chip_plan, store_household_plan


def take(target: Path, seq: int | None = None, at: float = 3.0, width: int = 1280, height: int = 800) -> None:
    chromium = find_chromium()
    if chromium is None:
        raise SystemExit("Chromium is not installed (apt-get install chromium, or set T3_CHROMIUM)")
    with tempfile.TemporaryDirectory() as folder:
        url = f"sqlite:///{Path(folder) / 't3.sqlite'}"
        upgrade(url)
        db = Database.from_url(url)
        store_chip_plan(db, older(120))
        plan_id = store_household_plan(db, older(60))
        with ViewerServer(DatabasePlanSource(db)) as viewer:
            browser = Browser(chromium, width, height)
            try:
                browser.navigate(viewer.plan_url(plan_id))
                session = viewer.wait_for_session(30)
                deadline = time.monotonic() + 30
                while session.shown.plan_id != plan_id and time.monotonic() < deadline:  # the link is read first
                    time.sleep(0.1)
                if seq is not None:
                    session.show_attempt(seq)
                session.time_slider.value = at
                browser.wait_for("document.querySelectorAll('canvas').length > 0")
                # the "software WebGL" notice is about this headless browser, not about the page
                browser.wait_for("document.body.innerText.includes('Software WebGL') || true")
                time.sleep(1.5)
                browser.evaluate(
                    "document.querySelectorAll('.mantine-Notification-root, .mantine-Notifications-root')"
                    ".forEach(e => e.remove())"
                )
                time.sleep(1.0)
                shot = browser.screenshot()
            finally:
                browser.close()
        db.dispose()
    target.parent.mkdir(parents=True, exist_ok=True)
    shot.save(target, optimize=True)
    print(f"{target}: {shot.width}x{shot.height}, {coloured_fraction(shot):.1%} coloured pixels")


if __name__ == "__main__":
    take(Path(sys.argv[1] if len(sys.argv) > 1 else "docs/replay.png"))
