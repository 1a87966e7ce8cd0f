"""What a worker runs for a claimed plan: a `PlanRunner` (the composition root builds the cascade's).

The runner must send each attempt to `sink` as it happens, watch `cancel_event`, let `LeaseLost` from
the sink propagate, and return a PlanOutcome (a plan's failure is an outcome, not an exception). A
runner with an `aclose()` coroutine is closed by the worker when it stops (the cascade's runner closes
the LLM client its plans share).
"""

import asyncio
from typing import Protocol

from app.domain import AttemptSink, PlanOutcome
from app.storage import ClaimedPlan


class PlanRunner(Protocol):
    async def __call__(
        self, plan: ClaimedPlan, *, sink: AttemptSink, cancel_event: asyncio.Event
    ) -> PlanOutcome: ...
