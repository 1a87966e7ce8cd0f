"""`t3 scenarios create FILE` against a real running API: created, refused with the API's words, a new
version with --new-version, the key from T3_API_KEY."""

import os
import subprocess
import sys

import pytest

from app.storage.plans import create_api_key
from tests.utils.paths import REPO_ROOT
from tests.utils.user_maps import OFFICE, REFUSALS, as_yaml, office


def _create(server, *args, api_key: str | None = None):
    env = {key: value for key, value in os.environ.items() if not key.startswith("T3_")}
    if api_key:
        env["T3_API_KEY"] = api_key
    return subprocess.run(
        [sys.executable, "-m", "app", "scenarios", "create", *args, "--url", server.url],
        capture_output=True, text=True, timeout=60, cwd=REPO_ROOT, env=env,
    )


@pytest.mark.slow  # five `t3` processes
def test_t3_scenarios_create_sends_the_file_with_the_callers_key(server, tmp_path):
    with server.database.write() as session:
        key = create_api_key(session, "alice").raw_key
    path = tmp_path / "office.yaml"
    path.write_bytes(as_yaml(OFFICE))

    anonymous = _create(server, str(path))
    assert anonymous.returncode == 1 and "(HTTP 401) Set T3_API_KEY to your key." in anonymous.stderr

    created = _create(server, str(path), api_key=key)
    assert created.returncode == 0, created.stderr
    assert created.stdout.startswith("created scenario 'office' version 1 (content hash ")

    again = _create(server, str(path), api_key=key)
    assert again.returncode == 2 and "PUT /scenarios/office makes a new version" in again.stderr

    path.write_bytes(as_yaml(office(title="Office floor, second try")))
    updated = _create(server, str(path), "--new-version", api_key=key)
    assert updated.returncode == 0 and updated.stdout.startswith("updated scenario 'office' version 2"), updated.stderr
    with server.client(headers={"Authorization": f"Bearer {key}"}) as http:
        assert http.get("/scenarios/office").json()["title"] == "Office floor, second try"

    _, document, _, path_in_document, words, _ = next(case for case in REFUSALS if case[2] == "start-blocked")
    bad = tmp_path / "bad.yaml"
    bad.write_bytes(as_yaml(document))
    refused = _create(server, str(bad), "--new-version", api_key=key)
    assert refused.returncode == 2
    assert f"error: {bad}: {path_in_document}: the start (6, 2.5) {words}" in refused.stderr and "(HTTP 422)" in refused.stderr


def test_t3_scenarios_create_says_when_the_service_is_unreachable(tmp_path):
    path = tmp_path / "office.yaml"
    path.write_bytes(as_yaml(OFFICE))
    done = subprocess.run(
        [sys.executable, "-m", "app", "scenarios", "create", str(path), "--url", "http://127.0.0.1:9"],
        capture_output=True, text=True, timeout=60, cwd=REPO_ROOT,
    )
    assert done.returncode == 1 and "cannot reach the service at http://127.0.0.1:9" in done.stderr
