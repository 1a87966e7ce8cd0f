"""Plans stored the way a worker stores them: claim, the DatabaseSink for every attempt, finish_plan.

The household plan has a refused task path (through the LivingRoom), an accepted one, a late timing
(the Kitchen after its deadline), an accepted timing, a controller and the simulated trajectory, so
every kind of attempt the viewer draws is there, with real verifier failures to mark.
"""

from __future__ import annotations

import asyncio
import math
import shutil
import uuid
from datetime import datetime, timedelta, timezone
from pathlib import Path

from app.cascade import run_plan
from app.composition.backend import make_planners
from app.core.paths import SCENARIOS_DIR
from app.domain import Attempt, Budgets, LlmCallRecord, PlanOutcome, PlanRequest, TrajectorySample
from app.scenarios import Scenario
from app.storage import Database, DatabaseSink, Plan, claim_next, finish_plan

MAPS = Path(__file__).parent / "maps"  # the tests' own maps (campus: 120 m, polygons, trees; tabletop: 2 m)

HOUSEHOLD_STL = "eventually[0,5] in(Kitchen) and eventually[0,12] in(Bedroom) and always not in(LivingRoom)"
HOUSEHOLD_INSTRUCTION = "Go to the kitchen within 5 s, then the bedroom within 12 s; never enter the living room."
REFUSED_TASK = [[3.5, 4.5], [0.5, 1.0], [7.0, 1.0]]
ACCEPTED_TASK = [[0.5, 1.0], [7.0, 1.0]]
LATE_TIMES = [[0.5, 1.0, 11.0], [7.0, 1.0, 14.0]]
ACCEPTED_TIMES = [[0.5, 1.0, 2.0], [7.0, 1.0, 6.0]]


def queue_plan(db: Database, request: PlanRequest, created_at: datetime | None = None) -> str:
    with db.write() as session:
        plan = Plan(
            request_hash=uuid.uuid4().hex * 2, scenario=request.scenario, instruction=request.instruction,
            stl=request.stl, request=request.model_dump(mode="json"),
            created_at=created_at or datetime.now(timezone.utc),
        )
        session.add(plan)
        session.flush()
        return plan.id


def simulate(timed: list[list[float]], start=(1.0, 3.0, 1.0), dt: float = 0.1, v_max: float = 3.0,
             w_max: float = 5.0, horizon: float = 30.0, hold_to: float | None = None) -> list[TrajectorySample]:
    """A unicycle chasing the timed waypoints one after another (a stand-in for the verified controller)."""
    x, y, theta = start
    samples: list[TrajectorySample] = []
    t = 0.0
    goals = [(gx, gy, gt) for gx, gy, gt in timed]
    index = 0
    while index < len(goals) and t < horizon:
        gx, gy, gt = goals[index]
        distance = math.hypot(gx - x, gy - y)
        if distance < 0.15:
            index += 1
            continue
        bearing = math.atan2(gy - y, gx - x)
        error = math.atan2(math.sin(bearing - theta), math.cos(bearing - theta))
        w = max(-w_max, min(w_max, 4.0 * error))
        v = min(v_max, distance / max(gt - t, dt), v_max * max(0.0, math.cos(error)))
        samples.append(TrajectorySample(t=round(t, 6), x=x, y=y, theta=theta, v=v, w=w))
        x, y, theta = x + v * math.cos(theta) * dt, y + v * math.sin(theta) * dt, theta + w * dt
        t += dt
    samples.append(TrajectorySample(t=round(t, 6), x=x, y=y, theta=theta))
    while hold_to is not None and t < hold_to - 1e-9:  # waiting where it arrived
        t += dt
        samples.append(TrajectorySample(t=round(t, 6), x=x, y=y, theta=theta))
    return samples


def _call() -> LlmCallRecord:
    return LlmCallRecord(model="scripted", latency_s=0.2, prompt_tokens=400, completion_tokens=60, status_code=200)


def _attempt(stage, verdict, rho, parsed, explanation=None, backend="llm") -> Attempt:
    calls = [_call()] if backend == "llm" else []
    return Attempt(
        stage=stage, index=0, backend=backend, model="scripted" if calls else None, parsed=parsed, verdict=verdict,
        rho=rho, explanation=explanation, latency_s=0.2, calls=calls,
        prompt_tokens=sum(c.prompt_tokens for c in calls), completion_tokens=sum(c.completion_tokens for c in calls),
    )


def household_attempts() -> list[Attempt]:
    trajectory = simulate(ACCEPTED_TIMES)
    return [
        _attempt("task", "fail", -0.5, REFUSED_TASK, "always not in(LivingRoom) fails at path point 3"),
        _attempt("task", "pass", 0.5, ACCEPTED_TASK),
        _attempt("time", "fail", -1.0, LATE_TIMES, "eventually[0, 5] in(Kitchen) fails"),
        _attempt("time", "pass", 0.5, ACCEPTED_TIMES),
        _attempt("controller", "pass", 0.1, {"code": "class Controller: ..."}, "12 cases passed", backend="reference"),
        _attempt("trajectory", "pass", 0.3, [s.model_dump() for s in trajectory], backend="reference"),
    ]


