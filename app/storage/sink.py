"""The database `AttemptSink`: each attempt is stored, fenced, the moment the cascade emits it.

One transaction per attempt: bump the plan's counters (fenced on the run's lease; this also assigns
the attempt's `seq`, its position in the plan's whole history across re-runs), insert the attempt and
its LLM calls, and announce it (`attempt` event, plus a `stage` event when the stage changes).
"""

import asyncio
import functools
import json
from concurrent.futures import Executor

from sqlalchemy import insert, update

from app.domain import Attempt, Stage
from app.storage.db import Database, clean_text
from app.storage.models import LlmCall, Plan, PlanAttempt, utcnow
from app.storage.queue import Lease, LeaseLost, held_by, announce


def record_attempt(db: Database, lease: Lease, attempt: Attempt, *, stage_changed: bool) -> int:
    """Store one attempt of the run holding `lease`; returns its seq. Raises LeaseLost."""
    now = utcnow()
    data = json.loads(attempt.model_dump_json())  # +-inf robustness as "Infinity" strings
    with db.write() as session:
        count = session.execute(
            update(Plan)
            .where(held_by(lease))
            .values(
                attempts_count=Plan.attempts_count + 1,
                llm_calls=Plan.llm_calls + len(attempt.calls),
                prompt_tokens=Plan.prompt_tokens + attempt.prompt_tokens,
                completion_tokens=Plan.completion_tokens + attempt.completion_tokens,
                stage=attempt.stage,
                updated_at=now,
            )
            .returning(Plan.attempts_count)
            .execution_options(synchronize_session=False)
        ).scalar()
        if count is None:
            raise LeaseLost(lease, f"record a {attempt.stage} attempt")
        seq = count - 1
        attempt_id = session.execute(
            insert(PlanAttempt)
            .values(
                plan_id=lease.plan_id, seq=seq, run=lease.token, stage=attempt.stage,
                verdict=attempt.verdict, rho=attempt.rho, data=data, created_at=now,
            )
            .returning(PlanAttempt.id)
        ).scalar_one()
        if attempt.calls:
            session.execute(
                insert(LlmCall),
                [
                    dict(
                        plan_id=lease.plan_id, attempt_id=attempt_id, created_at=now,
                        **call.model_dump(exclude={"error"}), error=clean_text(call.error),
                    )
                    for call in attempt.calls
                ],
            )
        if stage_changed:
            announce(session, lease.plan_id, "stage", {"stage": attempt.stage, "run": lease.token}, at=now)
        announce(
            session, lease.plan_id, "attempt",
            {"seq": seq, "run": lease.token, "stage": attempt.stage, "verdict": attempt.verdict, "rho": attempt.rho},
            at=now,
        )
    return seq


def record_stage(db: Database, lease: Lease, stage: Stage) -> None:
    """The run holding `lease` has started `stage`: the plan shows it and a `stage` event says so."""
    now = utcnow()
    with db.write() as session:
        updated = session.execute(
            update(Plan).where(held_by(lease)).values(stage=stage, updated_at=now).execution_options(synchronize_session=False)
        ).rowcount
        if not updated:
            raise LeaseLost(lease, f"start the {stage} stage")
        announce(session, lease.plan_id, "stage", {"stage": stage, "run": lease.token}, at=now)


class DatabaseSink:
    """An `app.domain.AttemptSink` writing to the database under one run's lease.

    `record` raises LeaseLost once the lease is gone: the cascade must let it propagate.
    """

    def __init__(self, db: Database, lease: Lease, *, executor: Executor | None = None) -> None:
        self._db = db
        self._lease = lease
        self._executor = executor  # None: the event loop's default executor
        self._stage: str | None = None
        self._lock = asyncio.Lock()

    async def stage_started(self, stage: Stage) -> None:
        """Set the plan's `stage` and announce a `stage` event now, before the stage's first attempt."""
        async with self._lock:
            if stage == self._stage:
                return
            await asyncio.get_running_loop().run_in_executor(
                self._executor, functools.partial(record_stage, self._db, self._lease, stage)
            )
            self._stage = stage

    async def record(self, attempt: Attempt) -> None:
        async with self._lock:
            store = functools.partial(
                record_attempt, self._db, self._lease, attempt, stage_changed=attempt.stage != self._stage
            )
            await asyncio.get_running_loop().run_in_executor(self._executor, store)
            self._stage = attempt.stage
