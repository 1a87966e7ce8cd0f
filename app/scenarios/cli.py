"""`t3 scenarios [NAME] [--json]`: list the scenarios, or show one (regions, robot, rules)."""

import json
from pathlib import Path
from typing import Annotated, Optional

import typer
from rich.console import Console
from rich.table import Table

from app.scenarios._errors import ScenarioError, UnknownScenario
from app.scenarios._examples import GUIDE, example_formulas
from app.scenarios._loader import list_scenarios, load_scenario
from app.scenarios._scenario import Scenario
from app.scenarios._schema import format_number


BOX_ORDER = "(x_min, x_max, y_min, y_max)"  # the order of a box's four numbers, as the YAML writes them


def _summary(scenario: Scenario) -> dict:
    return {
        "name": scenario.name,
        "title": scenario.title,
        "regions": len(scenario.regions),
        "rules": len(scenario.rules),
        "bounds": scenario.bounds.as_list(),
    }


def _show(console: Console, scenario: Scenario) -> None:
    robot = scenario.robot
    console.print(f"[bold]{scenario.name}[/bold]: {scenario.title}")
    if scenario.description:
        console.print(scenario.description.strip())
    console.print(
        f"bounds {BOX_ORDER} {scenario.bounds.to_text()}; robot {robot.kind} start ({format_number(robot.start.x)}, "
        f"{format_number(robot.start.y)}, {format_number(robot.start.theta)} rad), v_max {format_number(robot.v_max)} m/s, "
        f"w_max {format_number(robot.w_max)} rad/s, dt {format_number(robot.dt)} s"
    )
    regions = Table("region", "kind", "colour", f"shape: box {BOX_ORDER} or polygon [(x, y), ...]", title="regions")
    for region in scenario.regions:
        regions.add_row(region.name, region.kind, region.colour, region.shape.to_text())
    console.print(regions)
    if scenario.rules:
        rules = Table("rule", "meaning", "STL", title="standing rules")
        for rule in scenario.rules:
            rules.add_row(rule.name, rule.description, rule.stl)
        console.print(rules)
    else:
        console.print("standing rules: none")
    examples = Table("example formula (runs as written: t3 plan --stl '...')", "meaning", title=f"examples ({GUIDE})")
    for example in example_formulas(scenario):
        examples.add_row(example.stl, example.meaning)
    console.print(examples)


def scenarios(
    name: Annotated[Optional[str], typer.Argument(metavar="[NAME]", help="show this scenario; omit to list them all")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="print JSON instead of tables")] = False,
    folder: Annotated[
        Optional[Path], typer.Option("--folder", help="scenarios folder (default: $T3_SCENARIOS_DIR or scenarios/)")
    ] = None,
) -> None:
    """List the scenarios, or show one: regions, robot and standing rules."""
    console = Console()
    try:
        if name is None:
            found = list_scenarios(folder)
            if as_json:
                typer.echo(json.dumps([_summary(s) for s in found], indent=2))
                return
            table = Table("name", "title", "regions", "rules", f"bounds {BOX_ORDER}")
            for scenario in found:
                row = _summary(scenario)
                table.add_row(row["name"], row["title"], str(row["regions"]), str(row["rules"]), scenario.bounds.to_text())
            console.print(table)
            return
        scenario = load_scenario(name, folder)
    except UnknownScenario as exc:
        typer.echo(f"Error: {exc}", err=True)
        raise typer.Exit(2) from None
    except ScenarioError as exc:
        typer.echo(f"Error: {exc}", err=True)
        raise typer.Exit(1) from None
    if as_json:
        typer.echo(scenario.model_dump_json(indent=2, exclude_none=True))
    else:
        _show(console, scenario)


def register(cli: typer.Typer) -> None:
    cli.command("scenarios")(scenarios)
