"""Plans from before the first API key get an owner: `t3 api-key assign-unowned --to KEY_ID`."""

import subprocess
import sys

from tests.utils.paths import REPO_ROOT
from app.storage import Plan
from app.storage.plans import create_api_key, revoke_api_key
from tests.utils.api_server import fresh_settings, live_server
from tests.utils.submissions import STL

PAYLOAD = {"scenario": "household", "stl": STL}


def _assign_unowned(settings, key_id: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "app", "api-key", "assign-unowned", "--to", key_id, "--data-dir", str(settings.data_dir)],
        capture_output=True, text=True, timeout=60, cwd=REPO_ROOT,
    )


def test_cli_assign_unowned_gives_the_plans_from_before_the_first_key_to_that_key(tmp_path, migrated_sqlite):
    settings = fresh_settings(tmp_path, migrated_sqlite)
    with live_server(settings, migrate=False) as live:
        with live.client() as anonymous:
            before = [anonymous.post("/plans", json=PAYLOAD).json()["id"] for _ in range(2)]
        with live.database.write() as session:
            new = create_api_key(session, "ops")
            key, key_id = new.raw_key, new.record.id
        with live.client(headers={"Authorization": f"Bearer {key}"}) as http:
            assert http.get("/plans").json()["count"] == 0  # unreachable for everyone, the key too
            assert http.get(f"/plans/{before[0]}").status_code == 404

            result = _assign_unowned(settings, key_id)
            assert result.returncode == 0, result.stderr
            assert result.stdout.strip() == f"gave 2 plans without an owner to API key {key_id}"
            assert {plan["id"] for plan in http.get("/plans").json()["data"]} == set(before)
            assert http.get(f"/plans/{before[0]}").status_code == 200

            again = _assign_unowned(settings, key_id)
            assert again.stdout.strip() == f"gave 0 plans without an owner to API key {key_id}"


def test_cli_assign_unowned_refuses_an_unknown_or_revoked_key(tmp_path, migrated_sqlite):
    settings = fresh_settings(tmp_path, migrated_sqlite)
    with live_server(settings, migrate=False) as live:
        with live.client() as anonymous:
            plan_id = anonymous.post("/plans", json=PAYLOAD).json()["id"]
        with live.database.write() as session:
            revoked = create_api_key(session, "old").record.id
            revoke_api_key(session, revoked)
        for key_id in ("doesnotexist", revoked):
            result = _assign_unowned(settings, key_id)
            assert result.returncode == 1
            assert result.stderr.strip() == f"no active API key {key_id!r}: pass the id of one from `t3 api-key list`"
        with live.database.read() as session:
            assert session.get(Plan, plan_id).owner_key_id is None

