"""`t3 ... --help` as rendered: help text keeps its brackets, flags show no type, usage lines read plainly;
the root's listing, read from a table without importing the commands, says what each command says."""

import json
import re
import subprocess
import sys

import pytest
import typer
import typer.main
from typer.core import TyperGroup
from typer.testing import CliRunner

from app.cli import COMMANDS as TABLE
from app.cli import cli, load_command


def _command_paths(command, prefix=()) -> list[tuple[str, ...]]:
    paths = [prefix]
    if isinstance(command, TyperGroup):
        context = typer.Context(command)
        for name in sorted(command.list_commands(context)):
            paths += _command_paths(command.get_command(context, name), (*prefix, name))
    return paths


COMMANDS = _command_paths(typer.main.get_command(cli))


def _help(*path: str) -> str:
    result = CliRunner().invoke(cli, [*path, "--help"], env={"COLUMNS": "200", "NO_COLOR": "1"})
    assert result.exit_code == 0, result.output
    return result.output


def test_the_trajectory_format_survives_in_verify_help():
    text = _help("verify")
    assert "[[x, y, t], ...], [[[x, y], t], ...]" in text and "[[x, y], ...]" in text


@pytest.mark.parametrize("path", COMMANDS, ids=lambda path: " ".join(path) or "t3")
def test_help_shows_no_type_for_flags_and_plain_usage(path):
    text = _help(*path)
    assert "<bool>" not in text
    usage = next(line for line in text.splitlines() if "Usage:" in line)
    assert not re.search(r"\{[a-z_]+\}", usage), usage  # a parameter's name as a placeholder; {KEY_ID} is typer's required mark
    assert "<Path,Path>" not in text and ",Path>" not in text


def test_arguments_read_as_usage():
    assert re.search(r"Usage: t3 api-key revoke \[OPTIONS\] \{KEY_ID\}", _help("api-key", "revoke"))
    assert re.search(r"Usage: t3 eval-compare \[OPTIONS\] \{A\.json\} \{B\.json\}", _help("eval-compare"))


@pytest.mark.parametrize("name", list(TABLE))
def test_the_root_listing_says_what_each_command_says(name):
    modules, short_help = TABLE[name]
    command = load_command(name)
    assert " ".join((command.help or "").split("\n\n")[0].split()) == short_help


def test_root_help_imports_none_of_the_commands():
    code = ("import json, sys; from typer.testing import CliRunner; from app.cli import cli; "
            "result = CliRunner().invoke(cli, ['--help']); assert result.exit_code == 0, result.output; "
            "print(json.dumps(sorted(sys.modules)))")
    loaded = json.loads(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                                       timeout=60).stdout)
    commands = {module for modules, _ in TABLE.values() for module in modules}
    assert [module for module in loaded if module in commands or module.startswith(("sqlalchemy", "fastapi"))] == []
