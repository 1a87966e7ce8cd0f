"""`t3 serve` as a user runs it: one subprocess with migrations, the API and the viewer, and the worker
processes it starts and supervises.

The full lifecycle: a plan is submitted over HTTP, serve's worker process runs the real cascade against
the scripted OpenAI-compatible server (a wrong answer first, so the feedback loop runs), the client
follows the events to the end and reads the verified plan and its retry history. With no LLM configured
the same runs offline on the solver backend and the reference controller.
"""

import contextlib
import json
import os
import re
import signal
import socket
import sqlite3
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import parse_qs, urlsplit

import httpx2
import pytest
import yaml

from tests.utils.paths import REPO_ROOT
from tests.utils.problems import raw_exchange
from app.storage.db import SQLITE_FIXED_WAL_RESET
from tests.utils.events import read_events
from tests.utils.waiting import wait_for
from tests.utils.viewer_tab import ProtocolTab

LISTENING = re.compile(r"T3 API listening on (http://127\.0\.0\.1:\d+)")
REPLAY_PAGE = re.compile(r"replay page: (http://\S+/);")


@dataclass
class Served:
    url: str
    process: subprocess.Popen
    startup_log: str  # everything up to the "T3 API listening on ..." line

    @property
    def replay_page(self) -> str:
        match = REPLAY_PAGE.search(self.startup_log)
        assert match, self.startup_log
        return match.group(1)


@contextmanager
def t3_serve(data_dir: Path, *args: str, env: dict[str, str] | None = None) -> Iterator[Served]:
    """`t3 serve` on free ports with no T3_* setting from this environment (so no LLM) but `env`."""
    clean = {key: value for key, value in os.environ.items() if not key.startswith(("T3_", "DATABASE_URL"))}
    fast = {"T3_IDLE_POLL_MAX_SECONDS": "0.2", "T3_EVENTS_POLL_SECONDS": "0.1", "T3_GRACE_SECONDS": "5"}
    process = subprocess.Popen(
        [sys.executable, "-m", "app", "serve", "--port", "0", "--viewer-port", "0", "--data-dir", str(data_dir), *args],
        cwd=REPO_ROOT, env={**clean, **fast, **(env or {})},
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )
    output: list[str] = []
    try:
        deadline = time.monotonic() + 60
        served = None
        while served is None and time.monotonic() < deadline:
            line = process.stdout.readline()
            if not line:
                break
            output.append(line)
            if match := LISTENING.search(line):
                served = Served(match.group(1), process, "".join(output))
        assert served, "t3 serve did not start:\n" + "".join(output)
        yield served
    finally:
        if process.poll() is None:
            process.send_signal(signal.SIGTERM)
            try:
                process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
        process.stdout.close()


@pytest.mark.slow
def test_serve_migrates_answers_never_logs_keys_and_stops_on_sigterm(tmp_path):
    from app.core.config import Settings
    from app.storage import Database
    from app.storage.plans import create_api_key

    data_dir = tmp_path / "data"
    with t3_serve(data_dir, "--workers", "0") as served:
        with httpx2.Client(base_url=served.url, timeout=10) as http:
            assert http.get("/readyz").json()["status"] == "ready"  # `t3 serve` migrated the new database
            response = http.post("/plans", json={"scenario": "household", "stl": "eventually(in(Kitchen))", "backend": "llm"})
            assert response.status_code == 409 and "T3_LLM_BASE_URL" in response.json()["detail"]
            database = Database.from_settings(Settings(data_dir=data_dir))
            with database.write() as session:
                key = create_api_key(session, "ops").raw_key
            database.dispose()
            wrong = key[:-6] + "wrong0"
            assert http.get("/plans", headers={"Authorization": f"Bearer {key}"}).status_code == 200
            assert http.get("/plans", headers={"X-API-Key": wrong}).status_code == 401
            assert http.get("/plans").status_code == 401
        malformed = raw_exchange(served.url, b"GET /plans HTTP/1.1\r\nHost: x\r\nNo colon here\r\n\r\n")
        assert malformed.startswith(b"HTTP/1.1 400 ") and b"content-type: application/problem+json" in malformed
        served.process.send_signal(signal.SIGTERM)
        assert served.process.wait(timeout=20) == 0
        output = served.startup_log + served.process.stdout.read()
    assert f"SQLite library {sqlite3.sqlite_version}, database {data_dir.resolve() / 't3.sqlite'}" in output
    # --workers 0: separate worker processes will write too, which an old SQLite's WAL-reset bug needs.
    assert ("WAL-reset corruption bug" in output) == (sqlite3.sqlite_version_info < SQLITE_FIXED_WAL_RESET)
    assert "GET /plans" in output  # the access log ran, and names no key
    assert key not in output and wrong not in output and key[8:20] not in output


