"""Headless Chromium driven over the DevTools protocol (a websocket; no browser download, no playwright).

Flags from ../shared/notes/anchors.md: SwiftShader through ANGLE renders WebGL headless
(`--use-gl=swiftshader` breaks it); a fresh profile and no background traffic keep it offline.
"""

from __future__ import annotations

import base64
import io
import itertools
import json
import os
import re
import shutil
import subprocess
import tempfile
import time
import urllib.request
from pathlib import Path

import numpy as np
from PIL import Image
from websockets.sync.client import connect

CHROMIUM_CANDIDATES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
FLAGS = (
    "--headless", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
    "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run",
    "--no-default-browser-check", "--disable-extensions", "--mute-audio", "--hide-scrollbars",
)


def find_chromium() -> str | None:
    explicit = os.environ.get("T3_CHROMIUM")
    if explicit:
        return explicit if Path(explicit).exists() else None
    return next((path for name in CHROMIUM_CANDIDATES if (path := shutil.which(name))), None)


class Browser:
    """One Chromium process with one page; `evaluate`, `click`, `screenshot`."""

    def __init__(self, executable: str, width: int = 1280, height: int = 800) -> None:
        self.width, self.height = width, height
        self._profile = tempfile.mkdtemp(prefix="t3-chromium-")
        self._process = subprocess.Popen(
            [executable, *FLAGS, f"--user-data-dir={self._profile}", "--remote-debugging-port=0",
             f"--window-size={width},{height}", "about:blank"],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
        )
        port = self._devtools_port()
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10) as response:
            pages = [t for t in json.load(response) if t.get("type") == "page"]
        self._ws = connect(pages[0]["webSocketDebuggerUrl"], max_size=None, open_timeout=10)
        self._ids = itertools.count(1)
        self.console: list[str] = []
        self.send("Runtime.enable")
        self.send("Page.enable")
        self.send("Emulation.setDeviceMetricsOverride",
                  {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": False})

    def _devtools_port(self, timeout: float = 20.0) -> int:
        deadline = time.monotonic() + timeout
        assert self._process.stderr is not None
        while time.monotonic() < deadline:
            line = self._process.stderr.readline()
            if not line:
                if self._process.poll() is not None:
                    raise RuntimeError(f"chromium exited with {self._process.returncode}")
                continue
            match = re.search(r"DevTools listening on ws://[^:]+:(\d+)/", line)
            if match:
                return int(match.group(1))
        raise TimeoutError("chromium did not open its DevTools port")

    def send(self, method: str, params: dict | None = None, timeout: float = 20.0) -> dict:
        message_id = next(self._ids)
        self._ws.send(json.dumps({"id": message_id, "method": method, "params": params or {}}))
        deadline = time.monotonic() + timeout
        while True:
            message = json.loads(self._ws.recv(timeout=max(0.01, deadline - time.monotonic())))
            if message.get("id") == message_id:
                if "error" in message:
                    raise RuntimeError(f"{method}: {message['error']}")
                return message.get("result", {})
            if message.get("method") == "Runtime.consoleAPICalled":
                args = message["params"].get("args", [])
                self.console.append(" ".join(str(a.get("value", a.get("description", ""))) for a in args))

    def navigate(self, url: str) -> None:
        self.send("Page.navigate", {"url": url})

    def evaluate(self, expression: str):
        result = self.send("Runtime.evaluate", {"expression": expression, "returnByValue": True, "awaitPromise": True})
        if "exceptionDetails" in result:
            raise RuntimeError(f"{expression[:80]}...: {result['exceptionDetails']}")
        return result["result"].get("value")

    def wait_for(self, expression: str, timeout: float = 15.0, interval: float = 0.1):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            value = self.evaluate(expression)
            if value:
                return value
            time.sleep(interval)
        raise TimeoutError(f"not true within {timeout} s: {expression}")

    def click(self, x: float, y: float) -> None:
        for kind in ("mousePressed", "mouseReleased"):
            self.send("Input.dispatchMouseEvent", {"type": kind, "x": x, "y": y, "button": "left", "clickCount": 1})

    def click_text(self, selector: str, text: str) -> None:
        """Click the centre of the first element matching `selector` whose text is `text`."""
        box = self.wait_for(
            f"""(() => {{
                const el = [...document.querySelectorAll({json.dumps(selector)})]
                    .find(e => e.textContent.trim() === {json.dumps(text)} && e.getClientRects().length);
                if (!el) return null;
                el.scrollIntoView({{block: 'center'}});
                const r = el.getBoundingClientRect();
                return [r.x + r.width / 2, r.y + r.height / 2];
            }})()"""
        )
        self.click(*box)

    def screenshot(self) -> Image.Image:
        data = self.send("Page.captureScreenshot", {"format": "png"})["data"]
        return Image.open(io.BytesIO(base64.b64decode(data))).convert("RGB")

    def close(self) -> None:
        try:
            self._ws.close()
        finally:
            self._process.terminate()
            try:
                self._process.wait(10)
            except subprocess.TimeoutExpired:
                self._process.kill()
                self._process.wait(5)
            self._process.stderr.close()
            shutil.rmtree(self._profile, ignore_errors=True)


def virtual_time_screenshot(executable: str, url: str, budget_ms: int, width: int = 1280,
                            height: int = 800) -> Image.Image:
    """What a one-shot `chromium --headless=new --virtual-time-budget=... --screenshot` of `url` shows.

    Virtual time runs ahead of the page's websocket, so the screenshot may catch the page at any
    point of its start; that is the point: whatever it catches must be right.
    """
    with tempfile.TemporaryDirectory(prefix="t3-chromium-") as profile:
        target = Path(profile) / "shot.png"
        subprocess.run(
            [executable, "--headless=new", *FLAGS[1:], f"--user-data-dir={profile}/profile",
             f"--window-size={width},{height}", f"--virtual-time-budget={budget_ms}", f"--screenshot={target}", url],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=180, check=True,
        )
        return Image.open(target).convert("RGB")


def magenta_fraction(image: Image.Image, box: tuple[int, int, int, int] | None = None) -> float:
    """Share of strongly magenta pixels (the chip map's goal tiles; no household region has the colour)."""
    pixels = np.asarray(image.crop(box) if box else image, dtype=int)
    r, g, b = pixels[..., 0], pixels[..., 1], pixels[..., 2]
    return float(((r > 150) & (g < 110) & (b > 130)).mean())


def coloured_fraction(image: Image.Image, box: tuple[int, int, int, int] | None = None) -> float:
    """Share of pixels that are clearly coloured (not white, grey or black)."""
    pixels = np.asarray(image.crop(box) if box else image, dtype=int)
    saturation = pixels.max(axis=2) - pixels.min(axis=2)
    return float((saturation > 40).mean())


def difference(a: Image.Image, b: Image.Image, box: tuple[int, int, int, int] | None = None) -> float:
    """Share of pixels that differ clearly between two screenshots."""
    pa = np.asarray(a.crop(box) if box else a, dtype=int)
    pb = np.asarray(b.crop(box) if box else b, dtype=int)
    return float((np.abs(pa - pb).max(axis=2) > 30).mean())


# The replay page's tab, map and camera, as the browser tests read them (in a WIDTH x HEIGHT window).

WIDTH, HEIGHT = 1280, 800
MAP_AREA = (0, 0, 860, HEIGHT)  # left of the side panel


def open_tab(browser: Browser, viewer, url: str, plan_id: str):
    """Load `url` and return the tab's session once it shows `plan_id`."""
    known = {id(s) for s in viewer.sessions()}
    browser.navigate(url)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        fresh = [s for s in viewer.sessions() if id(s) not in known and not s.closed]
        if fresh and fresh[0].shown.plan_id == plan_id:
            return fresh[0]
        time.sleep(0.1)
    raise AssertionError(f"no tab showing plan {plan_id} within 30 s of loading {url}")


def rendered(browser: Browser, minimum: float = 0.03, timeout: float = 20.0) -> Image.Image:
    """A screenshot once the map area is coloured (or after `timeout`)."""
    deadline = time.monotonic() + timeout
    while True:
        shot = browser.screenshot()
        if coloured_fraction(shot, MAP_AREA) >= minimum or time.monotonic() > deadline:
            return shot
        time.sleep(0.3)


def map_point_on_screen(session, x: float, y: float) -> tuple[int, int]:
    """Where the map point (x, y) is on the page: the top-down camera the tab reports (+y up on screen)."""
    camera = session.client.camera
    height = camera.position[2] - camera.look_at[2]
    metres_per_px = 2 * height * np.tan(camera.fov / 2) / camera.image_height
    return (int(round(camera.image_width / 2 + (x - camera.look_at[0]) / metres_per_px)),
            int(round(camera.image_height / 2 - (y - camera.look_at[1]) / metres_per_px)))
