"""A plan's CPU, stage by stage, on the solver backend (no LLM), through the worker's real code path.

Each plan is queued in a real SQLite database (or the PostgreSQL `--database-url` names), claimed with
`claim_next`, run by `cascade_runner` (the runner `t3 worker` uses) with a `DatabaseSink` batching as the
worker's does (`T3_WRITE_BATCH_SECONDS`), and finished through it, one plan at a time in this process. The stages are timed by wrapping them, not by
editing them: a wrapper around each planner method, the trajectory stage's steps, the verifications, the
sandbox runs and the sink. CPU is `getrusage` of this process (all threads) plus its waited-for children
(a fresh controller sandbox is one) plus the warm sandbox servers' with the runs they forked (/proc); each
wrapper counts its own CPU minus that of the wrappers inside it, so the columns add up to the plan's total
("other" is what no wrapper covers: the cascade's glue, the scenario load, the runner).

Plans: the README plan on household (`--readme N` repetitions, the first is a warm-up: it pays the case
library and the first reference verification of the process), then a sample of each scenario's
instruction set (app/scenarios/builtin/instructions/*.jsonl, every `--step`th row, its `stl`).

`--throughput N`: quiet throughput instead. `t3 serve --workers 2` on a fresh SQLite file (and, with
`--postgres-url`, `t3 serve --workers 0` plus two `t3 worker` processes on a database created for the run
and dropped after it); N README plans are POSTed over HTTP at once, then the bench reads the database
(not the API, so polling costs the workers nothing) until all have ended. plans/s = N / (time from the
first POST to the last plan ending). The load average is printed beside each figure: the machine is shared.

    .venv/bin/python bench/plan_cpu_bench.py [--readme N] [--step K] [--database-url URL] [--out PATH]
    .venv/bin/python bench/plan_cpu_bench.py --throughput 100 [--postgres-url URL] [--out PATH]
"""

from __future__ import annotations

import argparse
import asyncio
import functools
import json
import os
import resource
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from collections import defaultdict
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
REPO_ROOT = Path(__file__).resolve().parents[1]

import app.cascade._run as cascade_run
import app.composition.runner as runner_module
import app.controller.stage as controller_stage
import app.controller.verification as controller_verification
from app.controller.sandbox_process import warm_server_pids
from app.composition import Configuration, cascade_runner
from app.core.config import Settings
from app.domain import PlanRequest
from app.llm import LlmSettings
from app.storage import Database, DatabaseSink
from app.storage.migrate import upgrade
from app.storage.plans import create_plan
from app.storage.queue import claim_next
import app.storage.sink as sink_module

README_STL = "eventually[0,10](in(Kitchen)) and eventually[0,25](in(Bedroom)) and always(not in(LivingRoom))"
INSTRUCTIONS = REPO_ROOT / "app" / "scenarios" / "builtin" / "instructions"
RESULTS = REPO_ROOT / "bench" / "results" / "plan_cpu_bench.json"
NO_LLM = LlmSettings(base_url=None, model=None, api_key=None)
COLUMNS = [
    "solver", "task/time verification", "controller: case library", "controller: sandbox",
    "controller: other", "trajectory: sandbox", "trajectory: simulation", "trajectory: verification", "trajectory: other",
    "storage", "other",
]


def cpu_now() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF)
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime + warm_sandbox_cpu()


def warm_sandbox_cpu() -> float:
    """CPU of the warm sandbox servers with the runs they forked and reaped (/proc stat: utime, stime,
    cutime, cstime; in clock ticks of 10 ms, and a run's is counted once its server has reaped it, so the
    sandbox columns are exact over many plans, not for one)."""
    ticks = 0
    for pid in warm_server_pids():
        try:
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        ticks += sum(int(value) for value in fields[11:15])
    return ticks / os.sysconf("SC_CLK_TCK")


