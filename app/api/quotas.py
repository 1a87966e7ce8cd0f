"""Per-key quotas on plan submission: plans in flight (queued or running) and plans per minute.

Plans in flight are counted in the database, so the quota holds across API processes; the count and the
insert are serialised per key (`app.storage.locks`). The per-minute
rate is a moving window of the `limits` library, kept in this process's memory: with several API
processes behind a balancer each enforces it on its own share of the traffic. Anonymous callers
(allowed while no API key exists) share one quota.
"""

import math
import time

from limits import RateLimitItemPerMinute
from limits.storage import MemoryStorage
from limits.strategies import MovingWindowRateLimiter
from sqlalchemy.orm import Session

from app.api.problems import Problem
from app.core.config import Settings
from app.storage import plans as store
from app.storage.locks import lock_quota_of

# How soon to try again when the in-flight quota is full: plans take seconds to minutes, so the client
# should come back soon rather than after a fixed window.
IN_FLIGHT_RETRY_AFTER_SECONDS = 5
_ANONYMOUS = "anonymous"


class PlanQuotas:
    def __init__(self, settings: Settings) -> None:
        self.max_in_flight = settings.max_plans_in_flight_per_key
        self._per_minute = RateLimitItemPerMinute(settings.max_plans_per_minute_per_key, namespace="t3-plans")
        self._limiter = MovingWindowRateLimiter(MemoryStorage())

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
        if not self._limiter.hit(self._per_minute, identity):
            reset_at = self._limiter.get_window_stats(self._per_minute, identity).reset_time
            retry_after = max(1, math.ceil(reset_at - time.time()))
            raise Problem(
                429,
                "too-many-plans-per-minute",
                f"This API key submitted {self._per_minute.amount} plans in the last minute, the limit "
                f"(T3_MAX_PLANS_PER_MINUTE_PER_KEY); try again in {retry_after} s.",
                title="Too many plans per minute",
                headers={"Retry-After": str(retry_after)},
                limit=self._per_minute.amount,
            )
