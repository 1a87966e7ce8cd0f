"""`t3 eval` (run a dataset through the service path and report) and `t3 export-sft`."""

from __future__ import annotations

import asyncio
import os
import shlex
import signal
from pathlib import Path
from collections.abc import Callable
from typing import NoReturn, Optional, Protocol

import typer

from app.core.config import Settings
from app.domain import Backend, PlanRequest
from app.llm import LlmSettings, LlmStage
from app.storage import Database
from workers import PlanRunner

EVAL_DATA_SUBDIR = "eval"


def register(cli: typer.Typer) -> None:
    """`t3 export-sft`; `t3 eval` is registered by the composition root (`eval_command_for`)."""
    cli.command("export-sft")(export_sft_command)


def _fail(message: str) -> NoReturn:
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(2)


class EvalWiring(Protocol):
    """What `t3 eval` needs from the composition root: the process's settings, the backend rule and the runner.

    `choose_backend(request)` raises `app.contracts.PlanRefused` for a request that cannot run here;
    `runner_factory(settings, db)` builds the runner for the evaluation's own settings and database.
    """

    @property
    def service(self) -> Settings: ...

    @property
    def llm(self) -> LlmSettings: ...

    def choose_backend(self, request: PlanRequest) -> Backend: ...

    def runner_factory(self, settings: Settings, db: Database) -> PlanRunner: ...


