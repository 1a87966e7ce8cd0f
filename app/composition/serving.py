"""`t3 serve`: migrations, the API and the replay page in one process, its worker processes beside it."""

import asyncio
import contextlib
import fcntl
import logging
import os
import secrets
import signal
import socket
from collections.abc import Iterator
from typing import IO, TYPE_CHECKING, Annotated

import typer
import uvicorn
from fastapi import FastAPI
from pydantic import SecretStr

from app.api.problems import ProblemH11Protocol
from app.composition.configuration import Configuration, load_configuration
from app.composition.runner import DEFAULT_RUNNER, RunnerNotFound, load_runner_factory
from app.composition.web import api_app
from app.composition.worker_processes import WorkerProcesses, worker_command
from app.storage.cli import DataDirOption, require_current_schema
from app.storage.db import Database, redacted_url
from app.storage.migrate import upgrade

if TYPE_CHECKING:
    from app.viewer import ViewerServer


class _ApiServer(uvicorn.Server):
    """uvicorn without its own signal handling: `t3 serve` stops the API and its workers together."""

    @contextlib.contextmanager
    def capture_signals(self) -> Iterator[None]:
        yield


def _llm_summary(configuration: Configuration) -> str:
    llm = configuration.llm
    if llm.configured:
        return f"LLM: {llm.model} at {llm.base_url}"
    return (
        "LLM: not configured (set T3_LLM_BASE_URL and T3_LLM_MODEL); plans run on the LLM-free solver "
        "backend and need an `stl` formula"
    )


def _worker_processes(configuration: Configuration, count: int, runner: str) -> WorkerProcesses:
    """The supervised workers; `runner` is checked here, so a wrong one is one error, not workers dying."""
    try:
        load_runner_factory(runner)
    except RunnerNotFound as exc:
        raise typer.BadParameter(f"{exc} (or pass --workers 0 to run the API alone)", param_hint="--runner") from None
    settings = configuration.service
    return WorkerProcesses(count, worker_command(settings.data_dir, runner), grace_seconds=settings.grace_seconds)


def default_worker_count() -> int:
    """Two worker processes where this process may run on more than one core, else one.

    A worker plans in Python, so it uses one core at most (the GIL): a second doubles what a two-core
    machine plans, and the API still answers first (workers run at a lower priority). More would queue
    on SQLite's single writer; `--workers N` sets any number."""
    return 2 if len(os.sched_getaffinity(0)) > 1 else 1


def _start_viewer(configuration: Configuration, database: Database, port: int) -> "ViewerServer":
    from app.viewer import DatabasePlanSource, ViewerServer  # viser: loaded by `t3 serve` only, not by every `t3`

    settings = configuration.service
    source = DatabasePlanSource(database)
    secret = settings.viewer_token_secret.get_secret_value() if settings.viewer_token_secret else None
    return ViewerServer(
        source, host=settings.api_host, port=port, scenarios_folder=settings.scenarios_dir,
        token_secret=secret, require_keys=settings.require_api_keys,
    ).start()


def _with_viewer_token_secret(configuration: Configuration) -> Configuration:
    """The configuration with a viewer token secret: the configured one, else one of this process's own.

    The API signs the links to the replay page this process runs, which checks them once API keys exist;
    a replay page elsewhere (`t3 view`) needs the same `T3_VIEWER_TOKEN_SECRET` configured on both.
    """
    if configuration.service.viewer_token_secret is not None:
        return configuration
    return configuration.with_service(viewer_token_secret=SecretStr(secrets.token_urlsafe(32)))


def _bind_api_socket(host: str, port: int) -> socket.socket:
    """The API's socket, bound before the worker and the viewer start: a taken port is one clear line."""
    # IPPROTO_TCP named: asyncio sets TCP_NODELAY only on connections of such a socket; without it every
    # keep-alive response waits ~40 ms for the client's delayed ACK (Nagle).
    sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_STREAM, socket.IPPROTO_TCP)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        typer.echo(
            f"error: port {port} on {host} is in use ({exc.strerror}): pass --port N (or set T3_API_PORT; "
            "0 picks a free port)", err=True,
        )
        raise typer.Exit(2) from None
    return sock


def _lock_sqlite_file(database: Database) -> IO[str] | None:
    """An advisory lock beside a SQLite file; None when another `t3 serve` holds it (two writers on one file)."""
    lock = open(f"{database.engine.url.database}.serve-lock", "a+")
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        lock.close()
        return None
    return lock


