"""`t3 eval` (run a dataset through the service path and report), `t3 eval-compare` and `t3 export-sft`."""

from __future__ import annotations

import asyncio
import os
import shlex
import signal
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, NoReturn, Optional, Protocol
from urllib.parse import urlsplit

import typer

from app.core.config import Settings
from app.domain import Backend, PlanRequest
from app.llm import LlmSettings, LlmStage
from app.storage import Database
from workers import PlanRunner

if TYPE_CHECKING:
    from app.evaluation import Dataset, EvalConfig, EvalOutcome, EvalReport, EvalRow, PlanRecord
    from app.evaluation._built import BuiltDataset
    from app.scenarios import Scenario

EVAL_DATA_SUBDIR = "eval"


def register(cli: typer.Typer) -> None:
    """`t3 eval-compare` and `t3 export-sft`; `t3 eval` is registered by the composition root (`eval_command_for`)."""
    cli.command("eval-compare")(compare_command)
    cli.command("export-sft")(export_sft_command)


def _fail(message: str) -> NoReturn:
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(2)


class EvalWiring(Protocol):
    """What `t3 eval` needs from the composition root: the process's settings, the backend rule and the runner.

    `choose_backend(request, llm)` raises `app.contracts.PlanRefused` for a request that cannot run on the
    LLM settings `llm`; `runner_factory(settings, llm, db)` builds the runner for the evaluation's own
    settings, LLM settings and database.
    """

    @property
    def service(self) -> Settings: ...

    @property
    def llm(self) -> LlmSettings: ...

    def choose_backend(self, request: PlanRequest, llm: LlmSettings) -> Backend: ...

    def runner_factory(self, settings: Settings, llm: LlmSettings, db: Database) -> PlanRunner: ...


@dataclass(frozen=True)
class EvalOptions:
    """One `t3 eval` invocation's options as given: what its report's command repeats."""

    backend: str | None = None
    model: str | None = None
    llm_url: str | None = None
    concurrency: int = 4
    limit: int | None = None
    run: str | None = None
    out: Path | None = None
    redact: bool | None = None


@dataclass(frozen=True)
class EvalInputs:
    """What `t3 eval` evaluates: a dataset's rows, and the scenario they run on."""

    dataset: Dataset
    shown: str  # the dataset as the report names it (`shown_dataset`)
    scenario: Scenario
    scenario_file: Path | None = None  # a user's map, read from this file (None: a built-in)
    split: str | None = None  # the split evaluated, of a folder `t3 dataset build` wrote

    def rows(self, limit: int | None) -> list[EvalRow]:
        return self.dataset.rows[:limit] if limit else self.dataset.rows


def eval_command_for(wiring: EvalWiring) -> Callable[..., None]:
    """The `t3 eval` command, running plans the way `wiring` says."""

    def eval_command(
        dataset: Path = typer.Argument(
            ..., metavar="DATASET", help="JSON-lines dataset (ours: id/instruction/stl/difficulty[/family]; the "
            "authors': id/instruction/STL), a scenario name for its instruction set in scenarios/instructions/, or "
            "a folder `t3 dataset build` wrote (its test split)"
        ),
        scenario: Optional[str] = typer.Option(
            None, "--scenario", help="scenario of every row (default: the dataset file's name when it is one, or the "
            "scenario a dataset folder was built on)"
        ),
        scenario_file: Optional[Path] = typer.Option(
            None, "--scenario-file", metavar="FILE", help="a scenario file of your own for every row, checked as "
            "`t3 scenarios validate` checks it (a dataset folder's default: the file it was built on)"
        ),
        split: Optional[str] = typer.Option(
            None, "--split", help="test | train: the split of a dataset folder to evaluate (default test)"
        ),
        backend: Optional[str] = typer.Option(
            None, "--backend", help=f"{' | '.join(Backend)} (default: llm when an LLM is configured or --llm-url "
            "given, else solver)"
        ),
        model: Optional[str] = typer.Option(None, "--model", help="LLM model for every stage (overrides T3_LLM_MODEL)"),
        llm_url: Optional[str] = typer.Option(
            None, "--llm-url", metavar="URL", help="OpenAI-compatible base URL of the model to evaluate (overrides "
            "T3_LLM_BASE_URL; the key stays in T3_LLM_API_KEY)"
        ),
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
        progress: bool = typer.Option(True, "--progress/--no-progress", help="show the progress bar"),
        redact: Optional[bool] = typer.Option(
            None, "--redact/--no-redact", help="leave the rows' text (instructions, STL, failure reasons) out of the "
            "report, naming rows by id; default: redact a dataset outside the working folder"
        ),
    ) -> None:
        """Evaluate a dataset: every row a plan in the database, run by an in-process worker; write the report."""
        from rich.console import Console

        options = EvalOptions(backend, model, llm_url, concurrency, limit, run, out, redact)
        _check_options(options, scenario, scenario_file)
        inputs = eval_inputs(dataset, scenario, scenario_file, split, wiring.service)
        llm = _llm_settings(wiring.llm, llm_url, model)
        config = _eval_config(inputs, options, llm, wiring)
        settings = _eval_settings(wiring.service, data_dir)
        console = Console(stderr=True)
        rows = inputs.rows(limit)
        console.print(f"run [bold]{config.run}[/bold]: {len(rows)} rows of {inputs.dataset.path} on {config.scenario}, "
                      f"backend {config.backend}{', model ' + model if model else ''}, concurrency {concurrency}",
                      highlight=False)
        outcome, records, unfinished = _evaluate(wiring, settings, llm, rows, config, console, progress)
        report = _build_report(inputs, options, config, llm, outcome, records, unfinished)
        files = _write(report, records, out or settings.data_dir / "reports" / config.run)
        _print_outcome(console, report, files[0])
        if not outcome.finished:
            console.print(f"[yellow]interrupted: {len(unfinished)} rows unfinished; run the same command again to "
                          "resume[/yellow]")
            raise typer.Exit(130)

    return eval_command


