"""Short-lived signed viewer tokens: what lets the replay page show one plan to whoever holds its link.

The API puts a token in each plan's `viewer_url` when `T3_VIEWER_TOKEN_SECRET` is set; the viewer
reads it with the same secret (`read_viewer_token`, then `ViewerGrant.expired`, so that it can say
whether a link was forged or only expired) and shows only the plan the token names (and, for a plan
picker, only plans of the token's owner key). A token is
`<base64url(plan id, owner key id, expiry)>.<base64url(HMAC-SHA256)>`: not secret, but unforgeable
without the secret, and useless after it expires.
"""

import base64
import binascii
import hashlib
import hmac
import time
from dataclasses import dataclass

_ANONYMOUS_OWNER = "-"


@dataclass(frozen=True)
class ViewerGrant:
    """What a valid token allows: viewing `plan_id`, which belongs to `owner_key_id` (None: anonymous)."""

    plan_id: str
    owner_key_id: str | None
    expires_at: int  # Unix seconds

    def expired(self, now: float | None = None) -> bool:
        return self.expires_at < (time.time() if now is None else now)


def issue_viewer_token(secret: str, plan_id: str, owner_key_id: str | None, *, valid_s: float, now: float | None = None) -> str:
    expires_at = int((time.time() if now is None else now) + valid_s)
    payload = f"{plan_id}:{owner_key_id or _ANONYMOUS_OWNER}:{expires_at}".encode()
    return f"{_encode(payload)}.{_encode(_signature(secret, payload))}"


def read_viewer_token(secret: str, token: str) -> ViewerGrant | None:
    """The grant a token carries, expired or not (to tell an expired link from a forged one);
    None when it is malformed or signed with another secret."""
    encoded_payload, _, encoded_signature = token.partition(".")
    try:
        payload, signature = _decode(encoded_payload), _decode(encoded_signature)
    except (binascii.Error, ValueError):
        return None
    if not hmac.compare_digest(signature, _signature(secret, payload)):
        return None
    try:
        plan_id, owner, expires_text = payload.decode().split(":")
        expires_at = int(expires_text)
    except ValueError:
        return None
    return ViewerGrant(plan_id, None if owner == _ANONYMOUS_OWNER else owner, expires_at)


def _signature(secret: str, payload: bytes) -> bytes:
    return hmac.new(secret.encode(), b"t3-viewer-token\0" + payload, hashlib.sha256).digest()


def _encode(data: bytes) -> str:
    return base64.urlsafe_b64encode(data).decode().rstrip("=")


def _decode(text: str) -> bytes:
    return base64.urlsafe_b64decode((text + "=" * (-len(text) % 4)).encode())
