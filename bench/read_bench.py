"""What a poll costs: `t3 serve`'s read path beside a bare FastAPI app serving the same bytes from memory.

One run, side by side: `t3 serve --workers 0` on a fresh SQLite database with one API key, one README
plan run to its end by a `t3 worker`, and a bare FastAPI app (the same uvicorn settings, the same socket
options) that answers each path with the bytes `t3 serve` gave for it, fetched once. Each row is
`--requests` sequential requests over one keep-alive connection per server, in four interleaved rounds
(t3, bare, t3, bare, ...) after a warm-up, every one with the API key; each row gives the wall time
(median, p95) and each server process's CPU time per request, which holds when other jobs share the
machine:

- `GET /plans/{id}`, `GET /plans?limit=20`, `GET /plans/{id}/attempts`, `GET /healthz`;
- `GET /plans/{id}` with `If-None-Match` (a 304 where the server sends an ETag; the bare app answers
  304 from memory);
- long-poll, at once: `Prefer: wait=5` with the finished plan's ETag (a finished plan never changes,
  so the answer is immediate);
- long-poll wake: a queued plan is long-polled (`Prefer: wait=10` and its ETag), then cancelled; the
  figure is the time from the cancel's answer to the poll's (the event poller's interval bounds it);
- long-poll bound: `Prefer: wait=1` on a queued plan that nobody changes.

`--source DIR` runs `t3` from another checkout (e.g. `git archive` of main into a folder) with this
bench's client and bare app, for a before/after in one sitting. Rows a server does not support (no
ETag, no long-poll) say so. Prints a table; writes JSON (default bench/results/read_bench.json).

`--polling-clients N` adds the throughput rows: `--plans` solver plans through `t3 serve` (its default
worker processes), 8 at a time, quiet; then with N clients each polling one plan's `GET /plans/{id}`
every 0.25 s (plain polls, no ETag: the worst case a careless client makes); then (where the server
long-polls) with N clients each following a plan being planned by long-polls (If-None-Match,
`Prefer: wait=30`) until it ends; a long-poll answered without `Preference-Applied` (the key holds
`T3_MAX_EVENT_STREAMS_PER_KEY` waits already, 20 by default, fewer than N) is asked again 0.25 s later.

    .venv/bin/python bench/read_bench.py [--requests 200] [--source /tmp/t3-main] [--label before]
        [--polling-clients 50 --plans 100] [--out FILE]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import platform
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx2
import uvicorn
from fastapi import FastAPI, Request, Response

ROOT = Path(__file__).resolve().parents[1]
README_STL = "eventually[0,10](in(Kitchen)) and eventually[0,25](in(Bedroom)) and always(not in(LivingRoom))"
QUEUED_STL = "eventually[0,20](in(Kitchen))"
FINAL = {"succeeded", "failed", "cancelled"}
ROUNDS = 4
WARM_UP = 20


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _api_socket(port: int) -> socket.socket:
    # As `t3 serve` binds it: IPPROTO_TCP named, so asyncio sets TCP_NODELAY on its connections.
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM, socket.IPPROTO_TCP)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind(("127.0.0.1", port))
    return sock


def serve_bare(port: int, bodies_file: Path) -> None:
    """The bare app: each path answers the bytes `t3 serve` gave for it (and 304 for its ETag)."""
    bodies = json.loads(bodies_file.read_text())
    plan = bodies["plan"]["body"].encode()
    etag = bodies["plan"]["etag"] or '"bare"'
    plans = bodies["plans"]["body"].encode()
    attempts = bodies["attempts"]["body"].encode()
    health = bodies["healthz"]["body"].encode()
    app = FastAPI()

    @app.get("/plans/{plan_id}")
    async def get_plan(plan_id: str, request: Request) -> Response:
        if request.headers.get("if-none-match") == etag:
            return Response(status_code=304, headers={"ETag": etag})
        return Response(plan, media_type="application/json", headers={"ETag": etag})

    @app.get("/plans")
    async def list_plans(limit: int = 50) -> Response:
        return Response(plans, media_type="application/json")

    @app.get("/plans/{plan_id}/attempts")
    async def list_attempts(plan_id: str) -> Response:
        return Response(attempts, media_type="application/json")

    @app.get("/healthz")
    async def healthz() -> Response:
        return Response(health, media_type="application/json")

    # `t3 serve`'s uvicorn settings (app.composition.serving), access log included.
    config = uvicorn.Config(app, timeout_graceful_shutdown=5, log_level="info", proxy_headers=False)
    uvicorn.Server(config).run(sockets=[_api_socket(port)])


class Processes:
    def __init__(self, work: Path, source: Path) -> None:
        self.work, self.source = work, source
        self.env = {
            **{name: value for name, value in os.environ.items() if not name.startswith("T3_LLM_")},
            "T3_DATA_DIR": str(work / "data"),
            "PYTHONPATH": str(source),
            "T3_MAX_PLANS_IN_FLIGHT_PER_KEY": "100000",
            "T3_MAX_PLANS_PER_MINUTE_PER_KEY": "100000",
        }
        for name in ("DATABASE_URL", "T3_DATABASE_URL", "T3_VIEWER_URL"):
            self.env.pop(name, None)
        self.running: list[subprocess.Popen] = []

    def t3(self, *args: str, check: bool = True) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "app", *args], env=self.env, cwd=self.source,
                              capture_output=True, text=True, check=check)

    def spawn(self, name: str, argv: list[str], *, nice: int = 0) -> subprocess.Popen:
        log = open(self.work / f"{name}.log", "ab")
        prefix = ["nice", "-n", str(nice)] if nice else []
        process = subprocess.Popen([*prefix, *argv], env=self.env, cwd=self.source, stdout=log, stderr=subprocess.STDOUT)
        self.running.append(process)
        return process

    def stop(self, process: subprocess.Popen) -> None:
        if process.poll() is None:
            process.send_signal(signal.SIGTERM)
        try:
            process.wait(30)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
        if process in self.running:
            self.running.remove(process)

    def stop_all(self) -> None:
        for process in list(self.running):
            self.stop(process)


def _wait_ready(url: str, path: str = "/readyz", timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            if httpx2.get(url + path, timeout=2).status_code == 200:
                return
        except httpx2.TransportError:
            pass
        time.sleep(0.1)
    raise RuntimeError(f"{url} did not become ready within {timeout:.0f} s")


def _wait_final(http: httpx2.Client, plan_id: str, timeout: float = 120.0) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        body = http.get(f"/plans/{plan_id}").json()
        if body["status"] in FINAL:
            return body
        time.sleep(0.1)
    raise RuntimeError(f"plan {plan_id} did not finish within {timeout:.0f} s")


def _stats(values: list[float]) -> dict:
    ordered = sorted(values)
    return {
        "median_ms": round(statistics.median(ordered), 3),
        "p95_ms": round(ordered[min(len(ordered) - 1, int(0.95 * len(ordered)))], 3),
        "n": len(ordered),
    }


def _timed(http: httpx2.Client, path: str, headers: dict, count: int, expect: int) -> list[float]:
    times = []
    for _ in range(count):
        started = time.perf_counter()
        response = http.get(path, headers=headers)
        times.append((time.perf_counter() - started) * 1000)
        if response.status_code != expect:
            raise RuntimeError(f"GET {path} answered {response.status_code}, expected {expect}: {response.text[:200]}")
    return times


def _cpu_seconds(pid: int) -> float:
    """The process's user + system CPU time so far (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _side_by_side(
    t3: httpx2.Client, bare: httpx2.Client, pids: dict[str, int], path: str, headers: dict, requests: int, expect: int = 200
) -> dict:
    """Wall time per request on each server, and each server process's CPU time per request (the figure
    that holds when other jobs share the machine)."""
    figures: dict[str, list[float]] = {"t3": [], "bare": []}
    cpu = {"t3": 0.0, "bare": 0.0}
    clients = {"t3": t3, "bare": bare}
    for client in clients.values():
        _timed(client, path, headers, WARM_UP, expect)
    for _ in range(ROUNDS):
        for name, client in clients.items():
            before = _cpu_seconds(pids[name])
            figures[name] += _timed(client, path, headers, requests // ROUNDS, expect)
            cpu[name] += _cpu_seconds(pids[name]) - before
    row = {}
    for name in clients:
        row[name] = {**_stats(figures[name]), "server_cpu_ms": round(cpu[name] / len(figures[name]) * 1000, 3)}
    row["ratio"] = round(row["t3"]["median_ms"] / row["bare"]["median_ms"], 2)
    row["cpu_ratio"] = round(row["t3"]["server_cpu_ms"] / max(row["bare"]["server_cpu_ms"], 1e-6), 2)
    return row


def _long_poll_rows(url: str, key: str, plan_id: str, etag: str | None, trials: int) -> dict:
    headers = {"Authorization": f"Bearer {key}"}
    with httpx2.Client(base_url=url, headers=headers, timeout=30) as http:
        probe = http.get(f"/plans/{plan_id}", headers={"If-None-Match": etag or "", "Prefer": "wait=5"})
        if etag is None or "preference-applied" not in probe.headers:
            return {"supported": False, "note": "no ETag or no Preference-Applied: long-poll not supported"}
        at_once = _stats(_timed(http, f"/plans/{plan_id}", {"If-None-Match": etag, "Prefer": "wait=5"}, 50, 304))

        wakes = []
        for _ in range(trials):
            queued = http.post("/plans", json={"scenario": "household", "stl": QUEUED_STL, "backend": "solver"})
            queued_id, queued_etag = queued.json()["id"], http.get(f"/plans/{queued.json()['id']}").headers["etag"]
            answered: dict[str, float] = {}

            def poll() -> None:
                with httpx2.Client(base_url=url, headers=headers, timeout=30) as poller:
                    response = poller.get(f"/plans/{queued_id}", headers={"If-None-Match": queued_etag, "Prefer": "wait=10"})
                    answered["at"] = time.perf_counter()
                    answered["status"] = response.status_code

            waiter = threading.Thread(target=poll)
            waiter.start()
            time.sleep(0.3)  # the poll is waiting by now (a bench, not a test: a late start only adds a trial's noise)
            http.post(f"/plans/{queued_id}/cancel")
            cancelled_at = time.perf_counter()
            waiter.join()
            if answered.get("status") != 200:
                raise RuntimeError(f"the long-poll answered {answered.get('status')} after the cancel")
            wakes.append((answered["at"] - cancelled_at) * 1000)

        queued = http.post("/plans", json={"scenario": "household", "stl": QUEUED_STL, "backend": "solver"}).json()["id"]
        queued_etag = http.get(f"/plans/{queued}").headers["etag"]
        bound = _timed(http, f"/plans/{queued}", {"If-None-Match": queued_etag, "Prefer": "wait=1"}, 3, 304)
        http.post(f"/plans/{queued}/cancel")
    return {"supported": True, "at_once": at_once, "wake_after_change": _stats(wakes), "bound_wait_1s": _stats(bound)}


def read_rows(processes: Processes, requests: int, trials: int) -> dict:
    processes.t3("migrate")
    key = processes.t3("api-key", "create", "--name", "bench").stdout.strip()
    port = _free_port()
    url = f"http://127.0.0.1:{port}"
    serve = processes.spawn("serve", [sys.executable, "-m", "app", "serve", "--port", str(port), "--workers", "0", "--no-viewer"])
    _wait_ready(url)
    headers = {"Authorization": f"Bearer {key}"}
    with httpx2.Client(base_url=url, headers=headers, timeout=30) as http:
        created = http.post("/plans", json={"scenario": "household", "stl": README_STL, "backend": "solver"})
        if created.status_code != 202:
            raise RuntimeError(f"POST /plans answered {created.status_code}: {created.text[:300]}")
        plan_id = created.json()["id"]
        worker = processes.spawn("worker", [sys.executable, "-m", "app", "worker"])
        plan = _wait_final(http, plan_id)
        processes.stop(worker)
        paths = {"plan": f"/plans/{plan_id}", "plans": "/plans?limit=20", "attempts": f"/plans/{plan_id}/attempts",
                 "healthz": "/healthz"}
        bodies = {}
        for name, path in paths.items():
            response = http.get(path)
            bodies[name] = {"body": response.text, "etag": response.headers.get("etag")}
    bodies_file = processes.work / "bodies.json"
    bodies_file.write_text(json.dumps(bodies))
    bare_port = _free_port()
    bare_url = f"http://127.0.0.1:{bare_port}"
    bare_server = processes.spawn("bare", [sys.executable, str(Path(__file__).resolve()), "--serve-bare", str(bare_port), str(bodies_file)])
    _wait_ready(bare_url, "/healthz")
    etag = bodies["plan"]["etag"]
    pids = {"t3": serve.pid, "bare": bare_server.pid}
    rows: dict = {"plan_status": plan["status"], "trajectory_samples": len(plan.get("trajectory") or []),
                  "plan_bytes": len(bodies["plan"]["body"].encode()), "etag": etag is not None}
    with httpx2.Client(base_url=url, timeout=30) as t3, httpx2.Client(base_url=bare_url, timeout=30) as bare:
        for name, path in paths.items():
            rows[f"GET {path.replace(plan_id, '{id}')}"] = _side_by_side(t3, bare, pids, path, headers, requests)
        if etag is not None:
            conditional = {**headers, "If-None-Match": etag}
            rows["GET /plans/{id} If-None-Match (304)"] = _side_by_side(t3, bare, pids, paths["plan"], conditional, requests, 304)
    rows["long_poll"] = _long_poll_rows(url, key, plan_id, etag, trials)
    processes.stop(serve)
    return rows


async def _throughput(url: str, key: str, plans: int, in_flight: int, polling_clients: int, long_poll: bool = False) -> dict:
    """`plans` solver plans, `in_flight` at a time, each checked every 0.5 s by its submitter; meanwhile
    `polling_clients` clients poll: plain GETs of one plan every 0.25 s, or (`long_poll`) each follows
    a plan being planned with If-None-Match and `Prefer: wait=30` until it ends, then another."""
    headers = {"Authorization": f"Bearer {key}"}
    body = {"scenario": "household", "stl": README_STL, "backend": "solver"}
    done = asyncio.Event()
    poll_ms: list[float] = []
    retried: list[str] = []
    running: list[str] = []  # plans submitted and not yet seen finished, newest last
    limits = httpx2.Limits(max_connections=in_flight + polling_clients + 10)
    async with httpx2.AsyncClient(base_url=url, headers=headers, timeout=60, limits=limits) as http:
        target = (await http.post("/plans", json=body)).json()["id"]

        async def timed_get(path: str, *, record: bool = True, **kwargs) -> httpx2.Response:
            for _ in range(5):  # a keep-alive connection the server closed as it was reused: once more
                started = time.perf_counter()
                try:
                    response = await http.get(path, **kwargs)
                except httpx2.TransportError:
                    retried.append(path)
                    continue
                if record:
                    poll_ms.append((time.perf_counter() - started) * 1000)
                return response
            raise RuntimeError(f"GET {path}: no answer after 5 tries")

        async def poller() -> None:
            while not done.is_set():
                await timed_get(f"/plans/{target}")
                await asyncio.sleep(0.25)

        async def long_poller(offset: int) -> None:
            followed: set[str] = set()  # a client follows a plan to its end once
            while not done.is_set():
                if not (unfollowed := [plan_id for plan_id in running if plan_id not in followed]):
                    await asyncio.sleep(0.25)
                    continue
                plan_id = unfollowed[offset % len(unfollowed)]
                followed.add(plan_id)
                etag = None
                while not done.is_set():
                    conditional = {"Prefer": "wait=30", **({"If-None-Match": etag} if etag else {})}
                    response = await timed_get(f"/plans/{plan_id}", headers=conditional)
                    etag = response.headers["etag"]
                    if response.status_code == 200 and response.json()["status"] in FINAL:
                        break
                    if "preference-applied" not in response.headers:  # the key had no room for a wait
                        await asyncio.sleep(0.25)  # as a plain poller does, not at once again

        semaphore = asyncio.Semaphore(in_flight)

        async def one() -> str:
            async with semaphore:
                plan_id = (await http.post("/plans", json=body)).json()["id"]
                running.append(plan_id)
                try:
                    while True:
                        status = (await timed_get(f"/plans/{plan_id}", record=False)).json()["status"]
                        if status in FINAL:
                            return status
                        await asyncio.sleep(0.5)
                finally:
                    running.remove(plan_id)

        clients = [asyncio.create_task(long_poller(n) if long_poll else poller()) for n in range(polling_clients)]
        started = time.monotonic()
        statuses = await asyncio.gather(*(one() for _ in range(plans)))
        wall = time.monotonic() - started
        done.set()
        await asyncio.gather(*clients)
    result = {"plans": plans, "polling_clients": polling_clients, "long_poll": long_poll, "wall_s": round(wall, 2),
              "plans_per_s": round(plans / wall, 2), "succeeded": statuses.count("succeeded"),
              "retried_requests": len(retried)}
    if poll_ms:
        result["poll_get"] = _stats(poll_ms)
        result["poll_requests_per_s"] = round(len(poll_ms) / wall, 1)
    return result


def throughput_rows(processes: Processes, plans: int, polling_clients: int, long_poll: bool) -> list[dict]:
    key = processes.t3("api-key", "create", "--name", "throughput").stdout.strip()
    port = _free_port()
    url = f"http://127.0.0.1:{port}"
    serve = processes.spawn("serve-throughput", [sys.executable, "-m", "app", "serve", "--port", str(port), "--no-viewer"])
    _wait_ready(url)
    try:
        asyncio.run(_throughput(url, key, 8, 4, 0))  # warm-up: the worker's first plans pay its imports
        rows = [asyncio.run(_throughput(url, key, plans, 8, clients)) for clients in (0, polling_clients)]
        if long_poll:
            rows.append(asyncio.run(_throughput(url, key, plans, 8, polling_clients, long_poll=True)))
        return rows
    finally:
        processes.stop(serve)


def _row(name: str, figures: dict) -> str:
    t3, bare = figures["t3"], figures["bare"]
    return (
        f"{name:<40} {t3['median_ms']:>8.2f} {t3['p95_ms']:>8.2f} {bare['median_ms']:>8.2f} {bare['p95_ms']:>8.2f} "
        f"{figures['ratio']:>6.2f}x {t3['server_cpu_ms']:>8.2f} {bare['server_cpu_ms']:>8.2f} {figures['cpu_ratio']:>6.2f}x"
    )


def print_table(result: dict) -> None:
    reads = result["reads"]
    print(f"{result['label']}: plan {reads['plan_status']}, {reads['trajectory_samples']} samples, {reads['plan_bytes']} bytes")
    print(f"{'ms per request (API key, keep-alive)':<40} {'t3 p50':>8} {'t3 p95':>8} {'bare p50':>8} {'bare p95':>8} "
          f"{'ratio':>7} {'t3 CPU':>8} {'bare CPU':>8} {'ratio':>7}")
    for name, figures in reads.items():
        if isinstance(figures, dict) and "ratio" in figures:
            print(_row(name, figures))
    if not reads["etag"]:
        print(f"{'GET /plans/{id} If-None-Match (304)':<40} no ETag sent")
    poll = reads["long_poll"]
    if poll["supported"]:
        for name in ("at_once", "wake_after_change", "bound_wait_1s"):
            figures = poll[name]
            print(f"{'long-poll ' + name.replace('_', ' '):<40} {figures['median_ms']:>9.1f} {figures['p95_ms']:>9.1f}   (n={figures['n']})")
    else:
        print(f"{'long-poll':<40} {poll['note']}")
    for row in result.get("throughput", []):
        extra = f", polls p50 {row['poll_get']['median_ms']:.1f} ms at {row['poll_requests_per_s']}/s" if "poll_get" in row else ""
        how = "long-polling" if row.get("long_poll") else "polling"
        print(f"throughput with {row['polling_clients']:>3} {how} clients: {row['plans_per_s']} plans/s "
              f"({row['plans']} plans in {row['wall_s']} s{extra})")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--requests", type=int, default=200, help="timed requests per row and server")
    parser.add_argument("--trials", type=int, default=20, help="long-poll wake trials")
    parser.add_argument("--source", type=Path, default=ROOT, help="the checkout whose `t3` runs (default: this one)")
    parser.add_argument("--label", default=None, help="a name for this run in the table and JSON (default: the source's folder)")
    parser.add_argument("--polling-clients", type=int, default=0, help="add throughput rows: quiet, then with N polling clients")
    parser.add_argument("--plans", type=int, default=100, help="plans per throughput row")
    parser.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "read_bench.json")
    parser.add_argument("--serve-bare", nargs=2, metavar=("PORT", "BODIES"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.serve_bare:
        serve_bare(int(args.serve_bare[0]), Path(args.serve_bare[1]))
        return
    source = args.source.resolve()
    commit = subprocess.run(["git", "-C", str(source), "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    result = {"label": args.label or source.name, "source": str(source), "commit": commit or None}
    with tempfile.TemporaryDirectory(prefix="t3-read-bench-") as work:
        processes = Processes(Path(work), source)
        try:
            result["reads"] = read_rows(processes, args.requests, args.trials)
            if args.polling_clients:
                long_poll = result["reads"]["long_poll"]["supported"]
                result["throughput"] = throughput_rows(processes, args.plans, args.polling_clients, long_poll)
        finally:
            processes.stop_all()
    print_table(result)
    machine = {"python": platform.python_version(), "cpus": os.cpu_count(), "load_average_at_end": os.getloadavg()}
    previous = json.loads(args.out.read_text()) if args.out.exists() else {}
    runs = {**previous.get("runs", {}), result["label"]: {**result, "machine": machine, "argv": sys.argv[1:]}}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"runs": runs}, indent=2))
    print(f"written {args.out} ({result['label']})")


if __name__ == "__main__":
    main()