def _received_within(tab: ProtocolTab, text: str, timeout: float = 30.0) -> bytes:
    deadline = time.monotonic() + timeout
    while text.encode() not in (sent := b"".join(tab.received)) and time.monotonic() < deadline:
        time.sleep(0.1)
    return sent


def test_serve_signs_viewer_links_its_own_replay_page_accepts_once_keys_exist(tmp_path):
    """No T3_VIEWER_TOKEN_SECRET configured: `t3 serve` signs each plan's viewer_url with a secret of its
    own, and its replay page, which refuses tabs without a token once a key exists, accepts the link."""
    from app.core.config import Settings
    from app.storage import Database
    from app.storage.plans import create_api_key

    data_dir = tmp_path / "data"
    with t3_serve(data_dir, "--workers", "0") as served, httpx2.Client(base_url=served.url, timeout=10) as http:
        database = Database.from_settings(Settings(data_dir=data_dir))
        with database.write() as session:
            key = create_api_key(session, "ops").raw_key
        database.dispose()
        created = http.post("/plans", json={"scenario": "household", "stl": "eventually(in(Kitchen))"},
                            headers={"Authorization": f"Bearer {key}"})
        assert created.status_code == 202, created.text
        plan_id = created.json()["id"]
        link = urlsplit(created.json()["viewer_url"])
        query = parse_qs(link.query)
        assert query["plan"] == [plan_id]
        with ProtocolTab(link.port, plan=plan_id, token=query["token"][0]) as tab:
            granted = _received_within(tab, f"Plan `{plan_id[:8]}`")
        with ProtocolTab(link.port, plan=plan_id) as tab:
            refused = _received_within(tab, "This page needs a plan link")
    assert f"Plan `{plan_id[:8]}`".encode() in granted and b"Kitchen" in granted
    assert b"This page needs a plan link" in refused and plan_id[:8].encode() not in refused


@pytest.mark.slow
def test_serve_no_migrate_on_an_empty_database_says_what_to_run(tmp_path):
    env = {key: value for key, value in os.environ.items() if not key.startswith(("T3_", "DATABASE_URL"))}
    result = subprocess.run(
        [sys.executable, "-m", "app", "serve", "--no-migrate", "--port", "0", "--data-dir", str(tmp_path)],
        cwd=REPO_ROOT, env=env, capture_output=True, text=True, timeout=60,
    )
    message = re.sub(r"[\s│]+", " ", result.stderr)  # typer's error box wraps the line
    assert result.returncode == 2
    assert "is at schema empty, `t3 serve` needs" in message and "run `t3 migrate` or drop --no-migrate" in message


