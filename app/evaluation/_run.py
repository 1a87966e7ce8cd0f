"""Running an evaluation through the service path: plans in the database, a worker, the cascade.

Each dataset row becomes a queued plan created by `app.storage.plans.create_plan` with the idempotency
key `eval:<run>:<row id>`: re-running the same run finds the plans it made before, so finished rows are
never run again, and plans an interruption left queued (or released) are simply run now. An in-process
`workers.Worker` with the default cascade runner (the code `t3 worker` runs) works the queue with
`concurrency` plans at once; the evaluation polls the database for progress and stops the worker when
every row's plan has finished. Stopping early (Ctrl-C) releases the plans in flight back to the queue.

Each plan is pinned to its scenario as the API pins one (`_scenario`): a built-in by its content hash, a
user's map by the version stored for it in the evaluation database. A resumed run whose map changed since
is refused, its finished plans having run on the old one.

The worker claims any queued plan of its database, so evaluations get their own database by default
(`<data dir>/eval`), apart from the service's queue.
"""

import asyncio
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone

from sqlalchemy import select

from app.core.config import Settings
from app.domain import Attempt, Budgets, PlanRequest
from app.evaluation._dataset import EvalRow
from app.evaluation._metrics import PlanRecord
from app.evaluation._scenario import pin_scenario
from app.scenarios import Scenario
from app.storage import FINAL_STATUSES, Database, Plan, PlanAttempt, PlanEvent
from app.storage.plans import IdempotencyConflict, create_plan
from app.storage.scenarios import ScenarioPin
from workers import PlanRunner, Worker

EVAL_KEY_PREFIX = "eval:"
_RUN_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._+\-]{0,99}$")
_POLL_SECONDS = 0.25

# Worker timings for an evaluation process (used where the environment sets none): short leases, so a
# run killed with SIGKILL can be resumed within seconds once its leases lapse.
EVAL_WORKER_DEFAULTS = {
    "lease_seconds": 20.0,
    "heartbeat_seconds": 4.0,
    "reaper_interval_seconds": 3.0,
    "grace_seconds": 5.0,
}


class EvalError(Exception):
    """An evaluation that cannot start or go on as asked; the message says what to change."""


@dataclass(frozen=True)
class EvalConfig:
    run: str
    scenario: str
    backend: str | None
    model: str | None = None
    concurrency: int = 4
    budgets: Budgets = field(default_factory=Budgets)
    map: Scenario | None = None  # the scenario itself, pinned by each plan (None: a built-in left unpinned)
    user_map: bool = False  # `map` is a user's, from a file: stored in the evaluation database

    def __post_init__(self) -> None:
        check_run_name(self.run)
        if self.map is not None and self.map.name != self.scenario:
            raise EvalError(f"the scenario given is named {self.map.name!r}, not {self.scenario!r}")


@dataclass(frozen=True)
class Progress:
    total: int
    finished: int
    succeeded: int
    llm_calls: int
    tokens: int


@dataclass(frozen=True)
class EvalOutcome:
    plan_ids: dict[str, str]  # row id -> plan id
    finished: bool  # every row's plan has finished (False: interrupted)
    started_at: datetime
    wall_s: float
    scenario: ScenarioPin = field(default_factory=ScenarioPin)  # what the plans are pinned to


def check_run_name(run: str) -> str:
    if not _RUN_NAME.match(run):
        raise EvalError(
            f"run name {run!r}: use 1-100 letters, digits and . _ + - (starting with a letter or digit)"
        )
    return run


def default_run_name(dataset_stem: str, scenario: str, backend: str, model: str | None) -> str:
    parts = [dataset_stem, scenario, backend] + ([model] if model else [])
    name = "-".join(dict.fromkeys(parts))  # "chip-chip-solver" reads "chip-solver"
    name = re.sub(r"[^A-Za-z0-9._+\-]+", "_", name).strip("._+-") or "eval"
    return check_run_name(name[:100])


def idempotency_key(run: str, row_id: str) -> str:
    key = f"{EVAL_KEY_PREFIX}{run}:{row_id}"
    if len(key) > 255:
        raise EvalError(f"row {row_id!r}: the id is too long for a plan's idempotency key (255 characters)")
    return key


def eval_settings(settings: Settings) -> Settings:
    """`settings` with the evaluation's worker timings wherever the environment did not choose."""
    chosen = {name: value for name, value in EVAL_WORKER_DEFAULTS.items() if name not in settings.model_fields_set}
    merged = settings.model_dump()
    merged.update(chosen)
    if merged["heartbeat_seconds"] >= merged["lease_seconds"]:
        merged["heartbeat_seconds"] = merged["lease_seconds"] / 4
    return Settings.model_validate(merged)


def plan_request(row: EvalRow, config: EvalConfig) -> PlanRequest:
    return PlanRequest(
        scenario=config.scenario, instruction=row.instruction, stl=row.stl, backend=config.backend,
        model=config.model, budgets=config.budgets,
    )