def eval_command_for(wiring: EvalWiring) -> Callable[..., None]:
    """The `t3 eval` command, running plans the way `wiring` says."""

    def eval_command(
        dataset: Optional[Path] = typer.Argument(
            None, metavar="[DATASET]", help="JSON-lines dataset (ours: id/instruction/stl/difficulty; the authors': id/instruction/STL), "
            "or a scenario name for its instruction set in scenarios/instructions/"
        ),
        scenario: Optional[str] = typer.Option(
            None, "--scenario", help="scenario of every row (default: the dataset file's name when it is one)"
        ),
        backend: Optional[str] = typer.Option(
            None, "--backend", help=f"{' | '.join(Backend)} (default: llm when an LLM is configured, else solver)"
        ),
        model: Optional[str] = typer.Option(None, "--model", help="LLM model for every stage (overrides T3_LLM_MODEL)"),
        concurrency: int = typer.Option(4, "--concurrency", min=1, max=256, help="plans run at once"),
        limit: Optional[int] = typer.Option(None, "--limit", min=1, help="only the first K rows"),
        out: Optional[Path] = typer.Option(
            None, "--out", help="report folder (default: <data dir>/eval/reports/<run>)"
        ),
        data_dir: Optional[Path] = typer.Option(
            None, "--data-dir", help="data folder; the evaluation database is <data dir>/eval/t3.sqlite "
            "(T3_DATABASE_URL overrides); default T3_DATA_DIR or ./data"
        ),
        run: Optional[str] = typer.Option(
            None, "--run", help="run name: the same name resumes (finished rows are not re-run); default "
            "<dataset>-<scenario>-<backend>[-<model>]"
        ),
        compare: Optional[tuple[Path, Path]] = typer.Option(
            None, "--compare", metavar="PATH PATH", help="print what changed from report A.json to report B.json (no run)"
        ),
        progress: bool = typer.Option(True, "--progress/--no-progress", help="show the progress bar"),
        redact: Optional[bool] = typer.Option(
            None, "--redact/--no-redact", help="leave the rows' text (instructions, STL, failure reasons) out of the "
            "report, naming rows by id; default: redact a dataset outside the working folder"
        ),
    ) -> None:
        """Evaluate a dataset: every row a plan in the database, run by an in-process worker; write the report."""
        from rich.console import Console

        console = Console(stderr=True)
        if compare is not None and compare[0] is not None:
            _compare(compare, Console())
            return
        if dataset is None:
            _fail("give a DATASET (a .jsonl file or a scenario name), or --compare A.json B.json")
        if backend is not None and backend not in list(Backend):
            _fail(f"--backend must be one of {', '.join(Backend)}, not {backend!r}")
        if out is not None and out.exists() and not out.is_dir():
            _fail(f"--out {out}: exists and is not a folder")
        from app.evaluation import (
            DatasetError,
            EvalConfig,
            EvalError,
            build_report,
            collect_records,
            default_run_name,
            derived_difficulty_note,
            eval_settings,
            load_dataset,
            write_report,
        )
        from app.scenarios import ScenarioError, load_scenario, scenario_names

        path = _dataset_path(dataset, scenario_names())
        try:
            loaded = load_dataset(path)
        except DatasetError as exc:
            _fail(str(exc))
        scenario = scenario or (path.stem if path.stem in scenario_names() else None)
        if scenario is None:
            _fail(f"give --scenario: {path.name} does not name a scenario ({', '.join(scenario_names())})")
        try:
            load_scenario(scenario)
        except ScenarioError as exc:
            _fail(str(exc))
        rows = loaded.rows[:limit] if limit else loaded.rows
        backend = backend or _default_backend(rows, config_scenario=scenario, wiring=wiring)
        try:
            run = run or default_run_name(path.stem, scenario, backend, model)
            config = EvalConfig(run=run, scenario=scenario, backend=backend, model=model, concurrency=concurrency)
        except EvalError as exc:
            _fail(str(exc))
        _refuse_unrunnable(rows, config, wiring)

        base = wiring.service.model_copy(update={"data_dir": data_dir}) if data_dir is not None else wiring.service
        settings = eval_settings(base.model_copy(update={"data_dir": base.data_dir / EVAL_DATA_SUBDIR}))
        db = _open_database(settings)
        try:
            console.print(f"run [bold]{run}[/bold]: {len(rows)} rows of {path} on {scenario}, backend {backend}"
                          f"{', model ' + model if model else ''}, concurrency {concurrency}", highlight=False)
            try:
                runner = wiring.runner_factory(settings, db)
                outcome = asyncio.run(_run_with_progress(db, settings, rows, config, runner, console, progress))
            except EvalError as exc:
                _fail(str(exc))
            records, unfinished = collect_records(db, rows, outcome.plan_ids)
        finally:
            db.dispose()
        derived = loaded.difficulty_source != "given"
        folder = out or settings.data_dir / "reports" / run
        report = build_report(
            records, run=run, dataset=shown_dataset(dataset, path), dataset_sha256=loaded.sha256, scenario=scenario,
            backend=backend, model=model or _configured_model(backend, wiring.llm), concurrency=concurrency,
            created_at=outcome.started_at, eval_wall_s=outcome.wall_s, difficulty_source=loaded.difficulty_source,
            difficulty_note=derived_difficulty_note(scenario) if derived else None,
            rows_in_dataset=len(loaded.rows), unfinished_rows=unfinished,
            redacted=not loaded.in_repository if redact is None else redact,
            command=reproduce_command(
                shown_dataset(dataset, path), scenario, backend, model, concurrency, limit, run, out, redact
            ),
        )
        files = write_report(report, records, folder)
        overall = report.overall
        rate = f"{100 * overall.success_rate:.1f} %" if overall.success_rate is not None else "n/a"
        fair = (f"{100 * overall.success_rate_satisfiable:.1f} %" if overall.success_rate_satisfiable is not None
                else "n/a")
        console.print(f"{overall.succeeded}/{overall.rows} succeeded ({rate}; {fair} of the satisfiable rows, "
                      f"{overall.proved_unsatisfiable} proved unsatisfiable, {overall.unparseable} unparseable), "
                      f"{overall.avg_llm_calls or 0:.2f} LLM calls per instruction; report: {files[0]}",
                      highlight=False)
        if not outcome.finished:
            console.print(f"[yellow]interrupted: {len(unfinished)} rows unfinished; run the same command again to "
                          "resume[/yellow]")
            raise typer.Exit(130)

    return eval_command