@pytest.mark.slow
@pytest.mark.timeout(180)
def test_serve_runs_a_plan_end_to_end_with_the_scripted_llm(tmp_path):
    from app.robot import reference_code
    from app.llm.testing import ScriptedLlmServer
    from tests.utils.stage_scripts import StageScript, times_reply, waypoints_reply

    spec = "eventually[0,10](in(LivingRoom)) and eventually[0,20](in(Kitchen)) and always(not in(Bedroom))"
    script = StageScript(
        task=[waypoints_reply((3.5, 4.5)), waypoints_reply((3.5, 4.5), (0.5, 1.0))],  # skips the Kitchen, then right
        time=[times_reply(3.0, 7.0)],
        controller=[f"```python\n{reference_code()}\n```"],
    )
    with ScriptedLlmServer(responder=script) as llm:
        env = {"T3_LLM_BASE_URL": llm.base_url, "T3_LLM_MODEL": "scripted-model", "T3_LLM_MAX_RETRIES": "1"}
        with t3_serve(tmp_path / "data", env=env) as served, httpx2.Client(base_url=served.url, timeout=30) as http:
            created = http.post("/plans", json={"scenario": "household", "stl": spec})
            assert created.status_code == 202, created.text
            plan_id = created.json()["id"]
            assert created.json()["backend"] == "llm"
            with http.stream("GET", f"/plans/{plan_id}/events", timeout=120) as response:
                events, _ = read_events(response)
            plan = http.get(f"/plans/{plan_id}").json()
            history = http.get(f"/plans/{plan_id}/attempts").json()["data"]
            llm_requests = len(llm.requests)
            page = httpx2.get(plan["viewer_url"], timeout=10)
    assert plan["viewer_url"].startswith(f"{served.replay_page}?plan={plan_id}&token=")
    assert page.status_code == 200 and "<html" in page.text.lower()
    assert events[0]["data"]["status"] == "queued" and events[-1]["event"] == "finished"
    assert plan["status"] == "succeeded", plan["reason"]
    assert plan["rho"] >= 0 and plan["trajectory"] and plan["stage"] == "trajectory"
    assert plan["controller_source"] == "llm"  # the LLM's controller drove it, not the reference
    assert [(a["stage"], a["verdict"]) for a in history][:2] == [("task", "fail"), ("task", "pass")]
    assert "Kitchen" in history[0]["explanation"]
    assert history[-1]["stage"] == "trajectory" and history[-1]["verdict"] == "pass"
    assert [a["seq"] for a in history] == list(range(plan["attempts"]))
    assert plan["llm_calls"] == sum(len(a["calls"]) for a in history) == llm_requests
    assert [e["data"]["seq"] for e in events if e["event"] == "attempt"] == [a["seq"] for a in history]


def test_compose_commands_are_real_t3_commands():
    """docker-compose.yml's commands parse with the CLI they name (no daemon needed for this check)."""
    import click
    import typer.main

    from app.cli import cli
    from app.core.config import Settings
    from app.llm import LlmSettings

    compose = yaml.safe_load((REPO_ROOT / "docker-compose.yml").read_text())
    assert {"api", "worker", "postgres", "migrate"} <= set(compose["services"])
    group = typer.main.get_command(cli)
    for name, service in compose["services"].items():
        command = service.get("command")
        if not command:
            continue
        assert command[0] == "t3", name
        with click.Context(group) as context:
            sub = group.get_command(context, command[1])
            assert sub is not None, f"{name}: no `t3 {command[1]}` command"
            sub.make_context(command[1], list(command[2:]), parent=context)  # raises on an unknown option
        assert service["environment"]["DATABASE_URL"].startswith("postgresql+psycopg://"), name
        for variable in service["environment"]:  # every T3_ variable is one a settings class reads
            field = variable.removeprefix("T3_").lower()
            assert variable == "DATABASE_URL" or field in Settings.model_fields or \
                field.removeprefix("llm_") in LlmSettings.model_fields, f"{name}: {variable} is read by nothing"
    assert compose["services"]["worker"]["deploy"]["replicas"] >= 1


def _poll_until_finished(http: httpx2.Client, plan_id: str, timeout: float) -> dict:
    deadline = time.monotonic() + timeout
    while True:
        plan = http.get(f"/plans/{plan_id}").json()
        if plan["status"] not in ("queued", "running") or time.monotonic() > deadline:
            return plan
        time.sleep(0.2)


