"""The `t3` command. Each concern contributes its commands through a `register(cli)` function in its `cli.py`.

A command's module is imported only when that command runs (as pip maps command names to modules): `t3
--help` reads the table below and touches nothing else, so it starts at once. Help is plain click text
(`rich_markup_mode=None` on every Typer): brackets in help texts stay as written, and arguments name
their metavars explicitly.
"""

import functools
import importlib
import typer
from typer._click import Command, Context, HelpFormatter  # the click typer vendors and builds on
from typer.core import TyperGroup

# name -> (the modules whose `register` adds it, the one-line help `t3 --help` shows). Kept in the order
# `t3 --help` lists them; tests/test_help.py checks each line against the command's own help.
COMMANDS: dict[str, tuple[tuple[str, ...], str]] = {
    "serve": (("app.composition.cli",), "Run the service on one machine: migrations, the API, worker processes and "
              "the replay page, on SQLite."),
    "worker": (("app.composition.cli",), "Run queued plans: claim, lease, heartbeat, store attempts. SIGTERM stops "
               "it gracefully."),
    "plan": (("app.composition.cli",), "Plan one instruction or STL formula in-process and print the outcome and "
             "every attempt."),
    "eval": (("app.composition.cli",), "Evaluate a dataset: every row a plan in the database, run by an in-process "
             "worker; write the report."),
    "eval-compare": (("app.evaluation.cli",), "Print what changed from one `t3 eval` report to another: each metric, "
                     "and the rows whose status changed."),
    "export-sft": (("app.evaluation.cli",), "Export verified LLM answers (prompt, reasoning, answer) as a "
                   "LLaMA-Factory SFT dataset."),
    "dataset": (("app.dataset.cli",), "Training data from the solver: the task and time planners' own prompts "
                "with verified answers, for any map."),
    "scenarios": (("app.scenarios.cli",), "The scenarios: `t3 scenarios [NAME]` lists them or shows one (as `show`); "
                  "`validate` checks a file as the service would, `create` sends one to it."),
    "migrate": (("app.storage.cli",), "Apply the database migrations (Alembic upgrade head)."),
    "verify": (("app.verification.cli",), "Verify a trajectory against an STL formula: prints rho and why it fails "
               "(exit 0 ok, 1 violated, 2 bad input)."),
    "view": (("app.viewer.cli",), "Serve the replay page: scenarios, every attempt of a plan, the trajectory "
             "replayed."),
    "api-key": (("app.api.cli",), "API keys: while one exists, every request needs one."),
    "controller": (("app.controller.cli",), "Robot controllers: motional verification against the case library."),
    "llm": (("app.llm.cli", "app.composition.cli"), "The LLM endpoints the planners use (T3_LLM_* settings)."),
}


@functools.cache
def load_command(name: str) -> Command:
    """The click command `name`, its modules imported and registered now (once per process)."""
    modules, _ = COMMANDS[name]
    holder = typer.Typer(rich_markup_mode=None)
    for module in modules:
        importlib.import_module(module).register(holder)
    group = typer.main.get_group(holder)
    command = group.get_command(Context(group), name)
    if command is None:
        raise LookupError(f"{', '.join(modules)} registered no command {name!r}")
    return command


class LazyGroup(TyperGroup):
    """The `t3` root group: lists the table's commands and loads one only when it is asked for."""

    def list_commands(self, ctx: Context) -> list[str]:
        return list(COMMANDS)

    def get_command(self, ctx: Context, cmd_name: str) -> Command | None:
        return load_command(cmd_name) if cmd_name in COMMANDS else None

    def format_commands(self, ctx: Context, formatter: HelpFormatter) -> None:
        with formatter.section("Commands"):
            formatter.write_dl([(name, short_help) for name, (_, short_help) in COMMANDS.items()])


cli = typer.Typer(
    name="t3",
    cls=LazyGroup,
    help="T3 planning service: natural-language instructions to STL-verified robot trajectories.",
    no_args_is_help=True,
    add_completion=False,
    rich_markup_mode=None,
)


@cli.callback()
def _root() -> None:
    """T3 planning service."""


def main() -> None:
    cli()
