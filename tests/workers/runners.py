"""A scripted PlanRunner for the worker tests: a test double of the cascade, never of the storage or worker.

What it does is read from the plan's instruction, a JSON object:
    attempts: how many attempts to emit (default 2), one every `sleep` seconds (default 0.01)
    hang_on_first_claim: after the attempts, wait forever on the plan's first run (a worker to kill)
    hang: after the attempts, wait for the cancel event (then return cancelled)
    ignore_cancel: never look at the cancel event (a runner stuck in a call)
    crash: raise after the attempts
Each run appends "<plan id> <run> <pid> start|end" to $T3_TEST_RUN_LOG when set (O_APPEND lines).
"""

import asyncio
import json
import os

from app.domain import Attempt, AttemptSink, LlmCallRecord, PlanOutcome
from app.storage import ClaimedPlan, Database

STAGES = ("translation", "task", "time", "controller", "trajectory")


def _log(plan: ClaimedPlan, what: str) -> None:
    path = os.environ.get("T3_TEST_RUN_LOG")
    if path:
        with open(path, "a") as log:
            log.write(f"{plan.lease.plan_id} {plan.lease.token} {os.getpid()} {what}\n")


async def _cancellable_sleep(seconds: float, cancel_event: asyncio.Event) -> bool:
    """Sleep; True when the cancel event fired first."""
    try:
        await asyncio.wait_for(cancel_event.wait(), seconds)
        return True
    except TimeoutError:
        return False


async def run_scripted(plan: ClaimedPlan, *, sink: AttemptSink, cancel_event: asyncio.Event) -> PlanOutcome:
    script = json.loads(plan.request.instruction or "{}")
    _log(plan, "start")
    count = script.get("attempts", 2)
    for index in range(count):
        watched = asyncio.Event() if script.get("ignore_cancel") else cancel_event
        if await _cancellable_sleep(script.get("sleep", 0.01), watched):
            return PlanOutcome(status="cancelled", reason="cancelled by request", attempts=index)
        last = index == count - 1
        await sink.record(Attempt(
            stage=STAGES[min(index, len(STAGES) - 1)], index=index, backend="llm", model="scripted",
            verdict="pass" if last else "fail", rho=0.5 if last else -1.0,
            calls=[LlmCallRecord(model="scripted", latency_s=0.01, prompt_tokens=10, completion_tokens=5, status_code=200)],
            prompt_tokens=10, completion_tokens=5,
        ))
    if script.get("hang_on_first_claim") and plan.claims == 1:
        await asyncio.Event().wait()
    if script.get("hang"):
        while True:
            await cancel_event.wait()
            if not script.get("ignore_cancel"):
                return PlanOutcome(status="cancelled", reason="cancelled by request", attempts=count)
            await asyncio.sleep(3600)
    if script.get("crash"):
        raise RuntimeError("scripted crash")
    _log(plan, "end")
    return PlanOutcome(status="succeeded", rho=0.5, attempts=count, llm_calls=count)


def scripted(configuration, db: Database | None = None):
    """The factory `t3 worker --runner tests.workers.runners:scripted` loads."""
    return run_scripted
