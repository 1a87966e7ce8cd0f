"""Load on the whole service over real HTTP. Set-ups: `sqlite` (`t3 serve` and the worker process it
supervises), `postgres` (`t3 serve --workers 0` plus W `t3 worker` processes, started at the niceness
serve gives its own) and, for comparison,
`sqlite-in-process` (the API and a worker in one process and one event loop, as `t3 serve` ran before
its workers became processes; built here, not a `t3 serve` option).

Each plan is a solver-backend request (no LLM), submitted with its own Idempotency-Key (a retry after a
dropped connection cannot duplicate it).

Throughput (default): N plans at K in flight, each polled with GET /plans/{id} until it ends. Printed and
written as JSON: plans/s, POST and GET p50/p95/p99, lost plans (submitted but not finished, or missing)
and duplicated plans (more than one plan row, or more than one `finished` event, for one submission).
`--kill-one` SIGKILLs one planning process halfway (PostgreSQL: one worker, not restarted; SQLite: the
`t3 serve` process, restarted at once) to show recovery.

`--while-planning`: the API's latency while its workers plan. A backlog of plans keeps every worker slot
busy (T3_WORKER_CONCURRENCY, 4); once that many run, P probes, one at a time and `--probe-interval` apart,
each POST /plans (another plan for the backlog) and GET /plans/{id}; the number of running plans is
sampled after each probe. Printed: POST and GET p50/p95/p99 of the probes and the running plans seen.

    .venv/bin/python bench/load_bench.py --plans 500 --in-flight 50 [--setups sqlite postgres] [--workers 3]
        [--kill-one] [--postgres-url postgresql+psycopg://postgres@127.0.0.1:5432/test] [--out FILE]
    .venv/bin/python bench/load_bench.py --while-planning [--probes 400] [--setups sqlite sqlite-in-process]
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import platform
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
import uuid
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import httpx2
import sqlalchemy as sa

from app.composition.worker_processes import WORKER_NICENESS

ROOT = Path(__file__).resolve().parents[1]
T3 = str(Path(sys.executable).with_name("t3"))
STL = "eventually[0,30](in(Kitchen)) and always(not in(LivingRoom))"
FINAL = {"succeeded", "failed", "cancelled"}


@dataclass
class Figures:
    setup: str
    plans: int
    in_flight: int
    killed: str | None = None
    wall_s: float = 0.0
    post_ms: list[float] = field(default_factory=list)
    get_ms: list[float] = field(default_factory=list)
    statuses: Counter = field(default_factory=Counter)
    lost: int = 0
    duplicated: int = 0
    retried_requests: int = 0
    running_seen: list[int] = field(default_factory=list)  # --while-planning: running plans after each probe

    def summary(self) -> dict:
        return {
            "setup": self.setup, "plans": self.plans, "in_flight": self.in_flight, "killed": self.killed,
            "wall_s": round(self.wall_s, 2), "plans_per_s": round(self.plans / self.wall_s, 2) if self.wall_s else None,
            "post_ms": _percentiles(self.post_ms), "get_ms": _percentiles(self.get_ms),
            "statuses": dict(self.statuses), "lost": self.lost, "duplicated": self.duplicated,
            "retried_requests": self.retried_requests,
            "running_seen": _spread(self.running_seen),
        }


def _percentiles(values: list[float]) -> dict:
    if not values:
        return {}
    ordered = sorted(values)
    pick = lambda q: round(ordered[min(len(ordered) - 1, int(q * len(ordered)))], 1)
    return {"p50": pick(0.50), "p95": pick(0.95), "p99": pick(0.99), "n": len(values)}


def _spread(values: list[int]) -> dict:
    if not values:
        return {}
    share = {str(count): round(samples / len(values), 3) for count, samples in sorted(Counter(values).items())}
    return {"min": min(values), "median": statistics.median(values), "max": max(values), "share": share}


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


class Service:
    """The processes of one setup; `kill_one` SIGKILLs a planning process (and restarts serve on SQLite)."""

    def __init__(self, setup: str, env: dict[str, str], workers: int, log_dir: Path) -> None:
        self.setup, self.env, self.workers, self.log_dir = setup, env, workers, log_dir
        self.port = _free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.serve: subprocess.Popen | None = None
        self.worker_processes: list[subprocess.Popen] = []

    def _spawn(self, name: str, argv: list[str]) -> subprocess.Popen:
        log = open(self.log_dir / f"{name}.log", "ab")
        return subprocess.Popen(argv, env=self.env, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT)

    def start(self) -> None:
        if self.setup == "sqlite-in-process":
            serve = [sys.executable, __file__, "--serve-in-process", str(self.port)]
        else:
            serve = [T3, "serve", "--port", str(self.port), "--no-viewer"]
        if self.setup == "postgres":
            serve += ["--workers", "0"]
        self.serve = self._spawn("serve", serve)
        if self.setup == "postgres":
            self.worker_processes = [self._spawn(f"worker{n}", ["nice", "-n", str(WORKER_NICENESS), T3, "worker"]) for n in range(self.workers)]
        self.wait_ready()

    def wait_ready(self, timeout: float = 60.0) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                if httpx2.get(f"{self.url}/readyz", timeout=2).status_code == 200:
                    return
            except httpx2.TransportError:
                pass
            time.sleep(0.2)
        raise RuntimeError(f"{self.setup}: the API did not become ready within {timeout:.0f}s (see {self.log_dir})")

    def kill_one(self) -> str:
        if self.setup == "postgres":
            victim = self.worker_processes[0]
            victim.send_signal(signal.SIGKILL)
            victim.wait()
            return f"worker pid {victim.pid} (not restarted)"
        assert self.serve is not None
        self.serve.send_signal(signal.SIGKILL)
        self.serve.wait()
        killed = self.serve.pid
        self.start()
        return f"serve pid {killed} (restarted)"

    def stop(self) -> None:
        for process in [*self.worker_processes, self.serve]:
            if process is not None and process.poll() is None:
                process.send_signal(signal.SIGTERM)
        for process in [*self.worker_processes, self.serve]:
            if process is not None:
                try:
                    process.wait(40)
                except subprocess.TimeoutExpired:
                    process.kill()
                    process.wait()


async def _request(client: httpx2.AsyncClient, figures: Figures, method: str, path: str, **kwargs) -> httpx2.Response:
    """One request, retried on a dropped connection (the service may be restarting)."""
    for attempt in range(120):
        started = time.perf_counter()
        try:
            response = await client.request(method, path, **kwargs)
        except httpx2.TransportError:
            figures.retried_requests += 1
            await asyncio.sleep(0.5)
            continue
        (figures.post_ms if method == "POST" else figures.get_ms).append((time.perf_counter() - started) * 1000)
        return response
    raise RuntimeError(f"{method} {path}: no answer after 120 tries")


async def _drive(service: Service, figures: Figures, plan_timeout_s: float, kill_one: bool) -> dict[str, str]:
    """Submit and follow every plan; returns idempotency key -> plan id."""
    semaphore = asyncio.Semaphore(figures.in_flight)
    ids: dict[str, str] = {}
    submitted = 0
    killed = asyncio.Event()

    async def one(client: httpx2.AsyncClient, key: str) -> None:
        nonlocal submitted
        async with semaphore:
            body = {"scenario": "household", "stl": STL, "backend": "solver"}
            response = await _request(client, figures, "POST", "/plans", json=body, headers={"Idempotency-Key": key})
            if response.status_code not in (200, 202):
                raise RuntimeError(f"POST /plans answered {response.status_code}: {response.text[:300]}")
            plan_id = ids[key] = response.json()["id"]
            submitted += 1
            if kill_one and submitted == figures.plans // 2 and not killed.is_set():
                killed.set()
                figures.killed = await asyncio.to_thread(service.kill_one)
            deadline = time.monotonic() + plan_timeout_s
            while time.monotonic() < deadline:
                await asyncio.sleep(0.25)
                status = (await _request(client, figures, "GET", f"/plans/{plan_id}")).json()["status"]
                if status in FINAL:
                    figures.statuses[status] += 1
                    return
            figures.statuses["unfinished"] += 1

    limits = httpx2.Limits(max_connections=figures.in_flight + 10)
    async with httpx2.AsyncClient(base_url=service.url, timeout=30, limits=limits) as client:
        await asyncio.gather(*(one(client, uuid.uuid4().hex) for _ in range(figures.plans)))
    return ids


async def _probe_while_planning(service: Service, figures: Figures, args: argparse.Namespace) -> None:
    """Fill the queue, wait until `args.running` plans run, then time `figures.plans` probes (module docstring)."""
    body = {"scenario": "household", "stl": STL, "backend": "solver"}
    untimed = Figures(figures.setup, 0, 0)
    async with httpx2.AsyncClient(base_url=service.url, timeout=30) as client:

        async def running() -> int:
            return (await _request(client, untimed, "GET", "/plans", params={"status": "running", "limit": 1})).json()["count"]

        backlog = await asyncio.gather(*(_request(client, untimed, "POST", "/plans", json=body) for _ in range(args.backlog)))
        if refused := [response for response in backlog if response.status_code != 202]:
            raise RuntimeError(f"POST /plans answered {refused[0].status_code}: {refused[0].text[:300]}")
        deadline = time.monotonic() + 120
        while await running() < args.running:
            if time.monotonic() > deadline:
                raise RuntimeError(f"{figures.setup}: {args.running} plans never ran at once (see {service.log_dir})")
            await asyncio.sleep(0.2)
        for _ in range(figures.plans):
            response = await _request(client, figures, "POST", "/plans", json=body)
            if response.status_code != 202:
                raise RuntimeError(f"POST /plans answered {response.status_code}: {response.text[:300]}")
            await _request(client, figures, "GET", f"/plans/{response.json()['id']}")
            figures.running_seen.append(await running())
            await asyncio.sleep(args.probe_interval)


def _count_losses(database_url: str, ids: dict[str, str], figures: Figures) -> None:
    engine = sa.create_engine(database_url)
    with engine.connect() as connection:
        rows = connection.execute(sa.text("SELECT idempotency_key, id, status FROM plans")).all()
        finished = Counter(
            plan_id for (plan_id,) in connection.execute(sa.text("SELECT plan_id FROM plan_events WHERE kind = 'finished'"))
        )
    engine.dispose()
    per_key = Counter(key for key, _, _ in rows)
    status = {plan_id: plan_status for _, plan_id, plan_status in rows}
    figures.lost = sum(1 for plan_id in ids.values() if status.get(plan_id) not in FINAL) + (figures.plans - len(ids))
    figures.duplicated = sum(1 for key in ids if per_key[key] > 1) + sum(1 for plan_id in ids.values() if finished[plan_id] > 1)


def run_setup(setup: str, args: argparse.Namespace, work: Path) -> Figures:
    plans = args.backlog + args.probes if args.while_planning else args.plans
    env = {
        **{name: value for name, value in os.environ.items() if not name.startswith("T3_LLM_")},
        "T3_MAX_PLANS_IN_FLIGHT_PER_KEY": str(plans + 1),
        "T3_MAX_PLANS_PER_MINUTE_PER_KEY": str(plans * 10 + 1),
        "T3_LEASE_SECONDS": "10", "T3_HEARTBEAT_SECONDS": "2", "T3_REAPER_INTERVAL_SECONDS": "2",
    }
    schema = None
    if setup.startswith("sqlite"):
        data_dir = work / setup
        env["T3_DATA_DIR"] = str(data_dir)
        env.pop("DATABASE_URL", None)
        env.pop("T3_DATABASE_URL", None)
        database_url = f"sqlite:///{data_dir / 't3.sqlite'}"
    else:
        schema = f"t3bench_{uuid.uuid4().hex[:10]}"
        admin = sa.create_engine(args.postgres_url)
        with admin.begin() as connection:
            connection.exec_driver_sql(f'CREATE SCHEMA "{schema}"')
        admin.dispose()
        separator = "&" if "?" in args.postgres_url else "?"
        database_url = f"{args.postgres_url}{separator}options=-csearch_path%3D{schema}"
        env["T3_DATABASE_URL"] = database_url
        subprocess.run([T3, "migrate"], env=env, check=True, cwd=ROOT, capture_output=True)
    log_dir = work / f"logs-{setup}"
    log_dir.mkdir(parents=True)
    service = Service(setup, env, args.workers, log_dir)
    name = f"postgres+{args.workers}w" if setup == "postgres" else setup
    if args.while_planning:
        figures = Figures(setup=name, plans=args.probes, in_flight=1)
    else:
        figures = Figures(setup=name, plans=args.plans, in_flight=args.in_flight)
    service.start()
    try:
        started = time.monotonic()
        if args.while_planning:
            asyncio.run(_probe_while_planning(service, figures, args))
        else:
            ids = asyncio.run(_drive(service, figures, args.plan_timeout, args.kill_one))
        figures.wall_s = time.monotonic() - started
    finally:
        service.stop()
    if not args.while_planning:
        _count_losses(database_url, ids, figures)
    if schema is not None:
        admin = sa.create_engine(args.postgres_url)
        with admin.begin() as connection:
            connection.exec_driver_sql(f'DROP SCHEMA "{schema}" CASCADE')
        admin.dispose()
    return figures


def _print_throughput(results: list[dict]) -> None:
    print(f"{'setup':<18} {'killed':<8} {'plans/s':>8} {'POST p50/p95/p99 ms':>22} {'GET p50/p95/p99 ms':>22} {'lost':>5} {'dup':>4}  statuses")
    for row in results:
        post, get = row["post_ms"], row["get_ms"]
        print(
            f"{row['setup']:<18} {'yes' if row['killed'] else 'no':<8} {row['plans_per_s']:>8} "
            f"{post['p50']:>7}/{post['p95']}/{post['p99']:<8} {get.get('p50', '-'):>7}/{get.get('p95', '-')}/{get.get('p99', '-'):<8} "
            f"{row['lost']:>5} {row['duplicated']:>4}  {row['statuses']}"
        )


def _print_while_planning(results: list[dict]) -> None:
    print(f"{'setup':<18} {'POST p50/p95/p99 ms':>22} {'GET p50/p95/p99 ms':>22}  running plans min/median/max, share of samples")
    for row in results:
        post, get, seen = row["post_ms"], row["get_ms"], row["running_seen"]
        print(
            f"{row['setup']:<18} {post['p50']:>7}/{post['p95']}/{post['p99']:<8} {get['p50']:>7}/{get['p95']}/{get['p99']:<8}  "
            f"{seen['min']}/{seen['median']}/{seen['max']}, {seen['share']}"
        )


def serve_in_process(port: int) -> None:
    """The `sqlite-in-process` set-up: the API and a worker sharing one process, one event loop and the GIL."""
    import uvicorn

    from app.composition import api_app, cascade_runner, load_configuration
    from app.storage import Database, upgrade
    from workers import Worker

    class ApiServer(uvicorn.Server):
        def capture_signals(self):  # SIGTERM is handled below, for the API and the worker together
            return contextlib.nullcontext()

    configuration = load_configuration()
    upgrade(configuration.service.sqlalchemy_url)
    database = Database.from_settings(configuration.service)
    worker = Worker(database, configuration.service, cascade_runner(configuration, database))
    server = ApiServer(uvicorn.Config(api_app(configuration, database), host="127.0.0.1", port=port, log_level="warning"))

    async def run() -> None:
        loop = asyncio.get_running_loop()
        for signum in (signal.SIGTERM, signal.SIGINT):
            loop.add_signal_handler(signum, lambda: setattr(server, "should_exit", True))
        working = asyncio.create_task(worker.run())
        await server.serve()
        worker.stop()
        await working

    try:
        asyncio.run(run())
    finally:
        database.dispose()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--plans", type=int, default=500)
    parser.add_argument("--in-flight", type=int, default=50)
    parser.add_argument("--setups", nargs="+", choices=["sqlite", "sqlite-in-process", "postgres"], default=None,
                        help="default: sqlite postgres (throughput), sqlite sqlite-in-process (--while-planning)")
    parser.add_argument("--workers", type=int, default=3, help="worker processes on PostgreSQL")
    parser.add_argument("--kill-one", action="store_true", help="SIGKILL one planning process halfway")
    parser.add_argument("--plan-timeout", type=float, default=600.0, help="seconds one plan may take to end")
    parser.add_argument("--postgres-url", default=os.environ.get("T3_TEST_POSTGRES_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/test"))
    parser.add_argument("--out", type=Path, default=None,
                        help="default bench/results/load_bench.json (--while-planning: load_bench_while_planning.json)")
    parser.add_argument("--while-planning", action="store_true", help="the API's latency while its workers plan")
    parser.add_argument("--probes", type=int, default=400, help="--while-planning: timed POST + GET pairs")
    parser.add_argument("--probe-interval", type=float, default=0.1, help="--while-planning: seconds between probes")
    parser.add_argument("--backlog", type=int, default=600, help="--while-planning: plans queued before the probes")
    parser.add_argument("--running", type=int, default=4, help="--while-planning: plans running when the probes start")
    parser.add_argument("--serve-in-process", type=int, metavar="PORT", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.serve_in_process is not None:
        serve_in_process(args.serve_in_process)
        return
    if args.setups is None:
        args.setups = ["sqlite", "sqlite-in-process"] if args.while_planning else ["sqlite", "postgres"]
    if args.out is None:
        args.out = ROOT / "bench" / "results" / ("load_bench_while_planning.json" if args.while_planning else "load_bench.json")

    results = []
    with tempfile.TemporaryDirectory(prefix="t3-load-bench-") as work:
        for setup in args.setups:
            results.append(run_setup(setup, args, Path(work)).summary())

    (_print_while_planning if args.while_planning else _print_throughput)(results)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    machine = {"python": platform.python_version(), "cpus": os.cpu_count(), "load_average_at_end": os.getloadavg()}
    args.out.write_text(json.dumps({"machine": machine, "argv": sys.argv[1:], "results": results}, indent=2))
    print(f"written {args.out}")


if __name__ == "__main__":
    main()
