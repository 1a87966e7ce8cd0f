"""The worker: claim plans, run each under a lease kept alive by a heartbeat, store what happens, finish.

One asyncio process runs up to `concurrency` plans at once. Per plan:

    claim (one atomic UPDATE) -> runner(plan, sink, cancel_event) -> finish (fenced)
                      heartbeat every heartbeat_seconds: renew the lease, read cancel_requested

- The heartbeat runs beside the runner, so a long LLM call never lets the lease lapse; no database
  transaction is open while the runner works (each write is its own short transaction, in a thread).
- A cancel request sets the runner's `cancel_event` within `cancel_poll_seconds` (one query per poll
  for all of this worker's plans); a runner that has not returned `cancel_grace_seconds` later is
  stopped. Either way the plan ends `cancelled` (`finish_plan` lets a requested cancel win).
- The sink holds a plan's stage, attempt and progress writes up to `write_batch_seconds` and stores
  those of that window in one transaction; the finish (or release) goes in one with what it still holds.
- LeaseLost (from the heartbeat, the sink or finish) means another worker owns the plan now: the
  runner is stopped and nothing more is written.
- A runner crash fails the plan with the error as its reason; the worker goes on. An outcome whose
  trajectory is over the operator's sample cap fails naming it (`app.admission`).
- `stop()` (SIGTERM): claim nothing more; in-flight plans get until the grace period ends to finish,
  then they are released (re-queued, attempts kept) for another worker.
- With the queue empty it claims again after a wait that doubles up to `idle_poll_max_seconds`, or at once
  when `wake()` says a plan was queued: on PostgreSQL at each NOTIFY of a queued plan
  (`app.storage.wakeups`), on SQLite when `t3 serve` writes a line to its workers' stdin at every POST.
- Every worker also reaps: plans whose lease expired (their worker died) go back to the queue. At its
  start it also ends the leases of dead worker processes of this host at once (`workers.liveness` judges
  which are gone): after a crash and restart their plans need not wait for the lease to expire.
"""

import asyncio
import functools
import logging
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

from app.admission import within_trajectory_cap
from app.core.config import Settings
from app.domain import PlanOutcome
from app.storage import (
    ClaimedPlan,
    Database,
    DatabaseSink,
    LeaseLost,
    cancels_requested,
    claim_next,
    reap_expired_leases,
    release_leases_of_gone_owners,
    renew_lease,
)
from app.storage.wakeups import QueuedPlanListener
from workers.liveness import default_worker_id, local_process_domain, owner_gone
from workers.runner import PlanRunner

log = logging.getLogger(__name__)

IDLE_POLL_MIN_SECONDS = 0.05

# Worker ids of this process's running workers: a lease of this pid owned by another id is an earlier
# incarnation's (see `workers.liveness.owner_gone`).
_RUNNING_HERE: set[str] = set()


def _wake_from_thread(loop: asyncio.AbstractEventLoop, worker: "Worker") -> None:
    try:
        loop.call_soon_threadsafe(worker.wake)
    except RuntimeError:  # the loop is closed: the worker has stopped
        pass


@dataclass
class _Run:
    plan: ClaimedPlan
    sink: DatabaseSink
    cancel_event: asyncio.Event = field(default_factory=asyncio.Event)
    runner_task: asyncio.Task | None = None
    lease_lost: bool = False
    cancel_deadline: float | None = None  # loop time after which a cancelled runner is stopped
    cancel_forced: bool = False
    released: bool = False


