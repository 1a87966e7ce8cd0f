"""The database `AttemptSink`: each attempt is stored, fenced, when the cascade emits it or just after.

A write is fenced on the run's lease. An attempt's bumps the plan's counters (this also assigns the
attempt's `seq`, its position in the plan's whole history across re-runs), inserts the attempt and its
LLM calls, and announces it (`attempt` event, plus a `stage` event when the stage changes); a stage's
start sets the plan's `stage` and announces it.

Batching (`batch_window_s`, the worker's `T3_WRITE_BATCH_SECONDS`): a write is held up to that long, and
every write of the run that comes meanwhile goes in the same transaction, in order, each with the time it
happened. A solver plan's stages take milliseconds each, so its stage starts and attempts go in one or two
transactions instead of one each (a transaction and a thread hop cost more than the write). The run's end
(`finish`, `release`) goes in one transaction with whatever is still held. The price: a follower sees a
write up to the window later, and a worker process that dies loses at most the window's writes of its
plans (which are then re-run). `batch_window_s=0` (the default) stores each write at once.

Progress reports become `progress` events, throttled: a report is stored only when `progress_interval_s`
has passed since this run's last event, so a try shorter than that adds none and a fast search cannot
flood the table. A report that comes sooner waits until a newer one replaces it; the one still waiting
when the try records its attempt goes just before the attempt if the try already showed progress (so a
follower sees the final effort), else it is dropped (the attempt says how the try ended).
"""

import asyncio
import functools
import time
from collections.abc import Callable
from concurrent.futures import Executor
from datetime import datetime
from typing import Any, TypeVar

from sqlalchemy import Integer, String, Update, and_, bindparam, insert, update
from sqlalchemy.orm import Session

from app.domain import Attempt, PlanOutcome, Stage
from app.storage.db import Database, EncodedJson, clean_text
from app.storage.models import LlmCall, Plan, PlanAttempt, UtcDateTime, table_of, utcnow
from app.storage.queue import Lease, LeaseLost, announce, finish_run, release_run


PROGRESS_INTERVAL_S = 1.0

Progress = tuple[Stage, dict[str, Any]]


# The statements of these writes, built once (building one per write cost more than running it):
# executed with the values of the write as parameters.
_PLANS = table_of(Plan)
_HELD = and_(
    _PLANS.c.id == bindparam("held_plan_id"), _PLANS.c.lease_token == bindparam("held_token"),
    _PLANS.c.status == "running",
)
_NOW = bindparam("now", type_=UtcDateTime())
_TOUCH_PLAN = update(_PLANS).where(_HELD).values(updated_at=_NOW)
_START_STAGE = update(_PLANS).where(_HELD).values(stage=bindparam("new_stage", type_=String()), updated_at=_NOW)
_COUNT_ATTEMPT = (
    update(_PLANS)
    .where(_HELD)
    .values(
        attempts_count=_PLANS.c.attempts_count + 1,
        llm_calls=_PLANS.c.llm_calls + bindparam("added_calls", type_=Integer()),
        prompt_tokens=_PLANS.c.prompt_tokens + bindparam("added_prompt_tokens", type_=Integer()),
        completion_tokens=_PLANS.c.completion_tokens + bindparam("added_completion_tokens", type_=Integer()),
        stage=bindparam("new_stage", type_=String()),
        updated_at=_NOW,
    )
    .returning(_PLANS.c.attempts_count)
)
_INSERT_ATTEMPT = insert(table_of(PlanAttempt)).returning(table_of(PlanAttempt).c.id)
_INSERT_LLM_CALLS = insert(table_of(LlmCall))


def _held(lease: Lease, now: datetime, **values: Any) -> dict[str, Any]:
    return {"held_plan_id": lease.plan_id, "held_token": lease.token, "now": now, **values}


def _update_held_plan(session: Session, statement: Update, lease: Lease, doing: str, params: dict[str, Any]) -> None:
    """Run `statement` on the plan while the run holding `lease` still holds it; LeaseLost (naming `doing`) if not."""
    if not session.connection().execute(statement, params).rowcount:
        raise LeaseLost(lease, doing)


