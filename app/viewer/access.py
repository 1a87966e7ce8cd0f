"""Who may see which plans on the replay page: the page follows the API's keys.

While no API key is active (and `T3_REQUIRE_API_KEYS` is off) the page is open, like the API: every
plan is listed and `?plan=<id>` opens that plan. Once a key is active, a tab sees only what the token
in its link grants (`app.core.viewer_tokens`, put in a plan's `viewer_url` by the API): the
token's plan and, in the plan picker, the other plans of the key the token names. A tab without a
valid token gets a notice saying why and no plan data. The decision is taken once, when the tab opens.
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass
from datetime import datetime, timezone
from typing import Literal

from app.core.viewer_tokens import read_viewer_token


@dataclass(frozen=True)
class PageLink:
    """The query of a tab's URL: `?plan=<id>&token=<viewer token>` (either may be missing)."""

    plan: str | None = None
    token: str | None = None


@dataclass(frozen=True)
class OpenAccess:
    """No key is active: every plan; `plan_id` is the linked plan (None: the newest)."""

    plan_id: str | None

    def may_see(self, owner_key_id: str | None) -> bool:
        return True


@dataclass(frozen=True)
class KeyAccess:
    """A valid token: its plan first, and only the plans of `key_id`."""

    plan_id: str
    key_id: str

    def may_see(self, owner_key_id: str | None) -> bool:
        return owner_key_id == self.key_id


RefusalReason = Literal["no-secret", "no-token", "invalid-token", "expired-token", "inactive-key", "no-owner"]


@dataclass(frozen=True)
class Refused:
    """No plan data for this tab; `title` and `message` (markdown) say why and what to do."""

    reason: RefusalReason
    title: str
    message: str

    def may_see(self, owner_key_id: str | None) -> bool:
        return False


Access = OpenAccess | KeyAccess | Refused

_FRESH_LINK = "`GET /plans/<id>` with your API key answers a fresh `viewer_url`."


def decide_access(
    link: PageLink, *, active_keys: Collection[str], secret: str | None, require_keys: bool = False,
    now: float | None = None,
) -> Access:
    """What a tab opened at `link` may see, given the ids of the active API keys and the token secret."""
    if not active_keys and not require_keys:
        return OpenAccess(link.plan)
    if secret is None:
        return Refused(
            "no-secret", "Plan links cannot be checked",
            "API keys are in use, so this page shows a plan only to the link in the plan's `viewer_url`, "
            "but the replay page has no `T3_VIEWER_TOKEN_SECRET` to check that link's token with. Give the "
            "API and the replay page the same `T3_VIEWER_TOKEN_SECRET` (`t3 serve` makes one for the "
            "replay page it runs when none is set).",
        )
    if not link.token:
        return Refused(
            "no-token", "This page needs a plan link",
            "API keys are in use: open the link in a plan's `viewer_url` (it carries a token). " + _FRESH_LINK,
        )
    grant = read_viewer_token(secret, link.token)
    if grant is None:
        return Refused(
            "invalid-token", "This plan link is not valid",
            "Its token was not made by this service, or the link was cut short. " + _FRESH_LINK,
        )
    if grant.expired(now):
        until = datetime.fromtimestamp(grant.expires_at, timezone.utc)
        return Refused(
            "expired-token", "This plan link has expired",
            f"It was valid until {until:%Y-%m-%d %H:%M:%S} UTC (`T3_VIEWER_TOKEN_SECONDS`). " + _FRESH_LINK,
        )
    if grant.owner_key_id is None:
        return Refused(
            "no-owner", "This plan link is from before API keys",
            "It was made for a plan without an owner. An operator gives such plans an owner with "
            "`t3 api-key assign-unowned --to KEY_ID`; then " + _FRESH_LINK,
        )
    if grant.owner_key_id not in active_keys:
        return Refused(
            "inactive-key", "This plan link's API key is revoked",
            "The link was made for an API key that is no longer active.",
        )
    return KeyAccess(grant.plan_id, grant.owner_key_id)
