"""Opaque page cursors: the position after the last item of a page, as URL-safe base64 JSON.

Clients treat a cursor as an opaque string; one that does not decode is a 422 problem.
"""

import base64
import binascii
import json
from datetime import datetime, timezone
from typing import Annotated, Any

from fastapi import Query

from app.api.problems import Problem

# Row ids and sequence numbers are 32-bit integer columns: a larger number cannot be a position.
MAX_ROW_NUMBER = 2**31 - 1
PLAN_ID_MAX_LENGTH = 32

LimitQuery = Annotated[int, Query(ge=1, le=500, description="items per page")]
CursorQuery = Annotated[str | None, Query(max_length=512, description="`next_cursor` of the previous page")]


def encode_cursor(position: list[Any]) -> str:
    raw = json.dumps(position, separators=(",", ":")).encode()
    return base64.urlsafe_b64encode(raw).decode().rstrip("=")


def decode_cursor(cursor: str, arity: int) -> list[Any]:
    """The position a cursor holds; `Problem` 422 when it was not made by `encode_cursor` here."""
    try:
        padded = cursor + "=" * (-len(cursor) % 4)
        position = json.loads(base64.urlsafe_b64decode(padded.encode()))
    except (binascii.Error, ValueError, UnicodeDecodeError):
        position = None
    if not isinstance(position, list) or len(position) != arity:
        raise invalid_cursor()
    if not all(_is_unicode(item) for item in position if isinstance(item, str)):
        # JSON's \ud800 escapes decode to a lone surrogate, which no database driver can send
        raise invalid_cursor("it holds a text that is not valid Unicode")
    return position


def _is_unicode(text: str) -> bool:
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        return False
    return True


def invalid_cursor(why: str | None = None) -> Problem:
    because = f" ({why})" if why else ""
    return Problem(
        422,
        "invalid-cursor",
        f"The `cursor` query parameter is not a cursor this API issued{because}: pass the `next_cursor` of a "
        "previous page unchanged.",
        title="Invalid cursor",
        field="cursor",
    )


def decode_plan_cursor(cursor: str) -> tuple[datetime, str]:
    """The (created_at, plan id) a plan-list cursor holds; `Problem` 422 unless both are well-formed:
    an ISO timestamp with a time zone and a plan id string."""
    created_at, plan_id = decode_cursor(cursor, 2)
    if not isinstance(created_at, str) or not is_plan_id(plan_id):
        raise invalid_cursor()
    try:
        when = datetime.fromisoformat(created_at)
    except ValueError:
        raise invalid_cursor() from None
    if when.tzinfo is None:
        raise invalid_cursor()
    try:
        when = when.astimezone(timezone.utc)  # the form it is compared in; year 9999 + an offset overflows
    except OverflowError:
        raise invalid_cursor() from None
    return when, plan_id


def decode_seq_cursor(cursor: str) -> int:
    """The attempt `seq` an attempts cursor holds; `Problem` 422 unless it is a row number."""
    (seq,) = decode_cursor(cursor, 1)
    if not is_row_number(seq):
        raise invalid_cursor()
    return seq


def is_row_number(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and 0 <= value <= MAX_ROW_NUMBER


def is_plan_id(value: Any) -> bool:
    return isinstance(value, str) and 0 < len(value) <= PLAN_ID_MAX_LENGTH and "\x00" not in value