@pytest.mark.timeout(180)
def test_serve_without_llm_runs_a_plan_offline_and_links_the_running_viewer(tmp_path):
    """No T3_LLM_* at all: the solver plans, the reference controller drives, no LLM is called.

    The viewer is asked for a port that is taken, so it moves: the plan's link must name the port the
    replay page really listens on.
    """
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        taken_port = taken.getsockname()[1]
        with t3_serve(tmp_path / "data", "--viewer-port", str(taken_port)) as served, \
                httpx2.Client(base_url=served.url, timeout=30) as http:
            assert "LLM: not configured" in served.startup_log
            created = http.post("/plans", json={"scenario": "household", "stl": "eventually[0,20](in(Kitchen))"})
            assert created.status_code == 202, created.text
            assert created.json()["backend"] == "solver"
            plan = _poll_until_finished(http, created.json()["id"], timeout=150)
            history = http.get(f"/plans/{plan['id']}/attempts").json()["data"]
            page = httpx2.get(plan["viewer_url"], timeout=10)
    assert plan["status"] == "succeeded", plan["reason"]
    assert plan["rho"] >= 0 and plan["trajectory"] and plan["stage"] == "trajectory"
    assert plan["controller_source"] == "reference"  # no LLM: the bundled reference controller drove it
    assert plan["llm_calls"] == 0 and plan["prompt_tokens"] == 0
    assert [(a["stage"], a["backend"], a["verdict"]) for a in history] == [
        ("task", "solver", "pass"),
        ("time", "solver", "pass"),
        ("controller", "reference", "pass"),
        ("trajectory", "reference", "pass"),
    ]
    assert all(a["calls"] == [] and a["latency_s"] is not None for a in history)
    task, time_, controller, trajectory = history
    assert task["parsed"] and len(time_["parsed"]) == len(task["parsed"])  # a time for every waypoint
    assert "class Controller" in controller["parsed"]["code"] and controller["parsed"]["verification"]["verdict"] == "pass"
    assert trajectory["rho"] == plan["rho"] and len(trajectory["parsed"]) == len(plan["trajectory"])
    link = urlsplit(plan["viewer_url"])
    assert (link.hostname, link.port) == (urlsplit(served.replay_page).hostname, urlsplit(served.replay_page).port)
    assert link.port != taken_port and parse_qs(link.query)["plan"] == [plan["id"]]
    assert page.status_code == 200 and "<html" in page.text.lower()


@pytest.mark.slow
@pytest.mark.timeout(180)
def test_t3_plan_json_is_the_api_plan_resource_plus_its_attempts(tmp_path):
    """`t3 plan --json` in-process and GET /plans/{id} through `t3 serve`, on the same solver-backend
    plan: the same keys, the attempts as GET /plans/{id}/attempts lists them under `data`, the one key
    only the in-process run has."""
    kitchen = {"scenario": "household", "stl": "eventually[0,20](in(Kitchen))", "backend": "solver"}
    clean = {key: value for key, value in os.environ.items() if not key.startswith(("T3_", "DATABASE_URL"))}
    offline = subprocess.run(
        [sys.executable, "-m", "app", "plan", "--scenario", kitchen["scenario"], "--stl", kitchen["stl"],
         "--backend", kitchen["backend"], "--json"],
        cwd=REPO_ROOT, env={**clean, "T3_DATA_DIR": str(tmp_path / "cli")}, capture_output=True, text=True, timeout=120,
    )
    assert offline.returncode == 0, offline.stderr
    document = json.loads(offline.stdout)
    with t3_serve(tmp_path / "data") as served, httpx2.Client(base_url=served.url, timeout=30) as http:
        created = http.post("/plans", json=kitchen)
        assert created.status_code == 202, created.text
        plan = _poll_until_finished(http, created.json()["id"], timeout=150)
        page = http.get(f"/plans/{plan['id']}/attempts").json()
    assert plan["status"] == document["status"] == "succeeded", (plan["reason"], document["reason"])
    assert set(document) - {"data"} == set(plan) and "data" not in plan
    assert [set(attempt) for attempt in document["data"]] == [set(attempt) for attempt in page["data"]]
    same = ("scenario", "instruction", "stl", "backend", "fallback", "model", "start", "budgets", "cancel_requested",
            "attempts", "best_attempt", "llm_calls", "prompt_tokens", "completion_tokens", "stage")
    assert {key: document[key] for key in same} == {key: plan[key] for key in same}
    assert plan["best_attempt"] == plan["attempts"] - 1 == 3
    in_process_only = {key: document[key] for key in ("id", "viewer_url", "links")}
    assert in_process_only == {"id": None, "viewer_url": None, "links": None}
    assert [(a["seq"], a["run"], a["stage"], a["verdict"]) for a in document["data"]] == \
        [(a["seq"], a["run"], a["stage"], a["verdict"]) for a in page["data"]]
    assert document["started_at"] <= document["data"][0]["created_at"] <= document["finished_at"]