def _check_options(options: EvalOptions, scenario: str | None, scenario_file: Path | None) -> None:
    """Refuse option values that cannot work, before anything is read."""
    if options.backend is not None and options.backend not in list(Backend):
        _fail(f"--backend must be one of {', '.join(Backend)}, not {options.backend!r}")
    if options.out is not None and options.out.exists() and not options.out.is_dir():
        _fail(f"--out {options.out}: exists and is not a folder")
    if scenario is not None and scenario_file is not None:
        _fail("give --scenario NAME or --scenario-file FILE, not both")


# --- what to evaluate --------------------------------------------------------------------------------


def eval_inputs(
    argument: Path, scenario: str | None, scenario_file: Path | None, split: str | None, settings: Settings
) -> EvalInputs:
    """The dataset DATASET names and the scenario its rows run on; exits 2 naming what is wrong."""
    from app.evaluation import DatasetError, load_dataset
    from app.evaluation._built import is_built_dataset, load_built_dataset

    names = _builtin_names(settings)
    path = _dataset_path(argument, names)
    shown = shown_dataset(argument, path)
    try:
        if is_built_dataset(path):
            built = load_built_dataset(path, split or "test")
            chosen, file = _built_scenario(built, scenario, scenario_file, settings, names)
            return EvalInputs(built.dataset, shown, chosen, file, built.split)
        if split is not None:
            _fail(f"--split applies to a folder `t3 dataset build` wrote; {path} is not one")
        loaded = load_dataset(path)
    except DatasetError as exc:
        _fail(str(exc))
    if scenario_file is not None:
        return EvalInputs(loaded, shown, _user_map(scenario_file, settings, names), scenario_file)
    name = scenario or (path.stem if path.stem in names else None)
    if name is None:
        _fail(f"give --scenario NAME or --scenario-file FILE: {path.name} does not name a scenario ({', '.join(names)})")
    return EvalInputs(loaded, shown, _builtin(name, settings))


def _built_scenario(
    built: BuiltDataset, scenario: str | None, scenario_file: Path | None, settings: Settings, names: list[str]
) -> tuple[Scenario, Path | None]:
    """The scenario a dataset folder was built on: the built-in it names, or its scenario file (`scenario_file`
    when given), checked against what the folder recorded of it."""
    from app.evaluation._scenario import scenario_hash

    folder, built_on, source, recorded_hash = built.dataset.path, built.scenario, built.source, built.content_hash
    if scenario is not None and scenario != built_on:
        _fail(f"{folder} was built on scenario {built_on!r}, not {scenario!r}")
    if scenario_file is None and source == built_on and source in names:
        chosen, file = _builtin(source, settings), None
    else:
        file = scenario_file or Path(source)
        if not file.is_file():
            _fail(f"{folder} was built on the scenario file {source}, which is not there: give it with "
                  "--scenario-file FILE")
        chosen = _user_map(file, settings, names)
    if chosen.name != built_on:
        _fail(f"{file}: scenario {chosen.name!r}, but {folder} was built on scenario {built_on!r}")
    if recorded_hash is not None and scenario_hash(chosen) != recorded_hash:
        _fail(f"{folder} was built on scenario {built_on!r} with content hash {recorded_hash}; "
              f"{file or 'the built-in'} now has {scenario_hash(chosen)}: the specs were drawn for the map as it was")
    return chosen, file


