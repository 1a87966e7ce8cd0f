"""The database `AttemptSink`: each attempt is stored, fenced, the moment the cascade emits it.

One transaction per attempt: bump the plan's counters (fenced on the run's lease; this also assigns
the attempt's `seq`, its position in the plan's whole history across re-runs), insert the attempt and
its LLM calls, and announce it (`attempt` event, plus a `stage` event when the stage changes).

Progress reports become `progress` events, throttled: a report is stored only when `progress_interval_s`
has passed since this run's last event, so a try shorter than that adds none and a fast search cannot
flood the table. A report that comes sooner waits until a newer one replaces it; the one still waiting
when the try records its attempt goes just before the attempt if the try already showed progress (so a
follower sees the final effort), else it is dropped (the attempt says how the try ended).
"""

import asyncio
import functools
import json
import time
from concurrent.futures import Executor
from datetime import datetime
from typing import Any

from sqlalchemy import insert, update
from sqlalchemy.orm import Session

from app.domain import Attempt, Stage
from app.storage.db import Database, clean_text, rows_changed
from app.storage.models import LlmCall, Plan, PlanAttempt, utcnow
from app.storage.queue import Lease, LeaseLost, held_by, announce


PROGRESS_INTERVAL_S = 1.0

Progress = tuple[Stage, dict[str, Any]]


def _update_held_plan(session: Session, lease: Lease, doing: str, **values: Any) -> None:
    """Set `values` on the plan while the run holding `lease` still holds it; LeaseLost (naming `doing`) if not."""
    if not rows_changed(
        session, update(Plan).where(held_by(lease)).values(**values).execution_options(synchronize_session=False)
    ):
        raise LeaseLost(lease, doing)


def _announce_progress(session: Session, lease: Lease, progress: Progress, at: datetime) -> None:
    stage, data = progress
    announce(session, lease.plan_id, "progress", {"stage": stage, "run": lease.token, **data}, at=at)


def record_progress(db: Database, lease: Lease, progress: Progress) -> None:
    """Announce a `progress` event of the run holding `lease`. Raises LeaseLost."""
    now = utcnow()
    with db.write() as session:
        _update_held_plan(session, lease, f"report the {progress[0]} stage's progress", updated_at=now)
        _announce_progress(session, lease, progress, now)


def record_attempt(
    db: Database, lease: Lease, attempt: Attempt, *, stage_changed: bool, progress: Progress | None = None
) -> int:
    """Store one attempt of the run holding `lease` (after the `progress` event given); returns its seq.
    Raises LeaseLost."""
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
        if progress is not None:
            _announce_progress(session, lease, progress, now)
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


def record_stage(db: Database, lease: Lease, stage: Stage, *, progress: Progress | None = None) -> None:
    """The run holding `lease` has started `stage` (after the `progress` event given): the plan shows it and
    a `stage` event says so."""
    now = utcnow()
    with db.write() as session:
        _update_held_plan(session, lease, f"start the {stage} stage", stage=stage, updated_at=now)
        if progress is not None:
            _announce_progress(session, lease, progress, now)
        announce(session, lease.plan_id, "stage", {"stage": stage, "run": lease.token}, at=now)


class DatabaseSink:
    """An `app.domain.AttemptSink` writing to the database under one run's lease.

    `record`, `stage_started` and `progress` raise LeaseLost once the lease is gone: the cascade must let
    it propagate.
    """

    def __init__(
        self, db: Database, lease: Lease, *, executor: Executor | None = None,
        progress_interval_s: float = PROGRESS_INTERVAL_S,
    ) -> None:
        self._db = db
        self._lease = lease
        self._executor = executor  # None: the event loop's default executor
        self._stage: str | None = None
        self._lock = asyncio.Lock()
        self._progress_interval_s = progress_interval_s
        self._quiet_until = time.monotonic() + progress_interval_s  # no progress event before this
        self._waiting: Progress | None = None  # the newest report not stored yet
        self._try_showed_progress = False

    async def stage_started(self, stage: Stage) -> None:
        """Set the plan's `stage` and announce a `stage` event now, before the stage's first attempt."""
        async with self._lock:
            if stage == self._stage:
                return
            await self._store(functools.partial(
                record_stage, self._db, self._lease, stage, progress=self._last_progress()
            ))
            self._stage = stage

    async def record(self, attempt: Attempt) -> None:
        async with self._lock:
            await self._store(functools.partial(
                record_attempt, self._db, self._lease, attempt, stage_changed=attempt.stage != self._stage,
                progress=self._last_progress(),
            ))
            self._stage = attempt.stage

    async def progress(self, stage: Stage, data: dict[str, Any]) -> None:
        """Announce a `progress` event when one is due (see the module's docstring), else keep it waiting."""
        async with self._lock:
            if time.monotonic() < self._quiet_until:
                self._waiting = (stage, data)
                return
            self._waiting = None
            await self._store(functools.partial(record_progress, self._db, self._lease, (stage, data)))
            self._try_showed_progress = True

    def _last_progress(self) -> Progress | None:
        """The waiting report to store before an attempt or stage event: only when its try showed progress."""
        waiting, self._waiting = self._waiting, None
        showed, self._try_showed_progress = self._try_showed_progress, False
        return waiting if showed else None

    async def _store(self, write: functools.partial) -> None:
        await asyncio.get_running_loop().run_in_executor(self._executor, write)
        self._quiet_until = time.monotonic() + self._progress_interval_s