@pytest.mark.slow
@pytest.mark.timeout(180)
def test_serve_cancels_a_running_plan_through_its_worker(tmp_path):
    from app.llm.testing import ScriptedLlmServer, ScriptedReply

    slow = ScriptedReply(content='{"waypoints": [[3.5, 4.5], [0.5, 1.0]]}', delay_s=60)
    with ScriptedLlmServer(responder=lambda body: slow) as llm:
        env = {
            "T3_LLM_BASE_URL": llm.base_url, "T3_LLM_MODEL": "scripted-model", "T3_LLM_MAX_RETRIES": "0",
            "T3_HEARTBEAT_SECONDS": "0.3", "T3_LEASE_SECONDS": "5", "T3_GRACE_SECONDS": "2",
        }
        with t3_serve(tmp_path / "data", env=env) as served, httpx2.Client(base_url=served.url, timeout=30) as http:
            plan_id = http.post("/plans", json={"scenario": "household", "stl": "eventually[0,20](in(Kitchen))"}).json()["id"]
            with http.stream("GET", f"/plans/{plan_id}/events", timeout=120) as response:
                running, _ = read_events(response, stop_after=2)
            assert running[-1]["data"]["status"] == "running"
            started = time.monotonic()
            cancel = http.post(f"/plans/{plan_id}/cancel")
            assert cancel.status_code == 202 and cancel.json()["cancel_requested"] is True
            with http.stream("GET", f"/plans/{plan_id}/events", headers={"Last-Event-ID": str(running[-1]["id"])}) as response:
                rest, _ = read_events(response)
            took = time.monotonic() - started
            plan = http.get(f"/plans/{plan_id}").json()
    assert rest[-1]["event"] == "finished" and rest[-1]["data"]["status"] == "cancelled"
    assert plan["status"] == "cancelled" and plan["reason"].startswith("cancelled")
    assert took < 30  # the 60 s LLM call did not hold the plan


def test_a_second_serve_on_one_sqlite_file_warns_that_two_processes_write_it(tmp_path):
    data_dir = tmp_path / "data"
    with t3_serve(data_dir, "--workers", "0", "--no-viewer") as first, t3_serve(data_dir, "--workers", "0", "--no-viewer") as second:
        pass
    warning = f"another `t3 serve` already uses {data_dir.resolve() / 't3.sqlite'}: two processes write one SQLite file"
    assert warning not in first.startup_log and warning in second.startup_log


def test_serve_on_a_taken_port_says_so_in_one_line_before_starting_anything(tmp_path):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        clean = {key: value for key, value in os.environ.items() if not key.startswith(("T3_", "DATABASE_URL"))}
        done = subprocess.run(
            [sys.executable, "-m", "app", "serve", "--port", str(port), "--viewer-port", "0",
             "--data-dir", str(tmp_path / "data")],
            cwd=REPO_ROOT, env=clean, capture_output=True, text=True, timeout=60,
        )
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [
        f"error: port {port} on 127.0.0.1 is in use (Address already in use): pass --port N "
        "(or set T3_API_PORT; 0 picks a free port)"
    ]
    assert not (tmp_path / "data" / "t3.sqlite").exists()  # nothing started: no migration, no worker


def _scripted_plan(http: httpx2.Client, **script) -> str:
    """Submit a plan for the scripted runner (tests/workers/runners.py); its id."""
    body = {"scenario": "household", "instruction": json.dumps(script), "stl": "eventually(in(Kitchen))"}
    created = http.post("/plans", json=body)
    assert created.status_code == 202, created.text
    return created.json()["id"]


