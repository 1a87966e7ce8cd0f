"""Real worker processes (`python -m app worker`) sharing one database, on SQLite and PostgreSQL.

The plans run the scripted runner (tests/workers/runners.py); claims, leases, heartbeats, fencing,
the reaper and the signal handling are the real ones.
"""

import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import pytest
from sqlalchemy import func, select, text
from sqlalchemy.exc import OperationalError

from tests.utils.paths import REPO_ROOT
from app.domain import Attempt, PlanOutcome
from app.storage import (
    FINAL_STATUSES, Lease, LeaseLost, Plan, PlanAttempt, PlanEvent, finish_plan, record_attempt, utcnow,
)
from app.storage.db import SQLITE_FIXED_WAL_RESET
from tests.storage.databases import add_plans, make_request

pytestmark = pytest.mark.timeout(120)


class WorkerProcess:
    def __init__(self, database_url: str, folder: Path, name: str, *, concurrency: int = 4, **settings: float) -> None:
        env = {k: v for k, v in os.environ.items() if k not in ("DATABASE_URL",)}
        env.update(
            T3_DATABASE_URL=database_url,
            T3_TEST_RUN_LOG=str(folder / "runs.log"),
            T3_LEASE_SECONDS="5",
            T3_HEARTBEAT_SECONDS="0.5",
            T3_REAPER_INTERVAL_SECONDS="0.3",
            T3_IDLE_POLL_MAX_SECONDS="0.2",
            T3_GRACE_SECONDS="5",
            PYTHONUNBUFFERED="1",
        )
        env.update({f"T3_{key.upper()}": str(value) for key, value in settings.items()})
        self.log_path = folder / f"{name}.log"
        self._log = open(self.log_path, "w")
        self.process = subprocess.Popen(
            [sys.executable, "-m", "app", "worker", "--concurrency", str(concurrency), "--runner", "tests.workers.runners:scripted"],
            cwd=REPO_ROOT, env=env, stdout=self._log, stderr=subprocess.STDOUT,
        )

    @property
    def log(self) -> str:
        return self.log_path.read_text()

    def signal(self, signum: int) -> None:
        self.process.send_signal(signum)

    def wait(self, timeout: float) -> int:
        try:
            return self.process.wait(timeout)
        finally:
            self._log.close()

    def kill(self) -> None:
        if self.process.poll() is None:
            self.process.kill()
        self.wait(10)


@pytest.fixture
def spawn(database_url, tmp_path):
    started: list[WorkerProcess] = []

    def start(name: str, **settings) -> WorkerProcess:
        worker = WorkerProcess(database_url, tmp_path, name, **settings)
        started.append(worker)
        return worker

    yield start
    for worker in started:
        worker.kill()


def _script(**script):
    return make_request(json.dumps(script))


def _wait_until(condition, timeout: float, what: str, workers=()) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            logs = "\n".join(f"--- {w.log_path.name}\n{w.log[-3000:]}" for w in workers)
            raise AssertionError(f"timed out after {timeout}s waiting for {what}\n{logs}")
        time.sleep(0.1)


def _plan(db, plan_id: str) -> Plan:
    with db.read() as session:
        return session.get(Plan, plan_id)


def _attempt_runs(db, plan_id: str) -> list[tuple[int, int]]:
    with db.read() as session:
        rows = session.execute(
            select(PlanAttempt.seq, PlanAttempt.run).where(PlanAttempt.plan_id == plan_id).order_by(PlanAttempt.seq)
        )
        return [tuple(row) for row in rows]


def _runs_log(tmp_path: Path) -> list[list[str]]:
    return [line.split() for line in (tmp_path / "runs.log").read_text().splitlines()]