async def _serve(
    server: _ApiServer, app: FastAPI, sock: socket.socket, workers: WorkerProcesses | None, announce: str
) -> None:
    loop = asyncio.get_running_loop()

    def stop() -> None:
        server.should_exit = True
        # Open event streams and long-polls end now, instead of being cancelled at the graceful timeout.
        app.state.event_hub.end_streams()
        if workers is not None:
            workers.stop()  # once: a second SIGTERM would release their in-flight plans without the grace period

    for signum in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(signum, stop)
    working = asyncio.create_task(workers.run()) if workers is not None else None
    api = asyncio.create_task(server.serve(sockets=[sock]))
    while not server.started and not api.done():
        await asyncio.sleep(0.02)
    if server.started:
        host, port = server.servers[0].sockets[0].getsockname()[:2]
        typer.echo(f"T3 API listening on http://{host}:{port} (OpenAPI docs at /docs); {announce}", err=True)
    try:
        await api
    finally:
        stop()
        if working is not None:
            await working


def serve(
    host: Annotated[str | None, typer.Option(help="address to bind; default T3_API_HOST or 127.0.0.1")] = None,
    port: Annotated[int | None, typer.Option(help="port; default T3_API_PORT or 8000 (0: any free port)")] = None,
    data_dir: DataDirOption = None,
    workers: Annotated[
        int | None, typer.Option(
            min=0, show_default=False,
            help="worker processes to start and supervise (0: none; run `t3 worker` apart); default 2 on a machine "
            "with more than one core, else 1",
        )
    ] = None,
    migrate: Annotated[bool, typer.Option(help="apply database migrations before starting")] = True,
    runner: Annotated[
        str, typer.Option(help="the workers' PlanRunner factory, 'package.module:factory'", show_default=True)
    ] = DEFAULT_RUNNER,
    viewer: Annotated[bool, typer.Option(help="serve the replay page beside the API")] = True,
    viewer_port: Annotated[
        int, typer.Option(min=0, max=65535, help="port of the replay page (0: any free one; a taken port moves up)")
    ] = 8080,
) -> None:
    """Run the service on one machine: migrations, the API, worker processes and the replay page, on SQLite."""
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    workers = default_worker_count() if workers is None else workers
    configuration = load_configuration(data_dir=data_dir, api_host=host, api_port=port)
    settings = configuration.service
    sock = _bind_api_socket(settings.api_host, settings.api_port)
    url = settings.sqlalchemy_url
    if migrate:
        upgrade(url)
    else:
        require_current_schema(url, "serve", fix="run `t3 migrate` or drop --no-migrate")
    database = Database.from_settings(settings)
    lock = _lock_sqlite_file(database) if database.is_sqlite else None
    if database.is_sqlite and lock is None:
        logging.getLogger(__name__).warning(
            "another `t3 serve` already uses %s: two processes write one SQLite file", database.engine.url.database
        )
    database.log_library(other_writers=True)  # worker processes, its own or `t3 worker`s
    replay_page = None
    try:
        supervised = _worker_processes(configuration, workers, runner) if workers else None
        if viewer:
            configuration = _with_viewer_token_secret(configuration)
            settings = configuration.service
            replay_page = _start_viewer(configuration, database, viewer_port)
            if not settings.viewer_url:
                configuration = configuration.with_service(viewer_url=replay_page.url)
                settings = configuration.service
        app = api_app(configuration, database, plan_queued=supervised.wake if supervised else lambda: None)
        config = uvicorn.Config(
            app,
            host=settings.api_host,
            port=settings.api_port,
            timeout_graceful_shutdown=5,
            log_level="info",
            proxy_headers=False,
            http=ProblemH11Protocol,  # malformed HTTP is answered as problem+json too
        )
        parts = [f"database {redacted_url(url)}"]
        processes = f"{workers} process" + ("es" if workers > 1 else "")
        parts.append(
            f"workers: {processes}, {settings.worker_concurrency} plans at once each" if supervised
            else "workers: none (--workers 0)"
        )
        parts.append(f"replay page: {replay_page.url}" if replay_page else "replay page: none")
        parts.append(_llm_summary(configuration))
        asyncio.run(_serve(_ApiServer(config), app, sock, supervised, "; ".join(parts)))
    finally:
        if replay_page is not None:
            replay_page.stop()
        database.dispose()
        sock.close()
        if lock is not None:
            lock.close()