def _runs(runs_log: Path) -> list[tuple[str, int, int, str]]:
    """The scripted runner's "<plan id> <run> <pid> start|end" lines."""
    if not runs_log.exists():
        return []
    return [(plan_id, int(run), int(pid), what) for plan_id, run, pid, what in map(str.split, runs_log.read_text().splitlines())]


def _parent_pid(pid: int) -> int:
    return int(Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()[1])


def _stop(served: Served) -> str:
    """SIGTERM `t3 serve`; everything it wrote after its start."""
    served.process.send_signal(signal.SIGTERM)
    output, _ = served.process.communicate(timeout=40)
    assert served.process.returncode == 0, output
    return output


@pytest.mark.timeout(120)
def test_serve_plans_in_a_worker_process_and_restarts_it_when_killed(tmp_path):
    """The plan runs in a child process of serve, not in serve. SIGKILLed mid-plan, that worker is started again
    and the new one re-runs the plan at once: the killed pid's lease is released at its start."""
    runs_log = tmp_path / "runs.log"
    with t3_serve(tmp_path / "data", "--workers", "1", "--runner", "tests.workers.runners:scripted",
                  env={"T3_TEST_RUN_LOG": str(runs_log)}) \
            as served, httpx2.Client(base_url=served.url, timeout=10) as http:
        plan_id = _scripted_plan(http, attempts=1, hang_on_first_claim=True)
        wait_for(lambda: _runs(runs_log), 60, "the first run to start")
        [(_, _, first_pid, _)] = _runs(runs_log)
        wait_for(lambda: http.get(f"/plans/{plan_id}").json()["attempts"] == 1, 30, "the first run's attempt")
        assert first_pid != served.process.pid and _parent_pid(first_pid) == served.process.pid
        # planning yields the cores to the API: the worker runs at a lower CPU priority than serve
        assert os.getpriority(os.PRIO_PROCESS, first_pid) == min(os.getpriority(os.PRIO_PROCESS, served.process.pid) + 10, 19)
        os.kill(first_pid, signal.SIGKILL)
        plan = _poll_until_finished(http, plan_id, timeout=60)
        output = _stop(served)
    assert (plan["status"], plan["attempts"]) == ("succeeded", 2), plan["reason"]
    _, (_, second_run, second_pid, _), _ = runs = _runs(runs_log)
    assert [what for *_, what in runs] == ["start", "start", "end"] and runs[1][1:3] == runs[2][1:3]
    assert second_run == 2 and second_pid not in (first_pid, served.process.pid)
    assert f"worker process 0 (pid {first_pid}) exited (killed by SIGKILL); starting it again in 1.0s" in output
    assert f"plan {plan_id}: its worker process on this host is gone; re-queued" in output
    assert f"worker process 0 (pid {second_pid}) stopped (exit status 0)" in output


@pytest.mark.slow
def test_serve_sigterm_lets_an_in_flight_plan_finish_in_its_grace_period(tmp_path):
    """One SIGTERM: serve passes it on once, its worker process stops claiming and the running plan finishes;
    it is never released (re-queued and redone) by a second stop."""
    runs_log = tmp_path / "runs.log"
    with t3_serve(tmp_path / "data", "--workers", "1", "--runner", "tests.workers.runners:scripted",
                  env={"T3_TEST_RUN_LOG": str(runs_log)}) \
            as served:
        with httpx2.Client(base_url=served.url, timeout=10) as http:
            plan_id = _scripted_plan(http, attempts=3, sleep=1.0)
            wait_for(lambda: http.get(f"/plans/{plan_id}").json()["status"] == "running", 60, "the plan to run")
        output = _stop(served)
    assert "stop again" not in output, output
    database = sqlite3.connect(tmp_path / "data" / "t3.sqlite")
    status, claims = database.execute("SELECT status, claims FROM plans WHERE id = ?", (plan_id,)).fetchone()
    database.close()
    assert (status, claims) == ("succeeded", 1), output
    (_, _, pid, started), (_, _, pid_at_end, ended) = _runs(runs_log)
    assert (started, ended) == ("start", "end") and pid == pid_at_end != served.process.pid
    assert f"worker process 0 (pid {pid}) stopped (exit status 0)" in output