@pytest.mark.slow
def test_four_worker_processes_run_200_plans_each_exactly_once(db, spawn, tmp_path):
    workers = [spawn(f"worker-{n}") for n in range(4)]
    # every process must be polling before the queue fills, or the first to start can drain it alone
    _wait_until(lambda: all(" started: concurrency" in worker.log for worker in workers), 60, "4 started workers", workers)
    plan_ids = add_plans(db, [_script(attempts=2, sleep=0.01) for _ in range(200)])

    def all_final() -> bool:
        with db.read() as session:
            return session.scalar(select(func.count()).where(Plan.status.in_(FINAL_STATUSES))) == 200

    _wait_until(all_final, 90, "200 finished plans", workers)
    for worker in workers:
        worker.signal(signal.SIGTERM)
    assert [worker.wait(15) for worker in workers] == [0, 0, 0, 0]
    for worker in workers:  # no retried "database is locked", no crash
        assert "Traceback" not in worker.log and "ERROR" not in worker.log, worker.log[-3000:]
    started = workers[0].log
    if db.is_sqlite:  # the library version is logged at start; an old one is warned about (several writers)
        assert f"SQLite library {sqlite3.sqlite_version}, database {db.engine.url.database}" in started
        assert ("WAL-reset corruption bug" in started) == (sqlite3.sqlite_version_info < SQLITE_FIXED_WAL_RESET)
    else:
        assert "SQLite" not in started and f"database {db.engine.url.render_as_string(hide_password=True)}" in started

    with db.read() as session:
        plans = session.execute(select(Plan.id, Plan.status, Plan.claims, Plan.lease_token, Plan.attempts_count)).all()
        attempts = Counter(session.scalars(select(PlanAttempt.plan_id)).all())
        finished = Counter(session.scalars(select(PlanEvent.plan_id).where(PlanEvent.kind == "finished")).all())
        claimed = Counter(session.scalars(
            select(PlanEvent.plan_id).where(PlanEvent.kind == "status", PlanEvent.data["status"].as_string() == "running")
        ).all())
    assert {row.id for row in plans} == set(plan_ids)
    assert {(row.status, row.claims, row.lease_token, row.attempts_count) for row in plans} == {("succeeded", 1, 1, 2)}
    assert set(attempts.values()) == {2} and set(finished.values()) == {1} and set(claimed.values()) == {1}
    runs = _runs_log(tmp_path)
    starts = Counter(plan_id for plan_id, _, _, what in runs if what == "start")
    ends = Counter(plan_id for plan_id, _, _, what in runs if what == "end")
    assert starts == ends == Counter(plan_ids)  # each plan ran once, in one process
    pids = Counter(pid for _, _, pid, what in runs if what == "start")
    assert len(pids) == 4, f"plans per process: {dict(pids)}"


def test_sigkilled_worker_plan_is_requeued_and_finished_and_its_late_writes_rejected(db, spawn):
    (plan_id,) = add_plans(db, [_script(attempts=2, sleep=0.05, hang_on_first_claim=True)])
    doomed = spawn("doomed", lease_seconds=1.5, heartbeat_seconds=0.3)
    _wait_until(lambda: _plan(db, plan_id).attempts_count == 2, 30, "the first run's 2 attempts", [doomed])
    owner = _plan(db, plan_id).lease_owner

    doomed.signal(signal.SIGKILL)
    assert doomed.wait(10) == -signal.SIGKILL
    assert _plan(db, plan_id).status == "running"  # nobody knows yet: the lease has not expired

    rescuer = spawn("rescuer", lease_seconds=1.5, heartbeat_seconds=0.3)
    _wait_until(lambda: _plan(db, plan_id).status == "succeeded", 30, "the re-run to finish", [rescuer])
    plan = _plan(db, plan_id)
    assert (plan.claims, plan.lease_token, plan.attempts_count) == (2, 2, 4)
    assert _attempt_runs(db, plan_id) == [(0, 1), (1, 1), (2, 2), (3, 2)]  # the killed run's attempts are kept
    # Same host, dead pid: re-queued at the rescuer's start, not after the lease expired.
    assert "its worker process on this host is gone; re-queued" in rescuer.log

    # What the killed run would still write, with its fencing token, is refused.
    killed_lease = Lease(plan_id, 1, owner)
    with pytest.raises(LeaseLost):
        record_attempt(db, killed_lease, Attempt(stage="task", index=2, backend="llm", verdict="fail"), stage_changed=False)
    with pytest.raises(LeaseLost):
        finish_plan(db, killed_lease, PlanOutcome(status="failed", reason="late"))
    assert (_plan(db, plan_id).status, _plan(db, plan_id).attempts_count) == ("succeeded", 4)
    rescuer.signal(signal.SIGTERM)
    assert rescuer.wait(10) == 0


