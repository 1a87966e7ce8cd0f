"""`t3 dataset build`: a verified training set of the task and time planners' prompts, from the solver."""

from __future__ import annotations

from pathlib import Path
from typing import NoReturn, Optional

import typer

dataset_cli = typer.Typer(
    help="Training data from the solver: the task and time planners' own prompts with verified answers, for any map.",
    no_args_is_help=True, rich_markup_mode=None,
)


@dataset_cli.callback()
def _group() -> None:
    """Training data from the solver: the task and time planners' own prompts with verified answers, for any map."""


def _fail(message: str) -> NoReturn:
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(2)


@dataset_cli.command("build")
def build_command(
    out: Path = typer.Option(..., "--out", metavar="DIR", help="Folder to write (a second run with the same seed adds only what is missing)."),
    specs: int = typer.Option(..., "--specs", metavar="N", help="How many specs to draw (the folder is brought to N)."),
    scenario: Optional[str] = typer.Option(None, "--scenario", metavar="NAME", help="A built-in scenario."),
    scenario_file: Optional[Path] = typer.Option(None, "--scenario-file", metavar="FILE", help="A scenario YAML of your own."),
    seed: int = typer.Option(0, "--seed", metavar="S", help="Seed of the spec draws and of the family split."),
    concurrency: Optional[int] = typer.Option(None, "--concurrency", metavar="K", help="Worker processes solving specs (default: CPUs - 1)."),
    effort: Optional[int] = typer.Option(None, "--effort", metavar="UNITS", help="Solver effort per spec (default 40,000)."),
    retries: bool = typer.Option(False, "--retries", help="Also write retry examples: a wrong first answer of a known mistake class, the verifier's feedback on it, the corrected answer."),
) -> None:
    """Draw N specs over the scenario's regions, solve each, write verified task and time examples.

    Every answer passes the stage's own verifier before it is written (logical verification for task,
    temporal for time). Writes train/ and test/ (split by spec family) in LLaMA-Factory alpaca and
    sharegpt (with dataset_info.json) and OpenAI chat JSONL, and a dataset card (README.md).
    """
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    from app.dataset._build import DEFAULT_EFFORT, DatasetError, ScenarioSource, build_dataset, default_concurrency
    from app.scenarios import ScenarioError, UnknownScenario

    if (scenario is None) == (scenario_file is None):
        _fail("give exactly one of --scenario NAME and --scenario-file FILE")
    source = ScenarioSource(name=scenario) if scenario else ScenarioSource(file=str(scenario_file))
    try:
        source.load()
    except (ScenarioError, UnknownScenario, OSError) as exc:
        _fail(str(exc))
    console = Console(stderr=True)
    with Progress(
        TextColumn("specs"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(), console=console,
        disable=not console.is_terminal,
    ) as bar:
        task = bar.add_task("specs", total=None)
        try:
            summary = build_dataset(
                source, specs, out, seed=seed, concurrency=concurrency or default_concurrency(),
                effort=effort or DEFAULT_EFFORT, retries=retries,
                progress=lambda done, total: bar.update(task, completed=done, total=total),
            )
        except (DatasetError, ValueError) as exc:
            _fail(str(exc))
    stages = ", ".join(f"{stage} {count}" for stage, count in sorted(summary.by_stage.items())) or "none"
    left = ", ".join(f"{why} {count}" for why, count in sorted(summary.left_out.items())) or "none"
    typer.echo(f"{summary.specs_new} new spec(s) of {summary.specs_total}; examples written: {stages}; left out: {left}")
    typer.echo(f"wrote {out} (README.md, train/, test/, dataset_info.json)")


def register(cli: typer.Typer) -> None:
    cli.add_typer(dataset_cli, name="dataset")
