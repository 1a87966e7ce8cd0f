"""`t3 ... --help` as rendered: help text keeps its brackets, flags show no type, usage lines read plainly."""

import re

import pytest
import typer.main
from typer.testing import CliRunner

from app.cli import cli


def _command_paths(command, prefix=()) -> list[tuple[str, ...]]:
    paths = [prefix]
    for name, sub in sorted(getattr(command, "commands", {}).items()):
        paths += _command_paths(sub, (*prefix, name))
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
    assert not re.search(r"\{\w+\}", usage), usage
    assert "<Path,Path>" not in text and ",Path>" not in text


def test_arguments_and_two_path_options_read_as_usage():
    assert re.search(r"Usage: t3 api-key revoke \[OPTIONS\] KEY_ID\b", _help("api-key", "revoke"))
    assert re.search(r"--compare\s+PATH PATH\s", _help("eval"))
