"""Scenarios as the API reads them: the built-ins of the scenarios folder (visible to every caller) and
each caller's own maps in the database, both through `app.storage.scenarios.resolve_scenario`, the one
resolution the workers and the replay page use too.

A built-in file is parsed again only when it changed; a stored version is parsed once per process.
"""

from pathlib import Path

from sqlalchemy.orm import Session

from app.core.config import Settings
from app.scenarios import ScenarioLimits, scenario_names
from app.storage.db import Database
from app.storage.scenarios import ResolvedScenario, builtin_resolved, resolve_scenario


class ScenarioCatalog:
    """The scenarios of `folder` (None: the package's built-ins) and, in `database`, the callers' own."""

    def __init__(self, database: Database, settings: Settings) -> None:
        self._database = database
        self._folder: Path | None = settings.scenarios_dir
        self.limits = ScenarioLimits.from_settings(settings)

    def resolve(
        self, name: str, *, owner_key_id: str | None, version: int | None = None, session: Session | None = None
    ) -> ResolvedScenario:
        """The scenario `name` as this caller sees it, read in `session` (None: a read session of its own);
        raises `app.scenarios.UnknownScenario`."""
        if session is not None:
            return resolve_scenario(session, name, owner_key_id=owner_key_id, version=version, folder=self._folder)
        with self._database.read() as own:
            return resolve_scenario(own, name, owner_key_id=owner_key_id, version=version, folder=self._folder)

    def builtin_names(self) -> list[str]:
        """The built-ins' names: a user's scenario may not take one."""
        return scenario_names(self._folder)

    def builtins(self) -> list[ResolvedScenario]:
        return [builtin_resolved(name, self._folder) for name in self.builtin_names()]
