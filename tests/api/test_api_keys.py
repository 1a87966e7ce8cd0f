"""Optional API keys: off while none exists, then required; hashed at rest; plans belong to their key."""

import hashlib
import subprocess
import sys

import pytest

from app.core.config import SQLITE_FILE_NAME
from tests.utils.paths import REPO_ROOT
from app.storage.plans import create_api_key, find_api_key
from tests.utils.api_server import fresh_settings, live_server
from tests.utils.problems import assert_problem
from tests.utils.submissions import STL

PAYLOAD = {"scenario": "household", "stl": STL}


def make_key(server, name: str) -> str:
    with server.database.write() as session:
        return create_api_key(session, name).raw_key


def test_no_key_needed_while_none_exists(client):
    assert client.post("/plans", json=PAYLOAD).status_code == 202
    assert client.get("/plans").json()["count"] == 1


def test_once_a_key_exists_requests_without_one_get_401(llm_server):
    make_key(llm_server, "ci")
    with llm_server.client() as http:
        for response in (http.get("/plans"), http.post("/plans", json=PAYLOAD), http.get("/scenarios")):
            body = assert_problem(response, 401, "api-key-required")
            assert response.headers["www-authenticate"] == "Bearer"
            assert "t3 api-key create" in body["detail"]
        assert http.get("/healthz").status_code == 200  # probes stay open
        assert http.get("/readyz").status_code == 200


def test_wrong_or_revoked_key_is_401_and_never_echoed(llm_server):
    from app.storage.plans import revoke_api_key

    key = make_key(llm_server, "alice")
    with llm_server.client() as http:
        wrong = key[:-4] + "AAAA"
        response = http.get("/plans", headers={"Authorization": f"Bearer {wrong}"})
        assert_problem(response, 401, "invalid-api-key")
        assert wrong not in response.text
        with llm_server.database.write() as session:
            assert revoke_api_key(session, find_api_key(session, key).id)
        assert_problem(http.get("/plans", headers={"X-API-Key": key}), 401, "invalid-api-key")


def test_each_plan_belongs_to_its_key(llm_server):
    alice, bob = make_key(llm_server, "alice"), make_key(llm_server, "bob")
    with llm_server.client(headers={"Authorization": f"Bearer {alice}"}) as as_alice, llm_server.client(
        headers={"X-API-Key": bob}
    ) as as_bob:
        created = as_alice.post("/plans", json=PAYLOAD, headers={"Idempotency-Key": "same"})
        assert created.status_code == 202
        plan_id = created.json()["id"]
        assert as_alice.get(f"/plans/{plan_id}").status_code == 200
        for path in (f"/plans/{plan_id}", f"/plans/{plan_id}/attempts", f"/plans/{plan_id}/events"):
            assert_problem(as_bob.get(path), 404, "plan-not-found")
        assert_problem(as_bob.post(f"/plans/{plan_id}/cancel"), 404, "plan-not-found")
        assert as_bob.get("/plans").json()["count"] == 0
        # Idempotency keys are per API key: bob's "same" is a new plan, not alice's.
        bobs = as_bob.post("/plans", json=PAYLOAD, headers={"Idempotency-Key": "same"})
        assert bobs.status_code == 202 and bobs.json()["id"] != plan_id
        assert [plan["id"] for plan in as_alice.get("/plans").json()["data"]] == [plan_id]


def test_keys_are_hashed_at_rest(llm_server):
    key = make_key(llm_server, "alice")
    with llm_server.client(headers={"X-API-Key": key}) as http:
        assert http.post("/plans", json=PAYLOAD).status_code == 202
    llm_server.database.dispose()  # checkpoint the WAL into the file
    raw = b"".join(path.read_bytes() for path in llm_server.settings.data_dir.glob(SQLITE_FILE_NAME + "*"))
    assert key.encode() not in raw
    assert key[8:].encode() not in raw  # not even the part after the display prefix
    assert hashlib.sha256(key.encode()).hexdigest().encode() in raw


def test_require_api_keys_setting_refuses_anonymous_use(tmp_path, migrated_sqlite):
    settings = fresh_settings(tmp_path, migrated_sqlite, require_api_keys=True)
    with live_server(settings, migrate=False) as live, live.client() as http:
        assert_problem(http.get("/plans"), 401, "api-key-required")


@pytest.mark.slow
def test_cli_api_key_create_prints_a_working_key(tmp_path, migrated_sqlite):
    settings = fresh_settings(tmp_path, migrated_sqlite)
    result = subprocess.run(
        [sys.executable, "-m", "app", "api-key", "create", "--name", "ops", "--data-dir", str(settings.data_dir)],
        capture_output=True, text=True, timeout=60, cwd=REPO_ROOT,
    )
    assert result.returncode == 0, result.stderr
    key = result.stdout.strip()
    assert key.startswith("t3_") and key not in result.stderr
    listed = subprocess.run(
        [sys.executable, "-m", "app", "api-key", "list", "--data-dir", str(settings.data_dir)],
        capture_output=True, text=True, timeout=60, cwd=REPO_ROOT,
    )
    assert "ops" in listed.stdout and key not in listed.stdout and key[:8] in listed.stdout
    with live_server(settings, migrate=False) as live, live.client() as http:
        assert_problem(http.get("/plans"), 401, "api-key-required")
        assert http.get("/plans", headers={"Authorization": f"Bearer {key}"}).status_code == 200
