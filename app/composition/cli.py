"""The process commands, each built by the composition root: `t3 serve`, `t3 worker`, `t3 plan`, `t3 eval`,
and `t3 llm show` (it reports the controller sandbox beside the LLM settings)."""

from __future__ import annotations

import asyncio
import functools
import logging
import os
import signal
import stat
import sys
from typing import IO, Annotated

import typer

from app.composition.backend import choose_backend
from app.composition.configuration import Configuration, load_configuration
from app.composition.llm_show import llm_show
from app.composition.planning import plan
from app.composition.runner import DEFAULT_RUNNER, RunnerNotFound, cascade_runner, load_runner_factory
from app.composition.serving import serve
from app.controller.sandbox import isolation_level
from app.core.config import Settings
from app.domain import Backend, PlanRequest
from app.evaluation.cli import eval_command_for
from app.llm import LlmSettings
from app.llm.cli import llm_cli
from app.storage import Database
from app.storage.cli import DataDirOption, require_current_schema
from workers import PlanRunner, Worker

log = logging.getLogger(__name__)

RunnerOption = Annotated[
    str, typer.Option(help="the worker's PlanRunner factory, 'package.module:factory'", show_default=True)
]


def worker(
    concurrency: Annotated[
        int | None, typer.Option(min=1, help="plans run at once; default T3_WORKER_CONCURRENCY (4)")
    ] = None,
    data_dir: DataDirOption = None,
    runner: RunnerOption = DEFAULT_RUNNER,
    stop_when_stdin_closes: Annotated[
        bool, typer.Option(
            help="also stop gracefully when standard input closes, and claim at once at each line it reads (how "
            "`t3 serve` starts its workers and tells them a plan was queued)"
        )
    ] = False,
) -> None:
    """Run queued plans: claim, lease, heartbeat, store attempts. SIGTERM stops it gracefully."""
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    if stop_when_stdin_closes and not _is_stream(sys.stdin):
        raise typer.BadParameter(
            "standard input is not a pipe, socket or terminal, so its writer's end cannot be seen: give a pipe "
            "(as `t3 serve` does) or drop the option",
            param_hint="--stop-when-stdin-closes",
        )
    configuration = load_configuration(data_dir=data_dir)
    require_current_schema(configuration.service.sqlalchemy_url, "worker")
    try:
        factory = load_runner_factory(runner)
    except RunnerNotFound as exc:
        raise typer.BadParameter(str(exc), param_hint="--runner") from None
    db = Database.from_settings(configuration.service)
    db.log_library(other_writers=True)
    try:
        plan_runner = factory(configuration, db)
        worker = Worker(db, configuration.service, plan_runner, concurrency=concurrency)
        _log_isolation(worker, configuration)
        asyncio.run(_work(worker, stop_when_stdin_closes=stop_when_stdin_closes))
    finally:
        db.dispose()


def _log_isolation(worker: Worker, configuration: Configuration) -> None:
    """How the generated controller code this worker's plans run is isolated, warned about when less than bubblewrap."""
    isolation, warning = isolation_level(configuration.sandbox.bubblewrap)
    log.info("worker %s: generated code isolation %s", worker.worker_id, isolation)
    if warning:
        log.warning("worker %s: %s", worker.worker_id, warning)


def _is_stream(file: IO) -> bool:
    mode = os.fstat(file.fileno()).st_mode
    return stat.S_ISFIFO(mode) or stat.S_ISSOCK(mode) or stat.S_ISCHR(mode)


async def _work(worker: Worker, *, stop_when_stdin_closes: bool) -> None:
    loop = asyncio.get_running_loop()
    for signum in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(signum, worker.stop)
    if not stop_when_stdin_closes:
        await worker.run()
        return
    stdin = asyncio.StreamReader()
    transport, _ = await loop.connect_read_pipe(lambda: asyncio.StreamReaderProtocol(stdin), sys.stdin)
    watching = asyncio.create_task(_follow(stdin, worker))
    try:
        await worker.run()
    finally:
        watching.cancel()
        transport.close()


async def _follow(stdin: asyncio.StreamReader, worker: Worker) -> None:
    """Claim at once at each line (a plan was queued), stop at the end (its `t3 serve` is gone)."""
    while await stdin.read(4096):
        worker.wake()
    if not worker.stopping:  # after a SIGTERM, a second stop() would end the grace period
        log.warning("worker %s: standard input closed (its `t3 serve` is gone); stopping", worker.worker_id)
        worker.stop()


class _EvalWiring:
    """`t3 eval`'s wiring; the configuration is read when the command runs, not for `t3 --help`."""

    @functools.cached_property
    def configuration(self) -> Configuration:
        return load_configuration()

    @property
    def service(self) -> Settings:
        return self.configuration.service

    @property
    def llm(self) -> LlmSettings:
        return self.configuration.llm

    def choose_backend(self, request: PlanRequest, llm: LlmSettings) -> Backend:
        return choose_backend(request, llm)

    def runner_factory(self, settings: Settings, llm: LlmSettings, db: Database) -> PlanRunner:
        return cascade_runner(Configuration.of(settings, llm), db)


def register(cli: typer.Typer) -> None:
    cli.command("serve")(serve)
    cli.command("worker")(worker)
    cli.command("plan")(plan)
    cli.command("eval")(eval_command_for(_EvalWiring()))
    llm_cli.command("show")(llm_show)
