"""Issue 15, item 17 (API side): a plan's viewer_url carries a short-lived signed token the viewer verifies."""

from urllib.parse import parse_qs, urlsplit

from app.storage.plans import create_api_key
from app.core.viewer_tokens import issue_viewer_token, read_viewer_token
from tests.utils.api_server import CONFIGURED_LLM, fresh_settings, live_server
from tests.utils.submissions import STL

SECRET = "viewer-secret-for-tests"


def test_the_viewer_url_carries_a_token_naming_the_plan_and_its_owner(tmp_path, migrated_sqlite):
    settings = fresh_settings(tmp_path, migrated_sqlite, viewer_token_secret=SECRET, viewer_token_seconds=60)
    with live_server(settings, llm_settings=CONFIGURED_LLM, migrate=False) as live:
        with live.database.write() as session:
            key = create_api_key(session, "alice")
        with live.client(headers={"X-API-Key": key.raw_key}) as http:
            plan = http.post("/plans", json={"scenario": "household", "stl": STL}).json()
            listed = http.get("/plans").json()["data"][0]
    query = parse_qs(urlsplit(plan["viewer_url"]).query)
    assert query["plan"] == [plan["id"]]
    grant = read_viewer_token(SECRET, query["token"][0])
    assert (grant.plan_id, grant.owner_key_id, grant.expired()) == (plan["id"], key.record.id, False)
    assert read_viewer_token(SECRET, parse_qs(urlsplit(listed["viewer_url"]).query)["token"][0]).plan_id == plan["id"]


def test_a_token_is_refused_when_forged_tampered_or_expired():
    token = issue_viewer_token(SECRET, "a" * 32, None, valid_s=60, now=1000.0)
    grant = read_viewer_token(SECRET, token)
    assert (grant.plan_id, grant.owner_key_id) == ("a" * 32, None)
    assert not grant.expired(now=1059.0) and grant.expired(now=1061.0)
    assert read_viewer_token("another secret", token) is None
    other = issue_viewer_token(SECRET, "b" * 32, None, valid_s=60, now=1000.0)
    forged = token.split(".")[0] + "." + other.split(".")[1]
    assert read_viewer_token(SECRET, forged) is None
    assert read_viewer_token(SECRET, "not a token") is None
    assert read_viewer_token(SECRET, "") is None


def test_without_a_secret_the_viewer_url_has_no_token(client):
    plan = client.post("/plans", json={"scenario": "household", "stl": STL}).json()
    assert "token=" not in plan["viewer_url"]
