"""Running workers in tests: quick timings (`FAST`), the in-process worker run until a condition holds,
and a real `t3 worker` process with bubblewrap required and none on PATH."""

import asyncio
import os
import signal
import subprocess
import sys
import time

from sqlalchemy import select

from tests.utils.paths import REPO_ROOT
from app.domain import PlanRequest
from app.storage import FINAL_STATUSES, Database, Plan
from tests.utils.migrated import migrated_sqlite_copy
from tests.storage.databases import add_plans
from workers import Worker

FAST = dict(lease_seconds=1.0, heartbeat_seconds=0.2, reaper_interval_seconds=0.2, grace_seconds=1.0, idle_poll_max_seconds=0.1)
KITCHEN = "eventually[0,20](in(Kitchen))"


async def wait_until(condition, timeout: float = 20.0) -> None:
    deadline = time.monotonic() + timeout
    while not await asyncio.to_thread(condition):
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout}s waiting for {condition.__name__}")
        await asyncio.sleep(0.05)


def run_worker(worker: Worker, until, *, timeout: float = 20.0, stop_within: float = 5.0) -> float:
    """Run `worker` until `until()` holds, stop it; returns how long stopping took."""

    async def main() -> float:
        task = asyncio.create_task(worker.run())
        try:
            await wait_until(until, timeout)
        finally:
            worker.stop()
            started = time.monotonic()
            await asyncio.wait_for(task, stop_within)
        return time.monotonic() - started

    return asyncio.run(main())


def finished_plans(db) -> dict[str, Plan]:
    with db.read() as session:
        return {plan.id: plan for plan in session.scalars(select(Plan))}


def run_worker_without_bubblewrap(tmp_path) -> Plan:
    """A household solver plan run by a real `t3 worker` process with T3_SANDBOX_BUBBLEWRAP=require and no
    `bwrap` on PATH (SQLite only: the database plays no part in this)."""
    tmp_path.mkdir(parents=True, exist_ok=True)
    database_url = migrated_sqlite_copy(tmp_path / "t3.sqlite")
    db = Database.from_url(database_url)
    (plan_id,) = add_plans(db, [PlanRequest(scenario="household", stl=KITCHEN, backend="solver")])
    env = without_bubblewrap(tmp_path, T3_DATABASE_URL=database_url, T3_IDLE_POLL_MAX_SECONDS="0.1")
    with open(tmp_path / "worker.log", "w") as log:
        process = subprocess.Popen([sys.executable, "-m", "app", "worker", "--concurrency", "1"], cwd=REPO_ROOT, env=env,
                                   stdout=log, stderr=subprocess.STDOUT)
        try:
            deadline = time.monotonic() + 60
            while finished_plans(db)[plan_id].status not in FINAL_STATUSES and time.monotonic() < deadline:
                time.sleep(0.2)
        finally:
            process.send_signal(signal.SIGTERM)
            process.wait(timeout=30)
    plan = finished_plans(db)[plan_id]
    db.dispose()
    assert plan.status == "failed", (tmp_path / "worker.log").read_text()
    return plan


def without_bubblewrap(tmp_path, **settings: str) -> dict[str, str]:
    """The environment with T3_SANDBOX_BUBBLEWRAP=require, PATH an empty folder (no bwrap), no other T3_ setting."""
    env = {key: value for key, value in os.environ.items() if not key.startswith(("T3_", "DATABASE_URL"))}
    env.update(T3_SANDBOX_BUBBLEWRAP="require", T3_DATA_DIR=str(tmp_path / "data"), PATH=str(tmp_path), **settings)
    return env