class Meter:
    """Exclusive CPU per label: a wrapper's CPU minus that of the wrappers that ran inside it.

    The sink's transactions run in its executor's threads, some in the background while a stage runs:
    each is counted by its thread's own CPU (`thread`), as storage, and taken out of the wrapper open then.
    """

    def __init__(self) -> None:
        self.totals: dict[str, float] = defaultdict(float)
        self._inner: list[float] = []  # CPU of nested wrappers, per open wrapper
        self._lock = threading.Lock()

    def thread(self, label: str, function: Callable) -> Callable:
        @functools.wraps(function)
        def timed(*args, **kwargs):
            started = time.thread_time()
            try:
                return function(*args, **kwargs)
            finally:
                spent = time.thread_time() - started
                with self._lock:
                    self.totals[label] += spent
                    if self._inner:
                        self._inner[-1] += spent
        return timed

    def _enter(self) -> float:
        with self._lock:
            self._inner.append(0.0)
        return cpu_now()

    def _exit(self, label: str, started: float) -> None:
        spent = cpu_now() - started
        with self._lock:
            inner = self._inner.pop()
            self.totals[label] += spent - inner
            if self._inner:
                self._inner[-1] += spent

    def sync(self, label: str | Callable[[], str], function: Callable) -> Callable:
        @functools.wraps(function)
        def timed(*args, **kwargs):
            name = label() if callable(label) else label
            started = self._enter()
            try:
                return function(*args, **kwargs)
            finally:
                self._exit(name, started)
        return timed

    def coroutine(self, label: str, function: Callable) -> Callable:
        @functools.wraps(function)
        async def timed(*args, **kwargs):
            started = self._enter()
            try:
                return await function(*args, **kwargs)
            finally:
                self._exit(label, started)
        return timed

    def take(self) -> dict[str, float]:
        totals, self.totals = dict(self.totals), defaultdict(float)
        return totals


class _TimedPlanner:
    """A planner whose methods are timed as `label`."""

    def __init__(self, planner: Any, meter: Meter, label: str) -> None:
        self._planner = planner
        self._meter = meter
        self._label = label

    def __getattr__(self, name: str) -> Any:
        value = getattr(self._planner, name)
        if callable(value) and asyncio.iscoroutinefunction(value):
            return self._meter.coroutine(self._label, value)
        return value


def _timed_planners(planners, meter: Meter):
    if planners is None:
        return None
    return replace(
        planners,
        translator=None if planners.translator is None else _TimedPlanner(planners.translator, meter, "solver"),
        task=_TimedPlanner(planners.task, meter, "solver"),
        time=_TimedPlanner(planners.time, meter, "solver"),
        fallback=_timed_planners(planners.fallback, meter),
    )


class _Where:
    """Which part of the trajectory stage is running, for the sandbox runs and simulations inside it."""

    part = "controller"


def instrument(meter: Meter, runner) -> None:
    """Wrap the stages of `runner` (a CascadeRunner) and the functions they call, in their modules."""
    where = _Where()
    planners_for = runner_module.planners_for
    runner_module.planners_for = lambda *args, **kwargs: _timed_planners(planners_for(*args, **kwargs), meter)
    for name in ("logical_verification", "temporal_verification", "search_schedules"):
        setattr(cascade_run, name, meter.sync("task/time verification", getattr(cascade_run, name)))
    controller_stage.load_case_library = meter.sync("controller: case library", controller_stage.load_case_library)
    controller_verification.run_in_sandbox = meter.sync(
        lambda: f"{where.part}: sandbox", controller_verification.run_in_sandbox
    )
    controller_verification.simulate = meter.sync(
        lambda: "trajectory: simulation" if where.part == "trajectory" else "controller: other",
        controller_verification.simulate,
    )
    controller_verification.trajectory_verification = meter.sync(
        "trajectory: verification", controller_verification.trajectory_verification
    )
    stage = runner._trajectory_stage

    def in_part(part: str, function: Callable) -> Callable:
        @functools.wraps(function)
        async def marked(*args, **kwargs):
            where.part = part
            return await function(*args, **kwargs)
        return marked

    stage._controller = meter.coroutine("controller: other", in_part("controller", stage._controller))
    stage._final_trajectory = meter.coroutine("trajectory: other", in_part("trajectory", stage._final_trajectory))
    for name in ("record", "stage_started", "progress", "finish"):
        setattr(DatabaseSink, name, meter.coroutine("storage", getattr(DatabaseSink, name)))
    sink_module._write_all = meter.thread("storage", sink_module._write_all)


def plan_rows(step: int, readme: int) -> list[tuple[str, PlanRequest]]:
    rows = [("readme", PlanRequest(scenario="household", stl=README_STL, backend="solver")) for _ in range(readme)]
    for path in sorted(INSTRUCTIONS.glob("*.jsonl")):
        lines = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
        for row in lines[::step]:
            rows.append((path.stem, PlanRequest(scenario=path.stem, stl=row["stl"], backend="solver")))
    return rows