class Worker:
    def __init__(
        self,
        db: Database,
        settings: Settings,
        runner: PlanRunner,
        *,
        concurrency: int | None = None,
        worker_id: str | None = None,
    ) -> None:
        self.db = db
        self.settings = settings
        self.runner = runner
        self.concurrency = concurrency or settings.worker_concurrency
        self.worker_id = worker_id or default_worker_id()
        self._stopping = asyncio.Event()
        self._hurry = asyncio.Event()
        self._woken = asyncio.Event()
        self._runs: dict[str, _Run] = {}
        self._tasks: set[asyncio.Task] = set()
        # Database calls get their own threads: heartbeats must not queue behind a runner's
        # simulations in the default executor, or leases would lapse while the plan is healthy.
        self._db_threads = ThreadPoolExecutor(self.concurrency + 2, thread_name_prefix="t3-db")

    async def _db_call(self, function, *args):
        return await asyncio.get_running_loop().run_in_executor(self._db_threads, function, *args)

    @property
    def stopping(self) -> bool:
        """Whether `stop()` was called."""
        return self._stopping.is_set()

    def wake(self) -> None:
        """A plan was queued: claim now, not after the idle wait (`t3 serve` says so on the worker's stdin)."""
        self._woken.set()

    def stop(self) -> None:
        """Stop claiming and wind down (see the module docstring); a second call releases at once."""
        if self._stopping.is_set():
            log.info("worker %s: stop again: releasing in-flight plans now", self.worker_id)
            self._hurry.set()
            return
        log.info("worker %s stopping: %d plans in flight", self.worker_id, len(self._runs))
        self._stopping.set()

    async def run(self) -> None:
        """Claim and run plans until `stop()`; returns when every in-flight plan is finished or released."""
        log.info("worker %s started: concurrency %d", self.worker_id, self.concurrency)
        _RUNNING_HERE.add(self.worker_id)
        listener = QueuedPlanListener.start(self.db, functools.partial(_wake_from_thread, asyncio.get_running_loop(), self))
        try:
            await self._release_dead_local_leases()
            background = [asyncio.create_task(self._reap_forever()), asyncio.create_task(self._watch_cancels())]
            try:
                await self._claim_until_stopped()
                await self._drain()
            finally:
                for task in background:
                    task.cancel()
                await asyncio.gather(*background, return_exceptions=True)
                if (close := getattr(self.runner, "aclose", None)) is not None:
                    await close()  # the runner's shared resources (the cascade's LLM client)
        finally:
            if listener is not None:
                listener.close()
            _RUNNING_HERE.discard(self.worker_id)
            self._db_threads.shutdown(wait=False)
        log.info("worker %s stopped", self.worker_id)

    async def _release_dead_local_leases(self) -> None:
        domain, live_owners = local_process_domain(), frozenset(_RUNNING_HERE)
        try:
            report = await self._db_call(
                functools.partial(
                    release_leases_of_gone_owners, self.db, owner_prefix=domain + ":",
                    gone=functools.partial(owner_gone, domain=domain, live_owners=live_owners),
                    max_claims=self.settings.max_claims,
                )
            )
        except Exception:
            log.exception("worker %s: releasing the leases of dead local workers failed; they expire instead", self.worker_id)
            return
        for plan_id in report.requeued:
            log.warning("plan %s: its worker process on this host is gone; re-queued", plan_id)
        for plan_id in report.failed + report.cancelled:
            log.warning("plan %s: its worker process on this host is gone; ended (see its reason)", plan_id)

    async def _claim_until_stopped(self) -> None:
        idle = IDLE_POLL_MIN_SECONDS
        while not self._stopping.is_set():
            if len(self._tasks) >= self.concurrency:
                await self._wait_for(asyncio.wait(set(self._tasks), return_when=asyncio.FIRST_COMPLETED))
                continue
            self._woken.clear()  # before the claim: a plan queued while it runs wakes the idle wait after it
            try:
                plan = await self._db_call(claim_next, self.db, self.worker_id, self.settings.lease_seconds)
            except Exception:
                log.exception("worker %s: claiming failed; retrying in %.1fs", self.worker_id, idle)
                plan = None
            if plan is None:
                await self._wait_for(self._woken.wait(), timeout=idle)
                idle = IDLE_POLL_MIN_SECONDS if self._woken.is_set() else min(idle * 2, self.settings.idle_poll_max_seconds)
                continue
            idle = IDLE_POLL_MIN_SECONDS
            log.info("plan %s claimed (run %d, claim %d)", plan.lease.plan_id, plan.lease.token, plan.claims)
            task = asyncio.create_task(self._run_plan(plan))
            self._tasks.add(task)
            task.add_done_callback(self._tasks.discard)

    async def _wait_for(self, awaitable, interrupt: asyncio.Event | None = None, *, timeout: float | None = None) -> None:
        """Wait for `awaitable`, or for `interrupt` (default: stop()) to be set, or `timeout`, whichever comes first."""
        interrupted = asyncio.ensure_future((interrupt or self._stopping).wait())
        waiting = asyncio.ensure_future(awaitable)
        await asyncio.wait({interrupted, waiting}, timeout=timeout, return_when=asyncio.FIRST_COMPLETED)
        for future in (interrupted, waiting):
            if not future.done():
                future.cancel()

    async def _drain(self) -> None:
        if not self._tasks:
            return
        grace = self.settings.grace_seconds
        # Keep a little of the grace period for releasing what is still running.
        finish_window = max(0.0, grace - min(2.0, 0.25 * grace))
        log.info("worker %s: %d plans in flight get %.1fs to finish", self.worker_id, len(self._tasks), finish_window)
        if finish_window > 0:
            await self._wait_for(asyncio.wait(set(self._tasks), timeout=finish_window), self._hurry)
        for run in list(self._runs.values()):
            run.released = True
            if run.runner_task is not None:
                run.runner_task.cancel()
        if self._tasks:
            await asyncio.wait(set(self._tasks))

    async def _run_plan(self, plan: ClaimedPlan) -> None:
        lease = plan.lease
        sink = DatabaseSink(self.db, lease, executor=self._db_threads, batch_window_s=self.settings.write_batch_seconds)
        run = _Run(plan, sink)
        if plan.cancel_requested:
            self._cancel(run)
        self._runs[lease.plan_id] = run
        run.runner_task = runner_task = asyncio.create_task(self.runner(plan, sink=sink, cancel_event=run.cancel_event))
        heartbeat = asyncio.create_task(self._heartbeat(run))
        try:
            outcome = await self._outcome(run, runner_task)
            if outcome is not None:
                outcome = within_trajectory_cap(outcome, self.settings)
                stored = await sink.finish(outcome)  # with the writes the sink still holds
                log.info("plan %s %s (run %d): %s", lease.plan_id, stored, lease.token, outcome.reason or "")
        except LeaseLost as lost:
            log.warning("%s", lost)
        except Exception:
            log.exception("plan %s: storing the outcome failed; its lease will expire and it will be re-run", lease.plan_id)
        finally:
            sink.discard()  # anything still held: its lease is gone, or storing it failed
            heartbeat.cancel()
            await asyncio.gather(heartbeat, return_exceptions=True)
            self._runs.pop(lease.plan_id, None)

    async def _outcome(self, run: _Run, runner_task: asyncio.Task[PlanOutcome]) -> PlanOutcome | None:
        """The runner's outcome, or what to store instead; None when nothing may be stored."""
        lease = run.plan.lease
        try:
            return await runner_task
        except LeaseLost as lost:
            log.warning("%s", lost)
            return None
        except asyncio.CancelledError:
            if run.lease_lost:
                log.warning("plan %s: lease lost (run %d); stopped the runner, wrote nothing more", lease.plan_id, lease.token)
                return None
            if run.released:
                await self._release(run, "worker shutting down")
                return None
            if run.cancel_forced:
                return PlanOutcome(
                    status="cancelled",
                    reason=f"cancelled by request (the run was stopped {self.settings.cancel_grace_seconds:g}s after the cancel)",
                )
            raise
        except Exception as exc:
            log.exception("plan %s: the runner crashed", lease.plan_id)
            return PlanOutcome(status="failed", reason=f"worker error: {type(exc).__name__}: {exc}")

    async def _release(self, run: _Run, why: str) -> None:
        lease = run.plan.lease
        try:
            await run.sink.release(why)  # with the writes the sink still holds
            log.info("plan %s released (run %d): %s", lease.plan_id, lease.token, why)
        except LeaseLost as lost:
            log.warning("%s", lost)
        except Exception:
            log.exception("plan %s: release failed; its lease will expire and the reaper re-queues it", lease.plan_id)

    def _cancel(self, run: _Run) -> None:
        if run.cancel_event.is_set():
            return
        log.info("plan %s: cancel requested", run.plan.lease.plan_id)
        run.cancel_event.set()
        run.cancel_deadline = asyncio.get_running_loop().time() + self.settings.cancel_grace_seconds

    async def _watch_cancels(self) -> None:
        """Set the cancel event of every plan whose cancel was requested, and stop runners that do not
        return within `cancel_grace_seconds` of it."""
        loop = asyncio.get_running_loop()
        while True:
            await asyncio.sleep(self.settings.cancel_poll_seconds)
            watched = [plan_id for plan_id, run in self._runs.items() if not run.cancel_event.is_set()]
            try:
                requested = await self._db_call(cancels_requested, self.db, watched)
            except Exception:
                log.exception("worker %s: reading cancel requests failed; retrying", self.worker_id)
                requested = set()
            for plan_id in requested:
                run = self._runs.get(plan_id)
                if run is not None:
                    self._cancel(run)
            for run in list(self._runs.values()):
                overdue = run.cancel_deadline is not None and loop.time() >= run.cancel_deadline
                if overdue and run.runner_task is not None and not run.runner_task.done() and not run.cancel_forced:
                    run.cancel_forced = True
                    run.runner_task.cancel()

    async def _heartbeat(self, run: _Run) -> None:
        lease = run.plan.lease
        while True:
            await asyncio.sleep(self.settings.heartbeat_seconds)
            try:
                cancel_requested = await self._db_call(renew_lease, self.db, lease, self.settings.lease_seconds)
            except LeaseLost as lost:
                log.warning("%s", lost)
                run.lease_lost = True
                run.cancel_event.set()
                if run.runner_task is not None:
                    run.runner_task.cancel()
                return
            except Exception:
                log.exception("plan %s: heartbeat failed; retrying", lease.plan_id)
                continue
            if cancel_requested:
                self._cancel(run)

    async def _reap_forever(self) -> None:
        while True:
            try:
                report = await self._db_call(
                    functools.partial(reap_expired_leases, self.db, max_claims=self.settings.max_claims)
                )
                for plan_id in report.requeued:
                    log.warning("plan %s: its worker's lease expired; re-queued", plan_id)
                for plan_id in report.failed + report.cancelled:
                    log.warning("plan %s: its worker's lease expired; ended (see its reason)", plan_id)
            except Exception:
                log.exception("reaping expired leases failed; retrying")
            await asyncio.sleep(self.settings.reaper_interval_seconds)
