"""`t3 view` as a real process against a data folder."""

import os
import re
import signal
import subprocess
import sys
import time
import urllib.request
from urllib.parse import urlsplit

from app.storage import Database, upgrade
from app.storage.plans import create_api_key
from app.core.viewer_tokens import issue_viewer_token
from tests.utils.viewer_tab import ProtocolTab
from tests.viewer.plans import give_to, older, store_chip_plan


def _t3(*args: str, env: dict[str, str] | None = None, **kwargs) -> subprocess.Popen:
    clean = {key: value for key, value in os.environ.items() if not key.startswith(("T3_", "DATABASE_URL"))}
    return subprocess.Popen(
        [sys.executable, "-m", "app", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**clean, **(env or {})}, **kwargs,
    )


def _announced(process: subprocess.Popen) -> tuple[str, str]:
    """The replay page's URL `t3 view` announces, and what it wrote to stderr until then."""
    lines: list[str] = []
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        line = process.stderr.readline()
        if not line and process.poll() is not None:
            break
        lines.append(line)
        if match := re.search(r"T3 replay page at (http://127\.0\.0\.1:\d+/)", line):
            return match.group(1), "".join(lines)
    raise AssertionError(f"no URL announced; exit {process.poll()}: {''.join(lines)}")


def _stop(process: subprocess.Popen) -> None:
    process.send_signal(signal.SIGTERM)
    process.communicate(timeout=20)  # drains and closes the pipes


def test_view_serves_the_page_until_terminated(tmp_path):
    upgrade(f"sqlite:///{tmp_path / 't3.sqlite'}")
    process = _t3("view", "--port", "0", "--data-dir", str(tmp_path))
    try:
        url, _ = _announced(process)
        with urllib.request.urlopen(url, timeout=10) as response:
            assert response.status == 200 and "viser" in response.read().decode().lower()
    finally:
        _stop(process)
    assert process.returncode == 0


def test_view_checks_plan_links_with_the_configured_secret_once_keys_exist(tmp_path):
    url = f"sqlite:///{tmp_path / 't3.sqlite'}"
    upgrade(url)
    db = Database.from_url(url)
    with db.write() as session:
        key_id = create_api_key(session, "ops").record.id
    plan_id = give_to(db, store_chip_plan(db, older(10)), key_id)
    db.dispose()

    unchecked = _t3("view", "--port", "0", "--data-dir", str(tmp_path))
    try:
        _, said = _announced(unchecked)
    finally:
        _stop(unchecked)
    assert "API keys are in use but T3_VIEWER_TOKEN_SECRET is not set" in said

    checked = _t3("view", "--port", "0", "--data-dir", str(tmp_path), env={"T3_VIEWER_TOKEN_SECRET": "s3cret-for-view"})
    try:
        page, said = _announced(checked)
        token = issue_viewer_token("s3cret-for-view", plan_id, key_id, valid_s=60)
        with ProtocolTab(urlsplit(page).port, plan=plan_id, token=token) as tab:
            deadline = time.monotonic() + 20
            while f"Plan `{plan_id[:8]}`".encode() not in b"".join(tab.received) and time.monotonic() < deadline:
                time.sleep(0.1)
            sent = b"".join(tab.received)
    finally:
        _stop(checked)
    assert "T3_VIEWER_TOKEN_SECRET" not in said
    assert f"Plan `{plan_id[:8]}`".encode() in sent and b"goal1" in sent


def test_view_refuses_a_database_without_schema(tmp_path):
    process = _t3("view", "--port", "0", "--data-dir", str(tmp_path))
    _, err = process.communicate(timeout=30)
    assert process.returncode == 2
    assert "t3 migrate" in err and "t3.sqlite" in err
