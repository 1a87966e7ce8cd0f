"""The replay page's access decision: open while no API key is active, else only what a link's token grants."""

import pytest

from app.core.viewer_tokens import issue_viewer_token
from app.viewer.access import KeyAccess, OpenAccess, PageLink, Refused, decide_access

SECRET = "viewer-secret-for-tests"
PLAN = "a" * 32
ALICE, BOB = "alice-key-id", "bob-key-id"
NOW = 1_800_000_000.0


def _token(owner: str | None = ALICE, *, plan: str = PLAN, secret: str = SECRET, issued: float = NOW) -> str:
    return issue_viewer_token(secret, plan, owner, valid_s=900, now=issued)


def _decide(link: PageLink, keys=(ALICE, BOB), secret: str | None = SECRET, require_keys: bool = False):
    return decide_access(link, active_keys=frozenset(keys), secret=secret, require_keys=require_keys, now=NOW)


def test_without_keys_the_page_is_open_and_follows_the_plan_link():
    assert _decide(PageLink(plan=PLAN), keys=()) == OpenAccess(PLAN)
    assert _decide(PageLink(), keys=(), secret=None) == OpenAccess(None)
    assert OpenAccess(None).may_see(ALICE) and OpenAccess(None).may_see(None)


def test_a_valid_token_grants_its_plan_and_its_keys_plans_only():
    access = _decide(PageLink(plan=PLAN, token=_token()))
    assert access == KeyAccess(PLAN, ALICE)
    assert access.may_see(ALICE) and not access.may_see(BOB) and not access.may_see(None)


def test_the_token_names_the_plan_not_the_plan_parameter():
    assert _decide(PageLink(plan="b" * 32, token=_token())) == KeyAccess(PLAN, ALICE)


@pytest.mark.parametrize(("link", "secret", "reason", "title"), [
    (PageLink(plan=PLAN), SECRET, "no-token", "This page needs a plan link"),
    (PageLink(plan=PLAN, token=_token()), None, "no-secret", "Plan links cannot be checked"),
    (PageLink(plan=PLAN, token=_token(secret="another secret")), SECRET, "invalid-token", "This plan link is not valid"),
    (PageLink(plan=PLAN, token=_token()[:-3]), SECRET, "invalid-token", "This plan link is not valid"),
    (PageLink(plan=PLAN, token="not a token"), SECRET, "invalid-token", "This plan link is not valid"),
    (PageLink(plan=PLAN, token=_token(issued=NOW - 901)), SECRET, "expired-token", "This plan link has expired"),
    (PageLink(plan=PLAN, token=_token(owner="revoked-key-id")), SECRET, "inactive-key", "This plan link's API key is revoked"),
    (PageLink(plan=PLAN, token=_token(owner=None)), SECRET, "no-owner", "This plan link is from before API keys"),
])
def test_with_keys_a_tab_without_a_valid_token_is_refused_saying_why(link, secret, reason, title):
    refused = _decide(link, secret=secret)
    assert isinstance(refused, Refused)
    assert (refused.reason, refused.title) == (reason, title)
    assert not refused.may_see(ALICE) and not refused.may_see(None)


def test_refusals_say_what_to_do():
    assert "T3_VIEWER_TOKEN_SECRET" in _decide(PageLink(token=_token()), secret=None).message
    assert "viewer_url" in _decide(PageLink(plan=PLAN)).message
    expired = _decide(PageLink(token=_token(issued=NOW - 901)))
    assert expired.message == (
        "It was valid until 2027-01-15 07:59:59 UTC (`T3_VIEWER_TOKEN_SECONDS`). "
        "`GET /plans/<id>` with your API key answers a fresh `viewer_url`."
    )
    assert "t3 api-key assign-unowned --to KEY_ID" in _decide(PageLink(token=_token(owner=None))).message


def test_require_api_keys_closes_the_page_before_the_first_key():
    assert _decide(PageLink(plan=PLAN), keys=(), require_keys=True).reason == "no-token"
    assert _decide(PageLink(plan=PLAN, token=_token()), keys=(), require_keys=True).reason == "inactive-key"
