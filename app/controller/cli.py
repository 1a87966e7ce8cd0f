"""`t3 controller verify`: motional verification of a controller file (or the bundled reference)."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Optional, TypeGuard, get_args

import typer

if TYPE_CHECKING:
    from app.controller.sandbox import BubblewrapMode

controller_cli = typer.Typer(
    help="Robot controllers: motional verification against the case library.", no_args_is_help=True,
    rich_markup_mode=None,
)


@controller_cli.callback()
def _group() -> None:
    """Robot controllers: motional verification against the case library."""


@controller_cli.command("verify")
def verify(
    file: Optional[Path] = typer.Argument(None, metavar="[FILE]", help="Python file defining `class Controller` (see prompts/controller.txt)."),
    robot: str = typer.Option("household", "--robot", help="Scenario whose robot (dt, v_max, w_max) and map to verify for."),
    scenario_file: Optional[Path] = typer.Option(
        None, "--scenario-file", help="A scenario file (any map and robot) to verify for, instead of --robot."
    ),
    cases: Optional[Path] = typer.Option(
        None, "--cases", help="Folder of case files: one whose robot matches exactly pins the cases (else they are generated)."
    ),
    reference: bool = typer.Option(False, "--reference", help="Verify the bundled reference controller instead of FILE."),
    as_json: bool = typer.Option(False, "--json", help="Print the report as JSON."),
    bubblewrap: str = typer.Option("auto", "--bubblewrap", help="auto: use bwrap when it works; require: refuse without it; off."),
) -> None:
    """Run syntax verification and every case of the robot's library in the sandbox; exit 0 only when all pass.

    The cases are generated for the scenario's robot limits and map, unless --cases pins a file for them.
    """
    from app.controller import (
        CaseLibraryError,
        SandboxSettings,
        SandboxUnavailable,
        load_case_library,
        motional_verification,
    )
    from app.robot import reference_code
    from app.scenarios import ScenarioError, load_scenario, load_scenario_file

    if reference == (file is not None):
        raise typer.BadParameter("give a controller FILE or --reference (one of them)")
    if not _is_bubblewrap_mode(bubblewrap):
        raise typer.BadParameter(f"--bubblewrap must be auto, require or off, not {bubblewrap!r}")
    if file is not None:
        try:
            code = file.read_text()
        except (OSError, UnicodeDecodeError) as exc:
            raise typer.BadParameter(f"cannot read {file}: {exc}") from None
    else:
        code = reference_code()
    try:
        scenario = load_scenario_file(scenario_file) if scenario_file is not None else load_scenario(robot)
        library = load_case_library(scenario.robot, cases, scenario=scenario)
        report = motional_verification(code, library, SandboxSettings(bubblewrap=bubblewrap))
    except (ScenarioError, CaseLibraryError, SandboxUnavailable) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    if as_json:
        json.dump({**report.to_json(), "library": library.origin()}, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        _print(report, library, str(file) if file else "reference controller")
    raise typer.Exit(0 if report.passed else 1)


def _print(report, library, name: str) -> None:
    from rich.console import Console
    from rich.table import Table

    console = Console()
    console.print(f"{name}: {library.origin()} (sandbox: {report.isolation or 'not run'})", highlight=False)
    if report.syntax_issues or report.load_error:
        console.print(f"[red]{report.feedback()}[/red]", highlight=False)
    else:
        table = Table(show_lines=False)
        for column in ("case", "covers", "verdict", "rho", "controls / why"):
            table.add_column(column)
        covers = {case.name: ", ".join(case.covers) for case in library.cases}
        colours = {"pass": "green", "fail": "red", "error": "magenta"}
        for case in report.cases:
            note = _first_clause(case.reason) if case.verdict != "pass" else case.flags.describe() if case.flags else ""
            rho = "-" if case.rho is None else f"{case.rho:.3f}"
            table.add_row(case.case, covers.get(case.case, ""), f"[{colours[case.verdict]}]{case.verdict}[/]", rho, note or "")
        console.print(table)
    colour = "green" if report.passed else "red"
    console.print(f"[{colour}]{report.verdict}[/{colour}]: {report.summary()} in {report.wall_s:.2f} s", highlight=False)


def _first_clause(reason: str | None) -> str:
    """The worst failing clause of an explanation (its first '- ' line), else the whole reason."""
    lines = (reason or "").splitlines()
    clauses = [line[2:] for line in lines if line.startswith("- ")]
    return clauses[0] if clauses else (reason or "")


def register(cli: typer.Typer) -> None:
    cli.add_typer(controller_cli, name="controller")


def _is_bubblewrap_mode(value: str) -> TypeGuard[BubblewrapMode]:
    from app.controller.sandbox import BubblewrapMode

    return value in get_args(BubblewrapMode)