def reproduce_command(
    dataset: str, scenario: str, backend: str, model: str | None, concurrency: int, limit: int | None, run: str,
    out: Path | None = None, redact: bool | None = None,
) -> str:
    """The `t3 eval` command that reproduces a run, to be typed in the project's root (wherever it ran);
    `dataset` as `shown_dataset` gives it."""
    parts = ["t3 eval", shlex.quote(dataset), "--scenario", scenario, "--backend", backend]
    parts += ["--model", shlex.quote(model)] if model else []
    parts += ["--concurrency", str(concurrency)] + (["--limit", str(limit)] if limit else [])
    parts += ["--run", run] + (["--out", shlex.quote(shown_path(out))] if out is not None else [])
    return " ".join(parts + ([] if redact is None else ["--redact" if redact else "--no-redact"]))


def shown_dataset(argument: Path, path: Path) -> str:
    """How a report names its dataset: a built-in instruction set by its scenario's name (it runs from any
    folder, the set being package data), a file as `shown_path` gives it."""
    return str(argument) if path != argument else shown_path(path)


def shown_path(path: Path) -> str:
    """`path` relative to the working folder when it lies in it or was given relative to it (reports get committed
    and their commands run from the project's root); absolute otherwise."""
    if not path.is_absolute():
        return os.path.normpath(path)
    absolute = Path(os.path.abspath(path))  # not resolve(): a path through the checkout's links keeps its spelling
    return os.path.relpath(absolute) if absolute.is_relative_to(Path.cwd()) else str(absolute)


def _configured_model(backend: str, llm: LlmSettings) -> str | None:
    """The model the task planner uses when no --model is given (None for the solver backend)."""
    from app.llm import LlmConfigError

    if backend == Backend.SOLVER:
        return None
    stage: LlmStage = "translation" if backend == Backend.TRANSLATE_SOLVER else "task"
    try:
        return llm.for_stage(stage).model
    except LlmConfigError:
        return None


def _dataset_path(dataset: Path, scenarios: list[str]) -> Path:
    if dataset.exists() or str(dataset) not in scenarios:
        return dataset
    from app.scenarios._instructions import instructions_file

    return instructions_file(str(dataset))


def _default_backend(rows, *, config_scenario: str, wiring: EvalWiring) -> Backend:
    """The backend the first row would run on when none is asked for (`llm` when an LLM is configured)."""
    from app.contracts import PlanRefused

    first = rows[0] if rows else None
    request = PlanRequest(scenario=config_scenario, stl=first.stl if first else None,
                          instruction=first.instruction if first else None)
    try:
        return wiring.choose_backend(request)
    except PlanRefused:
        return Backend.SOLVER


def _refuse_unrunnable(rows, config, wiring: EvalWiring) -> None:
    """Stop before any work when the rows cannot run on this backend here (e.g. no LLM configured)."""
    from app.contracts import PlanRefused
    from app.evaluation._run import plan_request

    checked: set[bool] = set()
    for row in rows:
        if (row.stl is None) in checked:
            continue
        checked.add(row.stl is None)
        try:
            wiring.choose_backend(plan_request(row, config))
        except PlanRefused as refused:
            _fail(f"row {row.id!r}: {refused}")


def _open_database(settings):
    """The evaluation database, migrated when it is the evaluation's own SQLite file."""
    from app.storage import Database, current_revision, head_revision, upgrade

    url = settings.sqlalchemy_url
    if current_revision(url) != head_revision():
        if settings.database_url is not None:
            _fail("the database T3_DATABASE_URL names is not at the current schema: run `t3 migrate` first")
        upgrade(url)  # the evaluation's own SQLite file: bring it to the schema this code needs
    return Database.from_url(url)


async def _run_with_progress(db, settings, rows, config, runner, console, show: bool):
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    from app.evaluation import run_eval

    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for signum in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(signum, stop.set)
    columns = (
        TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
        TextColumn("success {task.fields[succeeded]}/{task.completed:.0f}"),
        TextColumn("calls {task.fields[calls]}"), TextColumn("tokens {task.fields[tokens]}"),
        TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(),
    )
    with Progress(*columns, console=console, disable=not show, transient=False) as bar:
        task = bar.add_task(config.run, total=len(rows), succeeded=0, calls=0, tokens=0)

        def update(snapshot) -> None:
            bar.update(task, completed=snapshot.finished, succeeded=snapshot.succeeded, calls=snapshot.llm_calls,
                       tokens=snapshot.tokens)

        try:
            return await run_eval(db, settings, rows, config, runner=runner, on_progress=update, stop=stop)
        finally:
            for signum in (signal.SIGINT, signal.SIGTERM):
                loop.remove_signal_handler(signum)


