"""`t3 view` as a real process against a data folder."""

import os
import re
import signal
import subprocess
import sys
import time
import urllib.request

from app.storage import upgrade


def _t3(*args: str, **kwargs) -> subprocess.Popen:
    env = {**os.environ, "T3_DATABASE_URL": "", "DATABASE_URL": ""}
    return subprocess.Popen(
        [sys.executable, "-m", "app", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
        **kwargs,
    )


def test_view_serves_the_page_until_terminated(tmp_path):
    upgrade(f"sqlite:///{tmp_path / 't3.sqlite'}")
    process = _t3("view", "--port", "0", "--data-dir", str(tmp_path))
    try:
        url = None
        deadline = time.monotonic() + 30
        while url is None and time.monotonic() < deadline:
            line = process.stderr.readline()
            if not line and process.poll() is not None:
                break
            match = re.search(r"T3 replay page at (http://127\.0\.0\.1:\d+/)", line)
            url = match.group(1) if match else None
        assert url, f"no URL announced; exit {process.poll()}"
        with urllib.request.urlopen(url, timeout=10) as response:
            assert response.status == 200 and "viser" in response.read().decode().lower()
    finally:
        process.send_signal(signal.SIGTERM)
        process.communicate(timeout=20)  # drains and closes the pipes
    assert process.returncode == 0


def test_view_refuses_a_database_without_schema(tmp_path):
    process = _t3("view", "--port", "0", "--data-dir", str(tmp_path))
    _, err = process.communicate(timeout=30)
    assert process.returncode == 2
    assert "t3 migrate" in err and "t3.sqlite" in err