async def _record(db: Database, lease, attempts: list[Attempt]) -> None:
    sink = DatabaseSink(db, lease)
    for attempt in attempts:
        await sink.record(attempt)


def store_household_plan(db: Database, created_at: datetime | None = None, finish: bool = True,
                         attempts: list[Attempt] | None = None) -> str:
    """A household plan run by a 'worker' through the real queue and sink; returns its id."""
    plan_id = queue_plan(
        db, PlanRequest(scenario="household", instruction=HOUSEHOLD_INSTRUCTION, stl=HOUSEHOLD_STL), created_at
    )
    claimed = claim_next(db, "test-worker", lease_seconds=60)
    assert claimed is not None and claimed.lease.plan_id == plan_id
    attempts = household_attempts() if attempts is None else attempts
    asyncio.run(_record(db, claimed.lease, attempts))
    if finish:
        trajectory = [TrajectorySample.model_validate(s) for s in attempts[-1].parsed] if attempts else None
        finish_plan(db, claimed.lease, PlanOutcome(
            status="succeeded", stl=HOUSEHOLD_STL, trajectory=trajectory, rho=0.3, attempts=len(attempts),
            llm_calls=sum(a.llm_calls for a in attempts),
        ))
    return plan_id


def store_chip_plan(db: Database, created_at: datetime) -> str:
    """An older, failed chip plan with a single refused task path."""
    plan_id = queue_plan(db, PlanRequest(scenario="chip", instruction="reach goal1", stl="eventually in(goal1)"),
                         created_at)
    claimed = claim_next(db, "test-worker", lease_seconds=60)
    assert claimed is not None
    asyncio.run(_record(db, claimed.lease, [_attempt("task", "fail", -0.2, [[4.5, 5.0]], "never reaches goal1")]))
    finish_plan(db, claimed.lease, PlanOutcome(status="failed", reason="no path", stl="eventually in(goal1)"))
    return plan_id


def give_to(db: Database, plan_id: str, key_id: str) -> str:
    """Make `key_id` the plan's owner, as if that key had submitted it; returns the plan's id."""
    with db.write() as session:
        session.get(Plan, plan_id).owner_key_id = key_id
    return plan_id


def older(seconds: float) -> datetime:
    return datetime.now(timezone.utc) - timedelta(seconds=seconds)


def scenarios_folder(target: Path) -> Path:
    """A scenarios folder (for `T3_SCENARIOS_DIR` or the viewer's `scenarios_folder`) with the built-ins
    and the tests' own maps."""
    target.mkdir(parents=True, exist_ok=True)
    for source in [*SCENARIOS_DIR.glob("*.yaml"), *MAPS.glob("*.yaml")]:
        shutil.copy(source, target / source.name)
    return target


def store_trajectory_plan(db: Database, scenario: Scenario, stl: str, trajectory: list[TrajectorySample],
                          created_at: datetime | None = None) -> str:
    """A succeeded plan on `scenario` whose one attempt is `trajectory` (stored through the real queue and
    sink)."""
    plan_id = queue_plan(db, PlanRequest(scenario=scenario.name, stl=stl), created_at)
    claimed = claim_next(db, "test-worker", lease_seconds=60)
    assert claimed is not None and claimed.lease.plan_id == plan_id
    attempt = _attempt("trajectory", "pass", 0.2, [s.model_dump() for s in trajectory], backend="reference")
    asyncio.run(_record(db, claimed.lease, [attempt]))
    finish_plan(db, claimed.lease, PlanOutcome(status="succeeded", stl=stl, trajectory=trajectory, rho=0.2, attempts=1))
    return plan_id


def store_solver_plan(db: Database, scenario: Scenario, stl: str, effort: int = 30,
                      created_at: datetime | None = None) -> str:
    """A plan run by the real cascade on the solver backend (as a worker runs it, attempts through the
    database sink) and finished with its outcome; for specs the solver gives up on or refuses."""
    request = PlanRequest(scenario=scenario.name, stl=stl, backend="solver",
                          budgets=Budgets(solver_effort=effort, task_tries=1, restarts=0))
    plan_id = queue_plan(db, request, created_at)
    claimed = claim_next(db, "test-worker", lease_seconds=60)
    assert claimed is not None and claimed.lease.plan_id == plan_id

    async def run() -> PlanOutcome:
        return await run_plan(request, scenario=scenario, planners=make_planners("solver", None),
                              trajectory_stage=None, sink=DatabaseSink(db, claimed.lease))  # type: ignore[arg-type]

    outcome = asyncio.run(run())
    assert outcome.status == "failed", outcome  # a trajectory stage is never reached
    finish_plan(db, claimed.lease, outcome)
    return plan_id
