"""Issue 15, items 2 and 3: recovery from this host's dead workers at start, prompt cancellation that
always ends `cancelled`, and the trajectory sample cap on a plan's outcome (the start-up warning about
unisolated generated code is `t3 worker`'s, in tests/composition/test_worker_command.py)."""

import asyncio
import json
import subprocess
import sys
import time

from app.core.config import Settings
from app.domain import PlanOutcome
from app.storage import Plan, claim_next, finish_plan, request_cancel
from tests.storage.databases import add_plans, make_request
from tests.workers.runners import run_scripted
from workers import Worker, default_worker_id
from workers.liveness import local_process_domain

# The heartbeat is slow on purpose: what is tested must not ride on it.
SLOW_HEARTBEAT = dict(
    lease_seconds=60.0, heartbeat_seconds=20.0, reaper_interval_seconds=30.0, grace_seconds=1.0, idle_poll_max_seconds=0.1
)


def _settings(database_url: str, **overrides) -> Settings:
    return Settings(database_url=database_url, **{**SLOW_HEARTBEAT, **overrides})


def _script(**script) -> object:
    return make_request(json.dumps(script))


def _plan(db, plan_id: str) -> Plan:
    with db.read() as session:
        return session.get(Plan, plan_id)


async def _wait_until(condition, timeout: float) -> float:
    """Seconds until `condition()` held; AssertionError after `timeout`."""
    started = time.monotonic()
    while not await asyncio.to_thread(condition):
        if time.monotonic() - started > timeout:
            raise AssertionError(f"timed out after {timeout}s waiting for {condition.__name__}")
        await asyncio.sleep(0.02)
    return time.monotonic() - started


def _claim_as(db, owner: str) -> str:
    claimed = claim_next(db, owner, lease_seconds=60.0)
    assert claimed is not None
    return claimed.lease.plan_id


def _dead_pid() -> int:
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    return child.pid


async def _cancel_once_running(db, database_url: str, plan_id: str) -> tuple[str, float]:
    """Run a worker until `plan_id` has its first attempt, cancel it then: (the status the cancel met, the
    seconds until the plan was stored `cancelled`)."""
    worker = Worker(db, _settings(database_url), run_scripted)
    task = asyncio.create_task(worker.run())
    await _wait_until(lambda: _plan(db, plan_id).attempts_count == 1, timeout=10)
    with db.write() as session:
        cancelled_while = request_cancel(session, plan_id)
    took = await _wait_until(lambda: _plan(db, plan_id).status == "cancelled", timeout=5)
    worker.stop()
    await asyncio.wait_for(task, 5)
    return cancelled_while, took


def test_a_cancelled_running_plan_ends_cancelled_within_a_second(db, database_url):
    (plan_id,) = add_plans(db, [_script(attempts=1, hang=True)])
    cancelled_while, took = asyncio.run(_cancel_once_running(db, database_url, plan_id))
    assert cancelled_while == "running"
    assert took < 1.0, f"the cancel took {took:.2f}s"
    assert _plan(db, plan_id).reason == "cancelled by request"


def test_a_runner_ignoring_the_cancel_is_stopped_within_a_second(db, database_url):
    (plan_id,) = add_plans(db, [_script(attempts=1, hang=True, ignore_cancel=True)])
    _, took = asyncio.run(_cancel_once_running(db, database_url, plan_id))
    assert took < 1.0, f"the cancel took {took:.2f}s"
    assert _plan(db, plan_id).reason == "cancelled by request (the run was stopped 0.5s after the cancel)"


def test_a_run_that_succeeds_after_the_cancel_request_is_stored_cancelled(db):
    (plan_id,) = add_plans(db, [make_request()])
    claimed = claim_next(db, "worker-a", lease_seconds=30)
    with db.write() as session:
        assert request_cancel(session, plan_id) == "running"

    stored = finish_plan(db, claimed.lease, PlanOutcome(status="succeeded", rho=0.3, trajectory=[], attempts=2))
    plan = _plan(db, plan_id)
    assert stored == plan.status == plan.outcome["status"] == "cancelled"
    assert plan.rho is None


def test_at_start_a_worker_re_queues_plans_of_this_hosts_dead_worker_processes_at_once(db, database_url):
    domain = local_process_domain()
    live_child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        owners = {
            "dead": f"{domain}:{_dead_pid()}:aaaaaa",
            "alive elsewhere": f"{domain}:{live_child.pid}:bbbbbb",
            "other host": f"some-other-host:{_dead_pid()}:cccccc",
            "earlier me": default_worker_id(),  # this pid, but no running worker: an earlier incarnation's
        }
        plans = {}
        for name, owner in owners.items():
            (plans[name],) = add_plans(db, [_script(attempts=1)])
            assert _claim_as(db, owner) == plans[name]
        (plans["queued"],) = add_plans(db, [_script(attempts=1)])
        expected_done = [plans["dead"], plans["earlier me"], plans["queued"]]

        async def main() -> None:
            worker = Worker(db, _settings(database_url), run_scripted)
            task = asyncio.create_task(worker.run())
            try:
                await _wait_until(lambda: {_plan(db, p).status for p in expected_done} == {"succeeded"}, timeout=5)
            finally:
                worker.stop()
                await asyncio.wait_for(task, 5)

        asyncio.run(main())
    finally:
        live_child.kill()
        live_child.wait()

    assert (_plan(db, plans["dead"]).claims, _plan(db, plans["earlier me"]).claims) == (2, 2)  # re-run once each
    # A live process of this host and a process of another host keep their leases (fencing as before).
    for name in ("alive elsewhere", "other host"):
        plan = _plan(db, plans[name])
        assert (plan.status, plan.lease_owner) == ("running", owners[name])


def _runner_returning(samples_per_plan: dict[str, int]):
    from app.domain import TrajectorySample

    async def runner(plan, *, sink, cancel_event) -> PlanOutcome:
        samples = samples_per_plan[plan.lease.plan_id]
        trajectory = [TrajectorySample(t=0.1 * step, x=1.0, y=1.0, theta=0.0) for step in range(samples)]
        return PlanOutcome(status="succeeded", rho=0.2, trajectory=trajectory, stl="eventually in(Kitchen)")

    return runner


def test_a_trajectory_over_the_operators_cap_is_not_stored_and_the_plan_fails_naming_the_cap(db, database_url):
    too_long, within = add_plans(db, [make_request(), make_request()])
    runner = _runner_returning({too_long: 101, within: 100})

    async def main() -> None:
        worker = Worker(db, _settings(database_url, max_trajectory_samples=100), runner)
        task = asyncio.create_task(worker.run())
        await _wait_until(lambda: {_plan(db, p).status for p in (too_long, within)} <= {"succeeded", "failed"}, timeout=10)
        worker.stop()
        await asyncio.wait_for(task, 5)

    asyncio.run(main())
    plan = _plan(db, too_long)
    assert (plan.status, plan.rho, plan.outcome["trajectory"]) == ("failed", None, None)
    assert plan.reason == (
        "the trajectory has 101 samples, more than this service stores (100, T3_MAX_TRAJECTORY_SAMPLES); "
        "shorten the formula's time bounds"
    )
    assert _plan(db, within).status == "succeeded" and len(_plan(db, within).outcome["trajectory"]) == 100