def _builtin_names(settings: Settings) -> list[str]:
    from app.scenarios import ScenarioError, scenario_names

    try:
        return scenario_names(settings.scenarios_dir)
    except ScenarioError as exc:
        _fail(str(exc))


def _builtin(name: str, settings: Settings) -> Scenario:
    from app.scenarios import ScenarioError, load_scenario

    try:
        return load_scenario(name, settings.scenarios_dir)
    except ScenarioError as exc:
        _fail(str(exc))


def _user_map(file: Path, settings: Settings, builtins: list[str]) -> Scenario:
    """A user's scenario file, with the checks and the words of `t3 scenarios validate`."""
    from app.scenarios import ScenarioInvalid, ScenarioLimits, read_document_file

    try:
        return read_document_file(file, limits=ScenarioLimits.from_settings(settings), reserved=builtins)
    except ScenarioInvalid as invalid:
        _fail(f"{file}: {invalid}")


def _dataset_path(dataset: Path, scenarios: list[str]) -> Path:
    if dataset.exists() or str(dataset) not in scenarios:
        return dataset
    from app.scenarios._instructions import instructions_file

    return instructions_file(str(dataset))


# --- how to run it -----------------------------------------------------------------------------------


def _llm_settings(llm: LlmSettings, url: str | None, model: str | None) -> LlmSettings:
    """`llm` with `--llm-url` as the default endpoint and `--model` as the default model (per-stage settings
    keep theirs; each plan's request names the model too), so every stage counts as configured as the
    backend rule counts it."""
    changes = {name: value for name, value in (("base_url", url), ("model", model)) if value is not None}
    if not changes:
        return llm
    from pydantic import ValidationError

    try:
        return type(llm).model_validate({**llm.model_dump(exclude_unset=True), **changes})
    except ValidationError as exc:
        _fail(f"--llm-url: {exc.errors()[0]['msg'].removeprefix('Value error, ')}")


def _eval_config(inputs: EvalInputs, options: EvalOptions, llm: LlmSettings, wiring: EvalWiring) -> EvalConfig:
    """The run's configuration: its backend (the one asked, or the first row's default) and name, refused
    before any work when its rows cannot run on it here (an LLM backend without an LLM, say)."""
    from app.evaluation import EvalConfig, EvalError, default_run_name

    rows = inputs.rows(options.limit)
    name = inputs.scenario.name
    backend = options.backend or (Backend.LLM if options.llm_url else _default_backend(rows, name, llm, wiring))
    try:
        config = EvalConfig(
            run=options.run or default_run_name(inputs.dataset.path.stem, name, backend, options.model),
            scenario=name, backend=backend, model=options.model, concurrency=options.concurrency,
            map=inputs.scenario, user_map=inputs.scenario_file is not None,
        )
    except EvalError as exc:
        _fail(str(exc))
    _refuse_unrunnable(rows, config, llm, wiring)
    return config


def _default_backend(rows: list[EvalRow], scenario: str, llm: LlmSettings, wiring: EvalWiring) -> Backend:
    """The backend the first row would run on when none is asked for (`llm` when an LLM is configured)."""
    from app.contracts import PlanRefused

    first = rows[0] if rows else None
    request = PlanRequest(scenario=scenario, stl=first.stl if first else None,
                          instruction=first.instruction if first else None)
    try:
        return wiring.choose_backend(request, llm)
    except PlanRefused:
        return Backend.SOLVER


def _refuse_unrunnable(rows: list[EvalRow], config: EvalConfig, llm: LlmSettings, wiring: EvalWiring) -> None:
    """Stop before any work when the rows cannot run on this backend here (e.g. no LLM configured)."""
    from app.contracts import PlanRefused
    from app.evaluation._run import plan_request

    checked: set[bool] = set()
    for row in rows:
        if (row.stl is None) in checked:
            continue
        checked.add(row.stl is None)
        try:
            wiring.choose_backend(plan_request(row, config), llm)
        except PlanRefused as refused:
            _fail(f"row {row.id!r}: {refused}")


def _eval_settings(service: Settings, data_dir: Path | None) -> Settings:
    """The service settings with the evaluation's own data folder (<data dir>/eval) and worker timings."""
    from app.evaluation import eval_settings

    base = service.model_copy(update={"data_dir": data_dir}) if data_dir is not None else service
    return eval_settings(base.model_copy(update={"data_dir": base.data_dir / EVAL_DATA_SUBDIR}))


def _evaluate(
    wiring: EvalWiring, settings: Settings, llm: LlmSettings, rows: list[EvalRow], config: EvalConfig, console,
    show_progress: bool,
) -> tuple[EvalOutcome, list[PlanRecord], list[str]]:
    """Run the rows' plans in the evaluation database; the outcome, the finished rows' records, the rest's ids."""
    from app.evaluation import EvalError, collect_records

    db = _open_database(settings)
    try:
        runner = wiring.runner_factory(settings, llm, db)
        outcome = asyncio.run(_run_with_progress(db, settings, rows, config, runner, console, show_progress))
        records, unfinished = collect_records(db, rows, outcome.plan_ids)
    except EvalError as exc:
        _fail(str(exc))
    finally:
        db.dispose()
    return outcome, records, unfinished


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


