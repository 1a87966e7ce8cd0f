"""The README's path for a new user: `t3` reachable after its set-up, its commands real, a fast subset."""

import re
import sys
import tomllib
from pathlib import Path

import typer
import typer.main

from app.cli import cli
from tests.utils.paths import REPO_ROOT

README = (REPO_ROOT / "README.md").read_text()


def test_the_readme_says_how_to_reach_t3_after_its_setup():
    assert "source .venv/bin/activate" in README and "`.venv/bin/t3 ...`" in README
    # the install the README describes puts `t3` beside the interpreter, where it says
    assert (Path(sys.executable).parent / "t3").exists()


def test_every_t3_command_the_readme_shows_exists():
    root = typer.main.get_command(cli)
    commands = root.list_commands(typer.Context(root))
    used = set(re.findall(r"(?:^|[`;(]\s*|\$ )t3 ([a-z][a-z-]+)", README, flags=re.MULTILINE))
    assert {"serve", "plan", "llm", "verify", "scenarios", "view", "eval", "export-sft"} <= used
    assert used <= set(commands), sorted(used - set(commands))


def test_the_fast_subset_leaves_out_a_registered_slow_marker():
    assert '.venv/bin/python -m pytest -m "not slow"' in README
    markers = tomllib.loads((REPO_ROOT / "pyproject.toml").read_text())["tool"]["pytest"]["ini_options"]["markers"]
    assert any(marker.startswith("slow:") for marker in markers)


def test_the_setup_section_explains_the_sqlite_warning_t3_serve_logs():
    """Issue 25 item 10: the warning's words and fixed version as the code has them, and the ways out."""
    from app.storage.db import SQLITE_FIXED_WAL_RESET

    setup = README.split("## Set-up", 1)[1].split("\n## ", 1)[0]
    fixed = ".".join(map(str, SQLITE_FIXED_WAL_RESET))
    assert f"has the WAL-reset corruption bug fixed in {fixed}`" in setup
    assert "https://sqlite.org/wal.html#walresetbug" in setup
    assert "DATABASE_URL=postgresql+psycopg://" in setup and f"SQLite {fixed} or newer" in setup
    assert "import sqlite3; print(sqlite3.sqlite_version)" in setup