def enqueue_rows(
    db: Database, rows: Sequence[EvalRow], config: EvalConfig
) -> tuple[dict[str, str], ScenarioPin]:
    """Create (or find, for a resumed run) one plan per row, pinned to the scenario; returns row id -> plan id
    and the pin."""
    plan_ids: dict[str, str] = {}
    with db.write() as session:
        pin = ScenarioPin() if config.map is None else pin_scenario(session, config.map, user_map=config.user_map)
        for row in rows:
            try:
                created = create_plan(
                    session, plan_request(row, config), idempotency_key=idempotency_key(config.run, row.id), pin=pin,
                )
            except IdempotencyConflict as conflict:
                raise EvalError(
                    f"run {config.run!r} already has a plan for row {row.id!r} (plan {conflict.plan_id}) made with a "
                    "different request (backend, model, budgets, scenario or the row itself changed): choose "
                    "another --run name to evaluate these settings"
                ) from None
            ran_on = created.plan.scenario_hash
            if pin.content_hash is not None and ran_on is not None and ran_on != pin.content_hash:
                raise EvalError(
                    f"run {config.run!r} planned row {row.id!r} on another version of scenario {config.scenario!r} "
                    f"(content hash {ran_on[:12]}, now {pin.content_hash[:12]}): choose another --run name to "
                    "evaluate the edited map"
                )
            plan_ids[row.id] = created.plan.id
    return plan_ids, pin


def read_progress(db: Database, plan_ids: Sequence[str]) -> Progress:
    with db.read() as session:
        rows = session.execute(
            select(Plan.status, Plan.llm_calls, Plan.prompt_tokens, Plan.completion_tokens).where(Plan.id.in_(plan_ids))
        ).all()
    return Progress(
        total=len(plan_ids),
        finished=sum(row.status in FINAL_STATUSES for row in rows),
        succeeded=sum(row.status == "succeeded" for row in rows),
        llm_calls=sum(row.llm_calls for row in rows),
        tokens=sum(row.prompt_tokens + row.completion_tokens for row in rows),
    )


async def run_eval(
    db: Database,
    settings: Settings,
    rows: Sequence[EvalRow],
    config: EvalConfig,
    *,
    runner: PlanRunner,
    on_progress: Callable[[Progress], None] | None = None,
    stop: asyncio.Event | None = None,
) -> EvalOutcome:
    """Queue the rows' plans and work them with an in-process worker running `runner` until all have
    finished or `stop`."""
    loop = asyncio.get_running_loop()
    started_at, started = datetime.now(timezone.utc), loop.time()
    plan_ids, pin = await asyncio.to_thread(enqueue_rows, db, rows, config)
    ids = list(plan_ids.values())
    progress = await asyncio.to_thread(read_progress, db, ids)
    if on_progress:
        on_progress(progress)
    if progress.finished == progress.total:
        return EvalOutcome(plan_ids, True, started_at, loop.time() - started, pin)

    worker = Worker(db, settings, runner, concurrency=config.concurrency, worker_id=f"t3-eval:{config.run}")
    worker_task = asyncio.create_task(worker.run())
    stop = stop or asyncio.Event()
    stopped = asyncio.ensure_future(stop.wait())
    try:
        while progress.finished < progress.total and not stop.is_set() and not worker_task.done():
            await asyncio.wait({worker_task, stopped}, timeout=_POLL_SECONDS, return_when=asyncio.FIRST_COMPLETED)
            progress = await asyncio.to_thread(read_progress, db, ids)
            if on_progress:
                on_progress(progress)
    finally:
        stopped.cancel()
        # Twice: stop claiming, and release what is still in flight (re-queued, kept for a resume).
        worker.stop()
        worker.stop()
        await asyncio.gather(worker_task, return_exceptions=True)
    if worker_task.done() and not worker_task.cancelled() and worker_task.exception() is not None:
        raise EvalError(f"the worker stopped: {worker_task.exception()!r}")
    return EvalOutcome(plan_ids, progress.finished == progress.total, started_at, loop.time() - started, pin)


def collect_records(
    db: Database, rows: Sequence[EvalRow], plan_ids: dict[str, str]
) -> tuple[list[PlanRecord], list[str]]:
    """The finished rows' records (final run's attempts only) and the ids of rows not finished."""
    ids = [plan_ids[row.id] for row in rows if row.id in plan_ids]
    with db.read() as session:
        plans = {plan.id: plan for plan in session.scalars(select(Plan).where(Plan.id.in_(ids)))}
        finished = [plan_id for plan_id, plan in plans.items() if plan.status in FINAL_STATUSES]
        attempts: dict[str, list[PlanAttempt]] = {}
        for attempt in session.scalars(
            select(PlanAttempt).where(PlanAttempt.plan_id.in_(finished)).order_by(PlanAttempt.plan_id, PlanAttempt.seq)
        ):
            attempts.setdefault(attempt.plan_id, []).append(attempt)
        claimed_at: dict[tuple[str, int], datetime] = {}
        for event in session.scalars(
            select(PlanEvent).where(PlanEvent.plan_id.in_(finished), PlanEvent.kind == "status")
        ):
            run = event.data.get("run") if isinstance(event.data, dict) else None
            if event.data.get("status") == "running" and isinstance(run, int):
                claimed_at[(event.plan_id, run)] = event.created_at
    records: list[PlanRecord] = []
    unfinished: list[str] = []
    for row in rows:
        plan = plans.get(plan_ids.get(row.id, ""))
        if plan is None or plan.status not in FINAL_STATUSES:
            unfinished.append(row.id)
            continue
        stored = attempts.get(plan.id, [])
        final_run = [Attempt.model_validate(a.data) for a in stored if a.run == plan.lease_token]
        claimed = claimed_at.get((plan.id, plan.lease_token))
        wall = (plan.finished_at - claimed).total_seconds() if claimed and plan.finished_at else None
        records.append(PlanRecord(
            row_id=row.id, scenario=plan.scenario, difficulty=row.difficulty, family=row.family, plan_id=plan.id,
            status=plan.status,
            reason=plan.reason, rho=plan.rho, attempts=final_run, wall_s=wall, runs=plan.claims,
            discarded_attempts=len(stored) - len(final_run),
        ))
    return records, unfinished