def test_serve_killed_outright_leaves_no_worker_process_behind(tmp_path):
    """SIGKILL gives serve no chance to stop its workers: each notices its standard input close and stops."""
    from workers.liveness import process_alive

    with t3_serve(tmp_path / "data", "--workers", "2", "--no-viewer") as served:
        output = served.startup_log
        while output.count(" started: concurrency") < 2:
            line = served.process.stdout.readline()
            assert line, output
            output += line
        pids = [int(pid) for pid in re.findall(r"worker process \d started \(pid (\d+)\)", output)]
        assert len(pids) == 2 and "workers: 2 processes, 4 plans at once each" in output
        served.process.kill()
        served.process.wait(10)
        wait_for(lambda: not any(map(process_alive, pids)), 20, "both worker processes to stop")


def test_serve_with_a_runner_that_does_not_import_says_so_and_starts_nothing(tmp_path):
    clean = {key: value for key, value in os.environ.items() if not key.startswith(("T3_", "DATABASE_URL"))}
    done = subprocess.run(
        [sys.executable, "-m", "app", "serve", "--port", "0", "--no-viewer", "--runner", "tests.nowhere:factory",
         "--data-dir", str(tmp_path / "data")],
        cwd=REPO_ROOT, env=clean, capture_output=True, text=True, timeout=60,
    )
    message = re.sub(r"[\s│]+", " ", done.stderr)
    assert done.returncode == 2, done.stderr
    assert "runner 'tests.nowhere:factory': cannot import tests.nowhere" in message
    assert "(or pass --workers 0 to run the API alone)" in message
    assert "worker process 0 started" not in done.stderr


def test_serve_api_connections_have_tcp_nodelay():
    """The API's connections get TCP_NODELAY: else each keep-alive response waits for a delayed ACK (~40 ms)."""
    import asyncio

    from app.composition.serving import _bind_api_socket

    async def accepted_nodelay() -> int:
        sock = _bind_api_socket("127.0.0.1", 0)
        connected = asyncio.get_running_loop().create_future()
        server = await asyncio.get_running_loop().create_server(lambda: _Accepting(connected), sock=sock)
        _, writer = await asyncio.open_connection(*sock.getsockname())
        transport = await connected
        nodelay = transport.get_extra_info("socket").getsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY)
        writer.close()
        transport.close()
        server.close()
        await server.wait_closed()
        return nodelay

    assert asyncio.run(accepted_nodelay()) != 0


class _Accepting:
    def __init__(self, connected) -> None:
        self.connected = connected

    def connection_made(self, transport) -> None:
        self.connected.set_result(transport)

    def connection_lost(self, exc) -> None:
        pass


@pytest.mark.slow
def test_serve_sigterm_ends_open_event_streams_at_once_without_tracebacks(tmp_path):
    """uvicorn waits (5 s) for open responses at shutdown, then cancels them: the streams must end first."""
    with t3_serve(tmp_path / "data", "--workers", "0", "--no-viewer") as served:
        with httpx2.Client(base_url=served.url, timeout=10) as http:
            plan_id = http.post("/plans", json={"scenario": "household", "stl": "eventually(in(Kitchen))"}).json()["id"]
        with contextlib.ExitStack() as streams:
            lines = []
            for _ in range(3):
                client = streams.enter_context(httpx2.Client(base_url=served.url, timeout=10))
                lines.append(streams.enter_context(client.stream("GET", f"/plans/{plan_id}/events")).iter_lines())
                assert next(lines[-1]).startswith("retry:")  # open and waiting for events
            served.process.send_signal(signal.SIGTERM)
            started = time.monotonic()
            endings = [list(stream_lines) for stream_lines in lines]  # each stream's rest, until it closes
            assert served.process.wait(timeout=20) == 0
            stopped_in = time.monotonic() - started
        output = served.process.stdout.read()
    assert all(": stream ended: the server is shutting down" in ending for ending in endings), endings
    assert stopped_in < 3, f"shutdown took {stopped_in:.1f} s with event streams open"
    assert "Traceback" not in output and "CancelledError" not in output and "timeout graceful shutdown" not in output, output