def _stop_between_transactions(worker, db, plan_id: str) -> None:
    """SIGSTOP `worker` at a moment it holds no lock: stopped inside a write (a heartbeat, say) it would
    hold SQLite's write lock, or the plan's row lock, for ever, and no rescuer could write at all. The
    stall under test is a worker frozen between its writes."""
    for _ in range(200):
        worker.signal(signal.SIGSTOP)
        if not _write_locked(db, plan_id):
            return
        worker.signal(signal.SIGCONT)
        time.sleep(0.005)
    raise AssertionError("the worker was inside a write transaction every time it was stopped")


def _write_locked(db, plan_id: str) -> bool:
    if db.engine.dialect.name == "sqlite":
        probe = sqlite3.connect(db.engine.url.database, timeout=0, isolation_level=None)
        try:
            probe.execute("BEGIN IMMEDIATE")
            probe.execute("ROLLBACK")
            return False
        except sqlite3.OperationalError:
            return True
        finally:
            probe.close()
    try:
        with db.engine.begin() as connection:
            connection.execute(text("SELECT id FROM plans WHERE id = :id FOR UPDATE NOWAIT"), {"id": plan_id})
        return False
    except OperationalError:
        return True


def test_stalled_worker_resuming_after_its_plan_moved_on_gets_its_writes_rejected(db, spawn):
    (plan_id,) = add_plans(db, [_script(attempts=2, sleep=0.05, hang_on_first_claim=True)])
    stalled = spawn("stalled", lease_seconds=1.5, heartbeat_seconds=0.3)
    _wait_until(lambda: _plan(db, plan_id).attempts_count == 2, 30, "the first run's 2 attempts", [stalled])

    _stop_between_transactions(stalled, db, plan_id)
    rescuer = spawn("rescuer", lease_seconds=1.5, heartbeat_seconds=0.3)
    _wait_until(lambda: _plan(db, plan_id).status == "succeeded", 30, "the re-run to finish", [rescuer])
    stalled.signal(signal.SIGCONT)

    _wait_until(lambda: f"lease lost on plan {plan_id} (run 1" in stalled.log, 10, "the stalled worker to notice", [stalled])
    plan = _plan(db, plan_id)
    assert (plan.status, plan.lease_token, plan.attempts_count) == ("succeeded", 2, 4)
    assert _attempt_runs(db, plan_id) == [(0, 1), (1, 1), (2, 2), (3, 2)]
    for worker in (stalled, rescuer):
        worker.signal(signal.SIGTERM)
        assert worker.wait(10) == 0


def test_sigterm_finishes_quick_plans_and_requeues_the_rest_within_the_grace_period(db, spawn):
    quick, stuck = add_plans(db, [_script(attempts=3, sleep=0.4), _script(attempts=1, hang_on_first_claim=True)])
    worker = spawn("graceful", grace_seconds=3)

    def both_running() -> bool:
        return _plan(db, quick).status == "running" and _plan(db, stuck).attempts_count == 1

    _wait_until(both_running, 30, "both plans to run", [worker])
    sent = utcnow()
    worker.signal(signal.SIGTERM)
    assert worker.wait(10) == 0
    with db.read() as session:
        released_at = session.scalars(
            select(PlanEvent.created_at).where(PlanEvent.plan_id == stuck, PlanEvent.kind == "status")
            .order_by(PlanEvent.id.desc()).limit(1)
        ).one()
    assert (released_at - sent).total_seconds() < 3  # released within the grace period

    assert _plan(db, quick).status == "succeeded"
    stuck_plan = _plan(db, stuck)
    assert (stuck_plan.status, stuck_plan.lease_owner, stuck_plan.attempts_count) == ("queued", None, 1)
    assert "released (run 1): worker shutting down" in worker.log

    successor = spawn("successor")
    _wait_until(lambda: _plan(db, stuck).status == "succeeded", 30, "the released plan to finish", [successor])
    assert _attempt_runs(db, stuck) == [(0, 1), (1, 2)]