# --- the report --------------------------------------------------------------------------------------


def _build_report(
    inputs: EvalInputs, options: EvalOptions, config: EvalConfig, llm: LlmSettings, outcome: EvalOutcome,
    records: list[PlanRecord], unfinished: list[str],
) -> EvalReport:
    from app.evaluation import build_report, derived_difficulty_note

    dataset = inputs.dataset
    difficulty = dataset.difficulty_source
    scenario_file = shown_path(inputs.scenario_file) if inputs.scenario_file is not None else None
    return build_report(
        records, run=config.run, dataset=inputs.shown, dataset_sha256=dataset.sha256, dataset_split=inputs.split,
        scenario=config.scenario, scenario_hash=outcome.scenario.content_hash, scenario_file=scenario_file,
        scenario_version=outcome.scenario.version, backend=config.backend,
        model=options.model or _configured_model(str(config.backend), llm), concurrency=config.concurrency,
        created_at=outcome.started_at, eval_wall_s=outcome.wall_s, difficulty_source=difficulty,
        difficulty_note=derived_difficulty_note(config.scenario) if difficulty != "given" else None,
        rows_in_dataset=len(dataset.rows), unfinished_rows=unfinished,
        redacted=not dataset.in_repository if options.redact is None else options.redact,
        command=reproduce_command(inputs, options, config),
    )


def _write(report: EvalReport, records: list[PlanRecord], folder: Path) -> list[Path]:
    from app.evaluation import write_report

    return write_report(report, records, folder)


def _print_outcome(console, report: EvalReport, markdown: Path) -> None:
    overall = report.overall
    rate = f"{100 * overall.success_rate:.1f} %" if overall.success_rate is not None else "n/a"
    fair = (f"{100 * overall.success_rate_satisfiable:.1f} %" if overall.success_rate_satisfiable is not None
            else "n/a")
    console.print(f"{overall.succeeded}/{overall.rows} succeeded ({rate}; {fair} of the satisfiable rows, "
                  f"{overall.proved_unsatisfiable} proved unsatisfiable, {overall.unparseable} unparseable), "
                  f"{overall.avg_llm_calls or 0:.2f} LLM calls per instruction; report: {markdown}",
                  highlight=False)


def reproduce_command(inputs: EvalInputs, options: EvalOptions, config: EvalConfig) -> str:
    """The `t3 eval` command that reproduces a run, to be typed in the project's root (wherever it ran)."""
    parts = ["t3 eval", shlex.quote(inputs.shown)]
    if inputs.split is not None:
        parts += ["--split", inputs.split]
    if inputs.scenario_file is not None:
        parts += ["--scenario-file", shlex.quote(shown_path(inputs.scenario_file))]
    else:
        parts += ["--scenario", config.scenario]
    parts += ["--backend", str(config.backend)] + (["--model", shlex.quote(options.model)] if options.model else [])
    parts += ["--llm-url", shlex.quote(_without_credentials(options.llm_url))] if options.llm_url else []
    parts += ["--concurrency", str(config.concurrency)] + (["--limit", str(options.limit)] if options.limit else [])
    parts += ["--run", config.run] + (["--out", shlex.quote(shown_path(options.out))] if options.out else [])
    return " ".join(parts + ([] if options.redact is None else ["--redact" if options.redact else "--no-redact"]))


def _without_credentials(url: str) -> str:
    """`url` without a user name, password or query (a report is committed; keys belong in T3_LLM_API_KEY)."""
    parts = urlsplit(url)
    host = parts.hostname or ""
    netloc = f"[{host}]" if ":" in host else host
    return parts._replace(netloc=netloc + (f":{parts.port}" if parts.port else ""), query="", fragment="").geturl()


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


# --- t3 eval-compare ---------------------------------------------------------------------------------


def compare_command(
    a: Path = typer.Argument(..., metavar="A.json", help="the report before (a `t3 eval` report.json)"),
    b: Path = typer.Argument(..., metavar="B.json", help="the report after"),
) -> None:
    """Print what changed from one `t3 eval` report to another: each metric, and the rows whose status changed."""
    from rich.console import Console

    from app.evaluation import ReportError, compare_reports, load_report, print_comparison

    try:
        before, after = load_report(a), load_report(b)
    except ReportError as exc:
        _fail(str(exc))
    print_comparison(compare_reports(before, after), Console())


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

