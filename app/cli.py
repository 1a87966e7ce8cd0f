"""The `t3` command. Each concern contributes its commands through a `register(cli)` function.

Help is shown as written: typer renders it through rich, whose markup would eat `[[x, y, t], ...]`,
and shows `<bool>` after every flag, `{key_id}` for a required argument and `<Path,Path>...` for a
two-path option. The root group presents each command it hands out (and their subcommands) once,
before click formats it.
"""

import importlib
import typing
from typing import Any

import typer
from rich.markup import escape
from typer.core import TyperArgument, TyperGroup, TyperOption


class PlainUsageArgument(TyperArgument):
    """A positional argument shown as `KEY_ID` (required) or `[NAME]` (optional) in the usage line."""

    def _usage_display_name(self) -> str:
        name = self.display_name_raw if self.required else f"[{self.display_name_raw}]"
        return name + ("..." if self.nargs != 1 else "")


def _tuple_metavar(param: TyperOption) -> str | None:
    annotation = getattr(getattr(param, "type_descriptor", None), "annotation", None)
    members = typing.get_args(annotation) if typing.get_origin(annotation) is tuple else ()
    return " ".join(getattr(member, "__name__", str(member)).upper() for member in members) or None


def present(command: Any) -> Any:
    """Escape rich markup in `command`'s help texts and give its parameters plain metavars (recursively)."""
    if getattr(command, "_t3_presented", False):
        return command
    command._t3_presented = True  # type: ignore[attr-defined]
    for text in ("help", "short_help", "epilog"):
        if getattr(command, text, None):
            setattr(command, text, escape(getattr(command, text)))
    for param in command.params:
        if getattr(param, "help", None):
            param.help = escape(param.help)
        if isinstance(param, TyperOption) and param.metavar is None:
            if param.is_flag:
                param.metavar = ""  # a flag takes no value: no type to show
            elif param.nargs > 1:
                param.metavar = _tuple_metavar(param)
        elif isinstance(param, TyperArgument):
            if param.metavar is None:
                param.metavar = param.name.upper()
            param.__class__ = PlainUsageArgument
    make_help_option = command.get_help_option

    def help_option(ctx: Any) -> Any:  # click makes --help per context, outside `params`
        option = make_help_option(ctx)
        if option is not None:
            option.metavar = ""
        return option

    command.get_help_option = help_option
    if isinstance(getattr(command, "commands", None), dict):  # a group (typer carries its own click)
        for sub in command.commands.values():
            present(sub)
    return command


class PresentedGroup(TyperGroup):
    """The `t3` root group: every command it returns is `present`ed."""

    def get_command(self, ctx: Any, cmd_name: str) -> Any:
        command = super().get_command(ctx, cmd_name)
        return present(command) if command is not None else None

    def format_help(self, ctx: Any, formatter: Any) -> None:
        present(self)
        super().format_help(ctx, formatter)


COMMAND_MODULES = [
    # one line per package that adds commands; keep this list sorted
    "app.api.cli",
    "app.composition.cli",
    "app.controller.cli",
    "app.evaluation.cli",
    "app.llm.cli",
    "app.scenarios.cli",
    "app.storage.cli",
    "app.verification.cli",
    "app.viewer.cli",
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