def _announce_progress(session: Session, lease: Lease, progress: Progress, at: datetime) -> None:
    stage, data = progress
    announce(session, lease.plan_id, "progress", {"stage": stage, "run": lease.token, **data}, at=at)


def store_progress(session: Session, lease: Lease, progress: Progress, now: datetime) -> None:
    """Announce a `progress` event of the run holding `lease`, in the caller's transaction. Raises LeaseLost."""
    _update_held_plan(session, _TOUCH_PLAN, lease, f"report the {progress[0]} stage's progress", _held(lease, now))
    _announce_progress(session, lease, progress, now)


def record_progress(db: Database, lease: Lease, progress: Progress) -> None:
    """`store_progress` in a transaction of its own."""
    with db.write() as session:
        store_progress(session, lease, progress, utcnow())


def store_attempt(
    session: Session, lease: Lease, attempt: Attempt, now: datetime, *, stage_changed: bool,
    progress: Progress | None = None,
) -> int:
    """Store one attempt of the run holding `lease` (after the `progress` event given) in the caller's
    transaction; returns its seq. Raises LeaseLost."""
    data = EncodedJson(attempt.model_dump_json())  # +-inf robustness as "Infinity" strings
    connection = session.connection()
    count = connection.execute(_COUNT_ATTEMPT, _held(
        lease, now, added_calls=len(attempt.calls), added_prompt_tokens=attempt.prompt_tokens,
        added_completion_tokens=attempt.completion_tokens, new_stage=attempt.stage,
    )).scalar()
    if count is None:
        raise LeaseLost(lease, f"record a {attempt.stage} attempt")
    seq = count - 1
    if progress is not None:
        _announce_progress(session, lease, progress, now)
    attempt_id = connection.execute(_INSERT_ATTEMPT, dict(
        plan_id=lease.plan_id, seq=seq, run=lease.token, stage=attempt.stage,
        verdict=attempt.verdict, rho=attempt.rho, data=data, created_at=now,
    )).scalar_one()
    if attempt.calls:
        connection.execute(
            _INSERT_LLM_CALLS,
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


def record_attempt(
    db: Database, lease: Lease, attempt: Attempt, *, stage_changed: bool, progress: Progress | None = None
) -> int:
    """`store_attempt` in a transaction of its own; returns the attempt's seq."""
    with db.write() as session:
        return store_attempt(session, lease, attempt, utcnow(), stage_changed=stage_changed, progress=progress)


def store_stage(session: Session, lease: Lease, stage: Stage, now: datetime, *, progress: Progress | None = None) -> None:
    """The run holding `lease` has started `stage` (after the `progress` event given): the plan shows it and
    a `stage` event says so, in the caller's transaction. Raises LeaseLost."""
    _update_held_plan(session, _START_STAGE, lease, f"start the {stage} stage", _held(lease, now, new_stage=stage))
    if progress is not None:
        _announce_progress(session, lease, progress, now)
    announce(session, lease.plan_id, "stage", {"stage": stage, "run": lease.token}, at=now)


def record_stage(db: Database, lease: Lease, stage: Stage, *, progress: Progress | None = None) -> None:
    """`store_stage` in a transaction of its own."""
    with db.write() as session:
        store_stage(session, lease, stage, utcnow(), progress=progress)


Write = Callable[[Session], object]
T = TypeVar("T")


def _write_all(db: Database, writes: list[Write], last: Callable[[Session], T] | None) -> T | None:
    """`writes`, then `last`, in one transaction (all or none: a lost lease rolls back every one)."""
    with db.write() as session:
        for write in writes:
            write(session)
        return last(session) if last is not None else None


class DatabaseSink:
    """An `app.domain.AttemptSink` writing to the database under one run's lease.

    `record`, `stage_started` and `progress` raise LeaseLost once the lease is gone (with batching, at the
    call after the held write found it gone): the cascade must let it propagate. `finish` and `release`
    end the run in one transaction with the writes still held.
    """

    def __init__(
        self, db: Database, lease: Lease, *, executor: Executor | None = None,
        progress_interval_s: float = PROGRESS_INTERVAL_S, batch_window_s: float = 0.0,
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
        self._batch_window_s = batch_window_s
        self._held: list[Write] = []  # writes not stored yet, in the order they happened
        self._due: asyncio.TimerHandle | None = None  # when the held writes are stored
        self._storing: asyncio.Task | None = None  # the held writes being stored in the background
        self._failed: BaseException | None = None  # why storing held writes failed (LeaseLost), raised next

    async def stage_started(self, stage: Stage) -> None:
        """Set the plan's `stage` and announce a `stage` event now, before the stage's first attempt."""
        async with self._lock:
            if stage == self._stage:
                self._raise_failure()
                return
            await self._write(functools.partial(
                store_stage, lease=self._lease, stage=stage, now=utcnow(), progress=self._last_progress()
            ))
            self._stage = stage

    async def record(self, attempt: Attempt) -> None:
        async with self._lock:
            await self._write(functools.partial(
                store_attempt, lease=self._lease, attempt=attempt, now=utcnow(),
                stage_changed=attempt.stage != self._stage, progress=self._last_progress(),
            ))
            self._stage = attempt.stage

    async def progress(self, stage: Stage, data: dict[str, Any]) -> None:
        """Announce a `progress` event when one is due (see the module's docstring), else keep it waiting."""
        async with self._lock:
            if time.monotonic() < self._quiet_until:
                self._waiting = (stage, data)
                self._raise_failure()
                return
            self._waiting = None
            await self._write(functools.partial(store_progress, lease=self._lease, progress=(stage, data), now=utcnow()))
            self._try_showed_progress = True

    async def finish(self, outcome: PlanOutcome) -> str:
        """End the run with `outcome` (`app.storage.finish_plan`), after the writes still held, in one
        transaction; the status stored. Raises LeaseLost."""
        return await self._end(functools.partial(finish_run, lease=self._lease, outcome=outcome))

    async def release(self, why: str) -> str:
        """Give the plan back to the queue (`app.storage.release_plan`), after the writes still held, in
        one transaction; the status stored. Raises LeaseLost."""
        return await self._end(functools.partial(release_run, lease=self._lease, why=why))

    def discard(self) -> None:
        """Drop what is held and stop any pending store: the run wrote its last (its lease is gone)."""
        if self._due is not None:
            self._due.cancel()
            self._due = None
        self._held.clear()

    def _last_progress(self) -> Progress | None:
        """The waiting report to store before an attempt or stage event: only when its try showed progress."""
        waiting, self._waiting = self._waiting, None
        showed, self._try_showed_progress = self._try_showed_progress, False
        return waiting if showed else None

    async def _write(self, write: Write) -> None:
        """Store `write` now, or hold it for the batch (the lock is held)."""
        self._raise_failure()
        self._held.append(write)
        self._quiet_until = time.monotonic() + self._progress_interval_s
        if self._batch_window_s <= 0:
            await self._store_held()
        elif self._due is None:
            self._due = asyncio.get_running_loop().call_later(self._batch_window_s, self._store_in_background)

    async def _end(self, last: Callable[[Session], str]) -> str:
        async with self._lock:
            self._raise_failure()
            stored = await self._store_held(last)
            assert stored is not None  # `last` returns the status
            return stored

    async def _store_held(self, last: Callable[[Session], T] | None = None) -> T | None:
        """Store the held writes (then `last`) in one transaction (the lock is held)."""
        if self._due is not None:
            self._due.cancel()
            self._due = None
        writes, self._held = self._held, []
        if not writes and last is None:
            return None
        return await asyncio.get_running_loop().run_in_executor(
            self._executor, _write_all, self._db, writes, last
        )

    def _store_in_background(self) -> None:
        self._due = None
        self._storing = asyncio.ensure_future(self._store_due())

    async def _store_due(self) -> None:
        async with self._lock:
            try:
                await self._store_held()
            except Exception as exc:  # LeaseLost or a database error: the run's next call raises it
                self._failed = exc

    def _raise_failure(self) -> None:
        if self._failed is not None:
            failed, self._failed = self._failed, None
            raise failed