async def run_all(db: Database, settings: Settings, rows, meter: Meter) -> list[dict[str, Any]]:
    runner = cascade_runner(Configuration.of(settings, NO_LLM), db)
    instrument(meter, runner)
    timed_claim = meter.sync("storage", claim_next)
    results = []
    for group, request in rows:
        with db.write() as session:
            create_plan(session, request)
        meter.take()
        wall = time.perf_counter()
        started = meter._enter()
        plan = timed_claim(db, "bench", 60.0)
        sink = DatabaseSink(db, plan.lease, batch_window_s=settings.write_batch_seconds)
        outcome = await runner(plan, sink=sink, cancel_event=asyncio.Event())
        await sink.finish(outcome)
        meter._exit("other", started)
        totals = meter.take()
        results.append({
            "group": group, "stl": request.stl, "status": outcome.status, "attempts": outcome.attempts,
            "wall_ms": 1000 * (time.perf_counter() - wall),
            "cpu_ms": {name: 1000 * totals.get(name, 0.0) for name in COLUMNS},
            "total_cpu_ms": 1000 * sum(totals.values()),
        })
    return results


def summarise(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    groups: dict[str, list[dict[str, Any]]] = defaultdict(list)
    groups["readme (first, warm-up)"].append(results[0])
    for row in results[1:]:
        groups["readme" if row["group"] == "readme" else row["group"]].append(row)
    table = []
    for name, rows in groups.items():
        table.append({
            "group": name, "plans": len(rows), "succeeded": sum(r["status"] == "succeeded" for r in rows),
            "median_total_cpu_ms": statistics.median(r["total_cpu_ms"] for r in rows),
            "median_wall_ms": statistics.median(r["wall_ms"] for r in rows),
            "mean_cpu_ms": {c: statistics.fmean(r["cpu_ms"][c] for r in rows) for c in COLUMNS},
        })
    return table


def print_table(table: list[dict[str, Any]]) -> None:
    short = {c: c.replace("controller: ", "ctl ").replace("trajectory: ", "traj ").replace("task/time ", "")[:12] for c in COLUMNS}
    header = f"{'group':<24}{'n':>4}{'ok':>4}{'cpu p50':>9}{'wall p50':>9}  " + "".join(f"{short[c]:>13}" for c in COLUMNS)
    print("CPU per plan, ms (p50 of the total; the stage columns are means, and add up to the mean total)")
    print(header)
    for row in table:
        print(
            f"{row['group']:<24}{row['plans']:>4}{row['succeeded']:>4}{row['median_total_cpu_ms']:>9.1f}"
            f"{row['median_wall_ms']:>9.1f}  " + "".join(f"{row['mean_cpu_ms'][c]:>13.1f}" for c in COLUMNS)
        )


T3 = str(Path(sys.executable).with_name("t3"))
FINAL = ("succeeded", "failed", "cancelled")


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _statuses(url: str) -> dict[str, int]:
    import sqlalchemy as sa

    engine = sa.create_engine(url)
    try:
        with engine.connect() as connection:
            return dict(connection.exec_driver_sql("SELECT status, count(*) FROM plans GROUP BY status").all())
    finally:
        engine.dispose()


def throughput(setup: str, url: str, plans: int, folder: Path, timeout_s: float = 600.0) -> dict[str, Any]:
    """Quiet throughput of one set-up: N README plans submitted at once over HTTP, timed until all ended."""
    import httpx2

    port = _free_port()
    env = {
        **{k: v for k, v in os.environ.items() if not k.startswith(("T3_LLM_", "T3_DATABASE_URL", "DATABASE_URL"))},
        "T3_DATA_DIR": str(folder), "T3_DATABASE_URL": url,
        "T3_MAX_PLANS_IN_FLIGHT_PER_KEY": str(plans + 1), "T3_MAX_PLANS_PER_MINUTE_PER_KEY": str(plans * 10 + 1),
    }
    serve = [T3, "serve", "--port", str(port), "--no-viewer", "--workers", "2" if setup == "sqlite" else "0"]
    log = open(folder / f"{setup}.log", "ab")
    processes = [subprocess.Popen(serve, env=env, stdout=log, stderr=subprocess.STDOUT, cwd=REPO_ROOT)]
    if setup == "postgres":
        subprocess.run([T3, "migrate"], env=env, check=True, capture_output=True, cwd=REPO_ROOT)
        processes += [
            subprocess.Popen([T3, "worker"], env=env, stdout=log, stderr=subprocess.STDOUT, cwd=REPO_ROOT)
            for _ in range(2)
        ]
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 90
        while True:
            try:
                if httpx2.get(f"{base}/readyz", timeout=2).status_code == 200:
                    break
            except httpx2.TransportError:
                pass
            if time.monotonic() > deadline:
                raise RuntimeError(f"t3 serve not ready; see {folder / (setup + '.log')}")
            time.sleep(0.2)
        time.sleep(3.0)  # the workers start after the API answers: let them import and connect first
        body = {"scenario": "household", "stl": README_STL, "backend": "solver"}
        load_before = os.getloadavg()
        started = time.monotonic()
        with httpx2.Client(base_url=base, timeout=30) as client:
            for _ in range(plans):
                response = client.post("/plans", json=body, headers={"Idempotency-Key": uuid.uuid4().hex})
                if response.status_code not in (200, 201, 202):
                    raise RuntimeError(f"POST /plans answered {response.status_code}: {response.text[:300]}")
        submitted_s = time.monotonic() - started
        while time.monotonic() - started < timeout_s:
            statuses = _statuses(url)
            if sum(statuses.get(name, 0) for name in FINAL) >= plans:
                break
            time.sleep(0.05)
        wall = time.monotonic() - started
        return {
            "setup": "sqlite, t3 serve --workers 2" if setup == "sqlite" else "postgres, 2 x t3 worker",
            "plans": plans, "statuses": statuses, "wall_s": round(wall, 2), "submit_s": round(submitted_s, 2),
            "plans_per_s": round(statuses.get("succeeded", 0) / wall, 2),
            "load_average_before": load_before, "load_average_after": os.getloadavg(),
        }
    finally:
        for process in processes:
            process.terminate()
        for process in processes:
            try:
                process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                process.kill()
        log.close()


def run_throughput(plans: int, postgres_url: str | None) -> list[dict[str, Any]]:
    results = []
    with tempfile.TemporaryDirectory() as folder:
        sqlite_folder = Path(folder) / "sqlite"
        sqlite_folder.mkdir()
        results.append(throughput("sqlite", f"sqlite:///{sqlite_folder / 't3.sqlite'}", plans, sqlite_folder))
        if postgres_url:
            import sqlalchemy as sa

            name = f"t3_bench_{os.getpid()}"
            admin = sa.create_engine(postgres_url, isolation_level="AUTOCOMMIT")
            with admin.connect() as connection:
                connection.exec_driver_sql(f'CREATE DATABASE "{name}"')
            try:
                postgres_folder = Path(folder) / "postgres"
                postgres_folder.mkdir()
                url = postgres_url.rsplit("/", 1)[0] + f"/{name}"
                results.append(throughput("postgres", url, plans, postgres_folder))
            finally:
                with admin.connect() as connection:
                    connection.exec_driver_sql(f'DROP DATABASE "{name}" WITH (FORCE)')
                admin.dispose()
    print(f"{'setup':<32}{'plans':>6}{'plans/s':>9}{'wall s':>8}  load average (before -> after)  statuses")
    for row in results:
        before, after = row["load_average_before"], row["load_average_after"]
        print(
            f"{row['setup']:<32}{row['plans']:>6}{row['plans_per_s']:>9}{row['wall_s']:>8}  "
            f"{before[0]:.1f} -> {after[0]:.1f}{'':<20}{row['statuses']}"
        )
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--readme", type=int, default=21, help="README plans (the first is the warm-up)")
    parser.add_argument("--step", type=int, default=10, help="every STEP-th row of each instruction set")
    parser.add_argument("--database-url", help="default: a fresh SQLite file")
    parser.add_argument("--label", default="", help="a name for this run in the JSON (e.g. before/after)")
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument("--throughput", type=int, metavar="N", help="quiet throughput of N README plans instead")
    parser.add_argument("--postgres-url", help="with --throughput: also PostgreSQL, in a database made for the run")
    args = parser.parse_args()
    if args.throughput:
        results = run_throughput(args.throughput, args.postgres_url)
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"label": args.label, "throughput": results}, indent=2))
        print(f"wrote {args.out}")
        return
    with tempfile.TemporaryDirectory() as folder:
        url = args.database_url or f"sqlite:///{folder}/bench.db"
        upgrade(url)
        settings = Settings(database_url=url, data_dir=Path(folder), sandbox_bubblewrap="auto")
        db = Database.from_settings(settings)
        meter = Meter()
        results = asyncio.run(run_all(db, settings, plan_rows(args.step, args.readme), meter))
        db.dispose()
    table = summarise(results)
    print_table(table)
    load = os.getloadavg()
    print(f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}; database {url.split(':')[0]}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({
        "label": args.label, "database": url.split(":")[0], "load_average": load, "table": table,
        "plans": results, "run_id": uuid.uuid4().hex[:8],
    }, indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
