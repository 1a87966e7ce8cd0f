"""Per-key quotas on plan submission: plans in flight (queued or running) and plans per minute.

Plans in flight are counted in the database, so the quota holds across API processes; the count and the
insert are serialised per key (`app.storage.locks`). The per-minute rate is a moving window kept in this
process's memory: with several API processes behind a balancer each enforces it on its own share of the
traffic. Anonymous callers (allowed while no API key exists) share one quota.
"""

import math
import threading
import time
from collections import deque

from sqlalchemy.orm import Session

from app.api.problems import Problem
from app.core.config import Settings
from app.storage import plans as store
from app.storage.locks import lock_quota_of

# How soon to try again when the in-flight quota is full: plans take seconds to minutes, so the client
# should come back soon rather than after a fixed window.
IN_FLIGHT_RETRY_AFTER_SECONDS = 5
_ANONYMOUS = "anonymous"


class MovingWindow:
    """At most `limit` hits per identity in any `window_s` seconds.

    Each identity keeps the times of its hits in the window (at most `limit`): a hit costs a few
    microseconds and no thread (the `limits` library's memory storage started a timer thread per hit)."""

    def __init__(self, limit: int, window_s: float = 60.0) -> None:
        self.limit = limit
        self.window_s = window_s
        self._hits: dict[str, deque[float]] = {}
        self._lock = threading.Lock()

    def hit(self, identity: str) -> float | None:
        """Count one hit for `identity`; None when it is within the limit, else the seconds until it would be
        (the hit is then not counted)."""
        now = time.monotonic()
        with self._lock:
            hits = self._hits.setdefault(identity, deque())
            while hits and hits[0] <= now - self.window_s:
                hits.popleft()
            if len(hits) >= self.limit:
                return hits[0] + self.window_s - now
            hits.append(now)
            return None


class PlanQuotas:
    def __init__(self, settings: Settings) -> None:
        self.max_in_flight = settings.max_plans_in_flight_per_key
        self._per_minute = MovingWindow(settings.max_plans_per_minute_per_key)

    def admit(self, session: Session, key_id: str | None) -> None:
        """Count one new plan against `key_id`'s quotas, or raise a 429 `Problem` with Retry-After.

        Call it in the write transaction that creates the plan, after replays are ruled out (a replay
        is not a new plan and costs nothing). Submissions for one key take turns from here to the commit,
        so simultaneous ones cannot all count the same plans in flight."""
        identity = key_id or _ANONYMOUS
        lock_quota_of(session, identity)
        in_flight = store.count_plans_in_flight(session, owner_key_id=key_id)
        if in_flight >= self.max_in_flight:
            raise Problem(
                429,
                "too-many-plans-in-flight",
                f"This API key has {in_flight} plans queued or running; the limit is {self.max_in_flight} "
                "(T3_MAX_PLANS_IN_FLIGHT_PER_KEY). Wait for one to finish, or cancel one.",
                title="Too many plans in flight",
                headers={"Retry-After": str(IN_FLIGHT_RETRY_AFTER_SECONDS)},
                limit=self.max_in_flight,
            )
        wait_s = self._per_minute.hit(identity)
        if wait_s is not None:
            retry_after = max(1, math.ceil(wait_s))
            raise Problem(
                429,
                "too-many-plans-per-minute",
                f"This API key submitted {self._per_minute.limit} plans in the last minute, the limit "
                f"(T3_MAX_PLANS_PER_MINUTE_PER_KEY); try again in {retry_after} s.",
                title="Too many plans per minute",
                headers={"Retry-After": str(retry_after)},
                limit=self._per_minute.limit,
            )
