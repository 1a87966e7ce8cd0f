"""`t3 scenarios [NAME] [--json]`: list the scenarios, or show one (regions, robot, rules);
`t3 scenarios validate FILE`: the checks `POST /scenarios` makes, with its words (exit 2 on a bad file);
`t3 scenarios create FILE [--new-version]`: send a file to a running service (`--url`, `T3_API_KEY`)."""

import json
import os
from pathlib import Path
from typing import Annotated, Any, Optional

import httpx2
import typer
import yaml
from rich.console import Console
from rich.table import Table
from typer.core import TyperGroup

from app.core.config import Settings
from app.scenarios._errors import ScenarioError, UnknownScenario
from app.scenarios._examples import GUIDE, example_formulas
from app.scenarios._loader import list_scenarios, load_scenario, scenario_names
from app.scenarios._scenario import Scenario
from app.scenarios._schema import format_number
from app.scenarios._validation import (
    ScenarioInvalid,
    ScenarioLimits,
    canonical_document,
    content_hash,
    media_of,
    read_document_file,
)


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


class _ShowUnlessSubcommand(TyperGroup):
    """`t3 scenarios [NAME]` lists or shows, as before subcommands existed: anything but a subcommand's
    name (or --help) is `t3 scenarios show ...`."""

    def parse_args(self, ctx: Any, args: list[str]) -> list[str]:
        if not args or (args[0] not in self.commands and args[0] not in ("--help", "-h")):
            args = ["show", *args]
        return super().parse_args(ctx, args)


group = typer.Typer(
    cls=_ShowUnlessSubcommand,
    rich_markup_mode=None,
    help="The scenarios: `t3 scenarios [NAME]` lists them or shows one (as `show`); `validate` checks a file "
    "as the service would, `create` sends one to it.",
)
group.command("show")(scenarios)

FileArgument = Annotated[Path, typer.Argument(metavar="FILE", help="a scenario file: YAML, or JSON when it ends in .json")]


@group.command("validate")
def validate(
    file: FileArgument,
    as_json: Annotated[bool, typer.Option("--json", help="print the canonical document as JSON")] = False,
) -> None:
    """Check a scenario file as POST /scenarios does, with the same messages; exit 2 when it is refused."""
    settings = Settings()
    try:
        reserved = scenario_names(settings.scenarios_dir)
        scenario = read_document_file(file, limits=ScenarioLimits.from_settings(settings), reserved=reserved)
    except ScenarioInvalid as invalid:
        typer.echo(f"error: {file}: {invalid}", err=True)
        raise typer.Exit(2) from None
    except ScenarioError as exc:  # the built-ins' folder itself is unreadable
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(1) from None
    document = canonical_document(scenario)
    if as_json:
        typer.echo(json.dumps(document, indent=2))
        return
    typer.echo(
        f"{file}: scenario '{scenario.name}' is valid: {_count(len(scenario.regions), 'region')}, "
        f"{_count(len(scenario.rules), 'rule')}; content hash {content_hash(document)}"
    )


@group.command("create")
def create(
    file: FileArgument,
    url: Annotated[str, typer.Option("--url", envvar="T3_API_URL", help="the service's base URL")] = "http://127.0.0.1:8000",
    new_version: Annotated[
        bool, typer.Option("--new-version", help="make a new version of your scenario of that name (PUT)")
    ] = False,
) -> None:
    """Send a scenario file to a running service (POST /scenarios; --new-version: PUT), with the API key in T3_API_KEY; exit 2 when the service refuses the file, 1 when it cannot be reached."""
    try:
        data = file.read_bytes()
    except OSError as exc:
        typer.echo(f"error: {file}: cannot read the file ({exc.strerror or exc})", err=True)
        raise typer.Exit(2) from None
    content_type = "application/json" if media_of(file) == "json" else "application/yaml"
    headers = {"content-type": content_type}
    api_key = os.environ.get("T3_API_KEY", "").strip()
    if api_key:
        headers["authorization"] = f"Bearer {api_key}"
    base = url.rstrip("/")
    try:
        if new_version:
            name = read_name(data, file)
            response = httpx2.put(f"{base}/scenarios/{name}", content=data, headers=headers, timeout=30.0)
        else:
            response = httpx2.post(f"{base}/scenarios", content=data, headers=headers, timeout=30.0)
    except httpx2.HTTPError as exc:
        typer.echo(f"error: cannot reach the service at {base} ({exc})", err=True)
        raise typer.Exit(1) from None
    body = _json(response)
    if response.status_code in (200, 201):
        typer.echo(
            f"{'created' if response.status_code == 201 else 'updated'} scenario '{body['name']}' version "
            f"{body['version']} (content hash {body['content_hash']}); plan on it with \"scenario\": \"{body['name']}\""
        )
        return
    detail = body.get("detail") if isinstance(body, dict) else None
    hint = " Set T3_API_KEY to your key." if response.status_code == 401 else ""
    typer.echo(f"error: {file}: {detail or response.text[:500]} (HTTP {response.status_code}){hint}", err=True)
    raise typer.Exit(2 if response.status_code in (404, 409, 413, 415, 422) else 1)


def _count(number: int, thing: str) -> str:
    return f"{number} {thing}{'' if number == 1 else 's'}"


def read_name(data: bytes, file: Path) -> str:
    """The `name` a scenario file gives (for the PUT path); exit 2 when there is none to read."""
    try:
        raw = json.loads(data) if media_of(file) == "json" else yaml.safe_load(data)
    except (ValueError, yaml.YAMLError):
        raw = None
    name = raw.get("name") if isinstance(raw, dict) else None
    if not isinstance(name, str) or not name:
        typer.echo(f"error: {file}: name: the file gives no scenario name (run `t3 scenarios validate {file}`)", err=True)
        raise typer.Exit(2)
    return name


def _json(response: httpx2.Response) -> Any:
    try:
        return response.json()
    except ValueError:
        return {}


def register(cli: typer.Typer) -> None:
    cli.add_typer(group, name="scenarios")
