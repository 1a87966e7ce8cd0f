"""The package's data folders, found with `importlib.resources` wherever the package is installed.

Prompts, built-in scenarios and migrations ship inside the package (`app/prompts`, `app/scenarios/builtin`,
`app/storage/migrations`), so a wheel installed anywhere plans, serves and migrates; the top-level
`prompts/`, `scenarios/` and `migrations/` of a checkout are links to them.
"""

from importlib.resources import files
from pathlib import Path


def _package_folder(*parts: str) -> Path:
    # Anchored at `app` alone, so finding a folder imports none of the subpackages that will read it. A plain
    # install (wheel or editable) keeps package data on the file system; a zipped package is not supported.
    return Path(str(files("app").joinpath(*parts)))


SCENARIOS_DIR = _package_folder("scenarios", "builtin")
PROMPTS_DIR = _package_folder("prompts")
MIGRATIONS_DIR = _package_folder("storage", "migrations")