def _compare(paths: tuple[Path, Path], console) -> None:
    from app.evaluation import ReportError, compare_reports, load_report, print_comparison

    try:
        a, b = load_report(paths[0]), load_report(paths[1])
    except ReportError as exc:
        _fail(str(exc))
    print_comparison(compare_reports(a, b), console)


def export_sft_command(
    out: Path = typer.Option(..., "--out", help="folder for the dataset files and dataset_info.json"),
    scenario: list[str] = typer.Option([], "--scenario", help="only these scenarios (repeatable)"),
    stage: list[str] = typer.Option([], "--stage", help="only these stages: translation, task, time, controller"),
    model: list[str] = typer.Option([], "--model", help="only answers of these models (repeatable)"),
    fmt: str = typer.Option("both", "--format", help="alpaca | sharegpt | both"),
    name: str = typer.Option("t3_sft", "--name", help="dataset name prefix in dataset_info.json"),
    all_plans: bool = typer.Option(
        False, "--all-plans", help="also verified answers from plans that did not succeed in the end"
    ),
    reasoning: bool = typer.Option(True, "--reasoning/--no-reasoning", help="prefix answers with <think>reasoning</think>"),
    data_dir: Optional[Path] = typer.Option(
        None, "--data-dir", help="data folder whose database to read (T3_DATABASE_URL overrides); default "
        "T3_DATA_DIR or ./data; an evaluation's is <data dir>/eval"
    ),
) -> None:
    """Export verified LLM answers (prompt, reasoning, answer) as a LLaMA-Factory SFT dataset."""
    from app.core.config import Settings
    from app.evaluation import NothingToExport, SftError, SftFilter, export_sft
    from app.evaluation._sft import sft_format
    from app.llm import LlmSettings
    from app.storage import Database, current_revision, head_revision

    settings = Settings(data_dir=data_dir) if data_dir is not None else Settings()
    url = settings.sqlalchemy_url
    if settings.database_url is None and not (settings.data_dir / "t3.sqlite").exists():
        _fail(f"no database at {settings.data_dir / 't3.sqlite'}: give --data-dir (an evaluation's is <data dir>/eval)")
    if current_revision(url) != head_revision():
        _fail("the database schema is not current: run `t3 migrate` first")
    try:
        selection = SftFilter(scenarios=scenario, stages=stage, models=model, succeeded_plans_only=not all_plans,
                              with_reasoning=reasoning)
        dataset_format = sft_format(fmt)
    except SftError as exc:
        _fail(str(exc))
    db = Database.from_url(url)
    try:
        export = export_sft(db, out, selection, fmt=dataset_format, name=name, secrets=_configured_keys(LlmSettings()))
    except NothingToExport as exc:  # not bad input: the database holds no example
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(1) from None
    except SftError as exc:
        _fail(str(exc))
    finally:
        db.dispose()
    stages = ", ".join(f"{stage} {count}" for stage, count in sorted(export.by_stage.items())) or "none"
    typer.echo(f"{export.examples} examples ({stages}); {export.duplicates} duplicates dropped; "
               f"wrote {', '.join(str(path) for path in export.files)}")
    for why, count in sorted(export.skipped.items()):
        typer.echo(f"  skipped {count}: {why}")


def _configured_keys(settings) -> list[str]:
    """Every API key the LLM settings know (global and per stage), to redact from exported text."""
    from app.llm import LlmConfigError

    keys = []
    for stage in ("translation", "task", "time", "controller"):
        try:
            key = settings.for_stage(stage).api_key
        except LlmConfigError:  # an unconfigured stage has no key to hide
            continue
        if key is not None:
            keys.append(key.get_secret_value())
    return keys

