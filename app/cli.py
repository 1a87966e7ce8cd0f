"""The `t3` command. Each concern contributes its commands through a `register(cli)` function."""

import importlib

import typer

from app._help import PresentedGroup

COMMAND_MODULES = [
    # one line per package that adds commands; keep this list sorted
    "app.api.cli",
    "app.cascade.cli",
    "app.controller.cli",
    "app.evaluation.cli",
    "app.llm.cli",
    "app.scenarios.cli",
    "app.stl.cli",
    "app.storage.cli",
    "app.viewer.cli",
    "workers.cli",
]

cli = typer.Typer(
    name="t3",
    cls=PresentedGroup,  # help text as written (no rich markup), plain metavars
    help="T3 planning service: natural-language instructions to STL-verified robot trajectories.",
    no_args_is_help=True,
    add_completion=False,
)


@cli.callback()
def _root() -> None:
    """T3 planning service."""


for _module in COMMAND_MODULES:
    importlib.import_module(_module).register(cli)


def main() -> None:
    cli()
